# Identify, then swing up, in ONE run (issue #18): swingup_double_pendulum_cart_adaptive.yaml's loop (the 6 A plan
# tracked by the adaptive RTI through the EKF estimating m1, m2, I1, I2, l1cm, l2cm, Kdm, Kref, the TVLQR funnel)
# with controllers.nmpc.identify (pendid.nmpc.dual), as a lab would do it:
#   0-4 s   excite: a 3 V chirp of the voltage command, 0.3 -> 2 Hz (the hanging modes are at 0.66 and 0.85 Hz), added
#           to a gentle LQR at the hanging rest that keeps the cart centred; the EKF estimates;
#   4-8 s   back to rest: an LQR at the hanging rest designed for the estimates at 4 s (the links are within
#           0.03 rad/s of rest by about 7-8 s; the re-plan starts at max_rest, 8 s, in every run measured);
#   8 s     re-plan for the EKF's estimates at that instant: Gauss-Newton from the shipped plan (up to 150
#           iterations; the rig hangs at rest while it runs: the loop waits, its wall time is reported);
#   8-15 s  the adaptive RTI with the funnel tracks the new plan on a clock that starts at the swing.
# swingup.json's metrics.identify_then_swing: the phases, the estimates at 4 s and at the re-plan (factors), the
# re-plan's iterations, gap and time, and the swing-up time from the swing's start.
#
#   pendid swingup configs/swingup_double_pendulum_cart_identify_then_swing.yaml --out results/swingup_double_identify
#   python scripts/bench_swingup.py --parts double --double swingup_double_pendulum_cart_identify_then_swing.yaml
#
# MEASURED (2026-12-18, bench_swingup.py --parts double --double <this file>, the 2-core machine at load 2-3):
#   16/16 one at a time (+-10 % on m1, m2, I1, I2, l1cm, l2cm, Kdm, Kref) and 17/20 random draws (0, 3 and 11 lost: the
#   cart runs off the track during the swing), against the adaptive config's 14/16 and 11/20; swing-up 4.98-5.07 s after
#   the swing's start, peak current 8.00 A, |x| 0.37-0.46 m in the successes; RTI solves 15.6-24.3 ms median, 48 ms at
#   most (50 ms period); the re-plan 20-93 s (48-150 iterations, gaps 4e-11 to 7e-6); the estimates at the re-plan
#   within 1.1-10.1 % of the truth (worst parameter per case), Kref within 0.1 %; the links never within 0.03 rad/s of
#   rest by 8 s (every re-plan at max_rest).
#   On 20 held-out draws (bench_swingup.py --draw-seed 19): 18/20 (draws 1, 2 lost). A 6 s chirp (excite: 6.0,
#   duration: 17.0) swings up 16/16 and 20/20 on the grid above, but it was chosen after seeing draws 0, 3, 11 lost,
#   and on the held-out draws it also swings up 18/20 (draws 13, 15 lost): it is not shown better, so 4 s stays.
#
name: swingup_double_pendulum_cart_identify_then_swing
model: double_pendulum_cart
preset: seed001
runs:
  - {name: nmpc, file: nmpc.csv, inputs: {U: U}, outputs: {x: x_measured, theta1: theta1_measured, theta3: theta3_measured}}
swingup:
  duration: 15.0                      # 4 s excitation, up to 4 s back to rest, the 5 s plan, the 1 s hold, 1 s spare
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
        signal: chirp                   # 3 V, 0.3 -> 2 Hz over 4 s (the hanging modes: 0.66 and 0.85 Hz) ...
        excite: 4.0
        amplitude: 3.0
        f0: 0.3
        f1: 2.0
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
