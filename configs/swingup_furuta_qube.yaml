# NMPC swing-up of the Quanser QUBE-Servo 2 (direct drive) with the values identified on the real
# rig (preset qube_servo2_identified: pendid identify configs/identify_qube_servo2.yaml on
# shared/data/qube_servo2_closed_loop; Rm 7.80 ohm, Jarm 1.24e-4, Jp 2.93e-5 kg m^2, Bp 5.65e-5 N m s/rad,
# Br 0; km, kt the maker's 0.042).
#
# Why not the maker's values (preset qube_servo2): their pendulum damping Dp = 5e-4 N m s, nine times
# the identified Bp, damps the hanging pendulum strongly (linearised -6.7 +- 11.0j 1/s against
# -0.7 +- 14.6j 1/s identified): on that preset the swing-up needed 2.2 s at the +-10 V limit (seed
# 002's spec: 0.1 s) and 4.0 s in all, and none of the plans kept inside 8 or 9 V that we tried
# (3.6-4.4 s long) swings it up within the +-2 rad arm travel.  The real rig is what the identified values describe, so they are both the
# controller's model and the true plant here.
#
# The NMPC tracks a swing-up planned once at the start (plan:).  The plan is kept inside 8 V, so the
# tracking NMPC has 2 V in hand to correct the plant's deviations without sitting at 10 V, and it
# lasts 1.2 s: with longer plans (2-3.6 s, at 10 V) the swing-up took 2.2-3.8 s (the 3.6 s plan IPOPT
# found spins the lightly damped pendulum over the top several times before stopping it, a local
# optimum), and plans at the full 10 V left the closed loop 0.14-0.19 s at the limit.  Measured: swing-up 0.75 s, 0 s at 10 V (peak
# 9.6 V); with the plant's Rm, Jarm or Jp off by 10 % or twice the arm friction still 0 s at 10 V,
# with three times the identified Bp 0.17 s.
#
# True plant: the identified values plus dry friction on the arm, and 2048-count encoders
# (shared/data/README.md: angles quantised in steps of 2 pi/2048), sampled at 2 ms like the
# recorded QUBE runs.
name: swingup_furuta_qube
model: furuta
preset: qube_servo2_identified
runs:   # the closed-loop trajectories this command writes into --out, as runs
  - {name: nmpc, file: nmpc.csv, inputs: {V: V}, outputs: {theta: theta_measured, alpha: alpha_measured}}
swingup:
  duration: 6.0
  dt: 0.002
  start: down
  target: upright
  angles: [alpha]
  tolerance: 0.1
  hold: 1.0
  input_limit: 10.0                        # QUBE-Servo 2 amplifier: +-10 V (plant_input saturation in the data)
  limit_time_spec: 0.1
  state_bounds: {theta: [-2.0, 2.0]}  # arm travel: chosen, +-115 degrees
  plant:
    preset: qube_servo2_identified
    effects:
      - {name: "coulomb_friction:arm", values: {Fc_arm: 0.0005}}
    integration: {method: rk4, substeps: 4}
    sensors:
      theta: {counts_per_rev: 2048}
      alpha: {counts_per_rev: 2048}
  observer: {type: encoder, cutoff: 250.0}   # 125 rad/s (seed 002) lags too much for this faster pendulum
  controllers:
    nmpc:
      dt: 0.024
      horizon: 21                          # 0.5 s, tracking the plan
      plan: {duration: 1.2, input_limit: 8.0}   # planned once at the start, inside 8 V (see above)
      substeps: 2
      weights: {theta: 1.0, alpha: 50.0, theta_dot: 0.1, alpha_dot: 0.05, V: 0.5}
      terminal: {type: lqr}
      solver: {type: ipopt, max_iter: 100}
      constraint_margin: 0.02
      balance: {type: none}
