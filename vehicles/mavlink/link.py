"""A MAVLink 2 connection through pymavlink: URLs, thread-safe sending, 1 Hz heartbeats in a
thread, and message signing.

URLs (pymavlink's, plus the MAVSDK spellings): ``udpin:HOST:PORT`` (listen), ``udpout:HOST:PORT``
(send to), ``udp:`` (= udpin), ``tcp:HOST:PORT``, ``tcpin:HOST:PORT``, ``udpin://``, ``udpout://``,
``tcp://``, ``serial:///dev/ttyUSB0:57600`` and a plain serial device ``/dev/ttyUSB0[:BAUD]``
(also ``DEVICE,BAUD``; 57600 baud when not given).

Signing (MAVLink 2): the key is 64 hex characters, or any other text taken as a passphrase and
hashed with SHA-256 (MAVProxy's ``signing setup``). With a key every outgoing message is signed
and every unsigned or wrongly signed incoming message is dropped (counted in ``stats``), except
RADIO_STATUS, which radios inject unsigned (ArduPilot allows it too).
"""

from __future__ import annotations

import hashlib
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import all as mavlink

# ``mavlink`` is the MAVLink 2 dialect module (``all``: common, ardupilotmega and the rest), imported
# by name: no MAVLINK20 / MAVLINK_DIALECT environment variable decides it, and every link encodes
# and parses with it (see MavlinkLink).

DEFAULT_SERIAL_BAUD = 57600
GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190  # MAV_COMP_ID_MISSIONPLANNER
UNSIGNED_ALLOWED = frozenset({109})  # RADIO_STATUS


class LinkError(RuntimeError):
    """A connection that cannot be opened or a bad URL / key; the message is one line."""


@dataclass(frozen=True)
class Endpoint:
    """A parsed URL: pymavlink ``device`` string, ``baud`` for serial, and whether this side
    listens (learns its peer from the first packet) or sends first."""

    device: str
    baud: int
    listens: bool
    url: str


_HOST_PORT = re.compile(r"^(?P<host>[^:/]+):(?P<port>\d{1,5})$")


def parse_url(url: str) -> Endpoint:
    """Parse a connection URL or raise :class:`LinkError` saying what is expected."""
    text = url.strip()
    expected = "expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or a serial device[:BAUD]"
    m = re.match(r"^(udpin|udpout|udp|tcp|tcpin|tcpout)(://|:)(.*)$", text)
    if m:
        scheme, rest = m.group(1), m.group(3)
        hp = _HOST_PORT.match(rest)
        if not hp or not 0 < int(hp.group("port")) < 65536:
            raise LinkError(f"connection {url!r}: {expected}")
        scheme = {"udp": "udpin", "tcpout": "tcp"}.get(scheme, scheme)
        return Endpoint(f"{scheme}:{rest}", 0, scheme in ("udpin", "tcpin"), url)
    if text.startswith("serial://"):
        text = text[len("serial://") :]
    if text.startswith("/dev/") or re.match(r"^COM\d+", text, re.IGNORECASE):
        device, baud = text, DEFAULT_SERIAL_BAUD
        sm = re.match(r"^(.*?)[:,](\d+)$", text)
        if sm:
            device, baud = sm.group(1), int(sm.group(2))
        if baud <= 0:
            raise LinkError(f"connection {url!r}: bad baud rate")
        return Endpoint(device, baud, False, url)
    raise LinkError(f"connection {url!r}: {expected}")


def parse_signing_key(text: str) -> bytes:
    """The 32-byte signing key: 64 hex characters, or SHA-256 of a passphrase (MAVProxy)."""
    key = text.strip()
    if not key:
        raise LinkError("--signing-key: empty; give 64 hex characters or a passphrase")
    if re.fullmatch(r"[0-9a-fA-F]{64}", key):
        return bytes.fromhex(key)
    return hashlib.sha256(key.encode("utf-8")).digest()


# MAVLink 2 frame sizes [bytes]: 12 header + payload + 2 CRC (+ 13 signature when signed)
_PAYLOAD_BYTES = {"SET_ATTITUDE_TARGET": 39, "LOCAL_POSITION_NED": 28, "ATTITUDE_QUATERNION": 48, "HEARTBEAT": 9}


def link_load(rate_hz: float, baud: int, signed: bool = False) -> float:
    """Fraction of a serial link's capacity (8N1: 10 bits a byte, both directions counted as
    sharing one half-duplex radio) used by the setpoint stream plus the two state streams at
    ``rate_hz`` and 1 Hz heartbeats. Above ~0.8 the link cannot keep up: lower ``--rate``.
    At 57600 baud, 200 Hz needs 5.5 times the capacity and even 50 Hz 1.4 times (about 30 Hz
    fits); at 921600 baud (USB/Ethernet-class links) 200 Hz uses a third."""
    extra = 14 + (13 if signed else 0)
    streamed = ("SET_ATTITUDE_TARGET", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION")
    stream = sum(_PAYLOAD_BYTES[m] + extra for m in streamed)
    bytes_per_s = rate_hz * stream + 2 * (_PAYLOAD_BYTES["HEARTBEAT"] + extra)
    return bytes_per_s * 10.0 / baud


@dataclass
class LinkStats:
    """Counters of a link (mutable, updated by the link)."""

    sent: int = 0
    received: int = 0
    bad_data: int = 0
    rejected_signature: int = 0


HeartbeatFn = Callable[[], Any]
"""Builds the HEARTBEAT message to send (called from the heartbeat thread)."""


class MavlinkLink:
    """One MAVLink 2 connection. ``send`` may be called from any thread; ``recv`` from one reader
    thread only. ``close`` stops the heartbeat thread and closes the connection."""

    def __init__(
        self,
        url: str,
        *,
        system_id: int = GCS_SYSTEM_ID,
        component_id: int = GCS_COMPONENT_ID,
        signing_key: bytes | None = None,
    ) -> None:
        self.endpoint = parse_url(url)
        # pymavlink's mavutil (the transports) writes MAVLINK_DIALECT into os.environ when it is
        # imported: imported here, when a link is opened, so that importing aeromanip changes no
        # environment variable.
        from pymavlink import mavutil

        try:
            kwargs: dict[str, Any] = dict(source_system=system_id, source_component=component_id, autoreconnect=False)
            if self.endpoint.baud:
                kwargs["baud"] = self.endpoint.baud
            self._conn = mavutil.mavlink_connection(self.endpoint.device, **kwargs)
        except (OSError, ValueError) as exc:
            raise LinkError(f"connection {url!r}: {exc}") from None
        # MAVLink 2 on this connection whatever dialect mavutil chose from the environment: our
        # encoder/parser, and no switching on the first byte (which would set MAVLINK20 globally).
        self._conn.mav = mavlink.MAVLink(self._conn, srcSystem=system_id, srcComponent=component_id)
        self._conn.mav.robust_parsing = True
        self._conn.WIRE_PROTOCOL_VERSION = mavlink.WIRE_PROTOCOL_VERSION
        self._conn.first_byte = False
        self.system_id = system_id
        self.component_id = component_id
        self.stats = LinkStats()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._heartbeat_thread: threading.Thread | None = None
        self._heartbeat_stopped = threading.Event()
        self.signing = signing_key is not None
        if signing_key is not None:
            if len(signing_key) != 32:
                raise LinkError("signing key: expected 32 bytes")
            self._conn.setup_signing(
                signing_key, sign_outgoing=True, allow_unsigned_callback=self._allow_unsigned, link_id=0
            )

    @staticmethod
    def _allow_unsigned(_mav: Any, msg_id: int) -> bool:
        return msg_id in UNSIGNED_ALLOWED

    @property
    def mav(self) -> Any:
        """pymavlink's encoder (``link.mav.heartbeat_encode(...)`` builds a message)."""
        return self._conn.mav

    @property
    def closed(self) -> bool:
        return self._stop.is_set()

    def send(self, msg: Any) -> None:
        """Send one message (thread-safe); silently nothing once closed."""
        with self._lock:
            if self._stop.is_set():
                return
            try:
                self._conn.mav.send(msg)
            except OSError:
                return
            self.stats.sent += 1

    def recv(self, timeout: float) -> Any | None:
        """The next message, waiting up to ``timeout`` [s]; None when nothing arrived. Messages
        refused by signing or damaged are counted and skipped."""
        deadline = time.monotonic() + max(0.0, timeout)
        while not self._stop.is_set():
            with self._lock:
                try:
                    msg = self._conn.recv_msg()
                except (OSError, ValueError):
                    msg = None
            if msg is not None:
                if msg.get_type() == "BAD_DATA":
                    if "signature" in str(getattr(msg, "reason", "")).lower():
                        self.stats.rejected_signature += 1
                    else:
                        self.stats.bad_data += 1
                    continue
                self.stats.received += 1
                return msg
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return None
            try:
                self._conn.select(min(remaining, 0.05))
            except (OSError, ValueError):
                time.sleep(min(remaining, 0.01))
        return None

    def fileno(self) -> int:
        """The connection's file descriptor (for select)."""
        return self._conn.fd if self._conn.fd is not None else self._conn.port.fileno()

    def start_heartbeat(self, build: HeartbeatFn, period_s: float = 1.0) -> None:
        """Send ``build()`` now and then every ``period_s`` from a daemon thread until close()."""
        if self._heartbeat_thread is not None:
            return

        def run() -> None:
            while not self._stop.is_set():
                if not self._heartbeat_stopped.is_set():
                    self.send(build())
                self._stop.wait(period_s)

        self._heartbeat_thread = threading.Thread(target=run, name="mavlink-heartbeat", daemon=True)
        self._heartbeat_thread.start()

    def stop_heartbeat(self) -> None:
        """Stop sending heartbeats for good while everything else keeps flowing (fault injection:
        the ground station's heartbeat lost with the link up)."""
        self._heartbeat_stopped.set()

    def gcs_heartbeat(self) -> Any:
        """A ground-station HEARTBEAT (MAV_TYPE_GCS, autopilot invalid)."""
        return self.mav.heartbeat_encode(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
        )

    def close(self) -> None:
        """Stop the heartbeat thread and close the connection (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        if self._heartbeat_thread is not None:
            self._heartbeat_thread.join(timeout=2.0)
        with self._lock:
            try:
                self._conn.close()
            except OSError:
                pass
