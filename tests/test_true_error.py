"""The built-in simulator's truth in a mission's summary (``peak_true_pos_err_m``): the reported
state is what the executor gates and counts, the true position is what the vehicle flew."""

from __future__ import annotations

import dataclasses

import pytest
from aeromanip.mission.executor import MissionProgress
from aeromanip.mission.loop import LoopRun
from aeromanip.mission.mission_file import load_example
from aeromanip.mission.mission_model import Mission
from aeromanip.mission.runner import summarize
from aeromanip.vehicles.dynamics import VehicleDynamics
from aeromanip.vehicles.state_sensing import SensingParams
from flights import Flight, fly, without_turbulence

DELAY = 0.02
"""s: the reported state's age in the delayed flights."""


def delayed(compensated: bool) -> Mission:
    """The shipped pick-and-place on the ideal plant, its state reported ``DELAY`` late, no
    turbulence; ``compensated``: the controller told the delay (the prediction over it and the
    hold, which on the ideal plant is exact)."""
    m = without_turbulence(load_example("pick-and-place"))
    m = dataclasses.replace(m, dynamics=VehicleDynamics(sensing=SensingParams(delay=DELAY)))
    if compensated:
        m = dataclasses.replace(m, control=dataclasses.replace(m.control, state_delay=DELAY, predict_hold=True))
    return m


@pytest.fixture(scope="module")
def plain() -> Flight:
    return fly(without_turbulence(load_example("pick-and-place")))


@pytest.fixture(scope="module")
def delay_flights() -> dict[bool, Flight]:
    return {c: fly(delayed(c)) for c in (False, True)}


def phase(flight: Flight, name: str) -> dict[str, float]:
    return next(p for p in flight.summary["phases"] if p["name"] == name)


def test_without_sensing_the_true_error_is_the_reported_one(plain: Flight) -> None:
    s = plain.summary
    assert s["outcome"] == "success"
    assert s["peak_true_pos_err_m"] == pytest.approx(s["peak_pos_err_m"], rel=1e-12)
    for p in s["phases"]:
        assert p["peak_true_pos_err_m"] == pytest.approx(p["peak_pos_err_m"], rel=1e-12, abs=1e-15), p["name"]


def test_a_compensated_delay_shows_as_the_reported_error_only(delay_flights: dict[bool, Flight]) -> None:
    """At cruise the reported state lags the truth by ``v DELAY``: the controller that predicts over
    the delay flies on the reference (its true error a fraction of that) and reads ``v DELAY`` of
    error; the one that does not regulates the late state onto the reference, so its truth runs
    ahead by about as much."""
    speed = delayed(True).profile.cruise_speed
    lag = speed * DELAY
    comp, raw = phase(delay_flights[True], "transport"), phase(delay_flights[False], "transport")
    assert delay_flights[True].summary["outcome"] == "success"
    assert comp["peak_pos_err_m"] >= 0.8 * lag
    assert comp["peak_true_pos_err_m"] <= 0.3 * lag
    assert raw["peak_true_pos_err_m"] >= 0.8 * lag
    assert raw["peak_true_pos_err_m"] > comp["peak_true_pos_err_m"]


def test_a_vehicle_without_truth_reports_none() -> None:
    """Over MAVLink the truth is the autopilot's: the summary has no true error."""
    s = summarize(load_example("pick-and-place"), MissionProgress(), LoopRun(), "mavlink", None)
    assert s["peak_true_pos_err_m"] is None
