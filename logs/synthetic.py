"""A synthetic pick-and-place run written through the real :class:`~logs.writer.LogWriter`.

For tests, for trying ``aeromanip replay`` without a simulator, and for measuring the writer::

    python -m logs.synthetic OUT.mcap --duration 60 --rate 200

prints the file size per simulated minute and the writer's wall time per control tick. The
records follow the channel contract of :mod:`logs.channels` with smooth, deterministic values
(a function of ``t`` only), so two runs write the same messages.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from aeromanip.logs import channels as ch
from aeromanip.logs.derived import complete
from aeromanip.logs.writer import LogAttachment, LogWriter, run_metadata

LINK_LENGTH = 0.6
PHASES = ("takeoff", "approach", "grasp", "transport", "release", "return", "land")
_FRACTIONS = (0.10, 0.20, 0.12, 0.25, 0.10, 0.15, 0.08)
MISSION_YAML = b"""# synthetic mission (logs.synthetic)
name: synthetic
tasks:
  - pick: [1.0, 0.5, 0.3]
    drop: [-1.0, 1.5, 0.3]
"""


def _ref(t: float) -> tuple[list[float], ...]:
    """P* and its derivatives 0..3: a smooth closed curve."""
    w = 0.1
    s, c = math.sin(w * t), math.cos(w * t)
    s3, c3 = math.sin(3 * w * t), math.cos(3 * w * t)
    pos = [2.0 * s, 1.5 * (1.0 - c), 1.5 + 0.3 * s3]
    vel = [2.0 * w * c, 1.5 * w * s, 0.9 * w * c3]
    acc = [-2.0 * w * w * s, 1.5 * w * w * c, -2.7 * w * w * s3]
    jerk = [-2.0 * w ** 3 * c, -1.5 * w ** 3 * s, -8.1 * w ** 3 * c3]
    return pos, vel, acc, jerk


def _unit(v: Sequence[float]) -> list[float]:
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return [v[0] / n, v[1] / n, v[2] / n]


def tick_records(t: float, load_mass: float = 0.0, tick: str = "control") -> dict[str, dict[str, Any]]:
    """The records of one control tick at ``t``: state, reference, command, applied command,
    controller internals, and the truth of which the state is an estimate (off by a few
    millimetres)."""
    pos, vel, acc, jerk = _ref(t)
    decay = math.exp(-0.05 * t)
    err = [0.05 * decay * math.sin(1.3 * t), 0.04 * decay * math.cos(0.9 * t), 0.02 * math.sin(0.7 * t)]
    err_rate = [0.065 * decay * math.cos(1.3 * t), -0.036 * decay * math.sin(0.9 * t), 0.014 * math.cos(0.7 * t)]
    quad = [pos[i] + err[i] for i in range(3)]
    quad_v = [vel[i] + err_rate[i] for i in range(3)]
    swing = [0.08 * math.sin(1.1 * t), 0.06 * math.cos(0.8 * t), 1.0]
    n = _unit(swing)
    load = [quad[i] - LINK_LENGTH * n[i] for i in range(3)]
    load_v = [quad_v[i] - 0.05 * math.cos(1.1 * t) for i in range(3)]
    tilt, yaw = 0.1 * math.sin(0.5 * t), 0.2 * math.sin(0.05 * t)
    ct, st, cy, sy = math.cos(tilt), math.sin(tilt), math.cos(yaw), math.sin(yaw)
    att = [cy, -sy * ct, sy * st, sy, cy * ct, -cy * st, 0.0, st, ct]
    nd = _unit([0.02 * math.sin(0.2 * t), 0.0, 1.0])
    zero = [0.0, 0.0, 0.0]
    pos_err = math.sqrt(sum(e * e for e in err))
    thrust = (1.5 + load_mass) * (9.81 + acc[2]) + 0.05 * math.sin(2.0 * t)
    rate = [0.3 * math.cos(0.5 * t), 0.1 * math.sin(0.3 * t), 0.01 * math.cos(0.05 * t)]
    torque = [0.02 * math.sin(1.1 * t), -0.01 * math.cos(0.8 * t), 0.0]
    command = {"t": t, "tick": tick, "thrust": thrust, "quad_rate": rate, "link_torque": torque}
    applied = {"t": t, "tick": tick, "thrust": min(thrust, 30.0), "quad_rate": rate, "link_torque": torque}
    records = {
        ch.STATE: {"t": t, "quad_pos": quad, "quad_vel": quad_v, "load_pos": load, "load_vel": load_v,
                   "attitude": att},
        ch.REFERENCE: {"t": t, "quad_pos": pos, "quad_vel": vel, "quad_acc": acc, "quad_jerk": jerk,
                       "link_dir": nd, "link_dir_d": [0.004 * math.cos(0.2 * t), 0.0, 0.0],
                       "link_dir_dd": [-0.0008 * math.sin(0.2 * t), 0.0, 0.0], "link_dir_ddd": zero,
                       "heading": yaw},
        ch.COMMAND: command,
        ch.COMMAND_APPLIED: applied,
        ch.TRUTH: {"t": t, "quad_pos": [quad[0] - 0.004 * math.sin(0.3 * t), quad[1] + 0.003, quad[2] - 0.002],
                   "quad_vel": [quad_v[0] - 0.01 * math.cos(0.3 * t), quad_v[1], quad_v[2]], "load_pos": load,
                   "load_vel": load_v, "attitude": att, "body_rate": rate, "specific_force": [0.0, 0.0, 9.81 + acc[2]],
                   "thrust": thrust, "load_mass": load_mass, "resting": 0.0},
        ch.INTERNALS: {
            "t": t, "cm_pos_err": err, "cm_vel_err": err_rate, "acc_cmd": [acc[0], acc[1], acc[2] + 9.81],
            "thrust_dir_err": 1.0 - math.cos(0.01 * math.sin(t)),
            "link_err": 1.0 - sum(n[i] * nd[i] for i in range(3)), "link_rate_err": [0.01 * math.sin(t), 0.0, 0.0],
            "lyap_cm": pos_err ** 2, "lyap_rate_cm": 0.5 * pos_err ** 2, "lyap_link": 0.01 * decay,
            "lyap_rate_link": 0.005 * decay, "est_input": 0.01 * math.sin(0.4 * t), "thrust_acc": 9.81 + acc[2],
            "dist_est": 0.3 * (1.0 - decay), "dist_est_rate": 0.015 * decay,
            "dist_est_vec": [0.0, 0.0, 0.3 * (1.0 - decay)], "dist_est_rate_vec": [0.0, 0.0, 0.015 * decay],
            "load_mass_ctrl": load_mass,
            "pos_err": pos_err,
        },
    }
    # the derived fields as the reader computes them (r, n, w; n*), so that the records are
    # those a reader gives back
    return {topic: complete(topic, record) for topic, record in records.items()}


@dataclass(frozen=True)
class SyntheticRun:
    """What :func:`write_synthetic_log` wrote."""

    path: str
    ticks: int
    duration_s: float
    summary: dict[str, Any]
    writer_seconds: float
    """Wall time spent inside the writer's calls (excluding record generation)."""


def mission_events(duration_s: float) -> list[tuple[float, dict[str, Any]]]:
    """Phase transitions over ``duration_s`` with a gate pause, a grasp and a release: records
    with the fields a mission writes (see the README's "Logs and replay")."""
    events: list[tuple[float, dict[str, Any]]] = []
    start = 0.0
    for name, frac in zip(PHASES, _FRACTIONS, strict=True):
        task = 0 if name in ("approach", "grasp", "transport", "release") else None
        span = frac * duration_s
        data = {"duration_s": round(span, 3), "gated": name in ("grasp", "release"), "end_pos": [0.0, 0.0, 1.0]}
        events.append((round(start, 3), {"kind": "phase", "phase": name, "task": task, "data": data}))
        if name == "grasp":
            pause, resume = round(start + 0.3 * span, 3), round(start + 0.3 * span + 0.4, 3)
            got = round(start + 0.8 * span, 3)
            events += [
                (pause, {"kind": "gate_pause", "phase": name, "task": 0, "data": {"error": 0.21, "tolerance": 0.2}}),
                (resume, {"kind": "gate_resume", "phase": name, "task": 0,
                          "data": {"start": pause, "end": resume, "peak_error": 0.23}}),
                (round(start + 0.6 * span, 3), {"kind": "grasp_attempt", "phase": name, "task": 0,
                                                "data": {"object": "box", "attempt": 1}}),
                (got, {"kind": "grasp_result", "phase": name, "task": 0,
                       "data": {"object": "box", "success": True, "attempt": 1}}),
                (got, {"kind": "mass_switch", "phase": name, "task": 0, "data": {"old": 0.0, "new": 0.2}}),
            ]
        if name == "release":
            at = round(start + 0.5 * span, 3)
            events += [
                (at, {"kind": "release", "phase": name, "task": 0,
                      "data": {"object": "box", "target": "bin", "success": True, "placement_error_m": 0.0123,
                               "tip_pos": [0.5, 0.5, 0.0]}}),
                (at, {"kind": "mass_switch", "phase": name, "task": 0, "data": {"old": 0.2, "new": 0.0}}),
            ]
        start += span
    return sorted(events, key=lambda e: e[0])


def write_synthetic_log(path: str | os.PathLike[str], *, duration_s: float = 20.0, rate_hz: float = 200.0,
                        applied: bool = True, summary: bool = True, truth: bool = False,
                        **writer_options: Any) -> SyntheticRun:
    """Writes a synthetic run of ``duration_s`` at ``rate_hz`` control ticks to ``path`` (with
    ``truth``, the truth of which its state is an estimate too)."""
    n = int(round(duration_s * rate_hz))
    events = mission_events(duration_s)
    metadata = run_metadata(version="synthetic", backend="synthetic", seed=0, mission="synthetic",
                            parameters={"control_rate": rate_hz, "link_length": LINK_LENGTH})
    attach = [LogAttachment("synthetic.yaml", MISSION_YAML)]
    spent = 0.0
    clock = time.perf_counter
    c0 = clock()
    log = LogWriter(path, metadata=metadata, attachments=attach, **writer_options)
    spent += clock() - c0
    mass, k = 0.0, 0
    peak = 0.0
    topics = [ch.STATE, ch.REFERENCE, ch.COMMAND] + ([ch.COMMAND_APPLIED] if applied else []) + [ch.INTERNALS]
    topics += [ch.TRUTH] if truth else []
    for i in range(n + 1):
        t = i / rate_hz
        while k < len(events) and events[k][0] <= t:
            et, ev = events[k]
            if ev["kind"] == "mass_switch":
                mass = ev["data"]["new"]
            c0 = clock()
            log.event(et, ev)
            spent += clock() - c0
            k += 1
        recs = tick_records(t, mass)
        peak = max(peak, recs[ch.INTERNALS]["pos_err"])
        c0 = clock()
        for topic in topics:
            log.write(topic, t, recs[topic])
        spent += clock() - c0
    result = {"outcome": "success", "mission": "synthetic", "duration": n / rate_hz, "ticks": n + 1,
              "peak_pos_err": peak, "tasks": [{"task": 0, "placement_error": 0.0123, "grasped": True}]}
    c0 = clock()
    log.close(result if summary else None)
    spent += clock() - c0
    return SyntheticRun(str(path), n + 1, n / rate_hz, result, spent)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m logs.synthetic", description=__doc__.split("\n\n")[0])
    p.add_argument("out", help="the MCAP file to write")
    p.add_argument("--duration", type=float, default=60.0, help="simulated seconds (default 60)")
    p.add_argument("--rate", type=float, default=200.0, help="control ticks per second (default 200)")
    p.add_argument("--no-applied", action="store_true", help="do not log /command/applied")
    p.add_argument("--compression", default="zstd", choices=("zstd", "lz4", "none"))
    args = p.parse_args(argv)
    run = write_synthetic_log(args.out, duration_s=args.duration, rate_hz=args.rate, applied=not args.no_applied,
                              compression=args.compression)
    size = os.path.getsize(args.out)
    print(f"{run.path}: {run.ticks} ticks, {run.duration_s:g} s simulated, {size / 1e6:.2f} MB "
          f"({size / 1e6 * 60 / run.duration_s:.2f} MB per simulated minute)")
    print(f"writer: {run.writer_seconds:.3f} s wall, {run.writer_seconds / run.ticks * 1e6:.1f} us per control tick")
    return 0


if __name__ == "__main__":
    sys.exit(main())
