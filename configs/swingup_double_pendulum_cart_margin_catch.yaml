# The swing-up of swingup_double_pendulum_cart_margin.yaml (5 s plan inside 6 A, RTI tracking with the rig's 8 A;
# see its header) with an LQR catch at upright (issue #18: a wider basin for the final balance).
#
# Why: on the +-10 % grid several of the margin config's failures reach both links within 0.3 rad of upright
# near the plan's end (l1cm +10 %, l2cm +10 %, draws 3 and 14) and then fall: the tracking RTI does not
# hold them.  An LQR on the controller model at upright (the catch of
# pendid.nmpc.policies, designed on the quasi-steady model, seed 002 §5.2.1's switching) takes over inside
# 0.2 rad.  Weights tried on six cases (nominal, l1cm +10 %, l2cm +10 %, draws 0, 3, 14): x 5, angles 50,
# rates 0.1 with a 0.3 rad switch kept 2 of 6 (nominal, l2cm +10 %); these (x 50 so the cart stays on the
# track, angles 100, rates 1, 0.2 rad) kept 2 of 6 too (nominal, l1cm +10 %).  No region of attraction was
# estimated: the switching angle is a guess checked on the grid.
#
# Measured (README; scripts/bench_swingup.py --parts double --double this file, true state): 6/16 one at a time
# (the margin config's 5/16: m1 +10 % and l1cm +10 % gained, Kref +10 % lost) and 1/20 all at once (the same).
name: swingup_double_pendulum_cart_margin_catch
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
      balance:                          # the catch: an LQR at upright once both links are within 0.2 rad
        type: lqr
        lqr_q: [50.0, 100.0, 100.0, 1.0, 1.0, 1.0, 0.0]   # x, theta1, theta2, their rates, i (fast: no gain)
        lqr_r: 0.1
        switch_angle: 0.2
        release_angle: 0.6              # hand back to the RTI (which restarts cold) beyond 0.6 rad
