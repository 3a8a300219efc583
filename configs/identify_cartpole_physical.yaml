# The physical cart-pole (shared/data/cartpole_physical, MIT, SensorsINI/CartPoleSimulation):
# swing-ups by the lab's MPC on a 0.44 m track, 50 Hz with jitter (about 20 +- 1.5 ms,
# resampled to 20 ms).  The angle column is wrapped into (-pi, pi]: unwrap.  Q is the
# normalised motor command in [-1, 1] (force = u_max Q).
# The lab's nominal u_max and M_fric make the cart about 3x too strong for these runs
# (pendid/models/cartpole.py), so both are free; m, M, L and k stay at the lab's values
# (scaling all masses, frictions and u_max together leaves the motion unchanged, and k
# trades off against L).
# Masks: the angle sensor reads 1.147-1.157 rad while the pole passes through a dead zone
# near 1.15 rad (up to 9 samples in a row at 1.1548 rad);
# every reading in [1.10, 1.20] rad and every reading held on 3 or more samples is masked
# (5-15 samples of each run), so they weigh nothing in the fit and in fit %.
# Short pieces: the pole is balanced upright by a controller we do not have, so open loop
# the linearised continuity multiplies a state error by about 23 per 0.5 s while balanced
# (1e6-1e7 over a run): no simulation from one initial state follows a whole run, and
# multiple shooting's steps that join the segments diverge (the solver says so).  Every
# run, training and validation, is cut into 0.5 s pieces, each simulated from its own
# estimated initial state (validation pieces: the states estimated with the identified
# parameters fixed, as findstates does).
# Status (README, "Real recordings"): Gauss-Newton converges in 7 iterations (3 s of fitting);
# validation fit over the pieces x 90.3-91.2 %, theta 98.0-98.4 %.
name: identify_cartpole_physical
model: cartpole
preset: physical_cartpole
parameters:
  u_max: {free: true}
  M_fric: {free: true}
  J_fric: {free: true}
simulation: {integrator: rk4, substeps: 4}
identify:
  solver: gauss_newton
  shooting: single
  weights: auto
  estimate_initial_state: [x, theta, x_dot, theta_dot]
runs:
  - name: train_0
    file: ../../shared/data/cartpole_physical/train/Experiment-0.csv
    role: train
    time: time
    dt: 0.02
    split: 0.5
    inputs: {Q: Q}
    outputs:
      x: position
      theta: {column: angle, unwrap: true, mask: {exclude: [[1.10, 1.20]], stale: 3}}
  - name: train_1
    file: ../../shared/data/cartpole_physical/train/Experiment-1.csv
    role: train
    time: time
    dt: 0.02
    split: 0.5
    inputs: {Q: Q}
    outputs:
      x: position
      theta: {column: angle, unwrap: true, mask: {exclude: [[1.10, 1.20]], stale: 3}}
  - name: train_2
    file: ../../shared/data/cartpole_physical/train/Experiment-2.csv
    role: train
    time: time
    dt: 0.02
    split: 0.5
    inputs: {Q: Q}
    outputs:
      x: position
      theta: {column: angle, unwrap: true, mask: {exclude: [[1.10, 1.20]], stale: 3}}
  - name: train_3
    file: ../../shared/data/cartpole_physical/train/Experiment-3.csv
    role: train
    time: time
    dt: 0.02
    split: 0.5
    inputs: {Q: Q}
    outputs:
      x: position
      theta: {column: angle, unwrap: true, mask: {exclude: [[1.10, 1.20]], stale: 3}}
  - name: train_4
    file: ../../shared/data/cartpole_physical/train/Experiment-4.csv
    role: train
    time: time
    dt: 0.02
    split: 0.5
    inputs: {Q: Q}
    outputs:
      x: position
      theta: {column: angle, unwrap: true, mask: {exclude: [[1.10, 1.20]], stale: 3}}
  - name: train_5
    file: ../../shared/data/cartpole_physical/train/Experiment-5.csv
    role: train
    time: time
    dt: 0.02
    split: 0.5
    inputs: {Q: Q}
    outputs:
      x: position
      theta: {column: angle, unwrap: true, mask: {exclude: [[1.10, 1.20]], stale: 3}}
  - name: validate_2550
    file: ../../shared/data/cartpole_physical/validate/Experiment-2550.csv
    role: validation
    time: time
    dt: 0.02
    split: 0.5
    inputs: {Q: Q}
    outputs:
      x: position
      theta: {column: angle, unwrap: true, mask: {exclude: [[1.10, 1.20]], stale: 3}}
  - name: validate_2551
    file: ../../shared/data/cartpole_physical/validate/Experiment-2551.csv
    role: validation
    time: time
    dt: 0.02
    split: 0.5
    inputs: {Q: Q}
    outputs:
      x: position
      theta: {column: angle, unwrap: true, mask: {exclude: [[1.10, 1.20]], stale: 3}}
  - name: validate_2552
    file: ../../shared/data/cartpole_physical/validate/Experiment-2552.csv
    role: validation
    time: time
    dt: 0.02
    split: 0.5
    inputs: {Q: Q}
    outputs:
      x: position
      theta: {column: angle, unwrap: true, mask: {exclude: [[1.10, 1.20]], stale: 3}}
