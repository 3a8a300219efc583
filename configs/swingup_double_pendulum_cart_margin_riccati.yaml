# The swing-up of swingup_double_pendulum_cart_margin.yaml (the 5 s plan inside 6 A, RTI tracking with the rig's 8 A,
# horizon 10; see its header) with a time-varying terminal cost (issue #18): at step j the RTI's terminal weight
# is P_{j+10}, the cost-to-go of the plan's time-varying LQR (pendid.nmpc.tvlqr: the backward Riccati recursion
# with the controller model's step Jacobians at the plan's nodes and the tracker's stage weights, from the
# upright LQR's P at the plan's end), instead of the upright LQR's P at every step.
#
# Why: a horizon of 20 (1 s) rescued m1 +10 % on the margin config but took twice the period; the cost-to-go
# of the rest of the plan is the long horizon's effect at the short horizon's cost (MPC with an LQR terminal
# cost, Rawlings, Mayne and Diehl 2017; along a trajectory the TVLQR's cost-to-go, Tedrake 2010).
#
# Measured (scripts/bench_swingup.py --parts double --double this file, true state, 2026-12-18 at load 2-3): the
# nominal plant swings up in 4.99 s; 5/16 one at a time (m1 -10 %, I1 -10 %, I1 +10 %, Kdm -10 %, Kdm +10 %: the
# margin config's 5/16 with I1 -10 % gained and Kref +10 % lost) and 0/20 all at once (the margin config's 1/20):
# no better.  m1 +10 %, which a horizon of 20 rescued, still fails: the cost-to-go comes from the linearisation,
# which sees the 8 A limiter only at the plan's nodes (a node at the clamp has no input authority, one off it all
# of the tacho loop's 120 A per volt), not the clamp the horizon of 20 simulated.
name: swingup_double_pendulum_cart_margin_riccati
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
      terminal: {type: riccati}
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
