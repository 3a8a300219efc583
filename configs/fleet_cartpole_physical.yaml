# A fleet of the 60 real cart-pole episodes (shared/data/cartpole_physical, MIT,
# SensorsINI/CartPoleSimulation): swing-ups by the lab's MPC, 4-5 s each, 40 train, 10 test
# and 10 validate episodes.  Columns as in configs/identify_cartpole_physical.yaml (the
# angle unwrapped, resampled from its 20 +- 1.5 ms jitter to 20 ms).
#
# What one episode determines: the cart's viscous friction is strong for its mass (a time
# constant (M + m) / M_fric of about 10 ms at the fitted M_fric, under the 20 ms sample
# time), so the cart's speed follows u_max Q / M_fric almost at once: u_max and M_fric move
# together (correlation +1.000 in stage 1) and only their ratio, the cart's speed per unit
# command, is well determined.  M_fric is shared, so each episode's u_max carries that
# episode's speed per command (motor temperature, supply, track), on the scale M_fric sets.
# J_fric (the pole joint) stays at the lab's value: freed with M_fric fixed instead, it goes
# to its bound 0 and the stage-1 fit stops on a diverged simulation.
#
# Stage 1 fits M_fric shared and u_max per episode on the first six training episodes;
# stage 2 refits u_max on each of the 60 episodes alone, M_fric fixed.  Multiple shooting
# over 0.25 s segments (the swing-ups are chaotic: a whole-episode simulation drifts),
# Gauss-Newton.  Fleet order: the episodes' numbers (train 0-39, test 2500-2509, validate
# 2550-2559; each glob in natural name order).  An episode whose refit does not converge
# is named in the report and left out of the population.
#
# The per-episode intervals are those of pendid's multiple-shooting covariance (continuity
# imposed, as single shooting would have it): on these chaotic swing-ups they come out far
# narrower than the spread between episodes, so Cochran's Q is huge; the robust spread and
# the robust z-scores do not use them.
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
  shooting: multiple
  segment_length: 0.25
  weights: auto
  max_iterations: 50
  fleet:
    parameters: [u_max]
runs:
  - files: ../../shared/data/cartpole_physical/train/Experiment-[0-5].csv
    role: train
    time: time
    dt: 0.02
    inputs: {Q: Q}
    outputs: &outputs
      x: position
      theta: {column: angle, unwrap: true}
  - files: ../../shared/data/cartpole_physical/train/Experiment-[6-9].csv
    role: validation
    time: time
    dt: 0.02
    inputs: {Q: Q}
    outputs: *outputs
  - files: ../../shared/data/cartpole_physical/train/Experiment-[1-3][0-9].csv
    role: validation
    time: time
    dt: 0.02
    inputs: {Q: Q}
    outputs: *outputs
  - files: ../../shared/data/cartpole_physical/test/Experiment-*.csv
    role: validation
    time: time
    dt: 0.02
    inputs: {Q: Q}
    outputs: *outputs
  - files: ../../shared/data/cartpole_physical/validate/Experiment-*.csv
    role: validation
    time: time
    dt: 0.02
    inputs: {Q: Q}
    outputs: *outputs
