# swingup_double_pendulum_cart_margin_funnel.yaml (the TVLQR funnel catch; see its header) through the EKF of
# swingup_double_pendulum_cart_margin_catch_ekf.yaml instead of the true state: the whole loop issue #18 asks for.
#
# Measured (scripts/bench_swingup.py --parts double --double this file, 2026-12-18 at load 3): the nominal plant
# swings up in 4.99 s; 5/16 one at a time (m1 -10 %, I1 +10 %, l1cm -10 %, Kdm -10 %, Kdm +10 %) and 0/20 all at
# once: as many as the LQR catch through the EKF (its 5/16 has m1 +10 % instead of l1cm -10 %; 0/20), fewer than
# the funnel with the true state (7/16, 2/20).
name: swingup_double_pendulum_cart_margin_funnel_ekf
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
