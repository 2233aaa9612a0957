# two-objects: two tasks, link actuated -- the paper's model and simulation.
#
# The same IRIS+ quadrotor (1.442 kg), but the 0.35 m link swings freely on a ball joint and
# a joint motor drives it (the link law of the paper's Sec. V-B). It takes off from its launch
# stand, puts the red box in the left bin and the blue box in the right bin, and flies home.
#
#   aeromanip check two-objects.yaml       validate this file without flying
#   aeromanip run two-objects.yaml         fly it in the built-in simulator
#
# Units are SI (m, kg, s, N, rad). World frame: z up, the ground is the plane z = 0.
# A key marked "default" may be left out. Any unknown key is an error.

name: two-objects

vehicle:
  quad_mass: 1.442          # kg, quadrotor M (IRIS+)
  link_length: 0.35         # m, link L from the quadrotor to the gripper at its tip
  gripper_mass: 0.055       # kg, mass at the link tip with no object
  joint: actuated           # actuated: the link swings on its ball joint, driven by a joint torque
                            #   (the paper's model); locked: link fixed along the thrust axis
  thrust_min: 0.0           # N, default 0
  thrust_max: 30.0          # N, must exceed the hover thrust with the heaviest object (17.1 N here)
  max_rate: 3.0             # rad/s, limit on the norm of the quadrotor's angular velocity
  max_torque: 2.0           # N m, limit on the norm of the joint torque (required with joint actuated)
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
    - name: red-box
      mass: 0.25            # kg, > 0
      position: [0.8, 0.3, 0.10]      # m, where its grasp point rests: the top of a 10 cm box on the ground
    - name: blue-box
      mass: 0.2
      position: [0.7, -0.5, 0.20]     # a 10 cm box on a 10 cm step
  targets:                  # where to put things; names unique
    - name: left-bin
      position: [-0.7, 0.5, 0.10]     # m, where the grasp point of the placed object should end up
      placement_tolerance: 0.05       # m, horizontal distance that counts as placed, default 0.05
    - name: right-bin
      position: [-0.7, -0.5, 0.10]    # placement_tolerance left out: 0.05

tasks:                      # done in this order; each object is picked at most once
  - {pick: red-box, place: left-bin}
  - {pick: blue-box, place: right-bin}

profile:
  cruise_altitude: 0.9      # m, quadrotor altitude for every transit: above home and above every
                            #   grasp/release height (object z + link length), inside the geofence
  cruise_speed: 0.5         # m/s, transit speed
  descent_speed: 0.2        # m/s, speed of the descents to a grasp or a release
  gate_tolerance: 0.03      # m, the descent (and the dwell at the grasp/release point) pauses while the
                            #   position error is larger than this; inside the capture radius and the
                            #   placement tolerance, so a completed descent grasps and places
  hover_time: 1.0           # s, settle time before a descent and after a grasp or a release
  dwell_time: 0.5           # s, time held at the grasp or release point
  grasp_retries: 2          # missed grasps retried before the mission aborts (ascend, home, land)
  link_dir:                 # link-direction reference n_d per phase: unit vector from the link tip
    cruise: [0, 0, 1]       #   up to the quadrotor, z > 0; default [0, 0, 1] (hanging straight down)
    descend: [0, 0, 1]
    grasp: [0, 0, 1]
    release: [0, 0, 1]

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
                            #   its attitude pushed by torques (the gusts; in pick-and-place the
                            #   friction at a touching tip, which rolled iris over at 1/s). Here on
                            #   iris, seeds 1-20: placement median 0.32 cm (0.52 at 1/s), peak 4.3 cm
  link_att_weight: 20.0     # v_theta of the link law (Sec. V-B)
  link_att_gain: 1.0        # k_theta of the link law
  link_rate_weight: 20.0    # v_omega of the link law
  link_rate_gain: 1.0       # k_omega of the link law
  est_gain_cm: 1.0          # k_b1, disturbance estimator gain, centre-of-mass term (0: estimator off)
  est_gain_link: 0.05       # k_b2, disturbance estimator gain, link term
  disturbance_model: force3 # the estimator's model (the default of mission files): force3 estimates
                            #   a constant force in all three axes (wind, thrust-scale and -direction
                            #   errors); thrust: the paper's thrust-axis disturbance b only
                            # dist_bound (N, the bound on the estimate) is left out: with force3 it
                            #   defaults to 10 % of the weight with the heaviest object
  proj_margin: 0.1          # N, epsilon, how far past b_max the estimate may go
  projection: kkk           # kkk or smooth (spec section 8)
  smooth_proj_order: 2      # q of the smooth projection (projection: smooth only)
  smooth_proj_mu: 0.1       # mu-bar of the smooth projection (projection: smooth only)
  heading_gain: 1.0         # 1/s, heading law rate

control:
  rate_hz: 200              # Hz, control rate: thrust, angular velocity and torque are computed at
                            #   each tick and held until the next one, as on a real vehicle
  torque_rate_hz: null      # Hz, the joint torque alone recomputed at this faster rate (as a joint
                            #   servo would); a whole multiple of rate_hz; null: held with the rest.
                            #   1000 tracks the link tighter (spec section 13: 3 mm instead of 1.3 cm
                            #   on Fig. 2) but logs 5x the ticks: 87 MB and ~3x the wall time here
  velocity_bias_bandwidth: 0.0  # rad/s, default 0 (off): the observer removing a constant bias from the
                            #   reported velocity (an EKF's); 0.5-1 with motion capture

simulator:                  # the built-in simulator (ignored by other backends)
  physics_step: 0.001       # s, integration step; must divide the control and the torque periods
  thrust_disturbance: 0.1   # N, constant thrust disturbance b; |b| <= dist_bound + proj_margin
  seed: 2                   # integer >= 0: the same seed gives the same run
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
