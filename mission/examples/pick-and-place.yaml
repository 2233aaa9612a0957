# pick-and-place: one object, link locked -- the paper's Fig. 4 experiment.
#
# An IRIS+ quadrotor (1.442 kg) with a 0.35 m rigid link locked along its thrust axis
# takes off from its launch stand, flies to a 0.3 kg box, descends to it, grasps it, takes
# it to the drop zone, releases it there and flies home.
#
#   aeromanip check pick-and-place.yaml    validate this file without flying
#   aeromanip run pick-and-place.yaml      fly it in the built-in simulator
#
# Units are SI (m, kg, s, N, rad). World frame: z up, the ground is the plane z = 0.
# A key marked "default" may be left out. Any unknown key is an error.

name: pick-and-place

vehicle:
  quad_mass: 1.442          # kg, quadrotor M (IRIS+)
  link_length: 0.35         # m, link L from the quadrotor to the gripper at its tip
  gripper_mass: 0.055       # kg, mass at the link tip with no object: with the box, 0.355 kg as in the paper
  joint: locked             # locked: link fixed along the thrust axis, one rigid body, only the
                            #   centre-of-mass law runs, no torque (the paper's experiments);
                            # actuated: the link swings on its ball joint, driven by a joint torque
  thrust_min: 0.0           # N, default 0
  thrust_max: 30.0          # N, must exceed the hover thrust with the heaviest object (17.6 N here)
  max_rate: 3.0             # rad/s, limit on the norm of the quadrotor's angular velocity
  # max_torque: 2.0         # N m, joint torque limit: required with joint actuated, unused here
  capture_radius: 0.05      # m, the gripper captures an object whose grasp point is this close to its tip
  gravity: 9.81             # m/s^2, default 9.81

world:
  home: [0.0, 0.0, 0.45]    # m, quadrotor at rest on its launch stand; the link tip hangs 0.35 m
                            #   below it, so it must stay above the ground (z > 0.35 here)
  home_heading: 0.0         # rad, heading held during the whole mission, default 0
  geofence:                 # m, box that the quadrotor AND the link tip must stay in;
    min: [-3.0, -3.0, 0.0]  #   home, the objects, the targets and the cruise altitude must be in it
    max: [3.0, 3.0, 3.0]
  objects:                  # what to pick; names unique
    - name: box
      mass: 0.3             # kg, > 0
      position: [1.0, 0.5, 0.10]      # m, where its grasp point rests: the top of a 10 cm box on the ground
  targets:                  # where to put things; names unique
    - name: drop-zone
      position: [-0.8, 0.8, 0.10]     # m, where the grasp point of the placed object should end up (box on the ground)
      placement_tolerance: 0.05       # m, horizontal distance that counts as placed, default 0.05

tasks:                      # done in this order; each object is picked at most once
  - {pick: box, place: drop-zone}

profile:
  cruise_altitude: 1.0      # m, quadrotor altitude for every transit: above home and above every
                            #   grasp/release height (object z + link length), inside the geofence
  cruise_speed: 0.5         # m/s, transit speed
  descent_speed: 0.15       # m/s, speed of the descents to a grasp or a release
  gate_tolerance: 0.03      # m, the descent (and the dwell at the grasp/release point) pauses while the
                            #   position error is larger than this; inside the capture radius and the
                            #   placement tolerance, so a completed descent grasps and places
  hover_time: 1.0           # s, settle time before a descent and after a grasp or a release
  dwell_time: 0.5           # s, time held at the grasp or release point
  grasp_retries: 2          # missed grasps retried before the mission aborts (ascend, home, land)
  # link_dir: not with a locked joint (the link stays along the thrust axis)

controller:                 # default: the paper's Fig. 2 gains; any key may be left out
  # The paper's centre-of-mass loop is soft (natural frequency sqrt(a_s) = 0.5 rad/s): the gusts
  # configured below would shake it by ~9 cm at the grasp height, outside the 5 cm descent gate.
  # These three are stiffer (1.2 rad/s, damping ratio ~1: ~2 cm) and still satisfy the stability
  # conditions the loader checks (spec section 5): k^2 > a_s, a_r^2 < 4 (k a_r/sqrt2 - a_s), a_s < a_r/sqrt2.
  pos_sat_amp: 1.5          # a_s, amplitude of the position saturation, m/s^2 (paper 0.25)
  vel_sat_amp: 2.5          # a_r, amplitude of the velocity saturation, m/s^2 (paper 0.70)
  di_lyap_weight: 2.5       # k, weight of the double integrator's Lyapunov function (paper 1.0)
  thrust_dir_weight: 50.0   # v_theta of the thrust-direction law (18)
  thrust_dir_gain: 5.0      # k_theta of the thrust-direction law (18), 1/s (paper 1.0): the rate at
                            #   which the thrust direction's error decays. The paper's 1/s assumes the
                            #   commanded rate is flown at once; a real airframe (--dynamics iris) has
                            #   its attitude pushed by torques -- the gusts, the friction at a touching
                            #   tip -- and at 1/s 3 of 20 iris runs rolled over on the pad. At 10/s PX4
                            #   over the bridge oscillated (50 Hz, ~0.1 s of delay in the loop); 5/s
                            #   flies both (ArduPilot's angle loop runs at 4.5/s, PX4's at 6.5/s)
  est_gain_cm: 1.0          # k_b1, disturbance estimator gain (0 turns the estimator off)
  disturbance_model: force3 # the estimator's model (the default of mission files): force3 estimates
                            #   a constant force in all three axes (wind, thrust-scale and -direction
                            #   errors); thrust: the paper's thrust-axis disturbance b only
                            # dist_bound (N, the bound on the estimate) is left out: with force3 it
                            #   defaults to 10 % of the weight with the heaviest object
  proj_margin: 0.1          # N, epsilon, how far past b_max the estimate may go
  projection: kkk           # kkk or smooth (spec section 8)
  heading_gain: 1.0         # 1/s, heading law rate
  # The link law (link_att_weight, link_att_gain, link_rate_weight, link_rate_gain,
  # est_gain_link) only runs with an actuated joint; see the two-objects example.

control:
  rate_hz: 200              # Hz, control rate: thrust and angular velocity are computed at each
                            #   tick and held until the next one, as on a real vehicle
  torque_rate_hz: null      # Hz, joint torque rate (actuated joint only), default null
  velocity_bias_bandwidth: 0.0  # rad/s, default 0 (off): the observer removing a constant bias from the
                            #   reported velocity (an EKF's); 0.5-1 with motion capture

simulator:                  # the built-in simulator (ignored by other backends)
  physics_step: 0.001       # s, integration step; must divide the control period
  thrust_disturbance: 0.1   # N, constant thrust disturbance b; |b| <= dist_bound + proj_margin
  seed: 1                   # integer >= 0: the same seed gives the same run
  turbulence:               # propeller wash near the ground: a random gust force on the quadrotor
    height: 0.6             # m, gusts act while the quadrotor is lower than this above the ground
    force_std: 0.3          # N, gust std at the ground, fading linearly to 0 at height (0: off)
    correlation_time: 0.3   # s, the gusts are a first-order Gauss-Markov process

safety:
  max_pos_err: 1.0          # m, abort if the position error exceeds this
  battery_min: 0.2          # fraction of a full battery, in [0, 1] (MAVLink backends)
  safe_action: land         # what an abort does: land (where it is) or hold (hover in place)
  max_hover_fraction: 0.7   # pre-flight (MAVLink): hover thrust / full thrust with the heaviest object
                            #   must stay below this, default 0.7
