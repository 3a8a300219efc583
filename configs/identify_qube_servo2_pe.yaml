# The real QUBE-Servo 2 runs of identify_qube_servo2.yaml fitted by prediction error
# (README, "Objective"): the extended Kalman filter is driven by the recorded plant input
# (plant_input), so the unstable upright plant is fitted open loop, without its controller;
# simulation.closed_loop stays true so that the reported fit % is the closed-loop simulation
# fit, as for the simulation-error fit. The filter estimates the state from its prior, so
# estimate_initial_state is not used. Same parameters, runs and windows.
name: qube_servo2_prediction_error
model: furuta
preset: qube_servo2
parameters:
  Kg: {value: 1.0}
  eta_g: {value: 1.0}
  eta_m: {value: 1.0}
  Rm: {free: true}
  Jarm: {free: true}
  Jp: {free: true}
  Br: {free: true}
  Bp: {free: true}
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
  objective: prediction_error
  process_noise: {initial: 0.01, free: true}
  weights: auto
  max_iterations: 300
runs:
  - name: run_150615_434_696_394
    file: ../../shared/data/qube_servo2_closed_loop/qube_20230828T150615_434_696_394.csv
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
  - name: run_161441_859_110_994
    file: ../../shared/data/qube_servo2_closed_loop/qube_20230828T161441_859_110_994.csv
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
  - name: run_161843_650_565_746
    file: ../../shared/data/qube_servo2_closed_loop/qube_20230828T161843_650_565_746.csv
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
  - name: run_162441_820_652_365
    file: ../../shared/data/qube_servo2_closed_loop/qube_20230828T162441_820_652_365.csv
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
  - name: run_162807_494_586_378
    file: ../../shared/data/qube_servo2_closed_loop/qube_20230828T162807_494_586_378.csv
    role: validation
    time: t
    window: [1.0, 20.0]
    inputs: {V: plant_input}
    outputs:
      theta: theta
      alpha: {column: alpha, sign: -1}
    reference:
      theta: target_theta
      alpha: {column: target_alpha, sign: -1}
    feedforward: {V: feedforward}
  - name: run_163141_187_473_481
    file: ../../shared/data/qube_servo2_closed_loop/qube_20230828T163141_187_473_481.csv
    role: validation
    time: t
    window: [1.0, 20.0]
    inputs: {V: plant_input}
    outputs:
      theta: theta
      alpha: {column: alpha, sign: -1}
    reference:
      theta: target_theta
      alpha: {column: target_alpha, sign: -1}
    feedforward: {V: feedforward}
  - name: run_163558_031_071_138
    file: ../../shared/data/qube_servo2_closed_loop/qube_20230828T163558_031_071_138.csv
    role: validation
    time: t
    window: [1.0, 20.0]
    inputs: {V: plant_input}
    outputs:
      theta: theta
      alpha: {column: alpha, sign: -1}
    reference:
      theta: target_theta
      alpha: {column: target_alpha, sign: -1}
    feedforward: {V: feedforward}
  - name: run_163955_808_289_763
    file: ../../shared/data/qube_servo2_closed_loop/qube_20230828T163955_808_289_763.csv
    role: validation
    time: t
    window: [1.0, 20.0]
    inputs: {V: plant_input}
    outputs:
      theta: theta
      alpha: {column: alpha, sign: -1}
    reference:
      theta: target_theta
      alpha: {column: target_alpha, sign: -1}
    feedforward: {V: feedforward}
