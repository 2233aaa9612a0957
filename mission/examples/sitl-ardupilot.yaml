# sitl-ardupilot: pick-and-place matched to ArduPilot Copter SITL (--model +, copter.parm).
#
# The SITL `+` frame is a 3.0 kg quadrotor; the SITL gripper (GRIP_ENABLE 1, GRIP_TYPE 1,
# SERVO9_FUNCTION 28, SIM_GRPS_ENABLE 1, SIM_GRPS_PIN 9) carries no mass, so gripper and object
# are 10 g each: the load physics that SITL lacks does not matter. The gripper reports no state
# (only a COMMAND_ACK and a status text), so the grasp is confirmed by its acknowledgement
# (profile.grasp_confirmation: ack). See the README, "Flying a real vehicle".
#
#   aeromanip check sitl-ardupilot.yaml
#   aeromanip run sitl-ardupilot.yaml --backend mavlink --connect tcp:127.0.0.1:5760 --configure --arm
#
# Positions are absolute in the autopilot's local frame (EKF origin at the SITL home, z up): the
# vehicle stands at home on the ground, z = 0. The 0.1 m link hangs below it, into a recess
# (world.ground_z -0.15) so that a vehicle standing on the ground can be described; the objects
# stand on 0.3 m tables. The heading is ArduPilot's SITL home heading 353 deg (NED) in the
# mission frame (ENU): pi/2 - 353 deg = 1.693 rad.

name: sitl-ardupilot

vehicle:
  quad_mass: 3.0            # kg, the SITL `+` frame
  link_length: 0.1          # m
  gripper_mass: 0.01        # kg
  joint: locked             # over MAVLink the joint is locked
  thrust_min: 0.0
  thrust_max: 60.0          # N, below the ~75 N the hover calibration gives at full throttle
  max_rate: 2.0             # rad/s
  capture_radius: 0.05      # m

world:
  home: [0.0, 0.0, 0.0]     # m, where the vehicle stands (pre-flight refuses it elsewhere)
  home_heading: 1.693       # rad, ENU: ArduPilot's SITL home heading 353 deg
  ground_z: -0.15           # m, below the link tip at home
  geofence:
    min: [-4.0, -4.0, -0.15]
    max: [4.0, 4.0, 3.0]
  objects:
    - name: block
      mass: 0.01            # kg
      position: [1.0, 0.5, 0.3]       # m, grasp point on a 0.3 m table
  targets:
    - name: shelf
      position: [-0.8, 0.8, 0.3]
      placement_tolerance: 0.05

tasks:
  - {pick: block, place: shelf}

profile:
  cruise_altitude: 1.0
  cruise_speed: 0.5
  descent_speed: 0.15
  gate_tolerance: 0.03
  hover_time: 1.0
  dwell_time: 0.5
  grasp_retries: 0
  grasp_confirmation: ack   # the SITL gripper reports no state and carries no load

controller:
  pos_sat_amp: 1.5
  vel_sat_amp: 2.5
  di_lyap_weight: 2.5
  thrust_dir_weight: 50.0
  thrust_dir_gain: 1.0
  est_gain_cm: 1.0
  disturbance_model: force3 # constant force in all three axes: thrust-scale error, EKF biases
  proj_margin: 0.1
  projection: kkk
  heading_gain: 1.0

control:
  rate_hz: 50               # Hz; --rate overrides it
  velocity_bias_bandwidth: 0.5  # rad/s: removes the EKF's constant velocity bias (SITL: ~2 cm/s)

safety:
  max_pos_err: 0.5
  battery_min: 0.2
  safe_action: land
  max_hover_fraction: 0.7
  max_state_age: 0.5        # s: a shared SITL host delays the state by 0.25 s now and then

simulator:                  # the built-in simulator's stand-in for SITL (ignored over MAVLink)
  physics_step: 0.001
  thrust_disturbance: 0.0
  seed: 1
  turbulence: {height: 0.6, force_std: 0.0, correlation_time: 0.3}
