"""A sweep's arithmetic: the Wilson interval against published values and its invariants,
percentiles, failure reasons counted together, the counted prefix after a stop, the per-run
seeds, and the distributions' draws against their closed-form laws."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from aeromanip.mission.sweep_run import RunOutcome
from aeromanip.mission.sweep_spec import (
    Fixed,
    SweepSpec,
    TruncatedNormal,
    Uniform,
    Varied,
    draw_values,
    parameter_rng,
    simulator_seed,
)
from aeromanip.mission.sweep_stats import (
    SweepResult,
    counted_prefix,
    failure_reason,
    percentiles,
    wilson_interval,
)
from hypothesis import given
from hypothesis import strategies as st

# -- the Wilson interval -------------------------------------------------------------------------


@pytest.mark.parametrize(("k", "n", "low", "high"), [
    # Wilson score intervals at 95 %, to the 4 decimals they are published with (Newcombe 1998,
    # Stat. Med. 17:857, Table II: 81/263; the others as statsmodels' proportion_confint(method=
    # "wilson") gives them; 0/n has the upper end z^2 / (n + z^2) in closed form)
    (0, 10, 0.0, 0.2775),
    (10, 10, 0.7225, 1.0),
    (5, 10, 0.2366, 0.7634),
    (1, 10, 0.0179, 0.4042),
    (81, 263, 0.2553, 0.3662),
    (0, 200, 0.0, 1.959964**2 / (200 + 1.959964**2)),
])
def test_wilson_interval_matches_published_values(k: int, n: int, low: float, high: float) -> None:
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(low, abs=1e-4)
    assert hi == pytest.approx(high, abs=1e-4)


def test_wilson_interval_of_no_runs_is_everything() -> None:
    assert wilson_interval(0, 0) == (0.0, 1.0)


@given(st.integers(1, 5000).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_wilson_interval_holds_the_rate_and_mirrors(kn: tuple[int, int]) -> None:
    k, n = kn
    lo, hi = wilson_interval(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    lo_m, hi_m = wilson_interval(n - k, n)  # successes and failures swapped
    assert lo == pytest.approx(1.0 - hi_m, abs=1e-12) and hi == pytest.approx(1.0 - lo_m, abs=1e-12)


def test_wilson_interval_narrows_with_more_runs_at_the_same_rate() -> None:
    widths = [np.subtract(*wilson_interval(9 * m, 10 * m)[::-1]) for m in (1, 10, 100, 1000)]
    assert all(a > b for a, b in zip(widths, widths[1:], strict=False))
    # ... as 2 z sqrt(p (1 - p) / n) for large n
    assert widths[-1] == pytest.approx(2 * 1.959964 * math.sqrt(0.9 * 0.1 / 10000), rel=1e-3)


# -- percentiles and reasons ---------------------------------------------------------------------


def test_percentiles_interpolate_between_order_statistics() -> None:
    # 1..100: rank (n - 1) q between order statistics, so p50 = 50.5, p90 = 90.1, p99 = 99.01
    p = percentiles([float(v) for v in range(100, 0, -1)])
    assert p == pytest.approx({"p50": 50.5, "p90": 90.1, "p99": 99.01})
    assert percentiles([0.25]) == {"p50": 0.25, "p90": 0.25, "p99": 0.25}
    assert percentiles([]) == {"p50": None, "p90": None, "p99": None}


def test_failure_reasons_that_differ_only_in_numbers_count_together() -> None:
    a = failure_reason("aborted", "position error 1.234 m exceeds safety.max_pos_err 1 m")
    b = failure_reason("aborted", "position error 2.5 m exceeds safety.max_pos_err 1 m")
    assert a == b == "aborted: position error # m exceeds safety.max_pos_err # m"
    fence = failure_reason("aborted", "geofence: quadrotor at [1.00, -2.50, 3.00] left the box "
                                      "[-3.00, -3.00, 0.00]..[3.00, 3.00, 3.00]")
    assert fence == "aborted: geofence: quadrotor at [#, #, #] left the box [#, #, #]..[#, #, #]"
    diverged = "simulation diverged at t = 12.345 s: link length off by 1.2e-03 m in one step"
    assert failure_reason("diverged", diverged) == \
        "diverged: simulation diverged at t = # s: link length off by # m in one step"
    # names with digits are names, not numbers
    assert failure_reason("failed", "not placed within tolerance: box2, crate_3") == \
        "failed: not placed within tolerance: box2, crate_3"
    assert failure_reason("aborted", None) == "aborted: no reason given"


# -- the result of a sweep -----------------------------------------------------------------------


def outcome(index: int, result: str, reason: str | None = None, placement: float | None = 0.01,
            peak: float | None = 0.05, pauses: int = 0) -> RunOutcome:
    summary: dict[str, Any] | None = None
    if result != "diverged":
        summary = {"objects": [{"placement_error_m": placement}], "peak_pos_err_m": peak, "gate_pauses": pauses}
    return RunOutcome(index, 1000 + index, (("p", float(index)),), result, reason, summary, 1.0)


def test_a_sweep_result_counts_its_runs() -> None:
    runs = (
        outcome(0, "success", placement=0.01, peak=0.05, pauses=1),
        outcome(1, "aborted", "position error 1.5 m exceeds safety.max_pos_err 1 m", placement=None, peak=1.5),
        outcome(2, "success", placement=0.03, peak=0.02, pauses=2),
        outcome(3, "diverged", "simulation diverged at t = 3.0 s: x"),
        outcome(4, "aborted", "position error 1.1 m exceeds safety.max_pos_err 1 m", placement=None, peak=1.1),
    )
    r = SweepResult("m", SweepSpec(1), 5, runs, False, 2, None, 10.0)
    assert (r.runs, r.successes, r.success_rate) == (5, 2, 0.4)
    assert r.success_ci95 == wilson_interval(2, 5)
    assert r.failures_by_reason == {"aborted: position error # m exceeds safety.max_pos_err # m": 2,
                                    "diverged: simulation diverged at t = # s: x": 1}
    assert sorted(r.placement_errors_m) == [0.01, 0.03]
    assert sorted(r.peak_pos_errs_m) == [0.02, 0.05, 1.1, 1.5]
    assert r.gate_pauses == {"total": 3, "runs_with_pauses": 2, "max_per_run": 2}
    # failures first, the one without a peak (diverged) worst, then by peak error
    assert [o.index for o in r.worst(4)] == [3, 1, 4, 0]
    lo = r.success_ci95[0]
    assert r.passes(lo) and not r.passes(lo + 1e-9)


def test_the_counted_runs_are_the_prefix_that_all_finished() -> None:
    arrived = [outcome(2, "success"), outcome(0, "success"), outcome(1, "aborted", "x"), outcome(4, "success"),
               RunOutcome(3, 1003, (), "cut", None, None, 0.5)]
    assert [o.index for o in counted_prefix(arrived)] == [0, 1, 2]  # 3 was cut, so 4 does not count
    assert counted_prefix([outcome(1, "success")]) == ()


# -- per-run seeds and draws ---------------------------------------------------------------------


def test_run_k_draws_from_the_kth_spawned_child_of_the_sweep_seed() -> None:
    children = np.random.SeedSequence(42).spawn(7)
    for k, child in enumerate(children):
        (sim_child, params_child) = child.spawn(2)
        assert simulator_seed(42, k) == int(sim_child.generate_state(1, np.uint32)[0])
    assert len({simulator_seed(42, k) for k in range(500)}) == 500


def test_a_parameter_draws_the_same_values_whatever_else_varies() -> None:
    mass = Varied("load_mass_factor", "box", Uniform(0.8, 1.2))
    gusts = Varied("gust_force_std", None, TruncatedNormal(0.3, 0.1, 0.0, 0.6))
    alone = SweepSpec(3, 10, (mass,))
    both = SweepSpec(3, 10, (mass, gusts, Varied("thrust_disturbance", None, Fixed(0.2))))
    for k in range(10):
        assert draw_values(alone, k)[0] == draw_values(both, k)[0]
        assert draw_values(both, k)[2] == ("thrust_disturbance", 0.2)
    assert draw_values(alone, 0) != draw_values(alone, 1)
    assert draw_values(alone, 0) != draw_values(SweepSpec(4, 10, (mass,)), 0)


def _truncated_normal_cdf(x: float, d: TruncatedNormal) -> float:
    def phi(v: float) -> float:
        return 0.5 * (1.0 + math.erf((v - d.mean) / (d.std * math.sqrt(2.0))))

    return (phi(x) - phi(d.low)) / (phi(d.high) - phi(d.low))


def _truncated_normal_mean(d: TruncatedNormal) -> float:
    a, b = (d.low - d.mean) / d.std, (d.high - d.mean) / d.std

    def pdf(z: float) -> float:
        return math.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi)

    def cdf(z: float) -> float:
        return 0.5 * (1.0 + math.erf(z / math.sqrt(2.0)))

    return d.mean + d.std * (pdf(a) - pdf(b)) / (cdf(b) - cdf(a))


@pytest.mark.parametrize("dist", [
    TruncatedNormal(0.0, 1.0, -1.0, 2.0),
    TruncatedNormal(0.3, 0.1, 0.25, 0.9),
    TruncatedNormal(0.0, 1.0, 3.0, 5.0),      # the upper tail only: drawn mirrored
    TruncatedNormal(0.0, 1.0, -6.0, -4.0),    # the lower tail only
])
def test_truncated_normal_draws_follow_its_law(dist: TruncatedNormal) -> None:
    rng = parameter_rng(11, 0, "x")
    draws = np.sort([dist.draw(rng) for _ in range(4000)])
    assert draws[0] >= dist.low and draws[-1] <= dist.high
    ecdf = np.arange(1, len(draws) + 1) / len(draws)
    model = np.array([_truncated_normal_cdf(float(x), dist) for x in draws])
    assert np.max(np.abs(ecdf - model)) < 0.03  # Kolmogorov-Smirnov: the 1 % critical value is 0.026
    assert float(np.mean(draws)) == pytest.approx(_truncated_normal_mean(dist), abs=4 * dist.std / math.sqrt(4000))


def test_uniform_draws_cover_their_interval() -> None:
    rng = parameter_rng(11, 0, "u")
    u = Uniform(-0.2, 0.6)
    draws = np.sort([u.draw(rng) for _ in range(4000)])
    assert draws[0] >= -0.2 and draws[-1] < 0.6
    ecdf = np.arange(1, len(draws) + 1) / len(draws)
    assert np.max(np.abs(ecdf - (draws + 0.2) / 0.8)) < 0.03
