# Swing-up of seed 001's double inverted pendulum on a cart with authority left by design (issue #18): the RTI
# tracking NMPC of configs/swingup_double_pendulum_cart.yaml (see its header for the plant, the tacho loop, the
# quasi-steady current, the true-state observer) tracking a longer plan inside a clearly lower current limit.
#
# Why: tracking the 7 A plan of swingup_double_pendulum_cart_robust.yaml the current is at the rig's 8 A 61 % of
# the time until the swing-up (README), and 4 s plans below 7 A were not reached.  With 2 A more than the plan
# (plant and tracker at 10 A) the 8 A plan was tracked on the m1 -10 % plant.  So this plan gets 1 s more
# (5 s: room for more pumping) and is made inside 6 A, 2 A below the 8 A the tracker keeps (constraint
# tightening as in tube MPC: Chisci, Rossiter and Zappa 2001; Mayne, Seron and Rakovic 2005).
#
# The plan, reproducible by the script (the reference CSV's header repeats it):
#   python scripts/plan_swingup.py configs/swingup_double_pendulum_cart_margin.yaml --delay 1 \
#       --continuation I_max=7.75,7.5,7.25,7,6.75,6.5,6.25 --keep-unconverged
# (the 4 s 8 A plan started 1 s late, the hanging state held before it, then the current limit lowered in
# 0.25 A steps, 60 Gauss-Newton iterations from the previous plan each; every step ends with continuity gaps
# of 1e-6 to 2e-4 but steps above the 1e-4 tolerance, hence --keep-unconverged; 6.9 min and 129 MB on the
# loaded 2-core machine; run again, the same command wrote the same plan to the last digit).  A further step to 5.75 A worked, 5.5 A did not (QP failure after 23 iterations).
#
# Measured (README, Swing-up results; scripts/bench_swingup.py --parts double, true state): the nominal plant swings
# up in 5.00 s (|x| 0.40 m); on the +-10 % grid 5/16 one at a time (today's 1/16, the 7 A plan's 2/16) and 1/20
# all at once (today's 1/20, the 7 A plan's 2/20): the target is not reached.  Tracking it the current is still at
# the rig's 8 A 47 % of the time until the swing-up (the 7 A plan's 61 %).  Through the EKF:
# swingup_double_pendulum_cart_margin_ekf.yaml.
name: swingup_double_pendulum_cart_margin
model: double_pendulum_cart
preset: seed001
runs:
  - {name: nmpc, file: nmpc.csv, inputs: {U: U}, outputs: {x: x_measured, theta1: theta1_measured, theta3: theta3_measured}}
swingup:
  duration: 7.0                       # the 5 s plan and the 1 s hold, with 1 s to spare
  dt: 0.002
  start: down
  target: upright
  angles: [theta1, theta2]
  tolerance: 0.1
  hold: 1.0
  input_limit: 10.0                   # command voltage of the tacho loop, +-10 V (seed 001 Figure 4.2)
  limit_time_spec: null
  state_bounds: {x: [-0.48, 0.48], i: [-8.0, 8.0]}   # the 1 m track less the cart's half width
  plant:
    preset: seed001
    integration: {method: cvodes}      # adaptive BDF: Radau collocation's Newton fails at the current clamp
    sensors:
      x: {resolution: 0.0001}
      theta1: {resolution: 0.001}
      theta3: {resolution: 0.001}
  controller_model: {fast_states: [i]}
  observer: {type: true_state}
  controllers:
    nmpc:
      dt: 0.05
      horizon: 10                       # 0.5 s
      substeps: 40                      # RK4 step 1.25 ms: the tacho loop's pole is at -2056 1/s
      weights: {x: 5.0, theta1: 50.0, theta2: 50.0, x_dot: 0.1, theta1_dot: 0.1, theta2_dot: 0.1, U: 0.1}
      terminal: {type: lqr}
      solver: {type: rti, qp_solver: qrqp, hessian: gauss-newton, max_iter: 1}
      constraint_margin: 0.02
      plan:                             # 5 s inside 6 A (see above)
        duration: 5.0
        input_limit: 8.0
        constraint_margin: 0.08         # |x| <= 0.40 m in the plan
        solver: gauss-newton
        tol: 1.0e-4
        max_iter: 60
        parameters: {I_max: 6.0}        # the plan's current limit; the tracking NMPC keeps the rig's 8 A
        guess: swingup_double_pendulum_cart_reference.csv          # the 4 s plan inside 8 A (IPOPT), --delay 1
        reference: swingup_double_pendulum_cart_margin_reference.csv
      balance: {type: none}
