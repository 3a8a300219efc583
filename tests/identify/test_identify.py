"""Simulation-error identification (pendid.identify): known truth first.

Every run here is simulated with known parameters, with Gaussian noise and
encoder quantisation (2 pi / 4096 rad, seed 002 §1.4.2) added; the tests
check that the truth comes back inside the reported 95 % intervals, and that
bounds, fixed and tied parameters, several runs, diverging trial steps,
multiple shooting and closed loop each do what they must (each test fails if
the feature is ignored).

Numbers asserted here are computed, not published: true parameter values
are chosen, start values are the truth times a factor, tolerances say where
they come from.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import pendid
from pendid.config import (
    ControllerConfig,
    ExperimentConfig,
    IdentifyConfig,
    ParameterConfig,
    RunConfig,
    SimulationConfig,
)
from pendid.controllers import StateFeedback
from pendid.data import Run
from pendid.errors import ConfigError
from pendid.identify import Identifier, identify, simulate_runs
from pendid.linear import linearize, lqr
from pendid.models.base import ModelBuilder
from pendid.simulate import simulate, simulate_closed_loop

ENCODER = 2 * math.pi / 4096  # rad per count (seed 002 §1.4.2)


# ----------------------------------------------------------------------------- models
def pendulum_model(upright: bool = False):
    """A damped pendulum; ``upright`` measures the angle from the unstable upright position."""
    sign = 1.0 if upright else -1.0
    b = ModelBuilder("upright" if upright else "pendulum", "damped pendulum driven by a torque")
    q = b.state("q", "rad", "angle")
    w = b.state("w", "rad/s", "angular velocity")
    tau = b.input("tau", "N m", "torque")
    J = b.parameter("J", 0.01, 1e-4, 1.0, "kg m^2", "test", "inertia about the pivot")
    c = b.parameter("c", 0.002, 1e-6, 0.1, "N m s/rad", "test", "viscous damping")
    mgl = b.parameter("mgl", 0.2, 0.01, 2.0, "N m", "test", "gravity torque amplitude")
    t_ext = b.joint("pivot", position="q", velocity="w", unit="N m")
    b.ode(q=w, w=(tau + t_ext - c * w + sign * mgl * ca.sin(q)) / J)
    b.output("q", q, "rad", "encoder angle")
    b.equilibrium("rest", [0.0, 0.0], [0.0])
    return b.build()


def two_input_model():
    """A rotor driven by two motors: each run drives one, so each gain needs its own run.

    From the angle alone only ``c/J``, ``k1/J`` and ``k2/J`` are seen: ``J`` must be known.
    """
    b = ModelBuilder("two_motors", "rotor driven by two motors")
    q = b.state("q", "rad")
    w = b.state("w", "rad/s")
    u1 = b.input("u1", "V")
    u2 = b.input("u2", "V")
    J = b.parameter("J", 0.01, 1e-4, 1.0, "kg m^2", "test")
    c = b.parameter("c", 0.02, 1e-5, 1.0, "N m s/rad", "test")
    k1 = b.parameter("k1", 0.05, 1e-3, 1.0, "N m/V", "test")
    k2 = b.parameter("k2", 0.05, 1e-3, 1.0, "N m/V", "test")
    b.ode(q=w, w=(k1 * u1 + k2 * u2 - c * w) / J)
    b.output("q", q, "rad")
    return b.build()


def decay_model():
    """``w' = -a w + k V``: a negative ``a`` makes a long simulation overflow."""
    b = ModelBuilder("decay", "first-order lag")
    w = b.state("w", "rad/s")
    V = b.input("V", "V")
    a = b.parameter("a", 1.0, -50.0, 50.0, "1/s", "test", "decay rate")
    k = b.parameter("k", 1.0, 0.01, 10.0, "rad/(s V)", "test", "gain")
    b.ode(w=-a * w + k * V)
    b.output("w", w, "rad/s")
    return b.build()


PENDULUM = pendulum_model()
UPRIGHT = pendulum_model(upright=True)
TRUE = {"J": 0.012, "c": 0.003, "mgl": 0.25}


def truth(model, values):
    return model.parameter_vector(None, values)


def make_run(model, p, x0, u, dt, *, name="r", role="train", noise=0.005, quantize=True, seed=0,
             x0_data=None, reference=None, feedforward=None, y=None):
    """A Run from a simulation (or given outputs) with noise and encoder quantisation."""
    u = np.asarray(u, dtype=float).reshape(len(u), -1)
    if y is None:
        y = simulate(model, p, x0, u, dt).y
    rng = np.random.default_rng(seed)
    y = y + noise * rng.standard_normal(y.shape)
    if quantize:
        y = np.round(y / ENCODER) * ENCODER
    n = u.shape[0]
    return Run(
        name=name, role=role, file=Path(f"{name}.csv"), sha256="0" * 64, dt=dt, t=np.arange(n) * dt,
        u=u, y=y, measured=tuple(model.output_names),
        x0=np.asarray(x0 if x0_data is None else x0_data, dtype=float),
        reference=reference, feedforward=feedforward,
    )


def steps(n, hold, amplitude, seed, columns=1):
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-amplitude, amplitude, (n // hold + 1, columns)), hold, axis=0)[:n]


def start(model, factors, **extra):
    """ParameterConfig mapping: free parameters started at truth * factor."""
    p = truth(model, TRUE) if model.name in ("pendulum", "upright") else model.parameter_vector()
    out = {k: ParameterConfig(value=float(p[model.parameter_index(k)] * f), free=True) for k, f in factors.items()}
    out.update(extra)
    return out


def inside(result, model, p_true, names):
    """Whether each true value lies inside its (finite) reported 95 % interval."""
    out = {}
    for n in names:
        lo, hi = result.ci95[model.parameter_index(n)]
        out[n] = bool(np.isfinite(lo) and np.isfinite(hi) and lo <= p_true[model.parameter_index(n)] <= hi)
    return out


@pytest.fixture(scope="module")
def pendulum_run():
    # 10 s of +-0.05 N m torque steps: small swings (the pendulum never goes over the top)
    return make_run(PENDULUM, truth(PENDULUM, TRUE), [0.3, 0.0], steps(1000, 100, 0.05, 1), 0.01)


# ---------------------------------------------------------------------- recovery
def test_pendulum_parameters_come_back_inside_their_intervals(pendulum_run):
    res = Identifier(PENDULUM, parameters=start(PENDULUM, {"J": 0.8, "c": 1.5, "mgl": 1.2}), jit=False).fit(
        [pendulum_run]).result_
    assert res.status == "converged"
    assert all(inside(res, PENDULUM, truth(PENDULUM, TRUE), ["J", "c", "mgl"]).values())
    # auto weights are 1 / noise variance, so the weighted residual variance is about 1
    # (noise 0.005 rad plus quantisation 2pi/4096 / sqrt(12) rad, both in the weight)
    assert 0.8 < res.residual_variance < 1.2
    assert res.fit["train"]["r"]["q"] > 95.0
    assert res.cost < res.initial_cost


RIGS = {
    # rig: free parameters (start factor), input amplitude, dt (s), samples, hold (samples)
    "furuta": ({"lp": 1.1, "Jarm": 0.85, "Br": 1.2}, 2.0, 0.002, 1500, 100),
    "cart_pendulum": ({"L": 1.1, "zeta": 0.8}, 0.2, 0.01, 800, 40),
    "cartpole": ({"L": 1.1, "J_fric": 0.8, "M_fric": 1.1}, 0.3, 0.02, 250, 10),
    "simple_pendulum": ({"J": 1.1, "m_cx": 0.9, "Fv": 1.2}, 0.5, 0.005, 1000, 50),
}


@pytest.mark.parametrize("rig", sorted(RIGS))
def test_every_rig_recovers_its_parameters(rig):
    # One noise draw (seed 1) per rig: with a correct estimator each parameter misses its
    # 95 % interval with probability 5 %; the coverage test below checks that rate.
    free, amplitude, dt, n, hold = RIGS[rig]
    model = pendid.get_model(rig)
    p = model.parameter_vector()
    x0 = np.array(model.equilibrium("down").x)
    x0[1] += 0.05
    run = make_run(model, p, x0, steps(n, hold, amplitude, 1, model.nu), dt, noise=1e-3, seed=1)
    res = Identifier(model, parameters=start(model, free), jit=False).fit([run]).result_
    assert res.status == "converged"
    assert inside(res, model, p, list(free)) == {k: True for k in free}
    for k in free:  # the interval is informative: narrower than 10 % of the value
        i = model.parameter_index(k)
        assert res.ci95[i, 1] - res.ci95[i, 0] < 0.1 * p[i]


def test_intervals_cover_the_truth_about_95_percent():
    # 40 noise draws x 3 parameters of the pendulum, 3 s runs; a correct 95 % interval covers
    # the truth in 95 % of them (binomial sd 2 % for 120 checks, so [85 %, 100 %] is 5 sd wide
    # below and the test does not flake; intervals half as wide as they should be cover 68 %).
    p = truth(PENDULUM, TRUE)
    u = steps(300, 50, 0.05, 7)
    clean = simulate(PENDULUM, p, [0.3, 0.0], u, 0.01).y
    hits = []
    for seed in range(40):
        run = make_run(PENDULUM, p, [0.3, 0.0], u, 0.01, noise=0.01, seed=100 + seed, y=clean)
        res = Identifier(PENDULUM, parameters=start(PENDULUM, {"J": 0.9, "c": 1.3, "mgl": 1.1}), jit=False).fit(
            [run]).result_
        assert res.status == "converged"
        hits.extend(inside(res, PENDULUM, p, ["J", "c", "mgl"]).values())
    coverage = np.mean(hits)
    assert 0.85 <= coverage <= 1.0, coverage


# ------------------------------------------------------------------- parameters
def test_bounds_are_respected_and_flagged(pendulum_run):
    # the true J = 0.012 lies above the upper bound 0.011: the estimate stops at the bound
    params = start(PENDULUM, {"c": 1.5, "mgl": 1.2})
    params["J"] = ParameterConfig(value=0.009, upper=0.011, free=True)
    res = Identifier(PENDULUM, parameters=params, jit=False).fit([pendulum_run]).result_
    i = PENDULUM.parameter_index("J")
    assert res.values[i] <= 0.011
    assert res.values[i] == pytest.approx(0.011, rel=1e-9)
    assert res.at_bound[i]
    assert res.to_dict()["parameters"]["J"]["at_bound"] is True
    assert any("J is at its upper bound" in w for w in res.warnings)


def test_gauss_newton_reaches_the_constrained_optimum_of_ipopt(pendulum_run):
    # with J held at its bound, the others must reach the bounded least-squares optimum,
    # which IPOPT (interior point, exact bound handling) also finds
    params = start(PENDULUM, {"c": 1.5, "mgl": 1.2})
    params["J"] = ParameterConfig(value=0.009, upper=0.011, free=True)
    gn = Identifier(PENDULUM, parameters=params, jit=False).fit([pendulum_run]).result_
    ip = Identifier(PENDULUM, parameters=params, options=IdentifyConfig(solver="ipopt"), jit=False).fit(
        [pendulum_run]).result_
    assert ip.status == "converged"
    assert gn.at_bound[PENDULUM.parameter_index("J")]
    # the same point within 1e-3 standard deviations (IPOPT stays a hair inside the bound)
    assert np.all(np.abs(gn.values - ip.values)[gn.free] < 1e-3 * gn.std[gn.free])
    assert gn.cost == pytest.approx(ip.cost, rel=1e-8)


def test_fixed_parameters_stay_fixed(pendulum_run):
    # c is fixed at twice its true value: it must stay there while J and mgl move
    params = start(PENDULUM, {"J": 0.8, "mgl": 1.2})
    params["c"] = ParameterConfig(value=0.006, free=False)
    res = Identifier(PENDULUM, parameters=params, jit=False).fit([pendulum_run]).result_
    i = PENDULUM.parameter_index("c")
    assert res.values[i] == 0.006
    assert not res.free[i]
    assert np.isnan(res.std[i])
    assert res.to_dict()["parameters"]["c"]["free"] is False
    assert res.value("J") != pytest.approx(0.8 * TRUE["J"], rel=1e-3)


def test_tied_parameters_share_one_value():
    # two motor gains tied together; both motors get the same command, so only k1 + k2 is seen
    # and the tie (k2 = k1) is what makes them identifiable
    model = two_input_model()
    p = model.parameter_vector(None, {"J": 0.012, "c": 0.03, "k1": 0.08, "k2": 0.08})
    u = np.repeat(steps(800, 80, 1.0, 3), 2, axis=1)
    run = make_run(model, p, [0.0, 0.0], u, 0.01, noise=0.002)
    params = {"J": ParameterConfig(value=0.012), "c": ParameterConfig(value=0.02, free=True),
              "k1": ParameterConfig(value=0.05, free=True), "k2": ParameterConfig(tie="k1")}
    res = Identifier(model, parameters=params, jit=False).fit([run]).result_
    assert res.value("k2") == res.value("k1")
    assert res.free_names == ["c", "k1"]
    assert res.to_dict()["parameters"]["k2"]["tied_to"] == "k1"
    assert inside(res, model, p, ["c", "k1"]) == {"c": True, "k1": True}
    # untied, k1 and k2 (driven together) cannot be told apart
    params["k2"] = ParameterConfig(value=0.05, free=True)
    untied = Identifier(model, parameters=params, jit=False).fit([run]).result_
    assert any("k1" in w and "k2" in w for w in untied.warnings)


def test_a_parameter_seen_only_in_a_second_run_needs_both_runs():
    # run A drives motor 1 only, run B motor 2 only (different dt and lengths): k2 is only
    # identifiable from run B, k1 only from run A; both start 40 % off
    model = two_input_model()
    p = model.parameter_vector(None, {"J": 0.012, "c": 0.03, "k1": 0.08, "k2": 0.11})
    ua = np.column_stack([steps(600, 60, 1.0, 4), np.zeros(600)])
    ub = np.column_stack([np.zeros(1500), steps(1500, 150, 1.0, 5)])
    run_a = make_run(model, p, [0.0, 0.0], ua, 0.01, name="a", noise=0.002, seed=1)
    run_b = make_run(model, p, [0.0, 0.0], ub, 0.004, name="b", noise=0.002, seed=2)
    params = {"J": ParameterConfig(value=0.012), "c": ParameterConfig(value=0.02, free=True),
              "k1": ParameterConfig(value=0.048, free=True), "k2": ParameterConfig(value=0.066, free=True)}
    both = Identifier(model, parameters=params, jit=False).fit([run_a, run_b]).result_
    assert both.status == "converged"
    assert inside(both, model, p, ["c", "k1", "k2"]) == {"c": True, "k1": True, "k2": True}
    assert set(both.fit["train"]) == {"a", "b"}
    # run A alone cannot see k2: it is flagged, its interval unbounded, its value unmoved
    only_a = Identifier(model, parameters=params, jit=False).fit([run_a]).result_
    i = model.parameter_index("k2")
    assert not np.isfinite(only_a.std[i])
    assert only_a.values[i] == pytest.approx(0.066, rel=1e-6)
    assert any("k2 is not identifiable" in w for w in only_a.warnings)


def test_an_input_delay_is_estimated():
    # furuta with the input_delay effect, true delay 5 ms (2.5 samples at 500 Hz), started at 2 ms
    from pendid.effects import apply_effects
    from pendid.delay import delayed_input_and_derivative
    from pendid.simulate import delayed_inputs

    model = apply_effects(pendid.get_model("furuta"), ["input_delay"])
    name = model.input_delay
    p = model.parameter_vector(None, {name: 0.005})
    run = make_run(model, p, [0.0, math.pi + 0.05, 0.0, 0.0], steps(1500, 100, 2.0, 1), 0.002, noise=1e-3, seed=1)
    params = {"Jarm": ParameterConfig(value=0.0017, free=True), name: ParameterConfig(value=0.002, free=True)}
    res = Identifier(model, parameters=params, jit=False).fit([run]).result_
    assert res.status == "converged"
    assert inside(res, model, p, ["Jarm", name]) == {"Jarm": True, name: True}
    # the delayed input matches the simulator's, and its derivative a finite difference
    U = steps(60, 7, 1.0, 2)
    for delay in (0.0, 0.003, 0.0071):
        Vd, dV = delayed_input_and_derivative(U, delay, 0.002, 0.1)
        ref = np.array(ca.evalf(delayed_inputs(ca.DM(U.T), delay, 0.002, 0.1))).T
        step = np.array(ca.evalf(delayed_inputs(ca.DM(U.T), delay + 1e-7, 0.002, 0.1))).T
        np.testing.assert_allclose(Vd, ref, atol=1e-12)
        np.testing.assert_allclose(dV, (step - ref) / 1e-7, atol=1e-6)


def test_initial_state_is_estimated_per_run(pendulum_run):
    # the run starts with w = 1.2 rad/s, but its x0 says 0: estimating w recovers it
    p = truth(PENDULUM, TRUE)
    u = steps(600, 100, 0.05, 9)
    run = make_run(PENDULUM, p, [0.2, 1.2], u, 0.01, name="moving", x0_data=[0.2, 0.0], seed=3)
    val = make_run(PENDULUM, p, [-0.1, -0.8], steps(500, 50, 0.05, 10), 0.01, name="val", role="validation",
                   x0_data=[-0.1, 0.0], seed=4)
    opts = IdentifyConfig(estimate_initial_state=["w"])
    res = Identifier(PENDULUM, parameters=start(PENDULUM, {"J": 0.9, "c": 1.2, "mgl": 1.1}), options=opts,
                     jit=False).fit([run, val]).result_
    assert res.run("moving").x0[1] == pytest.approx(1.2, abs=0.02)
    assert res.run("val").x0[1] == pytest.approx(-0.8, abs=0.02)  # validation x0 with parameters fixed
    assert all(inside(res, PENDULUM, p, ["J", "c", "mgl"]).values())
    assert res.fit["validation"]["val"]["q"] > 95.0
    without = Identifier(PENDULUM, parameters=start(PENDULUM, {"J": 0.9, "c": 1.2, "mgl": 1.1}),
                         jit=False).fit([run]).result_
    assert without.cost > 10 * res.cost


# ------------------------------------------------------------- robustness, shooting
def test_a_diverging_trial_step_is_rejected_not_a_crash():
    # from a = 5 the first Gauss-Newton step overshoots to a < 0, where 100 s of w' = -a w
    # overflows to inf (computed: exp(|a| 100) > 1e308 for |a| > 7.1); LM must reject it
    model = decay_model()
    p = model.parameter_vector(None, {"a": 1.0, "k": 2.0})
    run = make_run(model, p, [1.0], steps(2000, 100, 1.0, 0), 0.05, noise=0.01, quantize=False)
    params = {"a": ParameterConfig(value=5.0, free=True), "k": ParameterConfig(value=1.0, free=True)}
    res = Identifier(model, parameters=params, jit=False).fit([run]).result_
    assert res.diverged_trials >= 1
    assert res.status == "converged"
    assert inside(res, model, p, ["a", "k"]) == {"a": True, "k": True}
    assert any("diverged" in w for w in res.warnings)


def test_a_diverging_start_is_reported_not_raised():
    model = decay_model()
    p = model.parameter_vector(None, {"a": 1.0, "k": 2.0})
    run = make_run(model, p, [1.0], steps(2000, 100, 1.0, 0), 0.05, noise=0.01, quantize=False)
    params = {"a": ParameterConfig(value=-40.0, free=True), "k": ParameterConfig(value=1.0, free=True)}
    res = Identifier(model, parameters=params, jit=False).fit([run]).result_
    assert res.status == "simulation diverged"
    assert res.iterations == 0
    assert json.loads(res.to_json())["fit"]["train"]["r"]["w"] is None


@pytest.fixture(scope="module")
def upright_run():
    # pendulum released 0.05 rad from upright: it falls and swings for 20 s (light damping)
    p = truth(UPRIGHT, {"J": 0.012, "c": 0.001, "mgl": 0.25})
    return p, make_run(UPRIGHT, p, [0.05, 0.0], steps(2000, 50, 0.05, 1), 0.01)


UPRIGHT_START = {"J": ParameterConfig(value=0.008, free=True), "c": ParameterConfig(value=0.004, free=True),
                 "mgl": ParameterConfig(value=0.18, free=True)}


def test_multiple_shooting_fits_an_unstable_plant_where_single_shooting_fails(upright_run):
    p, run = upright_run
    ms = IdentifyConfig(shooting="multiple", segment_length=0.5)
    multi = Identifier(UPRIGHT, parameters=UPRIGHT_START, options=ms, jit=False).fit([run]).result_
    single = Identifier(UPRIGHT, parameters=UPRIGHT_START, jit=False).fit([run]).result_
    assert multi.status == "converged"
    assert inside(multi, UPRIGHT, p, ["J", "c", "mgl"]) == {"J": True, "c": True, "mgl": True}
    assert multi.fit["train"]["r"]["q"] > 95.0
    assert multi.run("r").fit_segments["q"] > 95.0
    # from the same start, single shooting ends in a local minimum (computed: fit about 13 %,
    # mgl at its upper bound 2), hundreds of multiple shooting's standard deviations away
    assert single.cost > 1000 * multi.cost
    free = multi.free
    assert np.max(np.abs(single.values[free] - p[free]) / multi.std[free]) > 100


def test_pieces_of_a_split_run_fit_an_unstable_plant_and_report_one_fit(upright_run):
    """The config's ``split``: short pieces, each simulated from its own (estimated) state, one fit per run."""
    from pendid.config import RunConfig
    from pendid.data import split_run
    from pendid.metrics import fit_percent

    p, run = upright_run
    pieces = split_run(run, RunConfig(file="r.csv", inputs={"tau": "tau"}, outputs={"q": "q"}), UPRIGHT, 0.5, "test")
    assert len(pieces) == 40 and {r.series for r in pieces} == {"r"}
    opts = IdentifyConfig(estimate_initial_state=["q", "w"])
    res = Identifier(UPRIGHT, parameters=UPRIGHT_START, options=opts, jit=False).fit(pieces).result_
    assert res.status == "converged"
    assert inside(res, UPRIGHT, p, ["J", "c", "mgl"]) == {"J": True, "c": True, "mgl": True}
    # one fit for the recorded run, over its 40 pieces together
    assert list(res.fit["train"]) == ["r"]
    y = np.concatenate([res.run(r.name).y[:, 0] for r in pieces])
    ys = np.concatenate([res.run(r.name).y_sim[:, 0] for r in pieces])
    assert res.fit["train"]["r"]["q"] == pytest.approx(float(fit_percent(y, ys)), rel=1e-12)
    assert res.fit["train"]["r"]["q"] > 95.0


def test_gauss_newton_sqp_and_ipopt_reach_the_same_optimum(pendulum_run, upright_run):
    cases = [(PENDULUM, pendulum_run, start(PENDULUM, {"J": 0.8, "c": 1.5, "mgl": 1.2}), "single"),
             (UPRIGHT, upright_run[1], UPRIGHT_START, "multiple")]
    for model, run, params, shooting in cases:
        out = {}
        for solver in ("gauss_newton", "sqp", "ipopt"):
            opts = IdentifyConfig(solver=solver, shooting=shooting, segment_length=0.5)
            out[solver] = Identifier(model, parameters=params, options=opts, jit=False).fit([run]).result_
            assert out[solver].status == "converged", (solver, shooting)
        ref = out["gauss_newton"]
        for solver in ("sqp", "ipopt"):
            # same optimum: parameters within 1e-4 of a standard deviation, costs within 1e-8
            free = ref.free
            assert np.all(np.abs(out[solver].values[free] - ref.values[free]) < 1e-4 * ref.std[free]), solver
            assert out[solver].cost == pytest.approx(ref.cost, rel=1e-8)
        # the multiple-shooting covariance is the constrained one: equal to single shooting's
        if shooting == "multiple":
            ss = Identifier(model, parameters={k: ParameterConfig(value=ref.value(k), free=True) for k in ref.free_names},
                            jit=False).fit([run]).result_
            np.testing.assert_allclose(ss.std[free], ref.std[free], rtol=1e-4)


def test_iteration_limit_is_reported(pendulum_run):
    opts = IdentifyConfig(max_iterations=1)
    res = Identifier(PENDULUM, parameters=start(PENDULUM, {"J": 0.8, "c": 1.5, "mgl": 1.2}), options=opts,
                     jit=False).fit([pendulum_run]).result_
    assert res.status == "iteration limit"
    assert res.iterations == 1


# -------------------------------------------------------------------- closed loop
def test_closed_loop_identification_with_the_controller_in_the_loop():
    # the upright pendulum balanced by LQR state feedback (loose weights, so that it moves),
    # excited by reference steps of the angle and a feedforward torque
    p = truth(UPRIGHT, TRUE)
    lin = linearize(UPRIGHT, p, at="rest")
    K = lqr(lin, [1.0, 0.1], 1.0)
    ctrl = StateFeedback(K=K, x_ref=np.zeros(2), u_ref=np.zeros(1), u_limit=1.0)
    n, dt = 1500, 0.01
    uff = steps(n, 50, 0.15, 11)
    ref = np.column_stack([steps(n, 150, 0.3, 50), np.zeros(n)])
    sim = simulate_closed_loop(UPRIGHT, ctrl, p, [0.05, 0.0], dt, n, feedforward=uff, reference=ref)
    assert np.max(np.abs(sim.y)) < 0.6  # balanced: stays near upright
    run = make_run(UPRIGHT, p, [0.05, 0.0], sim.u, dt, y=sim.y, noise=0.002, feedforward=uff, reference=ref)
    res = Identifier(UPRIGHT, parameters=start(UPRIGHT, {"J": 0.8, "c": 1.5, "mgl": 1.2}), controller=ctrl,
                     jit=False).fit([run]).result_
    assert res.closed_loop
    assert res.status == "converged"
    assert inside(res, UPRIGHT, p, ["J", "c", "mgl"]) == {"J": True, "c": True, "mgl": True}
    assert res.fit["train"]["r"]["q"] > 90.0
    # the open-loop simulation of the same run falls over; the closed loop one does not
    open_loop = simulate_runs(UPRIGHT, res.values, [run])["r"].y
    assert np.max(np.abs(open_loop)) > 1.0
    again = simulate_closed_loop(UPRIGHT, ctrl, res.values, [0.05, 0.0], dt, n, feedforward=uff, reference=ref)
    assert np.allclose(res.run("r").y_sim, again.y)


def test_closed_loop_filtered_pd_run_cut_from_a_longer_recording():
    # the QUBE-Servo 2 setting: furuta model balanced upright by the filtered PD of
    # shared/data/README.md (kp 6, 30; kd 1.8, 2.5; tau 50; alpha gains negated because the data
    # counts alpha the other way, as the QUBE config maps it), +-0.5 V feedforward; the run is
    # cut from a longer one, so the controller's state at its first sample is not zero
    from pendid.controllers import FilteredPD

    model = pendid.get_model("furuta")
    p = model.parameter_vector("qube_servo2")  # direct drive: Kg = eta_g = eta_m = 1
    ctrl = FilteredPD(outputs=["theta", "alpha"], kp=[6.0, -30.0], kd=[1.8, -2.5], tau=50.0, sign=-1.0,
                      u_limit=10.0)
    dt, n, cut = 0.002, 2500, 500
    uff = steps(n, 25, 0.5, 21)
    sim = simulate_closed_loop(model, ctrl, p, [0.0, 0.02, 0.0, 0.0], dt, n, feedforward=uff)
    assert np.max(np.abs(sim.x[:, 1])) < 0.3  # balanced
    y = sim.y[cut:]
    # x0 as the data loader gives it: measured angles, zero velocities (estimated below)
    x0_data = [y[0, 0], y[0, 1], 0.0, 0.0]
    run = make_run(model, p, sim.x[cut], sim.u[cut:], dt, y=y, noise=1e-3, feedforward=uff[cut:], seed=2,
                   x0_data=x0_data)
    params = {k: ParameterConfig(value=float(p[model.parameter_index(k)] * f), free=True)
              for k, f in {"Jp": 1.2, "Bp": 0.8, "Jarm": 0.9}.items()}
    opts = IdentifyConfig(estimate_initial_state=["theta_dot", "alpha_dot"])
    res = Identifier(model, preset="qube_servo2", parameters=params, controller=ctrl, options=opts,
                     jit=False).fit([run]).result_
    assert res.status == "converged"
    assert inside(res, model, p, ["Jp", "Bp", "Jarm"]) == {"Jp": True, "Bp": True, "Jarm": True}
    # noise-limited: 100 (1 - sigma / std(alpha)) is about 94 % here (sigma 1.1e-3 rad with the
    # quantisation, std(alpha) about 0.02 rad; computed)
    assert res.fit["train"]["r"]["alpha"] > 90.0
    # the plant velocities and the controller's state at the cut are estimated with them
    np.testing.assert_allclose(res.run("r").x0[2:], sim.x[cut, 2:], atol=0.05)
    assert res.run("r").controller_state.shape == (4,)
    # without estimating them, the unknown state at the cut biases the fit (computed: cost
    # several times higher and the truth outside the intervals)
    bad = Identifier(model, preset="qube_servo2", parameters=params, controller=ctrl, jit=False).fit([run]).result_
    assert bad.cost > 3 * res.cost


# -------------------------------------------------------------- config, JSON, JIT
def test_identify_from_an_experiment_config():
    model = pendid.get_model("furuta")
    p = model.parameter_vector()
    x0 = np.array([0.0, math.pi + 0.05, 0.0, 0.0])
    run = make_run(model, p, x0, steps(1200, 100, 2.0, 2), 0.002, name="train", noise=1e-3)
    val = make_run(model, p, x0, steps(800, 80, 2.0, 3), 0.002, name="val", role="validation", noise=1e-3, seed=5)
    cfg = ExperimentConfig(
        model="furuta",
        runs=[RunConfig(file="train.csv", inputs={"V": "V"}, outputs={"theta": "theta", "alpha": "alpha"})],
        parameters={"Jp": {"value": 0.0010, "free": True, "lower": 1e-4, "upper": 5e-3},
                    "Bp": {"value": 0.0030, "free": True}},
        identify={"solver": "gauss_newton", "weights": {"theta": 1e6, "alpha": 1e6}},
    )
    res = identify(cfg, model, [run, val], jit=False)
    assert res.status == "converged"
    assert res.weights == {"theta": 1e6, "alpha": 1e6}
    assert res.upper[model.parameter_index("Jp")] == 5e-3
    assert inside(res, model, p, ["Jp", "Bp"]) == {"Jp": True, "Bp": True}
    doc = json.loads(res.to_json())
    assert set(doc["fit"]) == {"train", "validation"}
    assert set(doc["fit"]["validation"]["val"]) == {"theta", "alpha"}
    for key in ("parameters", "fit", "cost", "iterations", "status", "solver"):
        assert key in doc
    entry = doc["parameters"]["Jp"]
    assert set(entry) >= {"value", "std", "ci95", "lower", "upper", "nominal", "free", "at_bound"}
    assert entry["ci95"][0] < entry["value"] < entry["ci95"][1]
    assert doc["parameters"]["Rm"]["std"] is None and doc["parameters"]["Rm"]["free"] is False
    assert doc["solver"] == "gauss_newton" and doc["status"] == "converged"


def test_closed_loop_from_config_uses_the_controller():
    model = UPRIGHT
    p = truth(model, TRUE)
    K = lqr(linearize(model, p, at="rest"), [1.0, 0.1], 1.0)
    ctrl = StateFeedback(K=K, x_ref=np.zeros(2), u_ref=np.zeros(1))
    uff = steps(1000, 40, 0.15, 12)
    sim = simulate_closed_loop(model, ctrl, p, [0.05, 0.0], 0.01, 1000, feedforward=uff)
    run = make_run(model, p, [0.05, 0.0], sim.u, 0.01, y=sim.y, noise=0.002, feedforward=uff)
    cfg_dict = dict(
        model="furuta",  # only the sections identify reads matter here
        runs=[RunConfig(file="r.csv", inputs={"V": "V"}, outputs={"theta": "theta"})],
        parameters={"J": {"value": 0.010, "free": True}, "mgl": {"value": 0.3, "free": True}},
        controller=ControllerConfig(type="state_feedback", K=K.ravel().tolist(), equilibrium="rest"),
        simulation=SimulationConfig(closed_loop=True),
    )
    res = identify(ExperimentConfig(**cfg_dict), model, [run], jit=False)
    assert res.closed_loop
    assert inside(res, model, p, ["J", "mgl"]) == {"J": True, "mgl": True}


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc for CasADi's JIT")
def test_jit_compiled_functions_give_the_same_fit(pendulum_run, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the JIT must not leave files in the working directory
    params = start(PENDULUM, {"J": 0.8, "c": 1.5, "mgl": 1.2})
    vm = Identifier(PENDULUM, parameters=params, jit=False).fit([pendulum_run]).result_
    jit = Identifier(PENDULUM, parameters=params, jit=True).fit([pendulum_run]).result_
    assert jit.jit and not vm.jit
    np.testing.assert_allclose(jit.values, vm.values, rtol=1e-10)
    assert list(tmp_path.iterdir()) == []


def test_a_failing_jit_compiler_falls_back_to_the_vm(pendulum_run, monkeypatch, tmp_path):
    monkeypatch.setenv("PENDID_JIT_CACHE", str(tmp_path))  # empty: the compiler must be called
    monkeypatch.setenv("CC", "/nonexistent/cc")
    model = pendulum_model()  # a fresh model: no compiled functions cached
    res = Identifier(model, parameters=start(model, {"J": 0.8}), jit=True).fit(
        [make_run(model, truth(model, TRUE), [0.3, 0.0], steps(300, 50, 0.05, 1), 0.01)]).result_
    assert not res.jit
    assert res.status == "converged"
    assert any("JIT compilation" in w for w in res.warnings)


# -------------------------------------------------------------------- bad input
def test_bad_input_is_refused(pendulum_run):
    val = make_run(PENDULUM, truth(PENDULUM, TRUE), [0.3, 0.0], steps(100, 10, 0.05, 1), 0.01, role="validation")
    with pytest.raises(ConfigError, match="no such parameter"):
        Identifier(PENDULUM, free=["Jx"]).fit([pendulum_run])
    with pytest.raises(ConfigError, match="no state named 'v'"):
        Identifier(PENDULUM, free=["J"], options=IdentifyConfig(estimate_initial_state=["v"])).fit([pendulum_run])
    with pytest.raises(ConfigError, match="has no output 'y'"):
        Identifier(PENDULUM, free=["J"], options=IdentifyConfig(weights={"y": 1.0})).fit([pendulum_run])
    with pytest.raises(ConfigError, match="no training runs"):
        Identifier(PENDULUM, free=["J"]).fit([val])
    with pytest.raises(ConfigError, match="expected a free parameter"):
        Identifier(PENDULUM, free=["J"], parameters={"c": {"tie": "mgl"}}).fit([pendulum_run])
    with pytest.raises(ConfigError, match="unique"):
        Identifier(PENDULUM, free=["J"]).fit([pendulum_run, pendulum_run])
    with pytest.raises(ConfigError, match="needs lower < upper"):
        Identifier(PENDULUM, parameters={"J": {"free": True, "lower": 0.01, "upper": 0.01, "value": 0.01}}).fit(
            [pendulum_run])
