"""What the live view costs the run per control tick, with no viewer, with a viewer that reads
everything, and with one that subscribes to everything and never reads (a stalled viewer)::

    python -m aeromanip.logs.live_bench [--ticks 4000] [--repeats 5]

Each run sends the synthetic ticks of :mod:`logs.synthetic` (five records a tick) through a
:class:`~logs.live.LiveView`, unpaced, and times the ``write`` calls: medians over the repeats of
the wall time and of the calling thread's CPU time per tick. The viewers are WebSocket clients on
this machine (``websockets``, a test dependency) speaking the SDK's protocol.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

from aeromanip.logs import channels as ch
from aeromanip.logs.live import LiveView
from aeromanip.logs.synthetic import tick_records

SUBPROTOCOL = "foxglove.sdk.v1"
TOPICS = (ch.STATE, ch.REFERENCE, ch.COMMAND, ch.COMMAND_APPLIED, ch.INTERNALS)


class SubscribingViewer(threading.Thread):
    """A client that subscribes to every channel, then reads (``reads``) or only holds the socket."""

    def __init__(self, url: str, reads: bool) -> None:
        super().__init__(daemon=True)
        self.url = url
        self.reads = reads
        self.frames = 0
        self.subscribed = threading.Event()
        self.stop = threading.Event()

    def run(self) -> None:
        from websockets.exceptions import ConnectionClosed  # a test dependency, only for this benchmark
        from websockets.sync.client import connect
        from websockets.typing import Subprotocol

        with connect(self.url, subprotocols=[Subprotocol(SUBPROTOCOL)], open_timeout=10) as ws:
            while True:
                msg = ws.recv(timeout=10)
                if isinstance(msg, str) and json.loads(msg).get("op") == "advertise":
                    channels = json.loads(msg)["channels"]
                    break
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": i, "channelId": c["id"]} for i, c in enumerate(channels)]}))
            self.subscribed.set()
            while not self.stop.is_set():
                if not self.reads:
                    self.stop.wait(0.05)
                    continue
                try:
                    msg = ws.recv(timeout=0.1)
                except TimeoutError:
                    continue
                except ConnectionClosed:  # the server went away first (the run ended)
                    break
                if isinstance(msg, bytes):
                    self.frames += 1

    def close(self) -> None:
        self.stop.set()
        self.join(timeout=10)


def _one_run(records: list[dict[str, dict[str, Any]]], viewer: str) -> tuple[float, float, int]:
    live = LiveView(port=0)
    client = None if viewer == "none" else SubscribingViewer(live.url, reads=viewer == "reading")
    if client is not None:
        client.start()
        if not client.subscribed.wait(10):
            raise RuntimeError("the benchmark's viewer did not connect")
        time.sleep(0.5)  # the subscriptions take effect
    wall = cpu = 0.0
    try:
        for i, recs in enumerate(records):
            t = i * 0.005
            w0, c0 = time.perf_counter(), time.thread_time()
            for topic in TOPICS:
                live.write(topic, t, recs[topic])
            wall += time.perf_counter() - w0
            cpu += time.thread_time() - c0
    finally:
        frames = 0
        if client is not None:
            time.sleep(0.2)
            client.close()
            frames = client.frames
        live.close()
    n = len(records)
    return wall / n * 1e6, cpu / n * 1e6, frames


def live_cost(ticks: int = 4000, repeats: int = 5) -> dict[str, float]:
    """Median wall and CPU microseconds per tick of the live view's writes, per kind of viewer."""
    records = [tick_records(i * 0.005) for i in range(ticks)]
    out: dict[str, float] = {}
    for viewer in ("none", "reading", "stalled"):
        runs = [_one_run(records, viewer) for _ in range(repeats)]
        out[f"live_{viewer}_wall_us_per_tick_median"] = statistics.median(r[0] for r in runs)
        out[f"live_{viewer}_cpu_us_per_tick_median"] = statistics.median(r[1] for r in runs)
        out[f"live_{viewer}_frames_received_median"] = statistics.median(r[2] for r in runs)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m aeromanip.logs.live_bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--ticks", type=int, default=4000, help="control ticks per run (default 4000)")
    p.add_argument("--repeats", type=int, default=5, help="runs per kind of viewer (default 5)")
    args = p.parse_args(argv)
    for k, v in live_cost(args.ticks, args.repeats).items():
        print(f"  {k:<42} {v:10.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
