"""The mission's smooth references (mission/trajectory.py): the septic rest-to-rest profile, straight
segments, the take-off that starts in motion (``launch``), link-direction blends, the time warp
behind the tolerance gate and the chain rule that composes them. Derivatives are checked against
finite differences of the next-lower derivative."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import pytest
from aeromanip.controller.references import Derivs
from aeromanip.controller.vec3 import norm, scale, sub
from aeromanip.mission.trajectory import (
    DEFAULT_MAX_ACC,
    HERMITE_ACC_COEFFS,
    HERMITE_VEL_COEFFS,
    LAUNCH_MAX_BRAKE_ACC,
    LAUNCH_OVERSHOOT,
    SEPTIC_COEFFS,
    SEPTIC_PEAK_ACC,
    SEPTIC_PEAK_SPEED,
    WARP_BANDWIDTH,
    DirectionBlend,
    Segment,
    TimeWarp,
    acceleration_transient,
    climb_profile,
    launch,
    segment_duration,
    septic,
    warp_derivs,
)
from hypothesis import given, settings
from hypothesis import strategies as st

H = 1e-5  # finite-difference step


def central(f: Callable[[float], np.ndarray], x: float, h: float = H) -> np.ndarray:
    return (f(x + h) - f(x - h)) / (2.0 * h)


def vec(v: Sequence[float]) -> np.ndarray:
    return np.asarray(v, dtype=float)


def check_derivs(derivs: Callable[[float], Sequence[Sequence[float] | float]], xs: Sequence[float],
                 h: float = H, rtol: float = 1e-6, atol: float = 1e-7) -> None:
    """d_{k+1}(x) equals the central difference of d_k at x, k = 0..2."""
    for x in xs:
        d = [vec(np.atleast_1d(v)) for v in derivs(x)]
        for k in range(3):
            fd = central(lambda y, k=k: vec(np.atleast_1d(derivs(y)[k])), x, h)
            scale = max(1.0, float(np.max(np.abs(d[k + 1]))))
            assert np.allclose(fd, d[k + 1], rtol=rtol, atol=atol * scale), (x, k, fd, d[k + 1])


# -- septic ------------------------------------------------------------------------------------


def test_septic_derivatives_match_finite_differences() -> None:
    check_derivs(septic, np.linspace(0.01, 0.99, 37))


def test_septic_is_rest_to_rest_and_clamped() -> None:
    assert septic(0.0) == (0.0, 0.0, 0.0, 0.0)
    assert septic(1.0) == (1.0, 0.0, 0.0, 0.0)
    assert septic(-0.5) == (0.0, 0.0, 0.0, 0.0)
    assert septic(1.5) == (1.0, 0.0, 0.0, 0.0)
    # the formulas themselves vanish to order 3 at both ends (a C^3 join with a rest)
    for u in (1e-4, 1.0 - 1e-4):
        s = septic(u)
        end = 0.0 if u < 0.5 else 1.0
        assert abs(s[0] - end) < 1e-12 and abs(s[1]) < 1e-9 and abs(s[2]) < 1e-5 and abs(s[3]) < 0.1


def test_septic_is_monotone_and_its_peaks_match_the_constants() -> None:
    u = np.linspace(0.0, 1.0, 20001)
    vals = np.array([septic(x) for x in u])
    assert np.all(np.diff(vals[:, 0]) >= -1e-14)
    assert np.all(vals[:, 1] >= 0.0)
    assert vals[:, 1].max() == pytest.approx(SEPTIC_PEAK_SPEED, rel=1e-9)
    peak_acc = np.abs(vals[:, 2]).max()
    assert peak_acc <= SEPTIC_PEAK_ACC
    assert peak_acc == pytest.approx(SEPTIC_PEAK_ACC, rel=1e-4)


# -- segments ----------------------------------------------------------------------------------


def test_segment_derivatives_match_finite_differences() -> None:
    seg = Segment((1.0, -0.5, 1.0), (-0.8, 0.8, 0.4), 6.0)
    check_derivs(seg.derivatives, np.linspace(0.05, 5.95, 31))


def test_segment_ends_at_rest_on_its_end_points() -> None:
    seg = Segment((1.0, -0.5, 1.0), (-0.8, 0.8, 0.4), 6.0)
    p0 = seg.derivatives(0.0)
    p1 = seg.derivatives(6.0)
    assert p0 == ((1.0, -0.5, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert np.allclose(p1[0], (-0.8, 0.8, 0.4), atol=1e-15)
    assert all(v == (0.0, 0.0, 0.0) for v in p1[1:])
    assert seg.derivatives(9.0)[0] == seg.derivatives(6.0)[0]
    hold = Segment((0.2, 0.3, 0.4), (0.2, 0.3, 0.4), 0.0)
    assert hold.derivatives(1.0) == ((0.2, 0.3, 0.4), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


@pytest.mark.parametrize(("distance", "speed", "acc"), [
    (0.6, 0.15, DEFAULT_MAX_ACC),   # a descent: speed-limited
    (1.9, 0.5, DEFAULT_MAX_ACC),    # a transit: speed-limited
    (0.05, 0.5, DEFAULT_MAX_ACC),   # a short hop: acceleration-limited
    (2.0, 3.0, 0.2),                # acceleration-limited
])
def test_segment_duration_respects_speed_and_acceleration_limits(distance: float, speed: float, acc: float) -> None:
    T = segment_duration(distance, speed, acc)
    seg = Segment((0.0, 0.0, 0.0), (distance, 0.0, 0.0), T)
    ts = np.linspace(0.0, T, 4001)
    v = max(abs(seg.derivatives(t)[1][0]) for t in ts)
    a = max(abs(seg.derivatives(t)[2][0]) for t in ts)
    assert v <= speed * (1.0 + 1e-9)
    assert a <= acc * (1.0 + 1e-9)
    # the shortest such segment: one of the two limits is reached
    assert max(v / speed, a / acc) > 0.999


def test_segment_duration_of_nothing_is_zero() -> None:
    assert segment_duration(0.0, 0.5) == 0.0


# -- direction blends --------------------------------------------------------------------------

BLENDS = [
    DirectionBlend((0.0, 0.0, 1.0), (0.6, 0.0, 0.8), 2.0),
    DirectionBlend((0.0, 0.28, 0.96), (-0.36, 0.0, math.sqrt(1.0 - 0.36**2)), 1.5),
    DirectionBlend((0.0, 0.0, 1.0), (0.0, 0.0, -1.0), 2.0),  # opposite: any perpendicular axis
]


@pytest.mark.parametrize("blend", BLENDS, ids=["tilt-x", "general", "opposite"])
def test_direction_blend_derivatives_match_finite_differences(blend: DirectionBlend) -> None:
    check_derivs(blend.derivatives, np.linspace(0.02, blend.duration - 0.02, 29))


@pytest.mark.parametrize("blend", BLENDS, ids=["tilt-x", "general", "opposite"])
def test_direction_blend_stays_unit_and_ends_at_rest(blend: DirectionBlend) -> None:
    for u in np.linspace(-0.5, blend.duration + 0.5, 301):
        n, n1, n2, n3 = (vec(v) for v in blend.derivatives(u))
        assert abs(np.linalg.norm(n) - 1.0) < 1e-12
        # d/dt |n|^2 = 0 and its derivatives: n.n' = 0, n.n'' + |n'|^2 = 0, n.n''' + 3 n'.n'' = 0
        assert abs(n @ n1) < 1e-12
        assert abs(n @ n2 + n1 @ n1) < 1e-10
        assert abs(n @ n3 + 3.0 * (n1 @ n2)) < 1e-9
    start, end = blend.derivatives(0.0), blend.derivatives(blend.duration)
    assert np.allclose(start[0], blend.start, atol=1e-15)
    assert np.allclose(end[0], blend.end, atol=1e-12)
    for d in (start, end):
        assert all(np.allclose(v, 0.0, atol=0.0) for v in d[1:])


def test_direction_blend_rotates_in_the_plane_of_its_end_points() -> None:
    blend = BLENDS[0]
    normal = np.cross(blend.start, blend.end)
    for u in np.linspace(0.0, blend.duration, 41):
        assert abs(vec(blend.derivatives(u)[0]) @ normal) < 1e-12


# -- the time warp -----------------------------------------------------------------------------


def sampler(events: Sequence[tuple[float, float]]) -> Callable[[float], tuple[float, float, float, float]]:
    """sigma(t) of a warp started at 0 whose target changes at the given (time, target) pairs;
    each call replays the history on a fresh warp, so that samples do not depend on each other."""

    def sample(t: float) -> tuple[float, float, float, float]:
        w = TimeWarp(0.0)
        for te, target in events:
            if te > t:
                break
            w.set_target(te, target)
        return w.sample(t)

    return sample


EVENTS = [(2.0, 0.0), (2.4, 1.0), (4.0, 0.0), (6.0, 1.0)]


def test_time_warp_sample_derivatives_match_finite_differences() -> None:
    sample = sampler(EVENTS)
    ts = [t for t in np.linspace(0.05, 8.0, 60) if all(abs(t - te) > 1e-2 for te, _ in EVENTS)]
    check_derivs(sample, ts, h=1e-4, rtol=1e-5, atol=1e-5)


def test_time_warp_is_c3_across_set_target() -> None:
    """(sigma, sigma', sigma'', sigma''') are continuous at every target change: the jump over an
    interval 2 eps around it is what eps times the largest next derivative explains (sigma'''' jumps
    by omega^3 at most)."""
    sample = sampler(EVENTS)
    eps = 1e-6
    bound4 = 2.0 * WARP_BANDWIDTH**3
    for te, _ in EVENTS:
        before = np.array(sample(te - eps))
        at = np.array(sample(te))
        after = np.array(sample(te + eps))
        nxt = np.append(np.maximum(np.abs(before[1:]), np.abs(after[1:])), bound4)
        for k in range(4):
            assert abs(after[k] - before[k]) <= 2.0 * eps * nxt[k] * 1.01 + 1e-9, (te, k, before, after)
            assert abs(at[k] - before[k]) <= eps * nxt[k] * 1.01 + 1e-9, (te, k)


def test_set_target_keeps_the_sample_at_the_switch() -> None:
    w = TimeWarp(0.0)
    w.set_target(1.0, 0.0)
    x = w.sample(1.7)
    w.set_target(1.7, 1.0)
    assert w.sample(1.7) == x
    assert w.state == x


def test_time_warp_stops_smoothly_without_reversing() -> None:
    """From full speed, a stop halts progress after about 3/omega of nominal time and never runs
    it backwards (the descent never climbs back)."""
    w = TimeWarp(0.0)
    w.set_target(1.0, 0.0)
    ts = np.linspace(1.0, 5.0, 801)
    xs = np.array([w.sample(t) for t in ts])
    assert np.all(xs[:, 1] >= -1e-12)
    assert np.all(np.diff(xs[:, 0]) >= -1e-12)
    assert xs[-1, 0] - 1.0 == pytest.approx(3.0 / WARP_BANDWIDTH, rel=1e-4)
    assert xs[-1, 1] < 1e-4
    w.commit(8.0)
    assert w.stopped


def test_time_warp_restart_reaches_full_speed_and_snaps_to_steady() -> None:
    w = TimeWarp(0.0)
    w.set_target(0.5, 0.0)
    w.commit(4.0)
    w.set_target(4.0, 1.0)
    assert w.sample(4.0)[1] < 1e-3
    dt = 0.005
    t = 4.0
    while t < 12.0:
        t += dt
        w.commit(t)
    assert w.state[1:] == (1.0, 0.0, 0.0)
    sigma = w.state[0]
    assert w.sample(t + 2.0) == (sigma + 2.0, 1.0, 0.0, 0.0)


def test_commit_does_not_change_later_samples() -> None:
    w1, w2 = TimeWarp(0.0), TimeWarp(0.0)
    for w in (w1, w2):
        w.set_target(1.0, 0.0)
    for k in range(1, 200):
        w2.commit(1.0 + k * 0.005)
    for t in (2.0, 2.5, 3.0):
        assert np.allclose(w1.sample(t), w2.sample(t), rtol=1e-12, atol=1e-12)


# -- the chain rule ----------------------------------------------------------------------------


def composed(path: Callable[[float], Derivs], warp: Callable[[float], tuple[float, float, float, float]]
             ) -> Callable[[float], Derivs]:
    return lambda t: warp_derivs(path(warp(t)[0]), warp(t))


def test_warp_derivs_chain_rule_with_an_analytic_warp() -> None:
    def warp(t: float) -> tuple[float, float, float, float]:
        return (t + 0.3 * math.sin(t), 1.0 + 0.3 * math.cos(t), -0.3 * math.sin(t), -0.3 * math.cos(t))

    blend = DirectionBlend((0.0, 0.0, 1.0), (0.6, 0.0, 0.8), 3.0)
    check_derivs(composed(blend.derivatives, warp), np.linspace(0.1, 2.5, 25), h=1e-5, rtol=1e-5, atol=1e-6)


def test_warp_derivs_chain_rule_with_the_time_warp() -> None:
    """path(sigma(t)) through a gate-like pause: its derivatives in t are the finite differences
    of the lower ones, for a straight segment and for a direction blend."""
    sample = sampler(EVENTS)
    seg = Segment((1.0, 0.5, 1.0), (1.0, 0.5, 0.4), 6.0)
    blend = DirectionBlend((0.0, 0.0, 1.0), (0.0, 0.6, 0.8), 6.0)
    ts = [t for t in np.linspace(0.1, 7.5, 40) if all(abs(t - te) > 1e-2 for te, _ in EVENTS)]
    for path in (seg.derivatives, blend.derivatives):
        check_derivs(composed(path, sample), ts, h=1e-4, rtol=1e-5, atol=1e-5)


def test_warp_derivs_at_full_speed_is_the_path() -> None:
    seg = Segment((0.0, 0.0, 1.0), (1.0, 2.0, 1.0), 5.0)
    p = seg.derivatives(2.0)
    assert warp_derivs(p, (2.0, 1.0, 0.0, 0.0)) == p


def _poly(coeffs: Sequence[float]) -> np.polynomial.Polynomial:
    return np.polynomial.Polynomial(coeffs)


def test_the_launch_basis_is_the_degree_7_hermite_basis() -> None:
    """s: 0 -> 1 at rest at both ends; h1 carries a unit start velocity, h2 a unit start
    acceleration; every other value and derivative up to the third vanishes at 0 and 1."""
    want = {  # polynomial: (values at 0 of p, p', p'', p'''), (the same at 1)
        SEPTIC_COEFFS: ((0, 0, 0, 0), (1, 0, 0, 0)),
        HERMITE_VEL_COEFFS: ((0, 1, 0, 0), (0, 0, 0, 0)),
        HERMITE_ACC_COEFFS: ((0, 0, 1, 0), (0, 0, 0, 0)),
    }
    for coeffs, (at0, at1) in want.items():
        p = _poly(coeffs)
        for k in range(4):
            assert p.deriv(k)(0.0) == pytest.approx(at0[k], abs=1e-12) if k else p(0.0) == at0[0]
            assert p.deriv(k)(1.0) == pytest.approx(at1[k], abs=1e-12)
    for u in (0.0, 0.2, 0.5, 0.9, 1.0):  # the septic's coefficients are septic()'s
        assert _poly(SEPTIC_COEFFS)(u) == pytest.approx(septic(u)[0], abs=1e-12)


def _launch_samples(path: object, n: int = 2001) -> list[Derivs]:
    return [path.derivatives(path.duration * k / (n - 1)) for k in range(n)]  # type: ignore[attr-defined]


@settings(max_examples=40, deadline=None)
@given(vz=st.floats(0.0, 2.0), vx=st.floats(-0.3, 0.3), z0=st.floats(0.0, 0.5),
       az=st.floats(-6.0, 3.0), ax=st.floats(-0.5, 0.5))
def test_launch_starts_at_the_lift_off_state_and_ends_at_rest_at_the_target(
        vz: float, vx: float, z0: float, az: float, ax: float) -> None:
    """Position, velocity and acceleration (clipped to the given bound) are the vehicle's at the
    start, jerk 0; all four vanish at the end, at the target."""
    start, vel, acc, end = (0.1, -0.2, z0), (vx, 0.0, vz), (ax, 0.0, az), (0.0, 0.0, 1.0)
    path = launch(start, vel, end, 0.15, 3.0, acc)
    p, v, a, j = path.derivatives(0.0)
    want_acc = acc if norm(acc) <= 3.0 else scale(3.0 / norm(acc), acc)
    assert norm(sub(p, start)) < 1e-12 and norm(sub(v, vel)) < 1e-12
    assert norm(sub(a, want_acc)) < 1e-12 and norm(j) < 1e-12
    for u in (path.duration, path.duration + 1.0):
        p, v, a, j = path.derivatives(u)
        assert norm(sub(p, end)) < 1e-9 and norm(v) < 1e-9 and norm(a) < 1e-9 and norm(j) < 1e-9


def test_launch_is_c3_and_its_derivatives_match_finite_differences() -> None:
    """Inside, across the end of the acceleration transient and at the end of the climb."""
    path = launch((0.0, 0.0, 0.15), (0.05, -0.02, 0.4), (0.0, 0.0, 1.0), 0.15, 3.0, (0.3, 0.0, -1.2))
    assert path.acc_time < path.climb_time
    h = 1e-5
    for u in [0.01 * k * path.duration for k in range(1, 100)]:
        d0, d1 = path.derivatives(u - h), path.derivatives(u + h)
        mid = path.derivatives(u)
        for order in range(3):
            fd = tuple((b - a) / (2 * h) for a, b in zip(d0[order], d1[order], strict=True))
            assert norm(sub(fd, mid[order + 1])) < 1e-4 * max(1.0, norm(mid[order + 1])), (u, order)
    for knot in (path.acc_time, path.climb_time):
        before, after = path.derivatives(knot - 1e-9), path.derivatives(knot + 1e-9)
        for order in range(4):
            assert norm(sub(before[order], after[order])) < 1e-6, (knot, order)


@settings(max_examples=25, deadline=None)
@given(vz=st.floats(0.05, 0.4), vx=st.floats(-0.05, 0.05), height=st.floats(0.5, 2.0),
       speed=st.floats(0.1, 0.5))
def test_a_climbing_lift_off_climbs_on_to_the_target_without_stopping(
        vz: float, vx: float, height: float, speed: float) -> None:
    """Lifted off climbing towards the target: the climb's height rises monotonically to the target
    (never braked to rest on the way, never below the start, at most LAUNCH_OVERSHOOT past it);
    its speed stays within max(speed, |v0|) and its acceleration within DEFAULT_MAX_ACC: the
    vertical acceleration never dips below -DEFAULT_MAX_ACC (the old launch braked at 3 m/s^2)."""
    start, vel, end = (0.0, 0.0, 0.6), (vx, 0.0, vz), (0.0, 0.0, 0.6 + height)
    path = launch(start, vel, end, speed, 3.0)
    samples = _launch_samples(path)
    vzs = [d[1][2] for d in samples[1:-1]]
    assert min(vzs) > 0.0
    zs = [d[0][2] for d in samples]
    assert min(zs) >= start[2] - 1e-12 and max(zs) <= end[2] + LAUNCH_OVERSHOOT + 1e-9
    cap = max(speed, norm(vel))
    assert max(norm(d[1]) for d in samples) <= cap * (1.0 + 1e-3)
    assert max(norm(d[2]) for d in samples) <= DEFAULT_MAX_ACC * (1.0 + 1e-3)
    # the shortest such climb: 5 % shorter breaks a limit (the refined grid is finer than that)
    peak_v, peak_a, over, slowest = climb_profile(start, vel, end, np.array([0.95 * path.climb_time]))
    assert peak_v[0] > cap or peak_a[0] > DEFAULT_MAX_ACC or over[0] > LAUNCH_OVERSHOOT or slowest[0] < 0.0


def test_a_fast_lift_off_close_below_the_target_still_never_turns_back() -> None:
    """0.6 m/s with 0.3 m to go: no degree-7 climb brakes within DEFAULT_MAX_ACC without turning
    back, so the launch keeps climbing onward (no reversal, no overshoot) at the lowest peak
    acceleration it can, within twice what braking at constant deceleration takes (v^2 / 2h =
    0.6 m/s^2) and far below the 3 m/s^2 the launch used to brake at."""
    start, vel, end = (0.0, 0.0, 0.6), (0.0, 0.0, 0.6), (0.0, 0.0, 0.9)
    path = launch(start, vel, end, 0.15, 3.0)
    samples = _launch_samples(path)
    assert min(d[1][2] for d in samples) >= -1e-9
    assert max(d[0][2] for d in samples) <= end[2] + LAUNCH_OVERSHOOT
    peak = max(norm(d[2]) for d in samples)
    assert DEFAULT_MAX_ACC < peak < 2.0 * 0.6


@settings(max_examples=25, deadline=None)
@given(vz=st.floats(1.0, 1.6), gap=st.floats(0.02, 0.2), dx=st.floats(-0.02, 0.02))
def test_a_lift_off_too_fast_to_stop_below_the_target_overshoots_it_within_the_brake_bound(
        vz: float, gap: float, dx: float) -> None:
    """ArduCopter SITL's ground releases the frame at 1.1-1.6 m/s; handed over 0.1 m below a 0.7 m
    cruise, no climb stops there within LAUNCH_MAX_BRAKE_ACC (braking at a constant deceleration
    over the gap takes v^2 / (2 gap) >= 2.5 m/s^2 here, and a degree-7 climb peaks higher). The
    launch then brakes within the bound, overshoots and comes back to rest at the target, and is the
    shortest that does: 5 % shorter breaks the bound. (Forced to stop at the target it asked for
    -17 m/s^2, below -g: commanded thrust below zero, the vehicle tilted 27 deg and drifted 0.6 m.)"""
    start, vel, end = (dx, 0.0, 0.7 - gap), (0.0, 0.0, vz), (0.0, 0.0, 0.7)
    path = launch(start, vel, end, 0.2, 3.0)
    samples = _launch_samples(path)
    assert max(norm(d[2]) for d in samples) <= LAUNCH_MAX_BRAKE_ACC * (1.0 + 1e-3)
    assert max(d[0][2] for d in samples) > end[2] + LAUNCH_OVERSHOOT  # it could not stop in time
    assert max(abs(d[2][0]) for d in samples) < 0.1  # the small horizontal offset is not amplified
    p, v, a, _ = path.derivatives(path.duration)
    assert norm(sub(p, end)) < 1e-9 and norm(v) < 1e-9 and norm(a) < 1e-9
    peak_a = climb_profile(start, vel, end, np.array([0.95 * path.climb_time]))[1]
    assert peak_a[0] > LAUNCH_MAX_BRAKE_ACC


@settings(max_examples=40, deadline=None)
@given(ax=st.floats(-3.0, 3.0), ay=st.floats(-3.0, 3.0), az=st.floats(-3.0, 3.0), tau=st.floats(0.1, 2.0))
def test_the_acceleration_transient_starts_at_the_acceleration_and_leaves_at_rest_where_it_began(
        ax: float, ay: float, az: float, tau: float) -> None:
    acc = (ax, ay, az)
    p, v, a, j = acceleration_transient(acc, tau, 0.0)
    assert norm(p) == 0.0 and norm(v) == 0.0 and norm(sub(a, acc)) < 1e-12 and norm(j) == 0.0
    for u in (tau * (1 - 1e-9), tau, 2 * tau):
        assert all(norm(d) < 1e-6 * max(1.0, norm(acc)) for d in acceleration_transient(acc, tau, u))
    peak = max(norm(acceleration_transient(acc, tau, tau * k / 400)[2]) for k in range(401))
    assert peak <= norm(acc) * (1.0 + 1e-12)


def test_a_lift_off_acceleration_beyond_the_bound_is_clipped_to_it() -> None:
    path = launch((0.0, 0.0, 0.6), (0.0, 0.0, 1.2), (0.0, 0.0, 1.0), 0.15, 3.0, (0.0, 0.0, -12.0))
    assert path.derivatives(0.0)[2] == pytest.approx((0.0, 0.0, -3.0))


def test_launch_from_rest_is_the_rest_to_rest_segment() -> None:
    start, end = (0.1, 0.0, 0.0), (0.0, 0.2, 1.0)
    path = launch(start, (0.0, 0.0, 0.0), end, 0.15, 3.0)
    seg = Segment(start, end, segment_duration(norm(sub(end, start)), 0.15))
    assert math.isclose(path.duration, seg.duration)
    for k in range(21):
        u = seg.duration * k / 20
        for got, want in zip(path.derivatives(u), seg.derivatives(u), strict=True):
            assert norm(sub(got, want)) < 1e-9
