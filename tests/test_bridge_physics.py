"""The bridge's physics and sensor synthesis against the rigid body: what an IMU reads at rest, in
hover, tilted, spinning and at a touchdown; the thrust curve the firmware linearises; the gripper
output; the motion capture's delay; the IMU noise model's statistics."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from aeromanip.controller.heading import attitude_from
from aeromanip.controller.params import VehicleParams
from aeromanip.controller.types import VehicleState
from aeromanip.controller.vec3 import ZERO, Vec3, normalized
from aeromanip.mission.mission_file import example_path, load_mission
from aeromanip.mission.sim_setup import mission_simulator
from aeromanip.vehicles.bridge.physics import BridgePhysics, GripperOutput
from aeromanip.vehicles.bridge.sensors import IMU_GAZEBO_IRIS, ImuSynth, MocapParams, MocapSynth, density_ratio
from aeromanip.vehicles.bridge.thrust_curve import ThrustCurve, hover_fraction
from aeromanip.vehicles.dynamics import load_preset
from aeromanip.vehicles.mavlink.frames import euler_ned_frd, flu_to_frd
from aeromanip.vehicles.motors import rotor_layout
from aeromanip.vehicles.simulator import TIP_SUPPORT_STIFFNESS, PlantParams, SimulatedVehicle
from hypothesis import given, settings
from hypothesis import strategies as st

H = 0.001
IRIS = load_preset("iris")
VEHICLE = VehicleParams(quad_mass=1.442, load_mass=0.355, link_length=0.35, gravity=9.81)


def flying(attitude_dir: Vec3 = (0.0, 0.0, 1.0), heading: float = 0.0, z: float = 5.0) -> SimulatedVehicle:
    """The iris in free flight, locked link along the thrust axis, at rest in the air, rotors at hover."""
    r = attitude_from(normalized(attitude_dir), heading)
    n = (r[0][2], r[1][2], r[2][2])
    quad = (0.0, 0.0, z)
    load = (-VEHICLE.link_length * n[0], -VEHICLE.link_length * n[1], z - VEHICLE.link_length * n[2])
    return SimulatedVehicle(PlantParams(VEHICLE), VehicleState(quad, ZERO, load, ZERO, r), H, joint="locked",
                            dynamics=IRIS)


def pick_and_place_physics() -> BridgePhysics:
    mission = dataclasses.replace(load_mission(example_path("pick-and-place")), dynamics=IRIS)
    sim = mission_simulator(mission, turbulence=False)
    return BridgePhysics(sim, ThrustCurve(0.65, 0.15, 0.95), GripperOutput(1700.0, 1300.0))


def test_imu_at_rest_reads_plus_g_up_that_is_minus_g_along_frd_z() -> None:
    ph = pick_and_place_physics()
    truth = ph.truth()
    assert truth.resting
    assert truth.specific_force_frd == (0.0, 0.0, -9.81)
    assert truth.gyro_frd == (0.0, 0.0, 0.0)
    for _ in range(100):  # armed at idle (below MOT_SPIN_MIN: no thrust), still at rest
        ph.step([0.10] * 4, H)
    assert ph.truth().resting and ph.truth().specific_force_frd == pytest.approx((0.0, 0.0, -9.81), abs=1e-12)


@settings(max_examples=25, deadline=None)
@given(tilt=st.floats(0.0, 0.6), azimuth=st.floats(-math.pi, math.pi), heading=st.floats(-math.pi, math.pi))
def test_accelerometer_reads_thrust_over_mass_along_body_z_in_any_attitude(tilt: float, azimuth: float,
                                                                          heading: float) -> None:
    """Thrust along body z is the only force besides gravity: whatever the attitude, the specific
    force is (0, 0, T/(M+m)) in FLU (0, 0, -T/(M+m) in FRD), and the centre of mass accelerates by
    (T/(M+m)) r - g e3 (the world frame). Free fall reads zero."""
    r_dir = (math.sin(tilt) * math.cos(azimuth), math.sin(tilt) * math.sin(azimuth), math.cos(tilt))
    sim = flying(r_dir, heading)
    thrusts = sim.motor_thrusts
    assert thrusts is not None
    v0 = sim.true_state().quad_vel
    sim.advance_motors(thrusts, H)
    total = sum(thrusts) / VEHICLE.total_mass
    assert sim.specific_force == pytest.approx((0.0, 0.0, total), abs=1e-9)
    assert flu_to_frd(sim.specific_force) == pytest.approx((0.0, 0.0, -total), abs=1e-9)
    s = sim.true_state()
    acc = [(s.quad_vel[i] - v0[i]) / H for i in range(3)]
    r = s.thrust_dir
    assert acc == pytest.approx([total * r[0], total * r[1], total * r[2] - 9.81], abs=1e-6)
    fall = flying(r_dir, heading)
    fall.advance_motors([0.0] * 4, H)  # the rotors spin down within the step: less than hover thrust
    assert abs(fall.specific_force[0]) < 1e-9 and abs(fall.specific_force[1]) < 1e-9
    assert 0.0 < fall.specific_force[2] < total


def test_gyro_integrates_to_the_ned_yaw_the_attitude_reports() -> None:
    """A yaw moment (the CCW rotors 1 and 2 pushed harder) turns the level vehicle nose right: the
    FRD z rate is positive and its integral is the change of the NED yaw of the attitude."""
    sim = flying()
    thrusts = sim.motor_thrusts
    assert thrusts is not None
    commands = [thrusts[0] * 1.05, thrusts[1] * 1.05, thrusts[2] * 0.95, thrusts[3] * 0.95]
    yaw0 = euler_ned_frd(sim.true_state().attitude)[2]
    integral = 0.0
    rate = flu_to_frd(sim.body_rate)[2]
    for _ in range(400):
        sim.advance_motors(commands, H)
        previous, rate = rate, flu_to_frd(sim.body_rate)[2]
        integral += 0.5 * (previous + rate) * H  # the trapezoid rule
    yaw1 = euler_ned_frd(sim.true_state().attitude)[2]
    assert flu_to_frd(sim.body_rate)[2] > 0.1
    assert yaw1 - yaw0 == pytest.approx(integral, rel=1e-4)


def test_thrust_curve_is_inverted_by_the_firmware_linearisation() -> None:
    for expo in (0.0, 0.3, 0.65, 1.0):
        curve = ThrustCurve(expo, 0.15, 0.95)
        for fraction in np.linspace(0.0, 1.0, 21):
            assert curve.thrust_fraction(curve.output_for(float(fraction))) == pytest.approx(float(fraction), abs=1e-12)
        outputs = np.linspace(0.0, 1.0, 101)
        values = [curve.thrust_fraction(float(o)) for o in outputs]
        assert values == sorted(values)
        assert curve.thrust_fraction(0.15) == 0.0 and curve.thrust_fraction(0.10) == 0.0  # MOT_SPIN_ARM: none
        assert curve.thrust_fraction(0.95) == 1.0 and curve.thrust_fraction(1.0) == 1.0


def test_the_hover_output_carries_the_weight_and_a_little_more_lifts_off() -> None:
    """(The mission's simulator adds its thrust disturbance b = 0.1 N, 0.7 % of the weight.)"""
    ph = pick_and_place_physics()
    vehicle = ph.sim.plant.vehicle
    weight = vehicle.total_mass * vehicle.gravity
    hover = hover_fraction(weight, 4, ph.thrust_max)
    assert sum(ph.thrust_commands([ph.curve.output_for(hover)] * 4)) == pytest.approx(weight, rel=1e-12)
    for _ in range(300):
        ph.step([ph.curve.output_for(hover * 0.98)] * 4, H)
    assert ph.truth().resting
    for _ in range(300):
        ph.step([ph.curve.output_for(hover * 1.05)] * 4, H)
    assert not ph.truth().resting and ph.truth().state.quad_pos[2] > 0.45


def test_rotors_lose_the_thrust_the_thinner_air_takes_and_ardupilot_compensation_gives_it_back() -> None:
    """ISA densities (U.S. Standard Atmosphere 1976, kg/m^3 at 500, 1000, 2000 m over 1.2250); at
    ArduPilot's field (584 m) the rotors make 5.5 % less thrust, and ArduPilot's outputs scaled by
    1 / the density ratio (AP_MotorsMulticopter's compensation) carry the weight at the hover
    throttle of sea level (the MOT_THST_HOVER the bridge sets)."""
    assert density_ratio(0.0) == 1.0
    for altitude, density in ((500.0, 1.1673), (1000.0, 1.1117), (2000.0, 1.0066)):
        assert density_ratio(altitude) == pytest.approx(density / 1.2250, rel=2e-3)
    ratio = density_ratio(584.0)
    assert ratio == pytest.approx(0.945, abs=1e-3)
    sea = pick_and_place_physics()
    thin = BridgePhysics(sea.sim, sea.curve, sea.gripper, air_density_ratio=ratio)
    assert thin.thrust_commands([1.0] * 4) == pytest.approx([ratio * t for t in sea.thrust_commands([1.0] * 4)])
    vehicle = sea.sim.plant.vehicle
    weight = vehicle.total_mass * vehicle.gravity
    hover = hover_fraction(weight, 4, sea.thrust_max)
    assert sum(thin.thrust_commands([thin.curve.output_for(hover / ratio)] * 4)) == pytest.approx(weight, rel=1e-12)
    with pytest.raises(ValueError, match="air density ratio"):
        BridgePhysics(sea.sim, sea.curve, sea.gripper, air_density_ratio=0.0)


def test_touchdown_on_the_stand_stops_the_vehicle_and_the_accelerometer_sees_the_impact() -> None:
    ph = pick_and_place_physics()
    vehicle = ph.sim.plant.vehicle
    hover = hover_fraction(vehicle.total_mass * vehicle.gravity, 4, ph.thrust_max)
    for _ in range(1000):
        ph.step([ph.curve.output_for(hover * 1.1)] * 4, H)
    top = ph.truth().state.quad_pos[2]
    assert top > 0.5
    peak = 0.0
    while not ph.truth().resting:  # below half the weight in thrust: a landing (with more, the feet)
        v = ph.truth().state.quad_vel[2]
        ph.step([ph.curve.output_for(hover * 0.4)] * 4, H)
        peak = max(peak, ph.truth().specific_force[2])
        assert ph.time < 20.0
    truth = ph.truth()
    t, speed = ph.sim.touchdowns[-1]
    assert truth.state.quad_pos[2] == pytest.approx(0.45, abs=1e-12)
    assert truth.state.quad_vel == ZERO and truth.body_rate == ZERO
    assert speed == pytest.approx(-v, rel=0.05) and speed > 0.05
    assert peak == pytest.approx(9.81 + speed / H, rel=0.05)  # the impulse of one step
    ph.step([0.10] * 4, H)  # resting: the accelerometer reads R^T g e3 (the third row of R, times g)
    assert ph.truth().specific_force == pytest.approx(tuple(9.81 * x for x in truth.state.attitude[2]), abs=1e-9)


@pytest.mark.parametrize("substeps", [1, 4])
def test_the_accelerometer_over_a_sensor_period_keeps_the_velocity_change_of_an_impact_in_it(substeps: int) -> None:
    """PX4's HIL step is 4 physics steps: the IMU reports their mean, so the touchdown's impulse is
    in the velocity PX4 integrates whichever step it falls in (a sample of the last step alone
    lost it 3 times in 4: EKF2 then kept descending 7-9 cm into the pad it was resting on)."""
    ph = pick_and_place_physics()
    vehicle = ph.sim.plant.vehicle
    hover = hover_fraction(vehicle.total_mass * vehicle.gravity, 4, ph.thrust_max)
    period = substeps * H
    for _ in range(1000 // substeps):
        ph.step([ph.curve.output_for(hover * 1.1)] * 4, period)
    touched = 0
    for _ in range(3):  # touchdowns at three phases of the sensor period
        while not ph.truth().resting:
            v0 = ph.truth().state.quad_vel[2]
            ph.step([ph.curve.output_for(hover * 0.4)] * 4, period)
            assert ph.time < 60.0
        r = ph.truth().state.attitude
        # the body z axis' world z component times the measured specific force, less g: the
        # vertical acceleration; over the period it is the velocity change (to 0 at the stand)
        dv = (r[2][2] * ph.truth().specific_force[2] - vehicle.gravity) * period
        assert dv == pytest.approx(-v0, rel=0.1, abs=2e-3)
        touched += 1
        for _ in range(600 // substeps + touched):  # up again, a different number of steps each time
            ph.step([ph.curve.output_for(hover * 1.1)] * 4, period)
            if ph.truth().resting:
                ph.step([ph.curve.output_for(hover * 1.2)] * 4, period)
    assert touched == 3


def _tilt_deg(ph: BridgePhysics) -> float:
    return math.degrees(math.acos(min(1.0, ph.truth().state.attitude[2][2])))


def _foot_depths(ph: BridgePhysics) -> list[float]:
    """How far each foot (under each rotor, in the plane of the quadrotor's centre) is below the
    stand's top [m]."""
    s = ph.truth().state
    stand = ph.sim.world.stand
    assert stand is not None and ph.sim.dynamics.motors is not None
    r = s.attitude
    return [stand[2] - (s.quad_pos[2] + r[2][0] * rotor.x + r[2][1] * rotor.y)
            for rotor in rotor_layout(ph.sim.dynamics.motors)]


def test_with_half_the_weight_in_thrust_the_stand_bears_the_feet_and_with_less_the_vehicle_rests() -> None:
    """The stand's springs carry what the thrust does not (the mission's b adds 0.1 N): the
    quadrotor sinks by that over their stiffness and stands still, level, on its feet (not frozen);
    with less than half the weight in thrust it comes to rest (frozen) again."""
    ph = pick_and_place_physics()
    vehicle = ph.sim.plant.vehicle
    weight = vehicle.total_mass * vehicle.gravity
    z0 = ph.truth().state.quad_pos[2]
    for _ in range(2000):
        ph.step([_hover_output(ph, 0.8)] * 4, H)
    truth = ph.truth()
    assert not ph.sim.resting and truth.resting  # standing on its feet
    carried = sum(truth.rotor_thrusts) + ph.sim.plant.thrust_disturbance
    assert truth.state.quad_pos[2] - z0 == pytest.approx(-(weight - carried) / TIP_SUPPORT_STIFFNESS, rel=1e-3)
    assert math.hypot(*truth.state.quad_vel) < 1e-6 and _tilt_deg(ph) < 1e-6
    assert truth.specific_force[2] == pytest.approx(vehicle.gravity, rel=1e-6)  # standing still: +g up
    for _ in range(500):
        ph.step([_hover_output(ph, 0.3)] * 4, H)
    assert ph.sim.resting


@pytest.mark.parametrize("times_the_weight_moment", [0.5, 2.0])
def test_on_its_feet_the_vehicle_tips_over_two_of_them_once_the_torque_beats_the_weight_they_bear(
        times_the_weight_moment: float) -> None:
    """Standing at 95 % of the weight in thrust, the feet bear 5 % of it: a roll torque below that
    weight times the feet's lever (their y) leaves the vehicle standing level on its four feet (the
    springs' give only); twice that tips it over the two feet on one side, which stay on the stand
    while the other two rise off it — the frame turns as the autopilot's torque asks (a frozen stand
    let PX4's rate loop wind up instead)."""
    ph = pick_and_place_physics()
    motors = ph.sim.dynamics.motors
    assert motors is not None
    lever = max(abs(rotor.y) for rotor in rotor_layout(motors))
    vehicle = ph.sim.plant.vehicle
    weight = vehicle.total_mass * vehicle.gravity
    base = 0.95 * weight - ph.sim.plant.thrust_disturbance  # the rotors' total, with b
    for _ in range(1500):
        ph.step([_output_for_thrust(ph, base / 4)] * 4, H)
    borne = weight - base - ph.sim.plant.thrust_disturbance
    torque = times_the_weight_moment * borne * lever
    delta = torque / (4 * lever)  # each rotor +- delta: a roll torque sum(y_i T_i) with |y_i| = lever
    outputs = [_output_for_thrust(ph, base / 4 + math.copysign(delta, rotor.y)) for rotor in rotor_layout(motors)]
    for _ in range(300):
        ph.step(outputs, H)
    depths = _foot_depths(ph)
    if times_the_weight_moment < 1.0:
        assert _tilt_deg(ph) < 0.1 and all(d > 0.0 for d in depths)
    else:
        assert _tilt_deg(ph) > 2.0
        assert sum(d > 0.0 for d in depths) == 2 and max(depths) < 0.005  # two feet on the stand, a spring's give
    assert ph.truth().resting and not ph.sim.resting


def test_gripper_closes_on_the_object_in_reach_and_releases_it_on_the_surface() -> None:
    ph = pick_and_place_physics()
    sim = ph.sim
    box = sim.world.objects[0]
    ph.set_gripper_output(1500.0)  # ArduPilot's neutral at boot: no change
    assert not ph.gripper_closed and ph.gripper_events == []
    ph.set_gripper_output(1900.0)  # closes on the stand: nothing in reach
    assert ph.gripper_closed and ph.gripper_events[-1].held is None and sim.held_object is None
    ph.set_gripper_output(1100.0)
    # put the link tip on the box (a tidy way to fly there)
    s = sim.true_state()
    dx, dy, dz = box.position[0] - s.load_pos[0], box.position[1] - s.load_pos[1], box.position[2] - s.load_pos[2]
    moved = VehicleState((s.quad_pos[0] + dx, s.quad_pos[1] + dy, s.quad_pos[2] + dz), ZERO, box.position, ZERO,
                         s.attitude)
    sim2 = SimulatedVehicle(sim.plant, moved, H, joint="locked", world=sim.world, resting=True, dynamics=IRIS)
    ph2 = BridgePhysics(sim2, ph.curve, ph.gripper)
    mass0 = sim2.plant.vehicle.load_mass
    ph2.set_gripper_output(1650.0)  # between the thresholds: still open
    assert not ph2.gripper_closed
    ph2.set_gripper_output(1900.0)
    assert ph2.gripper_events[-1].held == box.name and sim2.held_object == box.name
    assert sim2.plant.vehicle.load_mass == pytest.approx(mass0 + box.mass)
    ph2.set_gripper_output(1100.0)
    assert ph2.gripper_events[-1].kind == "release" and sim2.held_object is None
    assert sim2.plant.vehicle.load_mass == pytest.approx(mass0)
    assert sim2.object_position(box.name) == pytest.approx(box.position)


def test_mocap_delivers_the_pose_of_delay_ago_at_its_rate_with_its_noise() -> None:
    params = MocapParams(position_noise=0.002, attitude_noise=0.0, delay=0.012, rate_hz=50.0)
    mocap = MocapSynth(params, np.random.default_rng(3))
    level = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    delivered = []
    for k in range(20001):
        t = k * H
        mocap.record(t, (t, 0.0, 1.0), level)
        pose = mocap.due(t)
        if pose is not None:
            delivered.append((t, pose))
    times = np.array([t for t, _ in delivered])
    assert np.allclose(np.diff(times), 0.02, atol=1.5 * H)
    assert all(abs(p.t - (t - 0.012)) <= 0.5 * H + 1e-12 for t, p in delivered)
    err = np.array([p.position[0] - p.t for _, p in delivered])
    assert abs(err.mean()) < 3e-4 and err.std() == pytest.approx(0.002, rel=0.1)


def test_imu_noise_has_the_gazebo_iris_discrete_sigma() -> None:
    dt = 0.004
    imu = ImuSynth(IMU_GAZEBO_IRIS, dt, np.random.default_rng(11))
    samples = np.array([imu.sample((0.0, 0.0, -9.81), ZERO) for _ in range(20000)])
    accel, gyro = samples[:, 0, :], samples[:, 1, :]
    # the white part, from differences (the turn-on bias cancels, the slow bias nearly does)
    assert np.diff(gyro, axis=0).std() / math.sqrt(2) == pytest.approx(1.8665e-4 / math.sqrt(dt), rel=0.05)
    assert np.diff(accel, axis=0).std() / math.sqrt(2) == pytest.approx(1.86e-3 / math.sqrt(dt), rel=0.05)
    assert np.abs(accel.mean(axis=0) - (0.0, 0.0, -9.81)).max() < 1.0  # within a few turn-on sigmas


def _over_the_box(tip_height: float) -> BridgePhysics:
    """The pick-and-place physics in the air, the link tip ``tip_height`` [m] above the box's top
    (its pad), level, at rest, motors still."""
    mission = dataclasses.replace(load_mission(example_path("pick-and-place")), dynamics=IRIS)
    box = mission.world.objects[0].position
    length = mission.vehicle.link_length
    tip = (box[0], box[1], box[2] + tip_height)
    start = VehicleState((tip[0], tip[1], tip[2] + length), ZERO, tip, ZERO, attitude_from((0.0, 0.0, 1.0), 0.0))
    sim = mission_simulator(mission, turbulence=False, initial=start)
    sim.resting = False
    return BridgePhysics(sim, ThrustCurve(0.65, 0.15, 0.95), GripperOutput(1700.0, 1300.0))


def _output_for_thrust(ph: BridgePhysics, thrust: float) -> float:
    """The normalised output that makes one rotor's ``thrust`` [N]."""
    return ph.curve.output_for(thrust / ph.thrust_max)


def _hover_output(ph: BridgePhysics, fraction: float) -> float:
    vehicle = ph.sim.plant.vehicle
    return ph.curve.output_for(fraction * hover_fraction(vehicle.total_mass * vehicle.gravity, 4, ph.thrust_max))


def test_a_tip_touching_a_surface_in_flight_is_borne_by_it_not_landed() -> None:
    """With 90 % of the weight in thrust the gripper rests on the box: the surface carries the rest
    (a few mm into its spring), the vehicle does not come to rest (no frozen attitude)."""
    ph = _over_the_box(0.05)
    out = _hover_output(ph, 0.9)
    for _ in range(3000):
        ph.step([out] * 4, H)
        assert not ph.truth().resting
    truth = ph.truth()
    pad = ph.sim.world.objects[0].position[2]
    depth = pad - truth.state.load_pos[2]
    vehicle = ph.sim.plant.vehicle
    weight = vehicle.total_mass * vehicle.gravity
    # the spring carries what the thrust does not (the thrust is 90 % of the hover thrust)
    assert depth == pytest.approx(0.1 * weight / TIP_SUPPORT_STIFFNESS, rel=0.15)
    assert math.hypot(*truth.state.load_vel) < 1e-3


def test_a_borne_tip_lets_the_vehicle_pivot_on_it() -> None:
    """A rotor stronger than the others turns the vehicle while its tip rests on the box (the
    firmware's attitude loop acts on a body that can turn, where a landed one is frozen); friction
    keeps the tip nearly in place."""
    ph = _over_the_box(0.05)
    out = _hover_output(ph, 0.9)
    for _ in range(1500):
        ph.step([out] * 4, H)
    tip0 = ph.truth().state.load_pos
    for _ in range(300):
        ph.step([_hover_output(ph, 0.97), out, out, out], H)
    truth = ph.truth()
    assert not truth.resting
    tilt = math.degrees(math.acos(min(1.0, truth.state.attitude[2][2])))
    assert tilt > 0.5  # a landed (resting) vehicle stays at exactly 0
    assert math.dist(tip0[:2], truth.state.load_pos[:2]) < 0.02


def test_a_tip_touching_down_with_little_thrust_lands() -> None:
    ph = _over_the_box(0.05)
    out = _hover_output(ph, 0.3)
    for _ in range(2000):
        ph.step([out] * 4, H)
        if ph.truth().resting:
            break
    assert ph.truth().resting
    assert ph.truth().state.load_pos[2] == pytest.approx(ph.sim.world.objects[0].position[2], abs=1e-12)
