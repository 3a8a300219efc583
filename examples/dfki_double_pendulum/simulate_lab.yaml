# The lab's model_2.0 (its friction included), simulated open loop from the recorded
# commanded torque over every run, cut into pieces of 0.5 s, each from the measured
# state at its start (no fitting).  Compare with identify.yaml's validation fits.
#
#   python examples/dfki_double_pendulum/run.py simulate examples/dfki_double_pendulum/simulate_lab.yaml --out results/dfki_dp_lab
name: dfki_double_pendulum_lab_model_2
model: rig.py
preset: lab_model_2
simulation: {integrator: rk4, substeps: 2}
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
