# NMPC swing-up of seed 001's double inverted pendulum on a cart: both arms from hanging to upright,
# within the amplifier's +-8 A current limit (seed 001 §3.7.2; in the model) and the 1 m track
# (seed 001 Table 6.1: x spans 1 m).
#
# Controller model: seed 001 Appendix B (preset seed001) with the motor current taken as quasi-steady
# (its time constant La/Ra is 0.13 ms; the NMPC plans over the six mechanical states).  True plant:
# the full stiff model (CVODES) with the seed's Coulomb friction, sampled at 2 ms.  Seed 001's
# potentiometers cover only 2.69 rad of theta1 (Table 6.1): the real rig could not even measure a
# swing-up; here the sensors are ideal apart from a 1 mrad / 0.1 mm resolution.
#
# Real time: the NMPC is a real-time iteration (solver rti: one Gauss-Newton SQP step per 50 ms
# interval, one Jacobian and one sparse QP, warm-started from the shifted previous iterate) tracking
# a swing-up planned offline (plan.reference).  The tacho loop stays in the controller model: its
# pole (-2056 1/s inside the current limit) keeps RK4 at 40 substeps of 1.25 ms (37 is the fewest
# that are stable), but Gauss-Newton needs no second derivatives of them (exact ones cost 2.5 ms
# per interval, the Jacobian 1 ms), and the RTI does not iterate to convergence: IPOPT with exact
# Hessians took 227-292 ms per step in the median and up to 3.6-4.6 s.  Reducing the tacho loop
# instead did not work: the cart velocity locks onto the commanded speed after accelerating at the
# 8 A limit (the current is saturated 54 % of the time along the earlier plan), a nearly
# non-smooth switch that a linearly implicit step (ROS2, 5-10 substeps) or a slowed loop (Ra x 5-20,
# RK4-8) reproduces only with 0.07-0.4 rad/s errors per interval, against 1.3e-3 for RK4-40.
#
# The plan (4 s, 80 intervals) is planned offline (it took 27 minutes): scripts/plan_swingup.py
# solves this section's planner (IPOPT, exact Hessian, converged after 2908 iterations from the
# earlier L-BFGS plan in plan.guess; 12 GB of memory) and writes plan.reference.  It is kept inside
# 8 V and 0.08 m of the track ends, so the tracking NMPC has room to correct.  Honest limits: the
# closed loop swings up from the hanging state and from +-0.03 rad off it, but not with a plant
# differing from the model by 5 % in m2 or 20 % in Kdm (the tracking NMPC has only 0.5 s to
# correct a chaotic, mostly current-saturated swing-up; IPOPT to convergence failed with m2 +10 %).
# On the +-10 % grid of scripts/bench_swingup.py --parts double it succeeds 1 of 16 one-parameter cases
# and 1 of 20 draws (README; swingup_double_pendulum_cart_robust.yaml: 2 and 2; _margin.yaml, a 5 s plan inside 6 A: 5 and 1).
name: swingup_double_pendulum_cart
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
      plan:                             # the swing-up to track, planned offline (see above)
        duration: 4.0
        input_limit: 8.0                # V: 2 V in hand for the tracking NMPC
        constraint_margin: 0.08         # |x| <= 0.40 m in the plan
        hessian: exact
        max_iter: 3000
        guess: swingup_double_pendulum_cart_plan.csv      # an earlier plan (3000 L-BFGS iterations from a sine)
        reference: swingup_double_pendulum_cart_reference.csv   # scripts/plan_swingup.py this config
      balance: {type: none}
