"""What the command line prints: tables, one line per mission event, the mission summary, and the
JSON files it writes."""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

from aeromanip.mission.errors import UserError
from aeromanip.mission.events import (
    Aborted,
    FailsafeFired,
    GatePaused,
    GateResumed,
    GraspChecked,
    GraspFinished,
    Landed,
    LiftedOff,
    MassSwitched,
    MissionEvent,
    Notice,
    PhaseStarted,
    Released,
)


def _fmt(v: Any) -> str:
    if v is None:
        return "never"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def print_table(rows: dict[str, Any], out: TextIO = sys.stdout) -> None:
    """``key  value`` lines, keys aligned (floats to 6 significant digits, None as "never")."""
    width = max(len(k) for k in rows)
    for k, v in rows.items():
        print(f"  {k:<{width}}  {_fmt(v)}", file=out)


def write_json(path: str | Path, data: dict[str, Any]) -> None:
    """Write ``data`` as indented JSON; a path that cannot be written is a :class:`UserError`."""
    try:
        Path(path).write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    except OSError as exc:
        raise UserError(f"{path}: cannot write: {exc.strerror or exc}") from None


def silence_stdout() -> None:
    """Point the standard output at the null device: its reader went away (``| head``, a closed
    terminal), and what is still printed (and the interpreter's last flush) goes nowhere."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # no file descriptor behind it (a captured stream): nothing to silence
        pass
    finally:
        os.close(devnull)


def shown(show: Callable[[], None]) -> None:
    """Run ``show`` (terminal output): a standard output that cannot be written any more (its
    reader went away: a broken pipe; a hung-up terminal: EIO) ends the output, not the command (the
    mission's result, its JSON and its log are written regardless)."""
    try:
        show()
    except OSError:
        silence_stdout()


class ProgressPrinter:
    """An event sink printing one line per mission event: sim time, task k of n, what happened.
    A standard output whose reader went away stops the printing, never the flight."""

    def __init__(self, n_tasks: int, out: TextIO = sys.stdout) -> None:
        self.n = n_tasks
        self.out = out

    def __call__(self, event: MissionEvent) -> None:
        shown(lambda: self._print(event))

    def _print(self, event: MissionEvent) -> None:
        if isinstance(event.payload, Notice):  # a line of the flight outside the mission's clock
            print(event.payload.message, file=sys.stderr if event.payload.level == "error" else self.out, flush=True)
            return
        what = describe(event)
        if what is None:
            return
        task = event.task
        where = f"task {task + 1}/{self.n}" if task is not None else " " * (len(str(self.n)) * 2 + 6)
        print(f"[{event.t:7.2f} s] {where}  {what}", file=self.out, flush=True)


def describe(event: MissionEvent) -> str | None:
    """The event as a short line for the terminal (None: not shown)."""
    p = event.payload
    if isinstance(p, PhaseStarted):
        name = event.phase or "?"
        return name + ("  (gated descent)" if p.gated and "descend" in name else "")
    if isinstance(p, GatePaused):
        return f"  gate: paused, error {p.error * 1000:.1f} mm > {p.tolerance * 1000:.1f} mm"
    if isinstance(p, GateResumed):
        return f"  gate: resumed after {p.end - p.start:.2f} s (peak {p.peak_error * 100:.1f} cm)"
    if isinstance(p, GraspFinished):
        return f"  grasp of {p.object}: {'held' if p.success else 'missed'} (attempt {p.attempt})"
    if isinstance(p, GraspChecked):
        if p.confirmable is False:
            noise = p.noise if p.noise is not None else float("nan")
            return (f"  grasp check by lifting: cannot confirm (half the object's weight, {p.bound:.3f} N, is within "
                    f"the estimate's noise {noise:.3f} N): counted as missed; grasp_confirmation: ack trusts the "
                    "gripper")
        verdict = "held" if p.held else "missed (switched back)"
        return (f"  grasp check by lifting: estimate moved {p.dist_est - p.dist_est_before:+.3f} N, bound "
                f"{p.bound:.3f} N: {verdict}")
    if isinstance(p, Released):
        return f"  released {p.object} at {p.target}: {p.placement_error_m * 100:.1f} cm off"
    if isinstance(p, MassSwitched):
        line = f"  load mass {p.old:.3f} -> {p.new:.3f} kg (centre of mass re-computed)"
        if p.vertical_dist_est is not None:
            line += f"; estimate's vertical {p.vertical_dist_est[0]:+.3f} -> {p.vertical_dist_est[1]:+.3f} N"
        if p.object_mass_est_kg is not None:
            line += f", the object weighed {p.object_mass_est_kg:.3f} kg by it"
        return line
    if isinstance(p, Aborted):
        return f"ABORT: {p.reason}"
    if isinstance(p, FailsafeFired):
        return f"FAILSAFE ({p.cause}): {p.reason}; {p.result}"
    if isinstance(p, Landed):
        return "landed"
    if isinstance(p, LiftedOff):
        return (f"  lifted off after {p.ground_s:.2f} s on the ground, at {p.position[2]:.3f} m climbing "
                f"{p.velocity[2]:.2f} m/s")
    if isinstance(p, Notice):
        return p.message
    return None


def print_mission_summary(summary: dict[str, Any], out: TextIO = sys.stdout) -> None:
    """The mission summary for a human: outcome, figures, objects and the phase table."""
    print(f"outcome: {summary['outcome']}" + (f" ({summary['reason']})" if summary["reason"] else ""), file=out)
    print(f"sim time {summary['sim_time_s']:.2f} s, wall time {summary['wall_time_s']:.2f} s, "
          f"gate pauses {summary['gate_pauses']}, peak position error {summary['peak_pos_err_m'] * 100:.1f} cm, "
          f"peak thrust {summary['peak_thrust_N']:.2f} N, peak torque {summary['peak_torque_Nm']:.3f} N m", file=out)
    for o in summary["objects"]:
        err = "-" if o["placement_error_m"] is None else f"{o['placement_error_m'] * 100:.1f} cm"
        print(f"  {o['name']} -> {o['target']}: {'placed' if o['placed'] else 'NOT placed'}, error {err}, "
              f"{o['grasp_attempts']} grasp attempt(s)", file=out)
    print("  phase            task   start [s]  time [s]  peak err [cm]  rms err [cm]", file=out)
    for p in summary["phases"]:
        task = "-" if p["task"] is None else str(p["task"] + 1)
        dur = "-" if p["duration_s"] is None else f"{p['duration_s']:.2f}"
        print(f"  {p['name']:<16} {task:>4} {p['start_s']:>11.2f} {dur:>9} {p['peak_pos_err_m'] * 100:>14.2f} "
              f"{p['rms_pos_err_m'] * 100:>13.2f}", file=out)
