"""Our side of the MAVLink command protocol: COMMAND_LONG out, COMMAND_ACK back.

One command in flight per command id (an ACK names only the command). A command without an
ACK is sent again with the ``confirmation`` field counted up, ``attempts`` times in all, each
waiting ``ack_timeout_s``; an ACK with result IN_PROGRESS is not final: the command then runs
without retransmission until its final ACK or ``in_progress_timeout_s`` after the last progress
report. Every outcome is a :class:`CommandState` with a :class:`CommandStatus`.

Pure bookkeeping, no I/O and no lock: the backend sends the :class:`CommandRequest` values this
module returns, feeds it the ACKs it receives, and serialises the calls (its own lock). Times
are host monotonic seconds.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass


class MavResult(enum.IntEnum):
    """MAV_RESULT (common.xml)."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    CANCELLED = 6
    COMMAND_LONG_ONLY = 7
    COMMAND_INT_ONLY = 8
    COMMAND_UNSUPPORTED_MAV_FRAME = 9

    @property
    def text(self) -> str:
        """The result in words, as the refusal messages print it ("temporarily rejected")."""
        return self.name.lower().replace("_", " ")


def result_text(result: int) -> str:
    """A MAV_RESULT value in words (the number when it is not one)."""
    try:
        return MavResult(result).text
    except ValueError:
        return str(result)


class CommandStatus(enum.Enum):
    PENDING = "pending"
    """Sent; no ACK yet."""
    IN_PROGRESS = "in progress"
    """Acknowledged as running (MAV_RESULT_IN_PROGRESS); the final ACK is still to come."""
    DONE = "done"
    """A final ACK arrived: see :attr:`CommandState.result`."""
    NO_ACK = "no ack"
    """No final ACK after every attempt (or the in-progress deadline)."""
    SUPERSEDED = "superseded"
    """A newer command with the same id was started before this one finished."""


@dataclass(frozen=True)
class CommandRequest:
    """A COMMAND_LONG to send: command id, its seven parameters, the confirmation counter."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    confirmation: int


@dataclass(frozen=True)
class CommandState:
    """Where a command stands: ``result`` is the final MAV_RESULT once ``status`` is DONE;
    ``progress`` the last reported percentage (IN_PROGRESS ACKs), if any."""

    command: int
    status: CommandStatus
    result: int | None = None
    progress: int | None = None
    attempts: int = 1

    @property
    def final(self) -> bool:
        return self.status not in (CommandStatus.PENDING, CommandStatus.IN_PROGRESS)

    @property
    def accepted(self) -> bool:
        return self.status is CommandStatus.DONE and self.result == MavResult.ACCEPTED


class CommandHandle:
    """One started command; ``state`` is where it stands (updated by the tracker)."""

    def __init__(self, request: CommandRequest, now: float, ack_timeout_s: float) -> None:
        self.request = request
        self.sent_at = now
        self.ack_timeout_s = ack_timeout_s
        self.deadline = now + ack_timeout_s
        self.state = CommandState(request.command, CommandStatus.PENDING)


class CommandTracker:
    """The commands in flight (see the module docstring)."""

    def __init__(self, ack_timeout_s: float, attempts: int = 2, in_progress_timeout_s: float = 10.0) -> None:
        if not (ack_timeout_s > 0.0 and attempts >= 1 and in_progress_timeout_s > 0.0):
            raise ValueError("command tracker: expected positive timeouts and at least one attempt")
        self.ack_timeout_s = ack_timeout_s
        self.attempts = attempts
        self.in_progress_timeout_s = in_progress_timeout_s
        self._open: dict[int, CommandHandle] = {}

    def start(self, command: int, params: Sequence[float], now: float,
              ack_timeout_s: float | None = None) -> tuple[CommandHandle, CommandRequest]:
        """Start ``command`` (parameters padded with zeros to seven): the handle, and the request
        to send now. A command of the same id still open is superseded. ``ack_timeout_s``: this
        command's wait for an ACK per attempt (default the tracker's; a command the autopilot
        answers only once it is done, such as ArduPilot's level calibration, needs longer)."""
        p = [float(x) for x in params]
        if len(p) > 7:
            raise ValueError(f"command {command}: at most 7 parameters, got {len(p)}")
        p += [0.0] * (7 - len(p))
        request = CommandRequest(command, (p[0], p[1], p[2], p[3], p[4], p[5], p[6]), 0)
        old = self._open.pop(command, None)
        if old is not None:
            old.state = CommandState(command, CommandStatus.SUPERSEDED, attempts=old.state.attempts)
        wait = self.ack_timeout_s if ack_timeout_s is None else ack_timeout_s
        if not wait > 0.0:
            raise ValueError(f"command {command}: expected a positive ACK timeout, got {ack_timeout_s}")
        handle = CommandHandle(request, now, wait)
        self._open[command] = handle
        return handle, request

    def on_ack(self, command: int, result: int, progress: int | None, now: float) -> bool:
        """Record a COMMAND_ACK; True when it answered an open command."""
        handle = self._open.get(command)
        if handle is None:
            return False
        attempts = handle.state.attempts
        if result == MavResult.IN_PROGRESS:
            handle.state = CommandState(command, CommandStatus.IN_PROGRESS, None, progress, attempts)
            handle.deadline = now + self.in_progress_timeout_s
            return True
        handle.state = CommandState(command, CommandStatus.DONE, int(result), handle.state.progress, attempts)
        del self._open[command]
        return True

    def due(self, now: float) -> list[CommandRequest]:
        """The retransmissions to send now; commands out of attempts (or past their in-progress
        deadline) end as NO_ACK."""
        out: list[CommandRequest] = []
        for command, handle in list(self._open.items()):
            if now < handle.deadline:
                continue
            st = handle.state
            if st.status is CommandStatus.PENDING and st.attempts < self.attempts:
                handle.state = CommandState(command, CommandStatus.PENDING, attempts=st.attempts + 1)
                handle.deadline = now + handle.ack_timeout_s
                req = handle.request
                out.append(CommandRequest(req.command, req.params, st.attempts))
            else:
                handle.state = CommandState(command, CommandStatus.NO_ACK, None, st.progress, st.attempts)
                del self._open[command]
        return out
