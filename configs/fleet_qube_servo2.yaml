# A fleet of the real QUBE-Servo 2 runs (shared/data/qube_servo2_closed_loop, MIT,
# decargroup/closed_loop_koopman): eight runs recorded over 1.5 hours on one rig (the file
# names carry the time, 15:06 to 16:39), balanced upright by the recorded PD controller with
# a random +-0.5 V feedforward.  Model, signs, controller and the closed-loop fit are those
# of configs/identify_qube_servo2.yaml (see its comments).
#
# Stage 1 fits Jarm, Jp, Br shared and Rm, Bp per run on the first three runs (2-8 s of
# each); stage 2 refits Rm and Bp on each of the eight runs alone (2-8 s), everything else
# fixed at stage 1.  The motor's resistance grows as its copper warms (about 0.4 %/K) and
# the pendulum bearing's friction may change over a session: the fleet says whether the
# runs differ by more than their intervals, which runs stand out, and whether either drifts
# over the session (run order = time order: the globs below match the files in time order).
#
#   pendid identify configs/fleet_qube_servo2.yaml --out results/fleet_qube_servo2 --workers 2
name: fleet_qube_servo2
model: furuta
preset: qube_servo2
parameters:
  Kg: {value: 1.0}
  eta_g: {value: 1.0}
  eta_m: {value: 1.0}
  Rm: {free: true, per_run: true}
  Jarm: {free: true}
  Jp: {free: true}
  Br: {free: true}
  Bp: {free: true, per_run: true}
controller:
  type: filtered_pd
  outputs: [theta, alpha]
  kp: [6.0, -30.0]
  kd: [1.8, -2.5]
  tau: 50.0
  sign: -1.0
  u_limit: 10.0
simulation: {integrator: rk4, substeps: 2, closed_loop: true}
identify:
  solver: gauss_newton
  shooting: single
  weights: auto
  estimate_initial_state: [theta_dot, alpha_dot]
  fleet:
    parameters: [Rm, Bp]
runs:
  - files: ../../shared/data/qube_servo2_closed_loop/qube_20230828T1[56][01]*.csv   # 15:06, 16:14, 16:18
    role: train
    time: t
    window: [2.0, 8.0]
    inputs: {V: plant_input}
    outputs:
      theta: theta
      alpha: {column: alpha, sign: -1}
    reference:
      theta: target_theta
      alpha: {column: target_alpha, sign: -1}
    feedforward: {V: feedforward}
  - files: ../../shared/data/qube_servo2_closed_loop/qube_20230828T16[23]*.csv   # 16:24 to 16:39
    role: validation
    time: t
    window: [2.0, 8.0]
    inputs: {V: plant_input}
    outputs:
      theta: theta
      alpha: {column: alpha, sign: -1}
    reference:
      theta: target_theta
      alpha: {column: target_alpha, sign: -1}
    feedforward: {V: feedforward}
