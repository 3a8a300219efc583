# What a frictionless model of the DFKI double pendulum misses, named by pendid diagnose.
#
#   python examples/dfki_double_pendulum/run.py diagnose examples/dfki_double_pendulum/diagnose.yaml --out results/dfki_dp_diagnose
#   (once `model:` accepts a rig file: pendid diagnose examples/dfki_double_pendulum/diagnose.yaml --out ...)
#
# Base model: the lab's equations with its friction removed (preset
# lab_model_2_frictionless: b1 = b2 = cf1 = cf2 = 0, fixed), the inertial
# parameters free as in identify.yaml.  The lab assumes viscous plus
# cf atan(100 q') Coulomb friction on both joints; the diagnosis adds effects
# from pendid's library through the rig's two joints (shoulder, elbow), the two
# inputs and the four outputs, and keeps one only if BIC falls by 10 and the
# validation runs improve.
# To stay within minutes, it trains on the first 5 s of two excitation runs and
# validates on the first 5 s of a third and on the swing-up run, all in 0.5 s
# pieces from their own fitted states (as identify.yaml).
name: dfki_double_pendulum_diagnose
model: rig.py
preset: lab_model_2_frictionless
parameters:
  I1: {free: true}
  I2: {free: true}
  Ir: {free: true}
  m1: {free: true}
  r2: {free: true}
simulation: {integrator: rk4, substeps: 2}
identify:
  solver: gauss_newton
  shooting: single
  weights: auto
  estimate_initial_state: [q1, q2, q1_dot, q2_dot]
  max_iterations: 50
  tolerance: 1.0e-6
diagnose: {correction: prewhiten, alpha: 0.01, refit: 4, max_refits: 6, max_effects: 4, criterion: bic,
  min_validation_gain: 0.005}
runs:
  - name: trajectory_00
    file: ../../../shared/data/dfki_double_pendulum/trajectory_00.csv
    role: train
    time: time
    dt: 0.002
    window: [0.0, 5.0]
    split: 0.5
    inputs: {tau1: tau_con1, tau2: tau_con2}
    outputs: {q1: pos_meas1, q2: pos_meas2, q1_dot: vel_meas1, q2_dot: vel_meas2}
  - name: trajectory_01
    file: ../../../shared/data/dfki_double_pendulum/trajectory_01.csv
    role: train
    time: time
    dt: 0.002
    window: [0.0, 5.0]
    split: 0.5
    inputs: {tau1: tau_con1, tau2: tau_con2}
    outputs: {q1: pos_meas1, q2: pos_meas2, q1_dot: vel_meas1, q2_dot: vel_meas2}
  - name: trajectory_03
    file: ../../../shared/data/dfki_double_pendulum/trajectory_03.csv
    role: validation
    time: time
    dt: 0.002
    window: [0.0, 5.0]
    split: 0.5
    inputs: {tau1: tau_con1, tau2: tau_con2}
    outputs: {q1: pos_meas1, q2: pos_meas2, q1_dot: vel_meas1, q2_dot: vel_meas2}
  - name: trajectory_11
    file: ../../../shared/data/dfki_double_pendulum/trajectory_11.csv
    role: validation
    time: time
    dt: 0.002
    split: 0.5
    inputs: {tau1: tau_con1, tau2: tau_con2}
    outputs: {q1: pos_meas1, q2: pos_meas2, q1_dot: vel_meas1, q2_dot: vel_meas2}
