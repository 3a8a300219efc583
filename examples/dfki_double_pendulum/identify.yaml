# Identify the DFKI double pendulum by the simulation error method, from the lab's
# model_2.0, open loop in the recorded commanded torque.
#
#   python examples/dfki_double_pendulum/run.py identify examples/dfki_double_pendulum/identify.yaml --out results/dfki_dp_identify
#   (once `model:` accepts a rig file: pendid identify examples/dfki_double_pendulum/identify.yaml --out ...)
#
# A double pendulum is chaotic: simulated open loop over 10 s, any error in the
# parameters or the start grows until the simulation has nothing to do with the
# run.  Every run is therefore cut into pieces of 0.5 s, each simulated from its
# own fitted initial state (all four states); fits are reported over each
# whole run.  Trained on three 10 s excitation runs, validated on the fourth and
# on the swing-up run trajectory_11.
#
# Free: the inertial parameters the runs can tell apart and the lab's friction.
# m2 and r1 stay at the lab's values: the dynamics depend on m1, r1, m2, r2, I1 only
# through I1 + m2 l1^2, m1 r1 + m2 l1 and m2 r2 (rig.py), so with m2 and r1
# fixed, I1, m1 and r2 carry those three combinations.
name: dfki_double_pendulum_identify
model: rig.py
preset: lab_model_2
parameters:
  I1: {free: true}
  I2: {free: true}
  Ir: {free: true}
  m1: {free: true}
  r2: {free: true}
  b1: {free: true}
  b2: {free: true}
  cf1: {free: true}
  cf2: {free: true}
simulation: {integrator: rk4, substeps: 2}
identify:
  solver: gauss_newton
  shooting: single
  weights: auto
  estimate_initial_state: [q1, q2, q1_dot, q2_dot]
  max_iterations: 50
  tolerance: 1.0e-6
runs:
  - name: trajectory_00
    file: ../../../shared/data/dfki_double_pendulum/trajectory_00.csv
    role: train
    time: time
    dt: 0.002
    split: 0.5
    inputs: {tau1: tau_con1, tau2: tau_con2}
    outputs: {q1: pos_meas1, q2: pos_meas2, q1_dot: vel_meas1, q2_dot: vel_meas2}
  - name: trajectory_01
    file: ../../../shared/data/dfki_double_pendulum/trajectory_01.csv
    role: train
    time: time
    dt: 0.002
    split: 0.5
    inputs: {tau1: tau_con1, tau2: tau_con2}
    outputs: {q1: pos_meas1, q2: pos_meas2, q1_dot: vel_meas1, q2_dot: vel_meas2}
  - name: trajectory_02
    file: ../../../shared/data/dfki_double_pendulum/trajectory_02.csv
    role: train
    time: time
    dt: 0.002
    split: 0.5
    inputs: {tau1: tau_con1, tau2: tau_con2}
    outputs: {q1: pos_meas1, q2: pos_meas2, q1_dot: vel_meas1, q2_dot: vel_meas2}
  - name: trajectory_03
    file: ../../../shared/data/dfki_double_pendulum/trajectory_03.csv
    role: validation
    time: time
    dt: 0.002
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
