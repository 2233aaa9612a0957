# sitl-px4-gnss: pick-and-place for a GNSS-grade position source, matched to PX4 SITL with SIH
# (airframe 10040 sihsim_quadx: 1.0 kg, 20 N at full thrust) and its stock simulated GNSS.
#
# A GNSS estimate is not motion capture. Measured on this SIH against its own ground truth (PX4's
# ULog): EKF2's position is off by 0.1-0.23 m (std, horizontal) plus a per-boot origin offset of up
# to 0.5 m (the EKF origin takes the GNSS height at boot), its velocity by 0.15-0.31 m/s rms and its
# tilt by 1-2 deg; PX4's OWN position hold (AUTO_LOITER) wanders 0.25-0.5 m (std) on it. No
# controller that tracks this estimate places to 10 cm, so the gates here fit what it gives: a
# 0.5 m descent gate, 0.5 m placement tolerance and capture radius, 2 m abort error. The 3 cm
# examples need a motion-capture-grade source (README, "External position").
#
# Status: it completes on PX4 SIH over pymavlink and MAVSDK, with the placement and errors of a
# GNSS-grade source (README, "Against the real firmware (SITL)", measured results).
#
#   aeromanip check sitl-px4-gnss.yaml
#   aeromanip run sitl-px4-gnss.yaml --backend mavlink --connect udpin:127.0.0.1:14540 --configure
#
# Positions are absolute in PX4's local frame (z up). Where the vehicle stands after a boot is a
# few cm horizontally and up to 0.5 m vertically from the origin: the dry run (without --arm)
# prints the measured home to paste into world (home, home_heading, ground_z) when it differs by
# more than 0.3 m / 0.15 m. SIH boots facing north: heading pi/2 in the mission frame (ENU).

name: sitl-px4-gnss

vehicle:
  quad_mass: 1.0            # kg, SIH quadx
  link_length: 0.1          # m
  gripper_mass: 0.01        # kg
  joint: locked
  thrust_min: 0.0
  thrust_max: 16.0          # N, below SIH's 20 N
  max_rate: 2.0
  capture_radius: 0.5       # m, the gate's error

world:
  home: [0.0, 0.0, 0.0]
  home_heading: 1.5708      # rad, facing north
  ground_z: -0.15
  geofence:
    min: [-4.0, -4.0, -0.8]
    max: [4.0, 4.0, 3.0]
  objects:
    - name: block
      mass: 0.01
      position: [1.0, 0.5, 0.5]
  targets:
    - name: shelf
      position: [-0.8, 0.8, 0.5]
      placement_tolerance: 0.5

tasks:
  - {pick: block, place: shelf}

profile:
  cruise_altitude: 1.5
  cruise_speed: 0.5
  descent_speed: 0.15
  gate_tolerance: 0.5       # m, what PX4's own hold wanders on SIH's GNSS
  hover_time: 1.0
  dwell_time: 0.5
  grasp_retries: 0
  grasp_confirmation: ack   # SIH carries no load; PX4 reports the gripper only by its acks

controller:
  pos_sat_amp: 1.5
  vel_sat_amp: 2.5
  di_lyap_weight: 2.5
  disturbance_model: force3 # absorbs SIH's drag-free offsets and the hover-thrust error
  heading_gain: 1.0

control:
  rate_hz: 50
  velocity_bias_bandwidth: 0.0

safety:
  max_pos_err: 2.0
  battery_min: 0.2
  safe_action: land
  max_hover_fraction: 0.7
  max_state_age: 0.5        # s: a shared SITL host delays the state by 0.25 s now and then

simulator:
  physics_step: 0.001
  thrust_disturbance: 0.0
  seed: 1
  turbulence: {height: 0.6, force_std: 0.0, correlation_time: 0.3}
