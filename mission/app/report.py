"""The text of ``aeromanip replay info``: a :class:`~aeromanip.mission.app.timeline.RunReport`
for a human."""

from __future__ import annotations

from typing import Any

from aeromanip.logs import channels as ch
from aeromanip.logs.encoding import encode_json
from aeromanip.logs.export import flatten
from aeromanip.mission.app.timeline import GatePause, RunReport
from aeromanip.mission.events import MassSwitched, MissionEvent


def _t(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def _err(x: float | None) -> str:
    return "-" if x is None else f"{x:.4g}"


def _value(v: Any) -> str:
    """Exact text of a summary value (floats with their shortest round-trip form)."""
    if isinstance(v, str):
        return v
    return encode_json(v)


def _data(data: dict[str, Any]) -> str:
    return "  ".join(f"{k}={_value(v)}" for k, v in data.items())


def _event_line(e: MissionEvent) -> str:
    task = "" if e.task is None else f"task {e.task}  "
    return f"  {e.t:10.3f}  {task}{e.kind.value:<14} {_data(e.payload.data())}".rstrip()


def _pause_line(p: GatePause) -> str:
    if p.end is None:
        span = f"{_t(p.start)} - (still paused at the end of the log)"
    else:
        span = f"{_t(p.start)} - {_t(p.end)} ({p.end - p.start:.3f} s)"
    extra = []
    if p.error_at_pause is not None:
        extra.append(f"error at pause {_err(p.error_at_pause)} m")
    if p.peak_error is not None:
        extra.append(f"peak {_err(p.peak_error)} m")
    return f"gate pause {span}" + (", " + ", ".join(extra) if extra else "")


def _placements(r: RunReport) -> list[str]:
    lines = []
    for e in r.releases:
        for k, v in e.payload.data().items():
            if "placement" in k or k.endswith("_err") or k.endswith("_error"):
                task = "" if e.task is None else f" task {e.task}"
                lines.append(f"  release at {e.t:.3f}{task}: {k} = {_value(v)}")
    if r.summary is not None:
        for k, v in flatten(r.summary).items():
            if "placement" in k:
                lines.append(f"  summary {k} = {_value(v)}")
    return lines


def format_report(r: RunReport) -> str:
    """The report as lines of text."""
    info = r.run_info
    out = [f"log        {r.file}"]
    mission = info.get("mission", "?")
    if r.attachments:
        mission += f"  (attached: {', '.join(r.attachments)})"
    out.append(f"mission    {mission}")
    backend = [f"backend    {info.get('backend', '?')}"]
    for key in ("seed", "version"):
        if key in info:
            backend.append(f"{key} {info[key]}")
    out.append("    ".join(backend))
    if r.duration is None:
        out.append("duration   - (no control ticks logged)")
    else:
        out.append(f"duration   {r.duration:.3f} s  (t = {_t(r.t_start)} .. {_t(r.t_end)})")
    counts = r.message_counts
    shown = [f"{counts.get(t, 0)} {t}" for t in ch.REPLAY_TOPICS if t in counts]
    out.append(f"messages   {', '.join(shown)}")
    if r.recovery is not None:
        lost = "nothing lost" if r.recovery.get("complete") == "true" else f"stopped: {r.recovery.get('stopped')}"
        out.append(f"recovered  by 'replay recover' ({lost})")
    out.append(f"outcome    {r.outcome}")

    out.append("")
    out.append("phase timeline (position error |P - P*| [m] from /controller/internals)")
    out.append(f"  {'start':>10}  {'end':>10}  {'duration':>9}  {'phase':<16} {'task':>4}  {'peak':>9}  {'RMS':>9}")
    pauses = list(r.gate_pauses)
    if not r.phases:
        out.append("  (no phase events)")
    for p in r.phases:
        task = "-" if p.task is None else str(p.task)
        out.append(f"  {p.start:10.3f}  {p.end:10.3f}  {p.duration:9.3f}  {p.phase:<16} {task:>4}  "
                   f"{_err(p.peak_pos_err):>9}  {_err(p.rms_pos_err):>9}")
        for g in [g for g in pauses if p.start <= g.start < p.end or (g.start == p.end == r.t_end)]:
            out.append(f"  {'':>10}  {'':>10}  {'':>9}    {_pause_line(g)}")
            pauses.remove(g)
    for g in pauses:
        out.append(f"  {_pause_line(g)}")

    for title, rows in (("grasps", r.grasps), ("releases", r.releases), ("mass switches", r.mass_switches),
                        ("aborts and failsafes", r.alerts)):
        out.append("")
        out.append(f"{title}: {'none' if not rows else len(rows)}")
        for e in rows:
            if isinstance(e.payload, MassSwitched):
                task = "" if e.task is None else f"task {e.task}  "
                line = f"  {e.t:10.3f}  {task}load mass {_value(e.payload.old)} -> {_value(e.payload.new)} kg"
                if e.payload.object_mass_est_kg is not None:
                    line += f"  (object {_value(e.payload.object_mass_est_kg)} kg by the estimate)"
                out.append(line)
            else:
                out.append(_event_line(e))
    if r.unreadable_events:
        out.append("")
        out.append(f"unreadable events: {r.unreadable_events} (not of this version's kinds or fields; skipped)")
    placements = _placements(r)
    out.append("")
    out.append(f"placement errors: {'none logged' if not placements else len(placements)}")
    out.extend(placements)

    out.append("")
    if r.summary is None:
        out.append("summary: none - the run did not finish (a crashed or killed run's log)")
    else:
        out.append("summary (as the run wrote it)")
        out.extend(f"  {k}: {_value(v)}" for k, v in r.summary.items())
    return "\n".join(out)
