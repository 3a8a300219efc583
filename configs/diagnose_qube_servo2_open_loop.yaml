# Diagnose the real QUBE-Servo 2 runs (../shared/data/qube_servo2_closed_loop,
# MIT, decargroup/closed_loop_koopman; read in place) open loop: the model is
# driven by the recorded voltage, not by the recorded PD controller.
#
#   pendid diagnose configs/diagnose_qube_servo2_open_loop.yaml --out results/diagnose_qube_servo2_open_loop
#
# The pendulum is balanced upright, an unstable equilibrium (the model's pole
# near +11 1/s), so a whole run cannot be simulated open loop: every run is
# split into pieces of 0.25 s (growth e^2.7 = 15 at most), each simulated from
# its own initial state, fitted (all four states).  Fits are reported over each
# whole run.  Open loop is what lets the diagnosis see effects between the
# recorded voltage and the motion (an input delay, offset or dead zone): in
# closed loop the recorded voltage is not used, the controller's is.
# Sign conventions as in configs/identify_qube_servo2.yaml (alpha counts the
# other way round than the model).
name: diagnose_qube_servo2_open_loop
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
simulation: {integrator: rk4, substeps: 2}
identify:
  solver: gauss_newton
  shooting: single
  weights: auto
  estimate_initial_state: [theta, alpha, theta_dot, alpha_dot]
diagnose: {correction: prewhiten, alpha: 0.01, refit: 4, max_effects: 3, criterion: bic,
  min_validation_gain: 0.005}
runs:
  - name: run_150615_434_696_394
    file: ../../shared/data/qube_servo2_closed_loop/qube_20230828T150615_434_696_394.csv
    role: train
    time: t
    window: [2.0, 8.0]
    split: 0.25
    inputs: {V: plant_input}
    outputs:
      theta: theta
      alpha: {column: alpha, sign: -1}
  - name: run_161441_859_110_994
    file: ../../shared/data/qube_servo2_closed_loop/qube_20230828T161441_859_110_994.csv
    role: train
    time: t
    window: [2.0, 8.0]
    split: 0.25
    inputs: {V: plant_input}
    outputs:
      theta: theta
      alpha: {column: alpha, sign: -1}
  - name: run_161843_650_565_746
    file: ../../shared/data/qube_servo2_closed_loop/qube_20230828T161843_650_565_746.csv
    role: train
    time: t
    window: [2.0, 8.0]
    split: 0.25
    inputs: {V: plant_input}
    outputs:
      theta: theta
      alpha: {column: alpha, sign: -1}
  - name: run_162441_820_652_365
    file: ../../shared/data/qube_servo2_closed_loop/qube_20230828T162441_820_652_365.csv
    role: train
    time: t
    window: [2.0, 8.0]
    split: 0.25
    inputs: {V: plant_input}
    outputs:
      theta: theta
      alpha: {column: alpha, sign: -1}
  - name: run_162807_494_586_378
    file: ../../shared/data/qube_servo2_closed_loop/qube_20230828T162807_494_586_378.csv
    role: validation
    time: t
    window: [1.0, 19.0]
    split: 0.25
    inputs: {V: plant_input}
    outputs:
      theta: theta
      alpha: {column: alpha, sign: -1}
  - name: run_163141_187_473_481
    file: ../../shared/data/qube_servo2_closed_loop/qube_20230828T163141_187_473_481.csv
    role: validation
    time: t
    window: [1.0, 19.0]
    split: 0.25
    inputs: {V: plant_input}
    outputs:
      theta: theta
      alpha: {column: alpha, sign: -1}
  - name: run_163558_031_071_138
    file: ../../shared/data/qube_servo2_closed_loop/qube_20230828T163558_031_071_138.csv
    role: validation
    time: t
    window: [1.0, 19.0]
    split: 0.25
    inputs: {V: plant_input}
    outputs:
      theta: theta
      alpha: {column: alpha, sign: -1}
  - name: run_163955_808_289_763
    file: ../../shared/data/qube_servo2_closed_loop/qube_20230828T163955_808_289_763.csv
    role: validation
    time: t
    window: [1.0, 19.0]
    split: 0.25
    inputs: {V: plant_input}
    outputs:
      theta: theta
      alpha: {column: alpha, sign: -1}
