# Real QUBE-Servo 2 runs (shared/data/qube_servo2_closed_loop, MIT, decargroup/closed_loop_koopman),
# balanced upright by the recorded PD controller with a random +-0.5 V feedforward.
#
# Sign conventions: the data counts alpha opposite to the furuta model
# (alpha_data = -alpha_model; with the recorded controller only that flip makes the loop
# stable, see pendid/models/furuta.py and tests/models/test_furuta.py). The alpha column and
# the alpha reference are mapped with sign -1, so in model coordinates the controller's
# alpha gains change sign: u = -(kp (r - y) + kd D(r - y)) with kp = [6, -30], kd = [1.8, -2.5]
# reproduces the recorded control_output exactly.
# The first second of each run is a start-up transient with saturation: it is cut (window).
# The plant is open-loop unstable here: it is simulated and identified in closed loop.
# Training uses 6 s of each of four runs (2-8 s): from the maker's nominal values the
# closed loop is barely stable and a 19 s simulation drifts off, so its sensitivities
# say little; the fitted model then validates on the other four runs over their
# whole 19 s.  km is fixed at the maker's value: back-EMF damping km^2/Rm and the arm's
# viscous friction Br act alike on the arm and these runs cannot tell them apart.
name: qube_servo2_closed_loop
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
  solver: gauss_newton
  shooting: single
  weights: auto
  estimate_initial_state: [theta_dot, alpha_dot]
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
