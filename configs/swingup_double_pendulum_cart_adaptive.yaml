# Certainty-equivalence adaptive NMPC for seed 001's double swing-up on a rig that is not the model (issue #18):
# swingup_double_pendulum_cart_margin_funnel_ekf.yaml (the 5 s plan inside 6 A tracked by the RTI with the rig's
# 8 A, the TVLQR funnel catch, the EKF at every 2 ms sample) whose EKF also estimates m1, m2, I1, I2, l1cm, l2cm, Kdm
# and Kref as constants (observer.ekf.augment_parameters, prior std 10 % of the preset's value), and whose RTI
# predicts, at every 50 ms step, with the filter's latest estimates held over the horizon (controllers.nmpc.adapt).
# The plan and the funnel keep the preset's values; swingup.json ends with the estimates
# (metrics.parameter_estimates).
#
#   python scripts/bench_swingup.py --parts double --double swingup_double_pendulum_cart_adaptive.yaml [--replan-after 2]
#   pendid swingup configs/swingup_double_pendulum_cart_adaptive.yaml --out results/swingup_double_adaptive
#
# Why: the EKF's joint state and parameter estimate used as if it were true (certainty equivalence, the simplest
# adaptive MPC; offset-free MPC, Pannocchia and Rawlings 2003, would estimate disturbances instead). The oracle
# (bench_swingup.py --oracle: the controller and its EKF given each case's true factors, the same nominal plan)
# swings up 13/16 one at a time and 13/20 all at once with the true state, 13/16 and 12/20 through the EKF, against
# the funnel's 7/16 and 2/20 (5/16 and 0/20 through the EKF): the plan is trackable for most of these plants, the
# tracker's model is what was missing. The estimates settle within 1-2 s of the run (draw 12 at 5 s: m2 1.5 %
# low, l2cm 1.7 % high, I2 0.6 % low; m2 and l2cm trade against each other, their product, which the upper link's
# swing sees, within 0.2 %).
#
# Measured (the first command, 2026-12-18, load 2, through the EKF): the nominal plant swings up in 4.99 s; 14/16
# one at a time (all but I2 +10 % and l2cm -10 %; m2 -10 % succeeds, which the oracle does not) and 11/20 all at
# once (draws 2, 4, 5, 7, 8, 10, 14, 15, 17, 18, 19; lost: 0, 1, 3, 6, 9, 11, 12, 13, 16, of which the oracle
# through the EKF swings up 13 only): swing-up 4.98-5.07 s, peak current 8.00 A, |x| 0.39-0.42 m in the successes
# (failures up to 7.4 m; all in the swing but l2cm -10 % and draws 0 and 3, which reach 0.3 rad and fall); RTI solve
# median 16-21 ms per run, p95 at most 23.4 ms, max 25.3 ms against the 50 ms period. The filter's step with 15
# states takes 1.97 ms median per 2 ms sample (update and predict; 1.02 ms with 7 states), 1.11 ms with
# observer.ekf.jit: true (7 s to compile; the grid ran without it).
#
# What is left is the plan's: re-planned for the model the EKF had estimated 2 s into the failed run (the cart still
# within 0.43 m; the estimates as controller_model.scale, up to 150 Gauss-Newton iterations from the shipped plan,
# 13-62 s; 177 MB in plan_swingup.py) and run again, adaptively, on the same plant (--replan-after 2), both one-at-
# a-time failures and 7 of the 9 lost draws swing up (4.98-5.16 s, |x| 0.36-0.44 m, 8.00 A; draw 12's re-plan
# stopped with gaps of 0.82 after 34 iterations and was tracked anyway; draw 1's stopped at 0.52 after 100 and draw
# 0's converged, both lost): 16/16 and 18/20 in two runs.
name: swingup_double_pendulum_cart_adaptive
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
  observer:                           # the EKF of swingup_double_pendulum_cart_margin_catch_ekf.yaml, every 2 ms plant sample
    type: ekf
    ekf:
      method: rk4                       # RK4 x 8 (0.25 ms): inside the current's 7700 1/s pole; Radau fails at the clamp
      substeps: 8
      input_std: {U: 0.1}               # V per sample
      process_variance: {x_dot: 1.0e-6, theta1_dot: 1.0e-5, theta2_dot: 1.0e-5}   # per 2 ms sample
      augment_parameters:               # constants the filter learns, prior std 10 % of the preset's value
        m1: {std: 0.0584}
        m2: {std: 0.021}
        I1: {std: 2.678e-3}
        I2: {std: 5.217e-4}
        l1cm: {std: 0.0355}
        l2cm: {std: 0.012}
        Kdm: {std: 6.06e-3}
        Kref: {std: 0.1}
  controllers:
    nmpc:
      dt: 0.05
      horizon: 10                       # 0.5 s
      substeps: 40                      # RK4 step 1.25 ms: the tacho loop's pole is at -2056 1/s
      weights: {x: 5.0, theta1: 50.0, theta2: 50.0, x_dot: 0.1, theta1_dot: 0.1, theta2_dot: 0.1, U: 0.1}
      terminal: {type: lqr}
      solver: {type: rti, qp_solver: qrqp, hessian: gauss-newton, max_iter: 1}
      constraint_margin: 0.02
      adapt: true                       # every RTI step predicts with the EKF's latest estimates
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
