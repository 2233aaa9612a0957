"""The control loop's rate and jitter over MAVLink with and without a live viewer::

    python -m aeromanip.mission.app.live_flight_bench [--example pick-and-place] [--repeats 1]
        [--backend mavlink] [--autopilot ardupilot]

Each run flies the shipped mission in real time against ``aeromanip sim-vehicle`` (the built-in
simulator behind our MAVLink emulation of the autopilot, speed 1) with ``aeromanip run ... --live
PORT --no-log``; in the runs "with viewer" a WebSocket client (the one of
:mod:`aeromanip.logs.live_bench`) subscribes to every channel and reads everything from the
moment the live view is up. The figures are the run's own ``link`` summary (vehicle time): loop
rate, median tick interval and its standard deviation (the jitter), the fraction of late ticks.
Medians over the repeats. Both processes and the viewer share this machine's cores, as on a
companion computer.
"""

from __future__ import annotations

import argparse
import json
import re
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

from aeromanip.logs.live_bench import SubscribingViewer

FIGURES = ("loop_rate_hz", "tick_interval_median_ms", "tick_interval_jitter_ms", "late_tick_fraction")


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _watch(stream: IO[str], lines: list[str]) -> threading.Thread:
    def pump() -> None:
        for line in stream:
            lines.append(line.rstrip("\n"))

    t = threading.Thread(target=pump, daemon=True)
    t.start()
    return t


def _wait_for(lines: list[str], pattern: str, proc: subprocess.Popen[str], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if any(re.search(pattern, line) for line in list(lines)):
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.05)
    return False


def one_flight(example: str, backend: str, autopilot: str, viewer: bool) -> dict[str, Any]:
    """Fly ``example`` once in real time over MAVLink; the run's link figures and the frames the
    viewer received (0 without one)."""
    aeromanip = [sys.executable, "-m", "aeromanip"]
    udp = _free_port(socket.SOCK_DGRAM)
    live_port = _free_port(socket.SOCK_STREAM)
    url = f"udpout://127.0.0.1:{udp}" if backend == "mavsdk" else f"udpout:127.0.0.1:{udp}"
    with tempfile.TemporaryDirectory() as tmp:
        summary_path = Path(tmp) / "summary.json"
        serve = ["sim-vehicle", "--listen", f"udpin:127.0.0.1:{udp}", "--autopilot", autopilot, "--example", example]
        sv = subprocess.Popen([*aeromanip, *serve, "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                              text=True)  # fmt: skip
        sv_lines: list[str] = []
        assert sv.stdout is not None
        _watch(sv.stdout, sv_lines)
        client = None
        try:
            if not _wait_for(sv_lines, r"^sim vehicle: ", sv, 30.0):
                raise RuntimeError("the sim vehicle did not start")
            run = subprocess.Popen([*aeromanip, "run", "--example", example, "--backend", backend, "--connect", url,
                                    "--arm", "--no-log", "--live", f"127.0.0.1:{live_port}", "--json",
                                    str(summary_path)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                   text=True)  # fmt: skip
            run_lines: list[str] = []
            assert run.stdout is not None
            pump = _watch(run.stdout, run_lines)
            if viewer:
                if not _wait_for(run_lines, r"^live view: ", run, 60.0):
                    raise RuntimeError("the run's live view did not start:\n" + "\n".join(run_lines))
                client = SubscribingViewer(f"ws://127.0.0.1:{live_port}", reads=True)
                client.start()
                if not client.subscribed.wait(15.0):
                    raise RuntimeError("the benchmark's viewer did not connect")
            code = run.wait(timeout=600)
            pump.join(timeout=5)
            if not summary_path.exists():  # an aborted flight still has its summary and its figures
                raise RuntimeError(f"the flight failed (exit {code}):\n" + "\n".join(run_lines[-20:]))
            summary = json.loads(summary_path.read_text(encoding="utf-8"))
        finally:
            frames = 0
            if client is not None:
                client.close()
                frames = client.frames
            sv.terminate()
            sv.wait(timeout=10)
    out = {k: float(summary["link"][k]) for k in FIGURES}
    out["viewer_frames"] = float(frames)
    out["outcome_success"] = float(summary["outcome"] == "success")
    out["stale_state_failsafe"] = float("stale_state" in str(summary.get("reason")))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    doc = __doc__ or ""
    p = argparse.ArgumentParser(prog="python -m aeromanip.mission.app.live_flight_bench",
                                description=doc.split("\n\n")[0])  # fmt: skip
    p.add_argument("--example", default="pick-and-place", help="shipped mission to fly (default pick-and-place)")
    p.add_argument("--backend", choices=("mavlink", "mavsdk"), default="mavlink")
    p.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot")
    p.add_argument("--repeats", type=int, default=1, help="flights per condition (default 1)")
    args = p.parse_args(argv)
    for viewer in (False, True):
        runs = [one_flight(args.example, args.backend, args.autopilot, viewer) for _ in range(args.repeats)]
        label = "with a reading viewer" if viewer else "no viewer"
        print(f"{label} ({args.repeats} flight(s), {args.backend}, {args.autopilot} sim vehicle, medians):")
        for k in (*FIGURES, "viewer_frames", "outcome_success", "stale_state_failsafe"):
            print(f"  {k:<28} {statistics.median(r[k] for r in runs):10.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
