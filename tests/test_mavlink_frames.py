"""Frame conversions between the controller's frame (ENU/FLU, world rates, N) and MAVLink's
(NED/FRD, body rates, normalised thrust)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from aeromanip.vehicles.mavlink import frames as mf

T = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
F = np.diag([1.0, -1.0, -1.0])


def random_rotations(n: int, seed: int = 1) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = rng.normal(size=4)
        out.append(np.array(mf.quaternion_to_matrix(tuple(q))))
    return out


def as_tuple(m: np.ndarray) -> tuple:
    return tuple(tuple(float(x) for x in row) for row in m)


def skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def test_vector_frames_are_involutions_and_match_the_matrices() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        v = tuple(rng.normal(size=3))
        assert mf.ned_to_enu(mf.enu_to_ned(v)) == pytest.approx(v)
        assert mf.frd_to_flu(mf.flu_to_frd(v)) == pytest.approx(v)
        assert mf.enu_to_ned(v) == pytest.approx(tuple(T @ v))
        assert mf.flu_to_frd(v) == pytest.approx(tuple(F @ v))
    # up is minus down; east is NED y
    assert mf.enu_to_ned((0.0, 0.0, 2.0)) == (0.0, 0.0, -2.0)
    assert mf.enu_to_ned((1.0, 0.0, 0.0)) == (0.0, 1.0, 0.0)


def test_identity_controller_attitude_faces_east_in_ned() -> None:
    q = mf.quaternion_ned_frd_from_attitude(((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))
    s = math.sqrt(0.5)
    assert q == pytest.approx((s, 0.0, 0.0, s))
    assert mf.heading_enu_to_yaw_ned(0.0) == pytest.approx(0.5 * math.pi)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_attitude_round_trips_through_mavlink_quaternion(seed: int) -> None:
    for r in random_rotations(200, seed):
        r_t = as_tuple(r)
        r_ned = np.array(mf.attitude_enu_flu_to_ned_frd(r_t))
        np.testing.assert_allclose(r_ned, T @ r @ F, atol=1e-12)
        assert np.linalg.det(r_ned) == pytest.approx(1.0)
        q = mf.quaternion_ned_frd_from_attitude(r_t)
        assert q[0] >= 0.0
        assert mf.quaternion_norm_error(q) < 1e-12
        back = np.array(mf.attitude_from_quaternion_ned_frd(q))
        np.testing.assert_allclose(back, r, atol=1e-12)
        # the thrust axis: body +z (FLU) up is body -z (FRD); same physical direction
        np.testing.assert_allclose(T @ r[:, 2], -r_ned[:, 2], atol=1e-12)


def test_quaternion_round_trip_up_to_sign() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q2 = np.array(mf.matrix_to_quaternion(mf.quaternion_to_matrix(tuple(q))))
        assert min(np.linalg.norm(q2 - q), np.linalg.norm(q2 + q)) < 1e-12


def test_quaternion_to_matrix_rejects_zero() -> None:
    with pytest.raises(ValueError, match="quaternion"):
        mf.quaternion_to_matrix((0.0, 0.0, 0.0, 0.0))


@pytest.mark.parametrize("seed", [4, 5])
def test_rates_round_trip_and_give_the_same_attitude_derivative(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for r in random_rotations(200, seed):
        r_t = as_tuple(r)
        w_world = rng.normal(size=3)
        w_frd = np.array(mf.world_rate_to_body_frd(tuple(w_world), r_t))
        back = np.array(mf.body_frd_rate_to_world(tuple(w_frd), r_t))
        np.testing.assert_allclose(back, w_world, atol=1e-12)
        # controller: R' = S(varpi) R ; MAVLink: R_ned_frd' = R_ned_frd S(omega_frd)
        r_ned = T @ r @ F
        np.testing.assert_allclose(T @ (skew(w_world) @ r) @ F, r_ned @ skew(w_frd), atol=1e-12)


def test_pure_yaw_rate_up_is_negative_frd_yaw_rate_when_level() -> None:
    level = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    # turning anticlockwise seen from above is a negative (left) yaw rate in FRD
    assert mf.world_rate_to_body_frd((0.0, 0.0, 0.5), level) == pytest.approx((0.0, 0.0, -0.5))
    # a positive roll rate in FRD (right wing down) rotates about world +x (east, body forward)
    assert mf.body_frd_rate_to_world((0.3, 0.0, 0.0), level) == pytest.approx((0.3, 0.0, 0.0))


def test_heading_round_trip() -> None:
    for h in np.linspace(-3.1, 3.1, 41):
        assert mf.yaw_ned_to_heading_enu(mf.heading_enu_to_yaw_ned(float(h))) == pytest.approx(float(h))


def test_thrust_normalisation_round_trip_and_clamp() -> None:
    cal = mf.HoverCalibration(hover_norm=0.36, mass_cal_kg=1.792, gravity=9.81)
    weight = 1.792 * 9.81
    assert cal.to_normalised(weight) == pytest.approx(0.36)
    for u in np.linspace(0.0, cal.max_thrust_n, 50):
        assert cal.to_newtons(cal.to_normalised(float(u))) == pytest.approx(float(u))
    for n in np.linspace(0.0, 1.0, 21):
        assert cal.to_normalised(cal.to_newtons(float(n))) == pytest.approx(float(n))
    assert cal.to_normalised(10 * weight) == 1.0
    assert cal.to_normalised(-1.0) == 0.0
    # the calibration is of the propulsion: a heavier vehicle needs proportionally more
    assert cal.hover_fraction(2 * 1.792) == pytest.approx(0.72)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(hover_norm=0.0, mass_cal_kg=1.0),
        dict(hover_norm=1.2, mass_cal_kg=1.0),
        dict(hover_norm=0.4, mass_cal_kg=-1.0),
    ],
)
def test_bad_calibration_is_refused(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        mf.HoverCalibration(**kwargs)


@pytest.mark.parametrize("seed", range(3))
def test_euler_angles_rebuild_the_ned_frd_rotation(seed: int) -> None:
    """R_ned_frd = Rz(yaw) Ry(pitch) Rx(roll) for the Z-Y-X angles of every attitude."""
    for r in random_rotations(20, seed):
        roll, pitch, yaw = mf.euler_ned_frd(as_tuple(r))
        cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw),
                                  math.sin(yaw))
        rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
        ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
        rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
        assert rz @ ry @ rx == pytest.approx(np.array(mf.attitude_enu_flu_to_ned_frd(as_tuple(r))), abs=1e-9)


def test_level_heading_east_is_ned_yaw_90_degrees() -> None:
    roll, pitch, yaw = mf.euler_ned_frd(((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))
    assert (roll, pitch, yaw) == pytest.approx((0.0, 0.0, math.pi / 2))


def test_geodetic_round_trip_and_scale() -> None:
    origin = mf.GeoOrigin(-35.363261, 149.165230, 584.0)
    rng = np.random.default_rng(4)
    for _ in range(50):
        ned = tuple(rng.uniform(-300.0, 300.0, size=3))
        lat, lon, alt = mf.ned_to_geodetic(origin, ned)
        assert mf.geodetic_to_ned(origin, lat, lon, alt) == pytest.approx(ned, abs=1e-6)
    lat, lon, alt = mf.ned_to_geodetic(origin, (1.0, 0.0, -2.0))
    assert (lat - origin.latitude_deg) * math.pi / 180 * mf.EARTH_RADIUS_M == pytest.approx(1.0)
    assert lon == origin.longitude_deg and alt == pytest.approx(586.0)
