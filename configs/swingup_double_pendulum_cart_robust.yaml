# Robust swing-up of seed 001's double inverted pendulum on a cart (issue #18): the RTI tracking NMPC of
# configs/swingup_double_pendulum_cart.yaml (see its header for the plant, the tacho loop, the
# quasi-steady current, the true-state observer), tracking a plan that leaves it current to correct with.
#
# Why this method: the 8 A plan of swingup_double_pendulum_cart.yaml is mostly current-saturated, so on a
# plant 10 % off in one mass or inertia the tracking NMPC has no authority left to pull the plant back
# onto it (measured: 1 of 16 one-at-a-time cases).  Given 2 A more (the plant's and the NMPC's limit
# at 10 A, the same 8 A plan) it tracked the m1 -10 % plant to upright.  So the plan is made inside a
# tightened current limit (constraint tightening, the idea of tube MPC: Chisci, Rossiter and Zappa 2001;
# Mayne, Seron and Rakovic 2005: the nominal plan keeps a margin on the constraint that binds, the
# feedback uses the margin), while the tracking NMPC keeps the rig's 8 A.  The voltage margin of the
# first plan (8 of 10 V) gave no such room: with the current saturated the voltage does not act.
# Tried and dropped (on the m1 -10 % plant alone, true state, 2026-12-18): re-planning the whole 4 s online from
# the current state (80-interval Gauss-Newton, warm-started, every 0.25 s): one full step per re-plan
# went non-finite by 1.75 s; 2-5 damped steps never closed the continuity gaps (every re-plan fell back
# to the old plan) and took 1-1.5 s per step on this loaded machine, far over the 50 ms period.  A
# time-varying LQR along the 8 A plan (50 ms gains from the same RK4 Jacobians, the NMPC's weights) did
# not swing up even the nominal plant.
#
# The plan: the 8 A plan's current limit lowered step by step (7.75, 7.5, 7.25, 7 A), Gauss-Newton SQP from
# the previous plan each time (plan.solver gauss-newton; about 3 minutes and 130 MB in all), as
# scripts/plan_swingup.py this config --continuation I_max=7.75,7.5,7.25 does.  The shipped reference came
# from that planner driven by a session script; the script's own run departs from it at 7.25 A and its
# plan fails the nominal plant (the reference CSV's header says which is which).
#
# Measured (README, Swing-up results): the target is not reached.  On the +-10 % grid this controller
# succeeds 2/16 one at a time and 2/20 all at once, today's 1/16 and 1/20.
name: swingup_double_pendulum_cart_robust
model: double_pendulum_cart
preset: seed001
runs:
  - {name: nmpc, file: nmpc.csv, inputs: {U: U}, outputs: {x: x_measured, theta1: theta1_measured, theta3: theta3_measured}}
swingup:
  duration: 6.0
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
  observer: {type: true_state}         # as swingup_double_pendulum_cart.yaml; with the EKF see README (observer.ekf)
  controllers:
    nmpc:
      dt: 0.05
      horizon: 10                       # 0.5 s
      substeps: 40                      # RK4 step 1.25 ms: the tacho loop's pole is at -2056 1/s
      weights: {x: 5.0, theta1: 50.0, theta2: 50.0, x_dot: 0.1, theta1_dot: 0.1, theta2_dot: 0.1, U: 0.1}
      terminal: {type: lqr}
      solver: {type: rti, qp_solver: qrqp, hessian: gauss-newton, max_iter: 1}
      constraint_margin: 0.02
      plan:                             # the swing-up to track, inside 7 A (see above)
        duration: 4.0
        input_limit: 8.0
        constraint_margin: 0.08
        solver: gauss-newton
        tol: 1.0e-4
        max_iter: 60
        parameters: {I_max: 7.0}        # the plan's current limit; the tracking NMPC keeps the rig's 8 A
        guess: swingup_double_pendulum_cart_reference.csv          # the 8 A plan (IPOPT)
        reference: swingup_double_pendulum_cart_robust_reference.csv   # scripts/plan_swingup.py this config --continuation ...
      balance: {type: none}
