# A fleet of the 60 real cart-pole episodes (shared/data/cartpole_physical, MIT,
# SensorsINI/CartPoleSimulation): swing-ups by the lab's MPC, 4-5 s each, 40 train, 10 test
# and 10 validate episodes.  Columns as in configs/identify_cartpole_physical.yaml (the
# angle unwrapped, resampled from its 20 +- 1.5 ms jitter to 20 ms).
#
# What one episode determines: the cart's viscous friction is strong for its mass (a time
# constant (M + m) / M_fric of about 40 ms at the fitted M_fric, two samples), so the cart's
# speed follows u_max Q / M_fric closely and u_max and M_fric move together (correlation
# +0.48 to +0.85 between M_fric and each episode's u_max in stage 1; +1.000 when whole episodes
# were fitted by multiple shooting).  M_fric is shared, so each episode's u_max carries that
# episode's speed per command (motor temperature, supply, track), on the scale M_fric sets.
# J_fric (the pole joint) stays at the lab's value: freed with M_fric fixed instead, it goes
# to its bound 0 and the stage-1 fit stops on a diverged simulation.
#
# Stage 1 fits M_fric shared and u_max per episode on the first six training episodes and
# validates on the others; stage 2 refits u_max on each of the 60 episodes alone, M_fric fixed.
# Every episode is cut into 0.5 s pieces, each simulated from its own estimated initial state,
# with the angle's dead zone and held readings masked, as configs/identify_cartpole_physical.yaml
# does and for the same reason: the pole is balanced by a controller we do not have, so no
# simulation from one initial state follows a whole episode.  (Multiple shooting over whole
# episodes converged too, but its covariance imposes continuity and came out at +-1e-8 to 1e-4 N
# per episode: the single-shooting sensitivities of a chaotic simulation, not the data's.)
# Fleet order: the episodes' numbers (train 0-39, test 2500-2509, validate 2550-2559; each glob
# in natural name order).  An episode whose refit does not converge is named in the report and
# left out of the population.
#
# Measured (README, "Fleets"): all 60 refits converge, u_max 4.54 N median, robust spread 2.8 %,
# no outlier, Q p = 0.076 (the episodes agree within their intervals), no significant drift.
#
#   pendid identify configs/fleet_cartpole_physical.yaml --out results/fleet_cartpole --workers 2
name: fleet_cartpole_physical
model: cartpole
preset: physical_cartpole
parameters:
  u_max: {free: true, per_run: true}
  M_fric: {free: true}
simulation: {integrator: rk4, substeps: 4}
identify:
  solver: gauss_newton
  shooting: single
  weights: auto
  estimate_initial_state: [x, theta, x_dot, theta_dot]
  max_iterations: 50
  fleet:
    parameters: [u_max]
runs:
  - files: ../../shared/data/cartpole_physical/train/Experiment-[0-5].csv
    role: train
    time: time
    dt: 0.02
    split: 0.5
    inputs: {Q: Q}
    outputs: &outputs
      x: position
      theta: {column: angle, unwrap: true, mask: {exclude: [[1.10, 1.20]], stale: 3}}
  - files: ../../shared/data/cartpole_physical/train/Experiment-[6-9].csv
    role: validation
    time: time
    dt: 0.02
    split: 0.5
    inputs: {Q: Q}
    outputs: *outputs
  - files: ../../shared/data/cartpole_physical/train/Experiment-[1-3][0-9].csv
    role: validation
    time: time
    dt: 0.02
    split: 0.5
    inputs: {Q: Q}
    outputs: *outputs
  - files: ../../shared/data/cartpole_physical/test/Experiment-*.csv
    role: validation
    time: time
    dt: 0.02
    split: 0.5
    inputs: {Q: Q}
    outputs: *outputs
  - files: ../../shared/data/cartpole_physical/validate/Experiment-*.csv
    role: validation
    time: time
    dt: 0.02
    split: 0.5
    inputs: {Q: Q}
    outputs: *outputs
