# swingup_double_pendulum_cart_identify_then_swing.yaml with a different excitation (issue #18): an 8 V chirp from
# 1.2 to 3 Hz over 6 s (there: 3 V, 0.3 to 2 Hz over 4 s), so the cart moves hard while the hanging links, whose
# modes are at 0.66 and 0.85 Hz, are not driven through resonance; everything else is that config's.
# Why: with the 3 V chirp the EKF's estimate of the links' common mass scale (m1, m2, I1, I2 together) was 4.5-8 %
# off in the lost held-out draws 13 and 15 (seed 19), and a re-plan with only that scale set to the truth swung both
# up; an 8 V chirp from 0.3 Hz showed the scale (1.2 % off) but spun the second link a full turn in draw 13.
#
#   python scripts/bench_swingup.py --parts double --double swingup_double_pendulum_cart_identify_then_swing_hi_chirp.yaml
#
# MEASURED (2026-12-18, bench_swingup.py --parts double, the 2-core machine at load 2, two processes):
#   seed 18 (the table's grid): nominal, 16/16 one at a time and 18/20 draws (0 and 12 lost; draw 12's re-plan ended
#   with a continuity gap of 0.83); swing-up 4.98-5.17 s after the swing's start, peak current 8.00 A, |x| 0.39-0.45 m
#   in the successes, re-plan 12-62 s.
#   seed 20 (draws no config was chosen on): 20/20, swing-up 4.98-5.07 s after the swing's start, |x| 0.40-0.46 m,
#   RTI solves 14.8-15.6 ms median, 17 ms p95 at most, 23 ms at most (50 ms period), re-plan 18-53 s.
#   It was chosen after seeing seed 19's draws 13 and 15 (both swung up with it; its other 18 were not run).
#   Against the 4 s chirp's 17/20 (seed 18) and 18/20 (seed 19) and the 6 s 3 V chirp's 20/20 and 18/20: 38 of 40
#   draws, as the 6 s chirp; not shown better, so it is not the default.
#
name: swingup_double_pendulum_cart_identify_then_swing_hi_chirp
model: double_pendulum_cart
preset: seed001
runs:
  - {name: nmpc, file: nmpc.csv, inputs: {U: U}, outputs: {x: x_measured, theta1: theta1_measured, theta3: theta3_measured}}
swingup:
  duration: 17.0                      # 6 s excitation, up to 4 s back to rest, the 5 s plan, the 1 s hold, 1 s spare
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
      identify:                         # one run: excite, back to rest, re-plan for the estimates, swing (pendid.nmpc.dual)
        signal: chirp                   # 8 V, 1.2 -> 3 Hz over 6 s: above the hanging modes (0.66 and 0.85 Hz) ...
        excite: 6.0
        amplitude: 8.0
        f0: 1.2
        f1: 3.0
        excite_q: [50.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.0]   # ... added to a gentle LQR at the rest (the cart kept centred)
        # back to rest: an LQR at the hanging rest designed for the estimates at 4 s
        rest_q: [20.0, 20.0, 20.0, 1.0, 2.0, 2.0, 0.0]
        rest_r: 0.1
        rest_tolerance: 0.03            # m, rad, m/s, rad/s
        max_rest: 4.0                   # re-plan and swing at the latest 4 s after the excitation
        max_iter: 150                   # Gauss-Newton iterations of the re-plan from the shipped plan
      balance:                          # the catch: the plan's TVLQR at the plant's sample once both links are within 0.2 rad
        type: tvlqr
        switch_angle: 0.2
        release_angle: 0.6              # hand back to the RTI (which restarts cold) beyond 0.6 rad
