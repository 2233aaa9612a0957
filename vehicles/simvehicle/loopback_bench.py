"""Benchmark of the MAVLink setpoint stream over loopback UDP against the sim vehicle in real time,
for both backends (pymavlink against the ArduPilot emulation, MAVSDK against the PX4 one): the
loop rate the backend holds, the command latency (send -> the sim vehicle's tick that first
applies it) and the send-interval jitter. Every tick sends a distinct thrust, which is how a
sent setpoint is found among the applied ones (MAVSDK re-sends setpoints on its own). Figures
are medians over repeated runs: the machine is shared and noisy.

    python -m aeromanip.vehicles.simvehicle.loopback_bench [--rate HZ] [--seconds S] [--repeats N]
"""

from __future__ import annotations

import argparse
import socket
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

from aeromanip.controller.params import VehicleParams
from aeromanip.controller.types import Command
from aeromanip.controller.vec3 import ZERO
from aeromanip.vehicles.mavlink.autopilot import AutopilotName
from aeromanip.vehicles.mavlink.backend import MavlinkBackend, MavlinkConfig
from aeromanip.vehicles.mavlink.mavsdk_backend import MavsdkVehicle
from aeromanip.vehicles.mavlink.pymavlink_backend import MavlinkVehicle
from aeromanip.vehicles.simvehicle.server import SimVehicleConfig, SimVehicleServer

BACKENDS: dict[str, AutopilotName] = {"mavlink": "ardupilot", "mavsdk": "px4"}
"""Backend -> the autopilot it is measured against."""
THRUST_STEP = 1e-4
"""Normalised thrust added per tick (a distinct, matchable value that stays near idle)."""


@dataclass(frozen=True)
class LoopbackFigures:
    """One run: ``sent`` setpoints, ``applied`` of them found applied by the vehicle, the loop rate
    [Hz of host time], latencies [ms, sorted] and the send-interval jitter [ms, std]."""

    backend: str
    loop_rate_hz: float
    sent: int
    applied: int
    latency_ms: tuple[float, ...]
    jitter_ms: float

    @property
    def latency_median_ms(self) -> float:
        return statistics.median(self.latency_ms) if self.latency_ms else float("nan")

    @property
    def latency_p95_ms(self) -> float:
        return self.latency_ms[int(0.95 * len(self.latency_ms))] if self.latency_ms else float("nan")

    @property
    def latency_max_ms(self) -> float:
        return self.latency_ms[-1] if self.latency_ms else float("nan")


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _connect(backend: str, cfg: MavlinkConfig) -> MavlinkBackend:
    if backend == "mavsdk":
        return MavsdkVehicle.connect(cfg)
    return MavlinkVehicle.connect(cfg)


def measure(backend: str, rate_hz: float = 100.0, seconds: float = 2.0) -> LoopbackFigures:
    """Stream ``seconds`` of setpoints at ``rate_hz`` over ``backend`` to a real-time sim vehicle
    (its control mode entered, not armed) and measure them."""
    if backend not in BACKENDS:
        raise ValueError(f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
    port = free_udp_port()
    veh = VehicleParams()
    server = SimVehicleServer(f"udpin:127.0.0.1:{port}", SimVehicleConfig(autopilot=BACKENDS[backend], speed=1.0))
    server.start()
    url = f"udpout://127.0.0.1:{port}" if backend == "mavsdk" else f"udpout:127.0.0.1:{port}"
    cfg = MavlinkConfig(url, mass_cal_kg=veh.quad_mass + veh.load_mass, link_length_m=veh.link_length,
                        rate_hz=rate_hz, connect_timeout_s=10.0)  # fmt: skip
    v = _connect(backend, cfg)
    try:
        v.enter_control_mode(Command(0.0, ZERO))
        cal = v.calibration
        sent: list[tuple[float, float]] = []  # (thrust field, host send time)
        period = 1.0 / rate_hz
        start = time.monotonic()
        next_t = start
        while (now := time.monotonic()) - start < seconds:
            thrust = round(THRUST_STEP * (len(sent) + 1), 6)
            v.apply(Command(cal.to_newtons(thrust), ZERO))
            sent.append((thrust, now))
            next_t += period
            pause = next_t - time.monotonic()
            if pause > 0.0:
                time.sleep(pause)
        elapsed = time.monotonic() - start
        time.sleep(0.1)  # the last setpoints arrive
        v.stop_stream()
        first_applied: dict[float, float] = {}
        for record in list(server.setpoints):
            first_applied.setdefault(round(record.thrust, 6), record.host_apply)
    finally:
        v.close()
        server.stop()
    latencies = sorted(1e3 * (first_applied[th] - t) for th, t in sent if th in first_applied)
    gaps = [b - a for (_, a), (_, b) in zip(sent, sent[1:], strict=False)]
    jitter = 1e3 * statistics.pstdev(gaps) if len(gaps) > 1 else float("nan")
    return LoopbackFigures(backend, len(sent) / elapsed, len(sent), len(latencies), tuple(latencies), jitter)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m aeromanip.vehicles.simvehicle.loopback_bench",
                                     description=__doc__.split("\n\n")[0] if __doc__ else None)  # fmt: skip
    parser.add_argument("--rate", type=float, default=100.0, help="setpoint rate [Hz] (default 100)")
    parser.add_argument("--seconds", type=float, default=2.0, help="length of one run [s] (default 2)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per backend (default 3)")
    parser.add_argument("--backend", choices=tuple(BACKENDS), action="append", help="default: both")
    args = parser.parse_args(argv)
    for backend in args.backend or list(BACKENDS):
        runs = [measure(backend, args.rate, args.seconds) for _ in range(args.repeats)]

        def med(values: list[float]) -> float:
            return statistics.median(values)

        rate = med([r.loop_rate_hz for r in runs])
        print(f"{backend} ({BACKENDS[backend]} sim vehicle), {args.rate:g} Hz for {args.seconds:g} s, "
              f"median of {len(runs)}: loop {rate:.1f} Hz ({rate / args.rate:.3f} of the rate); latency median "
              f"{med([r.latency_median_ms for r in runs]):.2f} ms, p95 {med([r.latency_p95_ms for r in runs]):.2f} ms, "
              f"max {med([r.latency_max_ms for r in runs]):.2f} ms; send-interval jitter "
              f"{med([r.jitter_ms for r in runs]):.2f} ms (std); applied "
              f"{sum(r.applied for r in runs)}/{sum(r.sent for r in runs)} setpoints", flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
