# The simulation of the paper's Fig. 2 (spec §12): quadrotor on a 1 m circle at 0.2 rev/s,
# link swinging n_d = [0, sin g, cos g], g = (pi/4) cos(pi t / 5), constant thrust disturbance
# b = 0.1 N estimated online. Continuous-time closed loop (the controller inside the integrator).
vehicle: {quad_mass: 1.442, load_mass: 0.35, link_length: 0.35, gravity: 9.81}
controller:
  pos_sat_amp: 0.25
  vel_sat_amp: 0.70
  di_lyap_weight: 1.0
  thrust_dir_weight: 50
  thrust_dir_gain: 1
  link_att_weight: 20
  link_att_gain: 1
  link_rate_weight: 20
  link_rate_gain: 1
  est_gain_cm: 1
  est_gain_link: 0.05
  dist_bound: 0.3
  proj_margin: 0.1
  projection: kkk
disturbance: 0.1
estimator: true
duration: 90
control: continuous
continuous_step: 0.01     # RK4 step of the continuous loop; reproduces spec §13 to the 10 ms grid
physics_step: 0.001       # used when `control` is a rate (sampled-data)
initial:
  quad_pos: [0, 0, 0]
  quad_vel: [0, 0, 0]
  link_dir: [0, 0, 1]
  link_rate: [0, 0, 0]
  thrust_dir: [0, 0, 1]
reference:
  quad_pos: {circle: {center: [0, 0, 0], radius: 1.0, rev_per_s: 0.2, phase: 0.0}}
  link_dir: {swing: {amplitude: 0.7853981634, frequency: 0.6283185307}}
