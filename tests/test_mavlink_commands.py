"""Our side of the MAVLink command protocol (vehicles/mavlink/commands.py): retransmission with the
confirmation counted up, IN_PROGRESS before the final result, no ACK, superseded commands.
Pure bookkeeping: time is passed in."""

from __future__ import annotations

import pytest
from aeromanip.vehicles.mavlink.commands import CommandStatus, CommandTracker, MavResult, result_text
from hypothesis import given
from hypothesis import strategies as st

DO_GRIPPER = 211
NAV_LAND = 21


def test_an_accepted_ack_ends_the_command() -> None:
    t = CommandTracker(ack_timeout_s=0.5)
    h, req = t.start(DO_GRIPPER, (1.0, 1.0), now=0.0)
    assert req.params == (1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0) and req.confirmation == 0
    assert h.state.status is CommandStatus.PENDING and not h.state.final
    assert t.on_ack(DO_GRIPPER, MavResult.ACCEPTED, None, now=0.1)
    assert h.state.final and h.state.accepted and h.state.attempts == 1
    assert not t.on_ack(DO_GRIPPER, MavResult.ACCEPTED, None, now=0.2)  # nothing open any more
    assert t.due(now=10.0) == []


def test_a_missing_ack_is_retransmitted_with_the_confirmation_counted_up_then_given_up() -> None:
    t = CommandTracker(ack_timeout_s=0.5, attempts=3)
    h, _ = t.start(NAV_LAND, (), now=0.0)
    assert t.due(now=0.49) == []
    again = t.due(now=0.5)
    assert [(r.command, r.confirmation) for r in again] == [(NAV_LAND, 1)]
    assert t.due(now=0.9) == []
    assert [r.confirmation for r in t.due(now=1.0)] == [2]
    assert t.due(now=1.5) == [] and h.state.status is CommandStatus.NO_ACK and h.state.result is None
    assert h.state.attempts == 3 and not h.state.accepted


def test_in_progress_is_not_final_and_stops_the_retransmission() -> None:
    """PX4 answers DO_GRIPPER with IN_PROGRESS, then ACCEPTED about a second later."""
    t = CommandTracker(ack_timeout_s=0.5, in_progress_timeout_s=3.0)
    h, _ = t.start(DO_GRIPPER, (1.0, 0.0), now=0.0)
    t.on_ack(DO_GRIPPER, MavResult.IN_PROGRESS, 40, now=0.1)
    assert h.state.status is CommandStatus.IN_PROGRESS and h.state.progress == 40 and not h.state.final
    assert t.due(now=2.0) == []  # no retransmission of a command that is running
    t.on_ack(DO_GRIPPER, MavResult.IN_PROGRESS, 80, now=2.5)  # progress extends the deadline
    assert t.due(now=5.0) == [] and not h.state.final
    t.on_ack(DO_GRIPPER, MavResult.ACCEPTED, None, now=5.1)
    assert h.state.accepted and h.state.progress == 80


def test_in_progress_without_a_final_result_times_out() -> None:
    t = CommandTracker(ack_timeout_s=0.5, in_progress_timeout_s=3.0)
    h, _ = t.start(DO_GRIPPER, (1.0, 0.0), now=0.0)
    t.on_ack(DO_GRIPPER, MavResult.IN_PROGRESS, None, now=0.1)
    assert t.due(now=3.1) == [] and h.state.status is CommandStatus.NO_ACK


def test_a_refusal_is_final_with_its_result() -> None:
    t = CommandTracker(ack_timeout_s=0.5)
    h, _ = t.start(DO_GRIPPER, (1.0, 1.0), now=0.0)
    t.on_ack(DO_GRIPPER, MavResult.TEMPORARILY_REJECTED, None, now=0.1)
    assert h.state.final and not h.state.accepted and h.state.result == MavResult.TEMPORARILY_REJECTED
    assert result_text(h.state.result) == "temporarily rejected"
    assert result_text(99) == "99"


def test_a_new_command_of_the_same_id_supersedes_the_open_one() -> None:
    t = CommandTracker(ack_timeout_s=0.5)
    old, _ = t.start(DO_GRIPPER, (1.0, 1.0), now=0.0)
    new, _ = t.start(DO_GRIPPER, (1.0, 0.0), now=0.1)
    assert old.state.status is CommandStatus.SUPERSEDED and old.state.final
    t.on_ack(DO_GRIPPER, MavResult.ACCEPTED, None, now=0.2)
    assert new.state.accepted and old.state.status is CommandStatus.SUPERSEDED


def test_commands_of_different_ids_are_tracked_apart() -> None:
    t = CommandTracker(ack_timeout_s=0.5)
    grip, _ = t.start(DO_GRIPPER, (1.0, 1.0), now=0.0)
    land, _ = t.start(NAV_LAND, (), now=0.0)
    t.on_ack(NAV_LAND, MavResult.DENIED, None, now=0.1)
    assert land.state.result == MavResult.DENIED and not grip.state.final


@given(acks=st.lists(st.tuples(st.sampled_from([DO_GRIPPER, NAV_LAND, 400]), st.sampled_from(list(MavResult)),
                               st.floats(0.0, 20.0)), max_size=12))  # fmt: skip
def test_every_command_ends_final_and_never_sends_more_than_its_attempts(acks) -> None:
    """Whatever ACKs arrive (any command, any result, any time), polling to the end leaves every
    command final, with at most ``attempts`` transmissions, and a DONE one has its result."""
    t = CommandTracker(ack_timeout_s=0.5, attempts=2, in_progress_timeout_s=2.0)
    handles = [t.start(DO_GRIPPER, (1.0, 1.0), 0.0)[0], t.start(NAV_LAND, (), 0.0)[0]]
    sent = {DO_GRIPPER: 1, NAV_LAND: 1}
    events = sorted(acks, key=lambda a: a[2])
    now = 0.0
    for command, result, at in events:
        while now < at:
            now = min(at, now + 0.05)
            for r in t.due(now):
                sent[r.command] += 1
        t.on_ack(command, result, None, now)
    for step in range(1000):
        for r in t.due(now + 0.05 * step):
            sent[r.command] += 1
    for h in handles:
        assert h.state.final
        assert (h.state.status is CommandStatus.DONE) == (h.state.result is not None)
        assert h.state.result != MavResult.IN_PROGRESS
    assert all(n <= 2 for n in sent.values())


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError):
        CommandTracker(ack_timeout_s=0.0)
    with pytest.raises(ValueError, match="at most 7"):
        CommandTracker(ack_timeout_s=0.5).start(DO_GRIPPER, [0.0] * 8, now=0.0)
