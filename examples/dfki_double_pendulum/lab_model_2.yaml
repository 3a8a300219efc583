# The lab's model_2.0 (lab_identified_model_2.0.yml, its friction included), with
# no parameter free: open loop from the recorded commanded torque, every run cut
# into the same 0.5 s pieces as identify.yaml, each from its own fitted initial
# state (the only thing fitted).  This is the lab's model judged exactly as
# identify.yaml's validation runs are.
#
#   python examples/dfki_double_pendulum/run.py identify examples/dfki_double_pendulum/lab_model_2.yaml --out results/dfki_dp_lab_model_2
#   python examples/dfki_double_pendulum/run.py simulate examples/dfki_double_pendulum/lab_model_2.yaml --out results/dfki_dp_lab_model_2_measured_start
#   (simulate: every piece from the measured state at its start instead, nothing fitted)
name: dfki_double_pendulum_lab_model_2
model: rig.py
preset: lab_model_2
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
