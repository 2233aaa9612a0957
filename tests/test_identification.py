"""Identification of a vehicle's response: of a simulated vehicle from its own responses
(vehicles/identification.py, what ``--compensate`` uses) and from a flight's log (``aeromanip
replay identify``, mission/app/identify.py), each against vehicles whose response is known."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from aeromanip.logs.reader import LogReader
from aeromanip.mission.app.cli import main
from aeromanip.mission.app.identify import flight_signals, identify_lags
from aeromanip.mission.mission_file import example_path, load_mission
from aeromanip.mission.run_log import RunLog
from aeromanip.mission.scenario import load_scenario
from aeromanip.mission.scenario_runner import run_scenario
from aeromanip.vehicles import identification as ident
from aeromanip.vehicles.dynamics import PRESETS, dynamics_from_mapping, load_preset

LAGGED = {"kind": "lagged", "rate_lag": 0.02, "thrust_lag": 0.03, "sensing": {"delay": 0.01}}
"""The issue's experiment: first-order rate and thrust lags of 20 and 30 ms, a 10 ms delay."""


def fig2_log(path: Path, dynamics: dict, duration: float = 20.0) -> Path:
    """A log of Fig. 2 sampled at 200 Hz on a vehicle with ``dynamics``, as ``aeromanip sim --log``
    writes it."""
    sc = replace(load_scenario("fig2"), control_rate=200.0, duration=duration, dynamics=dynamics_from_mapping(dynamics))
    log = RunLog.open(path, backend="sim", seed=None, name=sc.name, parameters=sc)
    result = run_scenario(sc, log, log.on_event)
    log.close(result.summary)
    return path


# --- a simulated vehicle, from its own responses --------------------------------------------------------
def test_a_lagged_vehicle_is_identified_as_its_lags() -> None:
    """The multisine experiments on a vehicle with first-order lags find exactly those lags (order
    1, no dead time) and the sensing delay (the roll rate and the thrust; the other rate axes run
    the same experiment about another axis)."""
    dyn = dynamics_from_mapping(LAGGED)
    thrust_record = ident.thrust_experiment(dyn)
    for channel, tau, record in (("roll_rate", 0.02, ident.rate_experiment(dyn, 0)), ("thrust", 0.03, thrust_record)):
        omegas, g = ident.frequency_response(record)
        fit = ident.fit_channel(channel, omegas, g, (1, 2, 3))
        assert fit.model is not None and fit.order == 1, channel
        assert -1.0 / fit.model.poles[0].real == pytest.approx(tau, rel=2e-3), channel
        assert fit.model.dead_time < 1e-4, channel
    assert ident.state_delay_of(thrust_record) == pytest.approx(0.01, abs=1e-12)


def test_an_ideal_vehicle_has_nothing_but_its_delay() -> None:
    found = ident.identify(dynamics_from_mapping({"kind": "ideal", "sensing": {"delay": 0.007}}))
    assert all(m is None for m in found.response.channels)
    assert found.response.state_delay == pytest.approx(0.007, abs=1e-12)


def test_the_frequency_response_of_a_known_lag_is_measured_exactly() -> None:
    """The multisine estimate of a lag's frequency response (input held one physics step) is
    1/(j omega tau + 1) at every tone, to 1e-3."""
    omegas, g = ident.frequency_response(ident.rate_experiment(dynamics_from_mapping(LAGGED), 0))
    expected = 1.0 / (1j * omegas * 0.02 + 1.0)
    assert max(abs(g - expected)) < 1e-3


@pytest.mark.parametrize("name", PRESETS)
def test_the_stored_identification_of_a_preset_matches_the_preset(name: str) -> None:
    """The identification stored next to a preset was made from the preset as it is now and with
    this method (its digest), and it is the one --compensate uses."""
    dyn = load_preset(name)
    data = yaml.safe_load(ident.stored_path(name).read_text(encoding="utf-8"))
    assert data["digest"] == ident.dynamics_digest(dyn), f"stale: run python -m aeromanip.vehicles.identification " \
                                                          f"--write {name}"
    assert ident.identified(dyn) == ident.identification_from_mapping(data)


@pytest.mark.parametrize("name", [p for p in PRESETS if p != "ideal"])
def test_the_stored_roll_rate_fit_of_a_preset_is_what_identifying_it_gives(name: str) -> None:
    """The stored roll-rate model is what the experiment and the fit give today (the simulation is
    deterministic; a change of the simulator or of the method that forgot to bump METHOD_VERSION
    shows here). One channel per preset, to keep the test short: ``python -m
    aeromanip.vehicles.identification`` identifies every channel."""
    dyn = load_preset(name)
    stored = ident.identification_from_mapping(
        yaml.safe_load(ident.stored_path(name).read_text(encoding="utf-8"))).fit("roll_rate")
    omegas, g = ident.frequency_response(ident.rate_experiment(dyn, 0))
    fresh = ident.fit_channel("roll_rate", omegas, g, (1, 2, 3))
    assert stored.model is not None and fresh.model is not None
    assert stored.order == fresh.order
    assert stored.model.poles == pytest.approx(fresh.model.poles, rel=1e-9)
    assert stored.model.dead_time == pytest.approx(fresh.model.dead_time, abs=1e-12)


def test_the_iris_rate_loop_is_slower_than_a_lag_and_feels_the_joint_torque() -> None:
    """The stored iris identification, what --compensate flies: the rate loop of order 3 (its
    integrator's dipole near 1 rad/s: a lag cannot match its gain above 1 at the circle's
    frequency), the motors' lag between their spin-up and spin-down constants, the reaction of the
    joint torque on the body rate, and the 10 ms delay of the preset's motion capture."""
    found = ident.identified(load_preset("iris"))
    roll = found.fit("roll_rate")
    assert roll.order >= 2 and roll.model is not None
    assert abs(roll.model.frequency_response(1.26)) > 1.03  # ArduPilot's I term: more than 1 at 0.2 Hz
    thrust = found.fit("thrust")
    assert thrust.first_order is not None and 0.0125 < thrust.first_order[0] < 0.025
    assert found.fit("roll_torque").model is not None
    assert found.response.state_delay == pytest.approx(0.01)


# --- from a flight's log ----------------------------------------------------------------------------------
def test_the_lags_and_the_delay_of_a_simulated_flight_are_recovered(tmp_path: Path) -> None:
    """From the log of Fig. 2 flown on the lagged vehicle: the rate lag, the thrust lag and the
    delay within 20 % (measured: within 2 %), the disturbance b = 0.1 N, their one-sigma
    uncertainties small."""
    est = identify_lags(flight_signals(str(fig2_log(tmp_path / "lagged.mcap", LAGGED, 12.0))))
    for name, known in (("rate_lag", 0.02), ("thrust_lag", 0.03), ("state_delay", 0.01)):
        value, sigma = est.get(name)
        assert value == pytest.approx(known, rel=0.2), name
        assert value == pytest.approx(known, rel=0.03), name
        assert sigma < 0.1 * known, name
    assert est.get("thrust_disturbance")[0] == pytest.approx(0.1, abs=0.01)


def test_a_vehicle_that_applies_its_commands_at_once_shows_only_its_delay(tmp_path: Path) -> None:
    est = identify_lags(flight_signals(str(fig2_log(tmp_path / "ideal.mcap", {"sensing": {"delay": 0.015}}, 8.0))))
    assert est.get("rate_lag")[0] < 0.002
    assert est.get("thrust_lag")[0] < 0.003
    assert est.get("state_delay")[0] == pytest.approx(0.015, rel=0.2)


def test_replay_identify_prints_and_writes_a_snippet_that_a_mission_takes(tmp_path: Path, capsys) -> None:
    log = fig2_log(tmp_path / "lagged.mcap", LAGGED, duration=8.0)
    snippet = tmp_path / "control.yaml"
    assert main(["replay", "identify", str(log), "--snippet", str(snippet)]) == 0
    out = capsys.readouterr().out
    assert "rate_lag" in out and "+-" in out and "(1 sigma)" in out
    pasted = yaml.safe_load(snippet.read_text(encoding="utf-8"))["control"]
    text = example_path("pick-and-place").read_text(encoding="utf-8")
    keys = "".join(f"  {k}: {v}\n" for k, v in pasted.items())
    mission_file = tmp_path / "compensated.yaml"
    mission_file.write_text(text.replace("control:\n", "control:\n" + keys, 1), encoding="utf-8")
    control = load_mission(mission_file).control
    assert control.predict_hold is True
    assert control.rate_lag == pytest.approx(0.02, rel=0.2)
    assert control.thrust_lag == pytest.approx(0.03, rel=0.2)
    assert control.state_delay == pytest.approx(0.01, rel=0.2)


def test_replay_identify_refuses_what_is_not_a_flight(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_text("not a log", encoding="utf-8")
    assert main(["replay", "identify", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "not an MCAP file" in err
    short = fig2_log(tmp_path / "short.mcap", LAGGED, duration=0.1)
    assert main(["replay", "identify", str(short)]) == 2
    assert "too short to identify" in capsys.readouterr().err


def test_the_logged_signals_are_the_applied_commands(tmp_path: Path) -> None:
    """The fit reads the commands as the vehicle applied them and the states as it reported them."""
    log = fig2_log(tmp_path / "l.mcap", LAGGED, duration=1.0)
    sig = flight_signals(str(log))
    with LogReader(log) as r:
        applied = [c for c in r.records("/command/applied") if c["tick"] == "control"]
    assert len(sig.t) == len(applied)
    assert sig.thrust[5] == applied[5]["thrust"]
    assert math.isclose(sig.total_mass, 1.442 + 0.35)


def test_replay_identify_warns_of_what_the_flight_does_not_pin_down() -> None:
    """An estimate at the search's bound or with a one-sigma uncertainty over half its value is
    named; the well-determined ones are not."""
    from aeromanip.mission.app.identify import MAX_LAG, LagEstimate

    corr = np.eye(4)
    est = LagEstimate((MAX_LAG, 0.03, 0.01, 0.1), (0.0, 0.0005, 0.02, 0.001), corr, 10, 10, 1e-3, 1e-3)
    problems = est.undetermined()
    assert len(problems) == 2
    assert problems[0].startswith("rate_lag is at the search's bound")
    assert problems[1].startswith("state_delay is not pinned down")
