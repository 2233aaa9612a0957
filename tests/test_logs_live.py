"""The live view with a real WebSocket client speaking the Foxglove protocol (``websockets``; the
SDK's server speaks it as subprotocol ``foxglove.sdk.v1``, the successor of the name
``foxglove.websocket.v1``, and refuses the old name): it advertises every channel of the log, sends the records on
/vehicle/state and /tf as the writer encodes them, and a client that leaves, or never reads, costs
the run nothing: the log written beside it is the log written without it."""

from __future__ import annotations

import json
import struct
import time
from pathlib import Path
from typing import Any

import pytest
from aeromanip.logs import channels as ch
from aeromanip.logs import schemas
from aeromanip.logs.live import LiveView, LiveViewError, LogTee, open_live_view, parse_address
from aeromanip.logs.reader import LogReader
from aeromanip.logs.synthetic import tick_records
from aeromanip.logs.writer import LogWriter
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from websockets.sync.client import ClientConnection, connect

SUBPROTOCOL = "foxglove.sdk.v1"
TOPICS = (ch.STATE, ch.REFERENCE, ch.COMMAND, ch.INTERNALS)
DT = 0.01
GIVE_UP_S = 20.0


def feed(sink: Any, start: int, n: int) -> None:
    """Ticks ``start .. start+n-1`` of the synthetic run, every 10 ms of log time."""
    for i in range(start, start + n):
        t = i * DT
        recs = tick_records(t)
        for topic in TOPICS:
            sink.write(topic, t, recs[topic])


def advertised(ws: ClientConnection) -> dict[str, dict[str, Any]]:
    """The channels the server advertises, by topic (read until the advertise op)."""
    deadline = time.monotonic() + GIVE_UP_S
    while time.monotonic() < deadline:
        msg = ws.recv(timeout=GIVE_UP_S)
        if isinstance(msg, str) and json.loads(msg).get("op") == "advertise":
            return {c["topic"]: c for c in json.loads(msg)["channels"]}
    raise AssertionError("no advertise message")


def test_parse_address() -> None:
    assert parse_address("8765") == ("127.0.0.1", 8765)
    assert parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert parse_address("[::1]:9000") == ("::1", 9000)
    for bad in ("", "host:", "host:port", "70000"):
        with pytest.raises(ValueError, match="PORT|port"):
            parse_address(bad)
    with pytest.raises(LiveViewError, match="--live"):
        open_live_view("nope:x")


def test_a_port_in_use_is_a_one_line_error() -> None:
    live = LiveView(port=0)
    try:
        with pytest.raises(LiveViewError, match=f"127.0.0.1:{live.port}") as info:
            LiveView(port=live.port)
        assert "\n" not in str(info.value)
    finally:
        live.close()


def test_a_client_lists_the_channels_and_receives_state_and_tf() -> None:
    live = LiveView(port=0)
    try:
        with connect(live.url, subprotocols=[SUBPROTOCOL], open_timeout=GIVE_UP_S) as ws:
            channels = advertised(ws)
            assert set(channels) == set(ch.CHANNELS) | set(ch.FOXGLOVE_TOPICS)
            state = channels[ch.STATE]
            assert (state["encoding"], state["schemaName"], state["schemaEncoding"]) == (
                "protobuf", "aeromanip.VehicleState", "protobuf")
            assert channels[ch.TF]["schemaName"] == "foxglove.FrameTransforms"
            subscriptions = {1: ch.STATE, 2: ch.TF}
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": sid, "channelId": channels[topic]["id"]} for sid, topic in subscriptions.items()]}))
            got: dict[str, list[tuple[int, bytes]]] = {ch.STATE: [], ch.TF: []}
            tick, deadline = 0, time.monotonic() + GIVE_UP_S
            while not (got[ch.STATE] and got[ch.TF]) and time.monotonic() < deadline:
                feed(live, tick, 10)  # the subscription takes effect in the server's own time
                tick += 10
                try:
                    while True:
                        frame = ws.recv(timeout=0.05)
                        if isinstance(frame, bytes) and frame[0] == 0x01:  # message data
                            sid, log_time = struct.unpack_from("<IQ", frame, 1)
                            got[subscriptions[sid]].append((log_time, frame[13:]))
                except TimeoutError:
                    pass
            assert got[ch.STATE] and got[ch.TF], "no message data within the time limit"
        state_class = schemas.message_class("aeromanip.VehicleState")
        for log_time, data in got[ch.STATE]:
            t = log_time / 1e9
            i = round(t / DT)
            expected = tick_records(i * DT)[ch.STATE]
            m = state_class.FromString(data)
            assert m.t == expected["t"] and list(m.quad_pos) == expected["quad_pos"]
            assert list(m.attitude) == expected["attitude"]
        for log_time, data in got[ch.TF]:
            tf = FrameTransforms.FromString(data)
            quad = next(x for x in tf.transforms if x.child_frame_id == "quad")
            expected = tick_records(round(log_time / 1e9 / DT) * DT)[ch.STATE]["quad_pos"]
            assert [quad.translation.x, quad.translation.y, quad.translation.z] == expected
            assert log_time % 50_000_000 == 0  # 20 Hz of log time
    finally:
        live.close()


@pytest.mark.long  # 20 s; test_run_live's client and the SIGKILL/recover tests stay in the default run
def test_viewers_that_leave_or_never_read_lose_nothing_of_the_log(tmp_path: Path) -> None:
    """The same run logged alone and through a tee with a live view whose one client subscribes to
    everything and never reads, and whose other client disconnects mid-run: identical messages."""
    alone, teed = tmp_path / "alone.mcap", tmp_path / "teed.mcap"
    with LogWriter(alone) as log:
        log.event(0.0, {"kind": "phase", "phase": "takeoff"})
        feed(log, 0, 300)
        log.close({"outcome": "success"})
    live = LiveView(port=0, message_backlog_size=16)
    with LogTee(LogWriter(teed), live) as tee:
        tee.event(0.0, {"kind": "phase", "phase": "takeoff"})
        with connect(live.url, subprotocols=[SUBPROTOCOL], open_timeout=GIVE_UP_S) as idle:
            channels = advertised(idle)
            idle.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": i, "channelId": c["id"]} for i, c in enumerate(channels.values())]}))
            with connect(live.url, subprotocols=[SUBPROTOCOL], open_timeout=GIVE_UP_S) as leaving:
                advertised(leaving)
                feed(tee, 0, 150)
            feed(tee, 150, 150)  # after a viewer went away mid-run
        tee.close({"outcome": "success"})
    assert not live.active
    with LogReader(alone) as a, LogReader(teed) as b:
        assert list(a.raw_messages()) == list(b.raw_messages())
        assert b.summary == {"outcome": "success"}
