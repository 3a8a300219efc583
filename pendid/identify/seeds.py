"""Seed directions: a run simulated with the output derivatives along any directions over ``[x0; p]``.

:func:`run_sensitivities` drives the chunk functions of
:mod:`pendid.identify.chunks` (pendid's one forward-sensitivity engine) for
seed directions at any parameter vector, fixed parameters included: the
simulated outputs, the input that drove the plant (closed loop: the
controller's output) and their derivatives.  The diagnosis (score tests,
base linearisation, delay refits) calls it.  Seeds with the structure of a
fit (the same parameter columns, state columns, measured outputs and chunk
length) reuse that fit's compiled functions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import casadi as ca
import numpy as np

from pendid.data import Run
from pendid.delay import delayed_input_and_derivative
from pendid.discretization import Discretization
from pendid.identify.chunks import CHUNK_SAMPLES, ChunkFunctions, chain_chunk, chunk_functions
from pendid.identify.runs import run_reference
from pendid.models.base import Derived, PlantModel
from pendid.simulate import _window_size, closed_loop_initial_buffer

__all__ = ["RunSensitivity", "run_sensitivities", "DIRECT_FACTOR"]

#: run_sensitivities propagates its seeds themselves (not every loop state, chained) when the loop state is
#: more than this many times the number of seeds: its functions are then not a fit's, but the step's cost,
#: which grows with its directions, falls by that factor or more
DIRECT_FACTOR = 2


@dataclass
class RunSensitivity:
    """One run simulated from ``x0`` with parameters ``p``, and the output derivatives along seed directions.

    Attributes
    ----------
    run : Run
    x0 : ndarray, shape (nx,)
    y : ndarray, shape (N, ny)
        Simulated outputs (NaN for an output the run does not measure or weights zero).
    u : ndarray, shape (N, nu)
        Input: open loop the recorded one, closed loop the controller's saturated output (before any delay).
    dy : ndarray, shape (N, ny, nd)
        ``d y / d z`` along each seed direction (``z = [x0; p]``; NaN where ``y`` is).
    """

    run: Run
    x0: np.ndarray
    y: np.ndarray
    u: np.ndarray
    dy: np.ndarray


def _initial_input_jacobian(model: PlantModel, controller, dt: float) -> ca.Function:
    """``(c0, x0, p, r0, uff0) -> (u_first, d u_first / d [x0; p])``: the closed loop's first command (delay buffers)."""

    def build():
        ctrl = controller.step_function(model, dt)
        c0 = ca.MX.sym("c0", controller.n_states)
        x0, p = ca.MX.sym("x0", model.nx), ca.MX.sym("p", model.np_)
        r0, uff0 = ca.MX.sym("r0", controller.n_reference(model)), ca.MX.sym("uff0", model.nu)
        _, u = ctrl(c0, model.h(x0, p), x0, r0, uff0)
        fun = ca.Function("u_first", [c0, x0, p, r0, uff0], [u, ca.jacobian(u, ca.vertcat(x0, p))])
        return controller, fun  # the controller kept alive beside its function, so that its id stays its own

    # kept beside the chunk functions it starts (its key's first entry is a name, theirs never)
    key = ("initial input", float(dt), id(controller), repr(controller.describe()))
    return model.cached(Derived.IDENTIFY_CHUNKS, key, build)[1]


def _run_signals(model: PlantModel, run: Run, p: np.ndarray, controller, window: int, delay_column):
    """Row-major exogenous data ``(N, nv)``, ``dV`` (open loop, a seeded delay) and the first ``(r, uff)`` (closed loop)."""
    h = np.asarray(run.intervals, dtype=float)[:, None]
    if controller is None:
        U, dV = np.asarray(run.u, dtype=float), None
        if model.input_delay is not None:
            par = model.parameter(model.input_delay)
            U, dU = delayed_input_and_derivative(U, float(p[model.parameter_index(model.input_delay)]), run.timing,
                                                 par.upper)
            dV = np.hstack([dU, np.zeros_like(h)]) if delay_column is not None else None
        return np.hstack([U, h]), dV, None
    R = run_reference(run, controller, model)
    Uff = np.zeros((run.n_samples, model.nu)) if run.feedforward is None else np.asarray(run.feedforward, dtype=float)
    return np.hstack([R, Uff, h]), None, (R[0], Uff[0])


class _SeedLayout(NamedTuple):
    """The seed directions as the chunk functions take them, and the loop state they move.

    Attributes
    ----------
    order : ndarray of int, shape (nd,)
        Column of ``directions`` for each seed in chunk order: state-only directions first.
    seeds : ndarray, shape (nx + np, nd)
        ``directions[:, order]``.
    n_state_dirs : int
        Seeds without a parameter part (the first ``n_state_dirs`` of ``seeds``).
    T : ndarray, shape (np, nd - n_state_dirs)
        Parameter parts of the others: ``p = pb + T q``.
    window : int
        Delay buffer window in samples (1 in open loop).
    nc : int
        Controller states (0 in open loop).
    n_loop : int
        Loop state length: plant, controller, then delay buffers.
    delay_column : int or None
        Open loop: the column of ``T`` that moves the input delay (by a unit step), if any.
    """

    order: np.ndarray
    seeds: np.ndarray
    n_state_dirs: int
    T: np.ndarray
    window: int
    nc: int
    n_loop: int
    delay_column: int | None


def _seed_layout(model: PlantModel, directions: np.ndarray, runs, controller) -> _SeedLayout:
    """Order ``directions`` state-only first and size the loop state (:class:`_SeedLayout`).

    Raises
    ------
    ValueError
        Open loop: the input delay moves along more than one direction, or not by a unit step.
    """
    D = np.asarray(directions, dtype=float).reshape(model.nx + model.np_, -1)
    nx, nu = model.nx, model.nu
    has_p = np.any(D[nx:] != 0, axis=0)
    order = np.concatenate([np.flatnonzero(~has_p), np.flatnonzero(has_p)])  # state directions first
    Do = D[:, order]
    n_state_dirs = int(np.count_nonzero(~has_p))
    T = Do[nx:, n_state_dirs:]
    window = 1 if controller is None else _window_size(model, min(float(np.min(r.intervals)) for r in runs))
    nc = 0 if controller is None else controller.n_states
    n_loop = nx + nc + (window - 1) * (nu + 1)
    delay_column = None
    if model.input_delay is not None and controller is None:
        row = T[model.parameter_index(model.input_delay)]
        cols = np.flatnonzero(row)
        if cols.size > 1 or (cols.size and row[cols[0]] != 1.0):
            raise ValueError("run_sensitivities: the input delay must move along one direction, by a unit step")
        delay_column = int(cols[0]) if cols.size else None
    return _SeedLayout(order, Do, n_state_dirs, T, window, nc, n_loop, delay_column)


def _loop_start(model: PlantModel, run: Run, p: np.ndarray, start: np.ndarray, lay: _SeedLayout, controller,
                first) -> tuple[np.ndarray, np.ndarray]:
    """The loop state ``(n_loop,)`` at the run's start and its sensitivity ``(n_loop, nd)`` along the seeds.

    The plant starts at ``start`` along the seeds' state parts; in closed
    loop the controller at ``controller.initial_state`` (not differentiated)
    and the delay buffers at its first command (``first = (r0, uff0)``),
    whose derivative along the seeds starts theirs.
    """
    nx, nu, nc, window = model.nx, model.nu, lay.nc, lay.window
    xl = np.zeros(lay.n_loop)
    xl[:nx] = start
    S = np.zeros((lay.n_loop, lay.seeds.shape[1]))
    S[:nx] = lay.seeds[:nx]
    if controller is not None:
        xl[nx : nx + nc] = controller.initial_state(model, p, start, first[0])
        if window > 1:
            u0, Ju = (np.array(a) for a in _initial_input_jacobian(model, controller, run.dt)(
                xl[nx : nx + nc], start, p, first[0], first[1]))
            xl[nx + nc :] = closed_loop_initial_buffer(model, window, u0.ravel(), run.intervals[0])
            S[nx + nc : nx + nc + nu * (window - 1)] = np.tile(Ju @ lay.seeds, (window - 1, 1))
    return xl, S


def _chained_columns(model: PlantModel, lay: _SeedLayout) -> tuple[int, ...]:
    """Loop-state columns a one-chunk run's sensitivity may be nonzero in: plant states the seeds move, the buffers."""
    seeded = set(np.flatnonzero(np.any(lay.seeds[: model.nx] != 0, axis=1)).tolist())
    return tuple(sorted(seeded | (set(range(model.nx + lay.nc, lay.n_loop)) if lay.window > 1 else set())))


def _all_outputs(model: PlantModel, run: Run, meas: tuple, y: np.ndarray, dy, order: np.ndarray):
    """``(Y, dY)`` over all ``ny`` outputs and in the order of ``directions``: NaN for an output not simulated.

    ``y`` ``(N, nm)`` and ``dy`` ``(N, nm, nd)`` (or None: no seeds) hold the simulated outputs ``meas``,
    their derivatives with the seeds in chunk order ``order``.
    """
    Y = np.full((run.n_samples, model.ny), np.nan)
    Y[:, list(meas)] = y
    dY = np.full((run.n_samples, model.ny, order.size), np.nan)
    if dy is not None:
        seeded = np.empty_like(dy)
        seeded[:, :, order] = dy  # back to the order of ``directions``
        dY[:, list(meas), :] = seeded
    return Y, dY


def run_sensitivities(
    model: PlantModel,
    p,
    runs,
    directions: np.ndarray,
    *,
    weights: np.ndarray,
    x0: dict | None = None,
    controller=None,
    disc: Discretization | None = None,
    jit: bool | str = False,
) -> list[RunSensitivity]:
    """Simulate each run at ``p`` and differentiate its outputs along seed ``directions`` over ``[x0; p]``.

    A seed column with a parameter part becomes a parameter direction of
    the chunk functions (``p = pb + T q`` with ``T`` the parameter parts,
    evaluated at ``q = 0``; its state part starts the sensitivity), one
    without becomes a state direction.  In open loop at most one direction
    may move the input delay, by a unit step.  In closed loop the
    controller starts from ``controller.initial_state`` (not differentiated)
    and the delay buffers from its first command, whose derivative starts
    theirs.

    Parameters
    ----------
    model : PlantModel
    p : array, shape (np,)
        Full parameter vector, model order.
    runs : sequence of Run
    directions : ndarray, shape (nx + np, nd)
        Seed directions over ``[x0; p]``.
    weights : ndarray, shape (ny,)
        Output weights: the outputs simulated are each run's measured ones of positive weight.
    x0 : dict run name -> initial state, optional
        Default: each run's ``x0``.
    controller : Controller, optional
        Closed loop: the controller in the loop, driven by each run's reference and feedforward.
    disc : Discretization, optional
    jit : bool or "auto"

    Returns
    -------
    list of RunSensitivity
    """
    disc = disc or Discretization()
    p = np.asarray(p, dtype=float)
    lay = _seed_layout(model, directions, runs, controller)
    nd = lay.seeds.shape[1]
    L = min(CHUNK_SAMPLES, max(r.n_samples for r in runs)) if runs else 1
    w = np.asarray(weights, dtype=float)
    # every loop state a direction, as a fit's (chained by chain_chunk): a fit's functions are reused; but a long delay
    # buffer (closed-loop Furuta, delay up to 0.2 s at 2 ms: 112 states, 158 000-instruction step): the seeds (direct)
    direct = lay.n_loop > DIRECT_FACTOR * nd
    one_chunk = all(r.n_samples <= L for r in runs)  # each run one chunk: chained from S's nonzero rows only
    columns = _chained_columns(model, lay) if not direct and one_chunk else None
    out = []
    for run in runs:
        meas = tuple(int(i) for i in np.flatnonzero(run.output_mask(model) & (w > 0)))
        funs = chunk_functions(model, run.dt, L, meas, lay.T, lay.n_state_dirs if direct else lay.n_loop, disc=disc,
                               controller=controller, jit=jit, notes=[], delay_column=lay.delay_column,
                               window=lay.window, state_columns=columns)
        start = np.asarray((x0 or {}).get(run.name, run.x0), dtype=float)
        V, dV, first = _run_signals(model, run, p, controller, lay.window, lay.delay_column)
        xl, S = _loop_start(model, run, p, start, lay, controller, first)
        y, u, dy = _simulate_chunks(funs, V, dV, xl, S if nd else None, lay.n_state_dirs, p, lay.T.shape[1],
                                    len(meas), L, model.nu, direct=direct)
        Y, dY = _all_outputs(model, run, meas, y, dy, lay.order)
        out.append(RunSensitivity(run=run, x0=start, y=Y, u=np.asarray(run.u, dtype=float) if controller is None else u,
                                  dy=dY))
    return out


def _simulate_chunks(funs: ChunkFunctions, V, dV, xl, S, n0, p, nq, nm, L, nu, *, direct: bool = False):
    """Outputs ``(N, nm)``, inputs ``(N, nu)`` and (``S`` given) output derivatives ``(N, nm, nd)``, chunk by chunk.

    ``S``: the sensitivity at the start, ``n0`` state-only directions first (:func:`chain_chunk`).
    ``direct``: the functions' directions are these ``n0 + nq`` seeds themselves (built with ``n0``
    state directions): ``S`` is carried through each chunk, no chaining.

    With ``ym = 0`` and ``wt = 1`` the residual+Jacobian function's residual
    ``wt (ym - yhat)`` is ``-yhat`` and its Jacobian ``-d yhat``.
    """
    n = V.shape[0]
    q = np.zeros(nq)
    Ym, Wt = np.zeros((L, nm)), np.ones((L, nm))
    y, u = np.empty((n, nm)), np.empty((n, nu))
    dy = None if S is None else np.empty((n, nm, S.shape[1]))
    nl = xl.size
    with np.errstate(all="ignore"):
        for a in range(0, n, L):
            take = min(L, n - a)
            Vc = V[a : a + take]
            if take < L:
                Vc = np.vstack([Vc, np.repeat(Vc[-1:], L - take, axis=0)])
            if S is None:
                XLh, _, Ys, U = funs.call_residual(xl, Vc, Ym, Wt, p, q)
                xl = XLh.reshape(L, nl)[take - 1]
                y[a : a + take] = Ys.reshape(L, nm)[:take]
            else:
                extra = ()
                if dV is not None:
                    dVc = dV[a : a + take]
                    extra = (np.vstack([dVc, np.zeros((L - take, dVc.shape[1]))]) if take < L else dVc,)
                if direct:  # the seeds themselves, carried through the chunk
                    nd = S.shape[1]
                    xl, Se, R, Jv, U, _ = funs.call_jacobian(xl, np.ascontiguousarray(S.T), Vc, Ym, Wt, p, q, *extra)
                    J = Jv.reshape(L, nd, nm)[:take].transpose(0, 2, 1).reshape(take * nm, nd)
                    S = Se.reshape(nd, nl).T.copy()
                else:
                    nd = nl + nq  # the function's directions: every loop state, then the parameters
                    S0 = np.zeros((nd, nl))  # S^T, C order = S column-major
                    S0[:nl] = np.eye(nl)
                    xl, Se, R, Jv, U, _ = funs.call_jacobian(xl, S0, Vc, Ym, Wt, p, q, *extra)
                    Jk = Jv.reshape(L, nd, nm)[:take].transpose(0, 2, 1).reshape(take * nm, nd)
                    J, S = chain_chunk(S, n0, Se.reshape(nd, nl).T, Jk)
                dy[a : a + take] = -J.reshape(take, nm, S.shape[1])
                y[a : a + take] = -R.reshape(L, nm)[:take]
            u[a : a + take] = U.reshape(L, nu)[:take]
    return y, u, dy
