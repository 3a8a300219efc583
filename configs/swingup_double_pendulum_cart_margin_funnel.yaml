# The swing-up of swingup_double_pendulum_cart_margin.yaml (the 5 s plan inside 6 A, RTI tracking with the rig's 8 A;
# see its header) with a time-varying LQR funnel as the catch (issue #18): once both links are within 0.2 rad the
# plan's TVLQR takes over on the run's clock, u = U_k - K_k (x - X_k) at every 2 ms plant sample, and past the
# plan's end it is the upright LQR of the same recursion (pendid.nmpc.tvlqr: the plan refined to 2 ms under the
# plan's own model, the backward Riccati recursion with the controller model's step Jacobians and the
# tracker's stage weights from the upright LQR's P).
#
# Why: swingup_double_pendulum_cart_margin_catch.yaml's LQR at upright holds what it catches near upright only;
# the funnel follows the rest of the plan into it.  At the plant's sample, not the RTI's 50 ms: the tacho loop
# demands about 120 A per volt of velocity-command error, so the 8 A limiter clamps within 0.07 V of the
# command, and a gain held for 50 ms (the same recursion at the NMPC's nodes) does not even hold the
# controller model from 1 mrad off upright (with the limiter removed it stays within 0.22 rad for 5 s; at 2 ms the
# upright LQR of the same weights holds 0.1 rad).
#
# Measured (scripts/bench_swingup.py --parts double --double this file, true state, 2026-12-18 at load 2-3): the
# nominal plant swings up in 4.99 s; 7/16 one at a time (m1 -10 %, m1 +10 %, I1 +10 %, l1cm +10 %, Kdm -10 %,
# Kdm +10 %, Kref +10 %: the LQR catch's six and Kref +10 %) and 2/20 all at once (draws 4 and 14; the LQR
# catch's 1/20).  Tried on the one-at-a-time grid: switching at 0.25 rad kept the same 7/16, at 0.15 and 0.3 rad
# 6/16, at 0.4 rad nothing (0/16, the nominal plant too); the LQR catch's weights in the recursion (balance.lqr_q
# [50, 100, 100, 1, 1, 1, 0], lqr_r 0.1) 6/16; the riccati terminal cost with it 6/16 and 1/20; the same funnel
# on a plan inside 5.75 A (60 Gauss-Newton iterations from this 6 A plan, 45 s, 129 MB, gaps 5e-9) 5/16 and
# 1/20; with the RTI's horizon 20 (1 s) 5/16 and 0/20 (m1 +10 % lost, though horizon 20 without a catch
# swings it up; solve median 30-34 ms at load 2-3, under the period there).  Through the EKF: _funnel_ekf.yaml.
name: swingup_double_pendulum_cart_margin_funnel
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
      balance:                          # the catch: the plan's TVLQR at the plant's sample once both links are within 0.2 rad
        type: tvlqr
        switch_angle: 0.2
        release_angle: 0.6              # hand back to the RTI (which restarts cold) beyond 0.6 rad
