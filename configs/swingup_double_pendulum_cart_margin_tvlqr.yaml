# The pure TVLQR check of issue #18 (no MPC): the 5 s plan inside 6 A of swingup_double_pendulum_cart_margin.yaml
# tracked by the plan's time-varying LQR alone (plan.tracker: tvlqr; pendid.nmpc.tvlqr), u = U_k - K_k (x - X_k)
# at every 2 ms plant sample, the upright LQR past the plan.  It does NOT swing up the nominal plant (measured
# 2026-12-18): it follows the plan within 0.12 rad until 2 s and loses it between 2.25 and 2.5 s, the current at
# the 8 A limit 64 % of the time until 5 s.  The tacho loop demands about 120 A per volt of velocity-command error,
# so any linear feedback on the command saturates the limiter almost always.  Saturation, not the recursion
# (tests/nmpc/test_tvlqr.py checks the recursion against the dense solution, and that the limiter defeats an
# upright LQR held for 50 ms): in a scratch run with the limiter removed (I_max 1000 A in plant and controller)
# and the inputs re-solved every 2 ms so that the 1000 A model follows the 6 A plan, this TVLQR followed the
# plan within 1 mrad and swung both links up at 4.98 s (|x| 0.40 m; no success by the grid's rule, which
# bounds the current at 8 A).  Held for 50 ms instead (the recursion at the NMPC's nodes) it
# followed the plan within 0.3 rad on the controller model to the plan's end and then fell: the upright LQR
# held for 50 ms does not hold the model from 1 mrad.
name: swingup_double_pendulum_cart_margin_tvlqr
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
        tracker: tvlqr
      balance: {type: none}
