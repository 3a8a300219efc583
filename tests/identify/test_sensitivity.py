"""One forward-sensitivity engine (issue 11): identify's chunk functions along any seed directions.

:func:`pendid.identify.seeds.run_sensitivities` drives the chunk functions
of :class:`pendid.identify.Problem` for seed directions over ``[x0; p]``,
fixed parameters included, and returns the simulated outputs, the input and
their derivatives.  Checked here against CasADi's own forward AD of the
whole-run simulator (:func:`pendid.simulate.interval_closed_loop_function`,
``casadi.jtimes``), an independent graph, in closed loop with an input delay
(whose buffers start from the controller's first command); against the
fit's own Jacobian in open loop, where a fit's structure reuses the fit's
compiled functions.
"""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import pendid
from pendid.controllers import FilteredPD
from pendid.data import Run
from pendid.discretization import Discretization
from pendid.effects import apply_effects
from pendid.identify import chunks, seeds
from pendid.identify.seeds import run_sensitivities
from pendid.identify.parameters import ParameterSet
from pendid.identify.problem import Problem
from pendid.models.base import Derived
from pendid.simulate import interval_closed_loop_function, simulate, simulate_closed_loop

DT = 0.002


def _run(model, x0, u, y, *, feedforward=None):
    n = u.shape[0]
    return Run(name="r", role="train", file=Path("r.csv"), sha256="0" * 64, dt=DT, t=np.arange(n) * DT, u=u, y=y,
               measured=tuple(model.output_names), x0=np.asarray(x0, dtype=float), feedforward=feedforward)


def _pulses(n, seed):
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-0.5, 0.5, (n // 40 + 1, 1)), 40, axis=0)[:n]


@pytest.mark.parametrize("direct", [False, True], ids=["chained", "direct"])
def test_closed_loop_with_a_delay_matches_casadi_ad_of_the_whole_run(direct, monkeypatch):
    """QUBE upright under its filtered PD, a 2.5-sample delay: outputs, input and derivatives along mixed seeds.

    Both ways of the engine: every loop state a direction, chained from chunk
    to chunk (what a fit's functions do), and the seeds themselves carried
    through (``DIRECT_FACTOR``, used when a long delay buffer makes the loop
    state long); chunks of 128 samples so that the 300 samples cross two joins.

    Seeds: a velocity's initial state, a fixed parameter (``Bp``), the delay,
    and one column mixing a state with the pendulum inertia.  The reference
    is CasADi's forward AD (``jtimes``) of the interval closed-loop
    simulator, with the controller started where the engine starts it; the
    agreement is to rounding (relative 1e-8 of each column's size).
    """
    monkeypatch.setattr(chunks, "CHUNK_SAMPLES", 128)
    monkeypatch.setattr(seeds, "DIRECT_FACTOR", 0 if direct else 10**9)
    model = apply_effects(pendid.get_model("furuta"), ["input_delay"])
    p = model.parameter_vector("qube_servo2")
    p[model.parameter_index("tau_delay")] = 2.5 * DT
    ctrl = FilteredPD(outputs=["theta", "alpha"], kp=[6.0, -30.0], kd=[1.8, -2.5], tau=50.0, sign=-1.0, u_limit=10.0)
    n = 300
    uff = _pulses(n, 3)
    x0 = np.array([0.01, 0.02, 0.0, 0.1])
    sim = simulate_closed_loop(model, ctrl, p, x0, DT, n, feedforward=uff)
    run = _run(model, x0, sim.u, sim.y, feedforward=uff)
    nx = model.nx
    D = np.zeros((nx + model.np_, 4))
    D[model.state_index("alpha_dot"), 0] = 1.0
    D[nx + model.parameter_index("Bp"), 1] = 1.0
    D[nx + model.parameter_index("tau_delay"), 2] = 1.0
    D[model.state_index("theta"), 3] = 0.5
    D[nx + model.parameter_index("Jp"), 3] = 2.0
    disc = Discretization("rk4", 2)
    (sens,) = run_sensitivities(model, p, [run], D, weights=np.ones(model.ny), controller=ctrl, disc=disc)

    fun = interval_closed_loop_function(model, ctrl, DT, n, disc, DT)
    xs, ps = ca.MX.sym("x0", nx), ca.MX.sym("p", model.np_)
    c0 = ctrl.initial_state(model, p, x0, np.zeros(ctrl.n_reference(model)))
    X, Y, U = fun(xs, c0, np.zeros((ctrl.n_reference(model), n)), uff.T, ps, ca.DM.ones(1, n) * DT)
    ref = ca.Function("ref", [xs, ps], [Y, U, ca.jtimes(ca.vec(Y), ca.vertcat(xs, ps), ca.DM(D))])
    Y_ref, U_ref, dY_ref = (np.array(a) for a in ref(x0, p))
    np.testing.assert_allclose(sens.y, Y_ref.T, rtol=0, atol=1e-10)
    np.testing.assert_allclose(sens.u, U_ref.T, rtol=0, atol=1e-9)
    dY_ref = dY_ref.reshape(n, model.ny, 4)  # vec(Y) is column-major over (ny, n)
    for c in range(4):
        size = np.abs(dY_ref[:, :, c]).max()
        assert size > 0
        np.testing.assert_allclose(sens.dy[:, :, c], dY_ref[:, :, c], rtol=0, atol=1e-8 * size)


def test_open_loop_seeds_of_a_fit_reuse_its_functions_and_give_its_jacobian():
    """A fit's own structure (its free parameters, its measured outputs): no new functions, the fit's Jacobian.

    The engine's derivative of the simulated output along the free
    parameters is minus the fit's residual Jacobian (``r = y - yhat``, unit
    weights), column by column; and a fixed parameter's seed gives what that
    parameter's column is once it is freed (to rounding).
    """
    model = pendid.get_model("furuta")
    p = model.parameter_vector("srv02_seed002_nominal")
    n = 400
    u = 3.0 * _pulses(n, 5)
    x0 = np.zeros(model.nx)
    run = _run(model, x0, u, simulate(model, p, x0, u, DT).y + 1e-3)
    free = sorted(["Jarm", "Bp", "Rm"], key=model.parameter_index)  # the fit's order
    params = ParameterSet.build(model, free=free, preset="srv02_seed002_nominal")
    weights = np.ones(model.ny)
    problem = Problem.build(model, params, [run], weights=weights, method="rk4", substeps=4, jit=False)
    ev = problem.evaluate(problem.initial_z(), jacobian=True)
    J_fit = problem.dense_jacobian(ev) / params.scale  # d r / d q, physical units
    kept = len(model._cache)
    nx = model.nx
    D = np.zeros((nx + model.np_, len(free)))
    for j, name in enumerate(free):
        D[nx + model.parameter_index(name), j] = 1.0
    (sens,) = run_sensitivities(model, p, [run], D, weights=weights, disc=Discretization("rk4", 4))
    assert len(model._cache) == kept  # the fit's chunk functions served the seeds
    np.testing.assert_allclose(sens.dy.reshape(-1, len(free)), -J_fit, rtol=1e-12, atol=1e-12 * np.abs(J_fit).max())
    np.testing.assert_allclose(sens.u, u)
    # a fixed parameter (Br): its column equals the fit's once Br is free
    Db = np.zeros((nx + model.np_, 1))
    Db[nx + model.parameter_index("Br"), 0] = 1.0
    (sb,) = run_sensitivities(model, p, [run], Db, weights=weights, disc=Discretization("rk4", 4))
    params_b = ParameterSet.build(model, free=["Br"], preset="srv02_seed002_nominal")
    prob_b = Problem.build(model, params_b, [run], weights=weights, method="rk4", substeps=4, jit=False)
    J_b = prob_b.dense_jacobian(prob_b.evaluate(prob_b.initial_z(), jacobian=True)) / params_b.scale
    np.testing.assert_allclose(sb.dy.reshape(-1, 1), -J_b, rtol=1e-12, atol=1e-12 * np.abs(J_b).max())
    assert any(k == Derived.IDENTIFY_CHUNKS for k, _ in model._cache)


@pytest.mark.parametrize("substeps", [1, 4])
def test_the_jacobian_chunk_in_blocks_and_merged_gives_one_mapaccums_bits(substeps):
    """The chunk's Jacobian function (blocks of ACCUMULATION_BLOCK samples, common subexpressions merged or not)
    against one ``mapaccum`` of the unmerged sample step over the chunk: bit for bit, at a chunk length that
    is not a multiple of the block; the merged step has fewer instructions (Furuta with a free delay).  With 4
    RK4 sub-steps the step calls one seeded sub-step (chunks.OUTLINE_INSTRUCTIONS), merged when it is built."""
    from pendid.accumulate import ACCUMULATION_BLOCK
    from pendid.identify import chunks

    model = apply_effects(pendid.get_model("furuta"), ["input_delay"])
    T = np.zeros((model.np_, 3))
    T[[model.parameter_index("Jarm"), model.parameter_index("Bp"), model.parameter_index("tau_delay")], [0, 1, 2]] = 1
    L = 3 * ACCUMULATION_BLOCK + 5
    disc = Discretization("rk4", substeps)
    funs = chunks.chunk_functions(model, DT, L, (0, 1), T, model.nx, disc=disc, controller=None,
                                  jit=False, notes=[], delay_column=2)
    _, _, step, merged, _ = chunks._sample_functions(model, DT, (0, 1), T, model.nx, disc=disc,
                                                     controller=None, delay_column=2, window=1)
    assert (merged is None) == (substeps > 1) and (funs.merged is None) == (substeps > 1)
    if merged is not None:
        assert merged().n_instructions() < step.n_instructions()
    rng = np.random.default_rng(7)
    p = model.parameter_vector("srv02_seed002_nominal")
    p[model.parameter_index("tau_delay")] = 2.5 * DT
    args = [np.array([0.1, 0.2, -0.5, 1.0]), rng.normal(size=funs.jacobian.size1_in(1)),
            np.vstack([_pulses(L, 2).T, np.full((1, L), DT)]), rng.normal(size=(2, L)), rng.uniform(0.5, 2, (2, L)),
            p, np.zeros(3), rng.normal(size=(2, L))]
    one = step.mapaccum("acc", L, [0, 1], [0, 1])(*args[:5], np.tile(p[:, None], (1, L)), np.zeros((3, L)), args[7])
    expected = [np.array(one[0])[:, -1], np.array(one[1])[:, -1]] + [np.array(o) for o in one[2:]]
    for fun in (funs.jacobian,) if funs.merged is None else (funs.jacobian, funs.merged()):
        for got, want in zip(fun(*args), expected):
            np.testing.assert_array_equal(np.array(got).ravel(), want.ravel())


@pytest.mark.parametrize("free, columns, forward", [(("Jarm", "Bp"), (1,), True),
                                                    (("Jarm", "Jp", "lp", "Br", "Bp", "Rm", "km"), (0, 1), False)])
def test_a_chunk_seeded_at_some_states_gives_the_every_state_chain(free, columns, forward):
    """Only the seeded states propagated (``state_columns``): the chained rows and end sensitivity of every state.

    A chunk that starts its segment is chained from ones at the estimated
    states (:func:`pendid.identify.chunks.chain_chunk`); propagating those
    directions alone must give the same rows.  Furuta (4 states, 2 outputs:
    6 reverse sweeps): along 1 state and 2 parameters the forward sweeps are
    fewer (the same to rounding), along 2 states and 7 parameters reverse
    stays (the same bits).
    """
    model = pendid.get_model("furuta")
    T = np.zeros((model.np_, len(free)))
    T[[model.parameter_index(n) for n in free], range(len(free))] = 1.0
    L, nl, nd = 120, model.nx, model.nx + len(free)
    disc = Discretization("rk4", 4)
    every, some = (chunks.chunk_functions(model, DT, L, (0, 1), T, nl, disc=disc, controller=None, jit=False,
                                          notes=[], state_columns=cols) for cols in (None, columns))
    # fewer instructions either way (measured: 4 882 forward against 6 950; 8 506 reverse against 8 576)
    assert some.instructions < (0.8 if forward else 1.0) * every.instructions
    p = model.parameter_vector("srv02_seed002_nominal")
    q = p[[model.parameter_index(n) for n in free]]
    pb = p.copy()
    pb[[model.parameter_index(n) for n in free]] = 0.0
    rng = np.random.default_rng(5)
    S0 = np.zeros((nd, nl))
    S0[:nl] = np.eye(nl)
    args = (np.array([0.1, 3.0, 0.0, 0.2]), S0, np.hstack([_pulses(L, 3), np.full((L, 1), DT)]),
            rng.normal(size=(L, 2)), np.ones((L, 2)), pb, q)
    S = np.zeros((nl, len(columns) + len(free)))
    S[list(columns), range(len(columns))] = 1.0
    got = []
    for funs in (every, some):
        xl, Se, R, Jv, *_ = funs.call_jacobian(*args)
        J, S_end = chunks.chain_chunk(S, len(columns), Se.reshape(nd, nl).T,
                                      Jv.reshape(L, nd, 2).transpose(0, 2, 1).reshape(L * 2, nd))
        got.append((xl, R, J, S_end))
    for a, b in zip(*got):
        if forward:
            np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12 * np.abs(a).max())
        else:
            np.testing.assert_array_equal(b, a)


@pytest.mark.parametrize("delay", [False, True])
def test_a_long_rk4_step_calls_one_seeded_substep_with_the_inlined_steps_state_and_shorter_c(delay, tmp_path):
    """The double pendulum's 8 RK4 sub-steps with sensitivities (over chunks.OUTLINE_INSTRUCTIONS): one seeded sub-step
    called 8 times gives the inlined step's state bit for bit and its sensitivities to rounding (each sub-step's AD
    mode is chosen on its own), from a C file under a third as long (measured: 5 779 lines against 44 287, with a
    free delay 6 747 against 66 321)."""
    model = pendid.get_model("double_pendulum_cart")
    if delay:
        model = apply_effects(model, ["input_delay"])
    names = ["m1", "I1", "Kdm", "Kref"] + (["tau_delay"] if delay else [])
    T = np.zeros((model.np_, len(names)))
    T[[model.parameter_index(n) for n in names], range(len(names))] = 1.0
    disc = Discretization("rk4", 8)
    kw = dict(disc=disc, controller=None, delay_column=len(names) - 1 if delay else None, window=1)
    outlined = chunks._sample_functions(model, DT, (0, 1, 2), T, 1, **kw)
    assert outlined[3] is None and outlined[2].n_instructions() < 1000  # the sub-steps are calls
    inline_sub, chunks._seeded_substep = chunks._seeded_substep, lambda *a, **k: None
    try:
        inline = chunks._sample_functions(model, DT, (0, 1, 2), T, 1, **kw)
    finally:
        chunks._seeded_substep = inline_sub
    assert inline[2].n_instructions() > chunks.OUTLINE_INSTRUCTIONS
    rng = np.random.default_rng(3)
    p = model.nominal.copy()
    if delay:
        p[model.parameter_index("tau_delay")] = 2.5 * DT
    x = np.array([0.1, np.pi + 0.2, np.pi - 0.1, 0.3, -1.0, 0.5, 2.0])
    args = [x, rng.normal(size=outlined[2].size1_in(1)), np.array([0.8, DT]), rng.normal(size=3), np.ones(3), p,
            np.zeros(len(names))] + ([rng.normal(size=2)] if delay else [])
    got, want = ([np.array(o).ravel() for o in fs[2](*args)] for fs in (outlined, inline))
    np.testing.assert_array_equal(got[0], want[0])  # the state
    for g, w in zip(got[1:], want[1:]):
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(w).max()))
    lines = []
    for k, fs in enumerate((outlined, inline)):
        gen = ca.CodeGenerator(f"step{k}.c", {"with_header": False})
        gen.add(fs[2])
        gen.generate(str(tmp_path) + "/")
        lines.append((tmp_path / f"step{k}.c").read_text().count("\n"))
    assert 3 * lines[0] < lines[1], lines


def test_a_fit_of_one_chunk_runs_propagates_its_estimated_states_only():
    """Every run one chunk: the fit's functions carry the estimated initial states' directions, not every state's."""
    model = pendid.get_model("furuta")
    n = 80
    run = _run(model, [0.0, 3.0, 0.0, 0.0], _pulses(n, 4), np.zeros((n, model.ny)))
    params = ParameterSet.build(model, free=["Br"], preset="srv02_seed002_nominal")
    weights = np.ones(model.ny)
    one = Problem.build(model, params, [run], weights=weights, method="rk4", substeps=4, jit=False,
                        estimate_initial_state=["alpha"])
    (funs,) = one.functions.values()
    assert funs.state_columns == (model.state_index("alpha"),) and funs.n_state_dirs == 1
    two = Problem.build(model, params, [run], weights=weights, method="rk4", substeps=4, jit=False,
                        estimate_initial_state=["alpha"], chunk_samples=n // 2)
    (funs,) = two.functions.values()
    assert funs.state_columns is None and funs.n_state_dirs == model.nx  # chained: every state a direction
    J1, J2 = (pr.dense_jacobian(pr.evaluate(pr.initial_z(), jacobian=True)) for pr in (one, two))
    np.testing.assert_allclose(J1, J2, rtol=1e-10, atol=1e-10 * np.abs(J2).max())


def test_a_delay_moved_along_two_directions_is_refused():
    """Open loop the delay's derivative is added in one column, by a unit step: anything else is an error."""
    model = apply_effects(pendid.get_model("furuta"), ["input_delay"])
    p = model.parameter_vector("srv02_seed002_nominal")
    n = 50
    u = _pulses(n, 1)
    run = _run(model, np.zeros(model.nx), u, np.zeros((n, model.ny)))
    D = np.zeros((model.nx + model.np_, 2))
    D[model.nx + model.parameter_index("tau_delay"), :] = 1.0
    with pytest.raises(ValueError, match="input delay"):
        run_sensitivities(model, p, [run], D, weights=np.ones(model.ny))
