"""The pictures of ``aeromanip replay plot``: matplotlib (Agg) PNGs of one log.

- ``path_3d.png``: the quadrotor's and the load's paths, the reference path, pick and drop points;
- ``position_error.png``: |P - P*| with the phases shaded and the gate pauses marked;
- ``link_error.png``: 1 - n.n_d and |w_err|;
- ``commands.png``: thrust, angular-velocity and torque commands (and as applied, when logged);
- ``disturbance.png``: the thrust-disturbance estimate b_hat and its rate;
- ``mass.png``: the load mass the controller used, with the mass switches;
- ``estimate_error.png`` (with a truth: the log's ``/vehicle/truth``, or another log's, e.g. the
  ``sitl-bridge`` log of the flight a ``run`` log flew): the state the controller saw minus the
  truth at the same instant (the firmware's clock is both logs' clock), position per axis [cm],
  velocity [cm/s] and attitude [deg]; the true path is drawn in ``path_3d.png`` too.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from aeromanip.logs import channels as ch
from aeromanip.logs.errors import LogError
from aeromanip.logs.reader import LogReader
from aeromanip.mission.app.timeline import RunReport, build_report
from aeromanip.mission.events import EventKind, GraspFinished, MassSwitched


@dataclass(frozen=True)
class Series:
    """The records of one channel as arrays: ``t`` (N,), and per field (N,), (N, 3) or (N, 9)."""

    t: np.ndarray
    fields: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.t)


def load_series(log: LogReader, topics: Iterable[str]) -> dict[str, Series]:
    """Numeric fields of ``topics`` as arrays (one pass over the file; null -> NaN)."""
    wanted = list(topics)
    rows: dict[str, list[dict[str, Any]]] = {t: [] for t in wanted}
    for m in log.messages(wanted):
        rows[m.topic].append(m.record)
    out = {}
    for topic, records in rows.items():
        spec = ch.CHANNELS[topic]
        fields = {}
        for f in spec.fields:
            if f.kind in ("number", "vec3", "mat3"):
                n = f.length
                empty = np.empty((0,) if n is None else (0, n))
                fields[f.name] = np.array([r[f.name] for r in records], dtype=float) if records else empty
        out[topic] = Series(fields.pop("t"), fields)
    return out


def _shade_phases(ax: Any, report: RunReport, label: bool = True) -> None:
    colors = ("#e8eef8", "#f6efe2")
    for i, p in enumerate(report.phases):
        ax.axvspan(p.start, p.end, color=colors[i % 2], zorder=0, lw=0)
        if label:
            ax.text((p.start + p.end) / 2, 1.0, p.phase, transform=ax.get_xaxis_transform(), ha="center",
                    va="bottom", fontsize=7, rotation=30, clip_on=False)
    for g in report.gate_pauses:
        end = g.end if g.end is not None else report.t_end
        if end is not None:
            ax.axvspan(g.start, end, color="tab:red", alpha=0.2, zorder=1, lw=0, hatch="//")
        ax.axvline(g.start, color="tab:red", lw=0.8, ls="--", zorder=2)


def _legend(ax: Any, **options: Any) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**options)


def _mark_points(log: LogReader, report: RunReport, state: Series) -> list[tuple[str, str, np.ndarray]]:
    """(kind, label, position) of the pick and drop points: the mission's markers when given,
    and the load's position at each successful grasp and each release."""
    points = []
    text = log.metadata.get("scene_markers", {}).get("json")
    if text:
        try:
            for m in json.loads(text):
                points.append((str(m.get("kind", "pick")), str(m.get("label", "")), np.array(m["position"], float)))
        except (ValueError, KeyError, TypeError):
            pass
    if len(state):
        for e in report.grasps + report.releases:
            if isinstance(e.payload, GraspFinished) and not e.payload.success:
                continue
            if e.kind is EventKind.GRASP_ATTEMPT:
                continue
            i = min(int(np.searchsorted(state.t, e.t)), len(state) - 1)
            kind = "pick" if e.kind is EventKind.GRASP_RESULT else "drop"
            points.append((kind, f"{kind} {'' if e.task is None else e.task}".strip(), state.fields["load_pos"][i]))
    return points


def estimate_errors(state: Series, truth: Series) -> tuple[np.ndarray, dict[str, np.ndarray]] | None:
    """At the state's instants within the truth's span: (t, {"position": (N, 3) [m], "velocity": (N,)
    [m/s], "attitude": (N,) [rad]}), the state minus the truth (position and velocity interpolated,
    the attitude of the nearest truth sample); None when they do not overlap."""
    if len(state) == 0 or len(truth) < 2:
        return None
    keep = (state.t >= truth.t[0]) & (state.t <= truth.t[-1])
    if not keep.any():
        return None
    t = state.t[keep]
    pos = np.stack([np.interp(t, truth.t, truth.fields["quad_pos"][:, k]) for k in range(3)], axis=1)
    vel = np.stack([np.interp(t, truth.t, truth.fields["quad_vel"][:, k]) for k in range(3)], axis=1)
    nearest = np.clip(np.searchsorted(truth.t, t), 0, len(truth) - 1)
    r_true = truth.fields["attitude"][nearest].reshape(-1, 3, 3)
    r_est = state.fields["attitude"][keep].reshape(-1, 3, 3)
    cos = np.clip((np.einsum("nij,nij->n", r_true, r_est) - 1.0) / 2.0, -1.0, 1.0)
    return t, {"position": state.fields["quad_pos"][keep] - pos,
               "velocity": np.linalg.norm(state.fields["quad_vel"][keep] - vel, axis=1), "attitude": np.arccos(cos)}


def write_plots(log: LogReader, out_dir: str | os.PathLike[str], truth_log: LogReader | None = None) -> list[Path]:
    """Writes the PNGs into ``out_dir`` (created if needed); returns their paths. The truth comes
    from ``truth_log`` when given, else from the log's own ``/vehicle/truth`` if it has one."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LogError(out, f"cannot create the output directory: {exc.strerror or exc}") from None
    report = build_report(log)
    topics = [t for t in (ch.STATE, ch.REFERENCE, ch.COMMAND, ch.COMMAND_APPLIED, ch.INTERNALS) if t in log.topics]
    s = load_series(log, topics)
    empty = Series(np.empty(0), {})
    state, ref, cmd, internals = (s.get(t, empty) for t in (ch.STATE, ch.REFERENCE, ch.COMMAND, ch.INTERNALS))
    applied = s.get(ch.COMMAND_APPLIED, empty)
    source = truth_log if truth_log is not None else log
    truth = load_series(source, [ch.TRUTH])[ch.TRUTH] if ch.TRUTH in source.topics else empty
    title = f"{report.run_info.get('mission', log.path.name)} ({report.run_info.get('backend', '?')})"
    files: list[Path] = []

    def save(fig: Any, name: str) -> None:
        fig.suptitle(title, fontsize=9)
        path = out / name
        try:
            fig.savefig(path, dpi=110)
        except OSError as exc:
            raise LogError(path, f"cannot write: {exc.strerror or exc}") from None
        finally:
            plt.close(fig)
        files.append(path)

    # 3-D path
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    if len(state):
        q, p = state.fields["quad_pos"], state.fields["load_pos"]
        ax.plot(q[:, 0], q[:, 1], q[:, 2], color="tab:blue", lw=1.2, label="quadrotor P")
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color="tab:orange", lw=1.0, label="load p")
    if len(ref):
        r = ref.fields["quad_pos"]
        ax.plot(r[:, 0], r[:, 1], r[:, 2], color="tab:green", lw=1.0, ls="--", label="reference P*")
    if len(truth):
        q = truth.fields["quad_pos"]
        ax.plot(q[:, 0], q[:, 1], q[:, 2], color="black", lw=0.8, ls=":", label="quadrotor P (truth)")
    styles = {"pick": ("tab:purple", "^"), "drop": ("tab:cyan", "v")}
    for kind, label, pos in _mark_points(log, report, state):
        c, m = styles.get(kind, ("gray", "o"))
        ax.scatter([pos[0]], [pos[1]], [pos[2]], color=c, marker=m, s=50, depthshade=False)
        ax.text(pos[0], pos[1], pos[2], f" {label}", fontsize=7, color=c)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    _legend(ax, loc="upper left", fontsize=8)
    save(fig, "path_3d.png")

    # position error
    fig, ax = plt.subplots(figsize=(9, 4), layout="constrained")
    _shade_phases(ax, report)
    if len(internals):
        ax.plot(internals.t, internals.fields["pos_err"], color="tab:blue", lw=1.0, label="|P - P*|")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("position error |P - P*| [m]")
    _legend(ax, loc="upper right", fontsize=8)
    save(fig, "position_error.png")

    def time_panels(name: str, panels: list[tuple[str, str, str]]) -> None:
        """A figure of internals fields over time, one panel per (field, y label, colour)."""
        fig, axes = plt.subplots(len(panels), 1, figsize=(9, 2.5 * len(panels)), sharex=True, layout="constrained")
        for i, (ax, (field, ylabel, color)) in enumerate(zip(axes, panels, strict=True)):
            _shade_phases(ax, report, label=i == 0)
            if len(internals):
                y = internals.fields[field]
                ax.plot(internals.t, np.linalg.norm(y, axis=1) if y.ndim == 2 else y, color=color, lw=1.0)
            ax.set_ylabel(ylabel)
        axes[-1].set_xlabel("t [s]")
        save(fig, name)

    time_panels("link_error.png", [("link_err", "link error 1 - n.n_d", "tab:blue"),
                                   ("link_rate_err", "|link rate error| [rad/s]", "tab:orange")])

    # commands
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(9, 7), sharex=True, layout="constrained")
    for a in (a1, a2, a3):
        _shade_phases(a, report, label=a is a1)
    for series, style, tag in ((cmd, "-", "commanded"), (applied, ":", "applied")):
        if not len(series):
            continue
        a1.plot(series.t, series.fields["thrust"], ls=style, color="tab:blue", lw=1.0, label=f"thrust ({tag})")
        for i, axis in enumerate("xyz"):
            color = ("tab:red", "tab:green", "tab:blue")[i]
            a2.plot(series.t, series.fields["quad_rate"][:, i], ls=style, color=color, lw=0.9, label=f"{axis} ({tag})")
            a3.plot(series.t, series.fields["link_torque"][:, i], ls=style, color=color, lw=0.9,
                    label=f"{axis} ({tag})")
    a1.set_ylabel("thrust U [N]")
    a2.set_ylabel("quad rate [rad/s]")
    a3.set_ylabel("link torque [N m]")
    a3.set_xlabel("t [s]")
    for a in (a1, a2, a3):
        _legend(a, loc="upper right", fontsize=7, ncol=2)
    save(fig, "commands.png")

    time_panels("disturbance.png", [("dist_est", "disturbance estimate b_hat [N]", "tab:blue"),
                                    ("dist_est_rate", "b_hat' [N/s]", "tab:orange")])

    errors = estimate_errors(state, truth)
    if errors is not None:
        t, err = errors
        fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(9, 7), sharex=True, layout="constrained")
        for a in (a1, a2, a3):
            _shade_phases(a, report, label=a is a1)
        for k, axis in enumerate("xyz"):
            a1.plot(t, 100.0 * err["position"][:, k], color=("tab:red", "tab:green", "tab:blue")[k], lw=0.9,
                    label=f"{axis}: rms {100.0 * np.sqrt(np.mean(err['position'][:, k] ** 2)):.2f} cm")
        a2.plot(t, 100.0 * err["velocity"], color="tab:purple", lw=0.9)
        a3.plot(t, np.degrees(err["attitude"]), color="tab:orange", lw=0.9)
        a2.set_ylabel("|velocity| [cm/s]")
        a3.set_ylabel("attitude [deg]")
        a3.set_xlabel("t [s]")
        a1.set_ylabel("state - truth: position [cm]")
        _legend(a1, loc="upper right", fontsize=7, ncol=3)
        save(fig, "estimate_error.png")

    # mass parameter
    fig, ax = plt.subplots(figsize=(9, 3.5), layout="constrained")
    _shade_phases(ax, report)
    if len(internals):
        ax.step(internals.t, internals.fields["load_mass_ctrl"], where="post", color="tab:blue", lw=1.2)
    for e in report.mass_switches:
        ax.axvline(e.t, color="tab:purple", lw=0.8, ls="--")
        if isinstance(e.payload, MassSwitched):
            ax.annotate(f"{e.payload.old} -> {e.payload.new} kg", (e.t, 0.5),
                        xycoords=("data", "axes fraction"), fontsize=7, rotation=90, ha="right")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("load mass used [kg]")
    save(fig, "mass.png")
    return files
