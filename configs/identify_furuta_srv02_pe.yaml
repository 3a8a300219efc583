# The SRV02 runs of identify_furuta_srv02.yaml, fitted by prediction error instead of simulation
# error (README, "Objective"): maximum likelihood of the extended Kalman filter's one-step
# innovations, with a diffusion (process noise) per state estimated with the parameters.
# Same parameters, bounds and runs; the reported fit % is still the simulation fit.
name: identify_furuta_srv02_pe
description: the SRV02 virtual-lab runs identified by prediction error (maximum likelihood of the EKF innovations)
model: furuta
preset: srv02_seed002_nominal
parameters:
  Jarm: {free: true, lower: 1.0e-5, upper: 2.5e-3}
  Jp: {free: true, lower: 1.0e-5, upper: 1.7e-3}
  lp: {free: true, lower: 0.01, upper: 0.337}
  Br: {free: true, lower: 0.0, upper: 3.0e-3}
  Bp: {free: true, lower: 1.0e-4, upper: 3.0e-3}
  Rm: {free: true, lower: 2.288, upper: 2.912}
  km: {free: true, lower: 0.0068, upper: 0.0086}
simulation: {integrator: rk4, substeps: 4}
identify:
  objective: prediction_error     # solver: ipopt (exact gradient, Fisher information as Hessian)
  process_noise: {initial: 0.01, free: true}   # diffusion std per state, unit/sqrt(s)
  weights: auto                   # the measurement noise: 1 / weight, kept fixed
  max_iterations: 300
runs:
  - name: train_pulses
    file: ../datasets/furuta_srv02/train_pulses.csv
    initial_state: {theta_dot: 0.0, alpha_dot: 0.0}
    role: train
    inputs: {V: V}
    outputs: {theta: theta, alpha: alpha}
  - name: validation_pulse
    file: ../datasets/furuta_srv02/validation_pulse.csv
    initial_state: {theta_dot: 0.0, alpha_dot: 0.0}
    role: validation
    inputs: {V: V}
    outputs: {theta: theta, alpha: alpha}
  - name: chirp
    file: ../datasets/furuta_srv02/chirp.csv
    initial_state: {theta_dot: 0.0, alpha_dot: 0.0}
    role: validation
    inputs: {V: V}
    outputs: {theta: theta, alpha: alpha}
