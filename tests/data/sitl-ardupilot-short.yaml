# A short pick-and-place for the CI's SITL check (tests/test_sitl_flights.py): the shipped
# sitl-ardupilot example with the object 0.4 m from home, a 0.7 m cruise and no hover pauses.
name: sitl-ardupilot-short

vehicle:
  quad_mass: 3.0
  link_length: 0.1
  gripper_mass: 0.01
  joint: locked
  thrust_max: 60.0
  max_rate: 2.0
  capture_radius: 0.05

world:
  home: [0.0, 0.0, 0.0]
  home_heading: 1.693
  ground_z: -0.15
  geofence:
    min: [-3.0, -3.0, -0.15]
    max: [3.0, 3.0, 2.0]
  objects:
    - {name: block, mass: 0.01, position: [0.4, 0.0, 0.3]}
  targets:
    - {name: shelf, position: [0.0, 0.4, 0.3], placement_tolerance: 0.05}

tasks:
  - {pick: block, place: shelf}

profile:
  cruise_altitude: 0.7
  cruise_speed: 0.5
  descent_speed: 0.2
  gate_tolerance: 0.03
  hover_time: 0.5
  dwell_time: 0.3
  grasp_retries: 0
  grasp_confirmation: ack

controller:
  pos_sat_amp: 1.5
  vel_sat_amp: 2.5
  di_lyap_weight: 2.5
  disturbance_model: force3

control:
  rate_hz: 50
  velocity_bias_bandwidth: 0.5

safety:
  max_pos_err: 0.6
  battery_min: 0.2
  safe_action: land
  max_state_age: 0.5      # s: the CI host runs other tests beside this flight

simulator:
  physics_step: 0.001
  thrust_disturbance: 0.0
  seed: 1
  turbulence: {height: 0.6, force_std: 0.0, correlation_time: 0.3}
