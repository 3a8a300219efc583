"""Simulated outputs of recorded runs and their forward sensitivities, by CasADi AD.

The score tests of :mod:`pendid.diagnose.score` need, at the base fit, the
Jacobian of every run's simulated outputs with respect to a few parameters
(the base model's free ones, a candidate effect's) and the estimated initial
states.  :func:`run_sensitivities` builds one CasADi function per run shape
that simulates the whole run (open loop with
:func:`pendid.simulate.rollout_function`, or closed loop with
:func:`pendid.simulate.closed_loop_function`) and returns the directional
derivatives ``dY/dz D`` for a seed matrix ``D`` over ``z = [x0; p]``:
forward-mode AD.  In open loop the sensitivities are propagated sample by
sample, ``S[k+1] = F_x S[k] + F_p D_p``, ``dy[k] = h_x S[k] + h_p D_p``, with
the Jacobians of one discretised step (:func:`pendid.simulate.discretize`) by
CasADi's AD on its SX expression, mapped over the run with ``mapaccum`` (as
:class:`pendid.identify.Problem` does); in closed loop CasADi differentiates
the whole :func:`pendid.simulate.closed_loop_function` (``casadi.jtimes``).
Nothing is differentiated by hand; an input delay is differentiated through
the simulator's interpolation of the delayed input
(:func:`pendid.simulate.delayed_inputs` applied to a window of the last
inputs; one-sided derivative at whole samples).

The weighted residual rows are ``sqrt(w_o) (y_o[k] - yhat_o[k])`` over the
measured, finite samples, sample-major (all outputs of sample 0, then of
sample 1, ...), as in :class:`pendid.identify.Problem`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import casadi as ca
import numpy as np

from pendid.config import SimulationConfig
from pendid.data import Run
from pendid.models.base import Derived, PlantModel
from pendid.simulate import closed_loop_function, delayed_inputs, discretize, rollout_function

if TYPE_CHECKING:  # pragma: no cover
    from pendid.controllers import Controller

__all__ = ["RunSensitivity", "run_sensitivities", "weighted_rows"]


@dataclass
class RunSensitivity:
    """One run simulated from ``x0`` with parameters ``p``, and the output derivatives.

    Attributes
    ----------
    run : Run
    x0 : ndarray, shape (nx,)
    x : ndarray, shape (N, nx)
        Simulated states.
    y : ndarray, shape (N, ny)
        Simulated outputs.
    u : ndarray, shape (N, nu)
        Input that drove the simulated plant (closed loop: the controller's output).
    dy : ndarray, shape (N, ny, nd)
        ``d y / d z`` along each seed direction (``z = [x0; p]``).
    """

    run: Run
    x0: np.ndarray
    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    dy: np.ndarray


def _delay_window(model: PlantModel, dt: float) -> int:
    """Number of past inputs the delayed input needs (``jmax`` of :func:`pendid.simulate.delayed_inputs`)."""
    if model.input_delay is None:
        return 0
    return int(np.ceil(model.parameter(model.input_delay).upper / dt)) + 1


#: samples per call of the open-loop sensitivity function (one compiled length serves every run)
CHUNK = 256


def _open_loop_step(model: PlantModel, dt: float, nd: int, n: int, sim: SimulationConfig) -> ca.Function:
    """``mapaccum`` over ``n`` samples of one step with sensitivities (open loop).

    Inputs ``(z0, W, p, Dp)``: ``z = [x; vec(S)]`` with ``S`` (nx, nd); ``W``
    (nu (jmax + 1), n) the window of the current and past inputs of each
    sample (oldest first); ``p`` and ``Dp`` (np, nd) repeated per sample.
    Outputs ``(Z, [y; vec(dy)])`` per sample.
    """
    key = (float(dt), int(nd), int(n), sim.integrator, int(sim.substeps))
    return model.cached(Derived.DIAGNOSE_STEP, key, lambda: _build_open_loop_step(model, dt, nd, n, sim))


def _build_open_loop_step(model: PlantModel, dt: float, nd: int, n: int, sim: SimulationConfig) -> ca.Function:
    F = discretize(model, dt, method=sim.integrator, substeps=sim.substeps)
    jmax = _delay_window(model, dt)
    sym = ca.SX if F.class_name() == "SXFunction" else ca.MX
    x = sym.sym("x", model.nx)
    S = sym.sym("S", model.nx, nd)
    W = sym.sym("W", model.nu * (jmax + 1))
    p = sym.sym("p", model.np_)
    Dp = sym.sym("Dp", model.np_, nd)
    Wm = ca.reshape(W, model.nu, jmax + 1)
    if model.input_delay is not None:
        delay = p[model.parameter_index(model.input_delay)]
        u = delayed_inputs(Wm, delay, dt, model.parameter(model.input_delay).upper)[:, jmax]
    else:
        u = Wm[:, 0]
    x_next = F(x, u, p)
    y = model.h(x, p)
    if nd:
        S_next = ca.mtimes(ca.jacobian(x_next, x), S) + ca.mtimes(ca.jacobian(x_next, p), Dp)
        dy = ca.mtimes(ca.jacobian(y, x), S) + ca.mtimes(ca.jacobian(y, p), Dp)
        z, z_next, out = ca.vertcat(x, ca.vec(S)), ca.vertcat(x_next, ca.vec(S_next)), ca.vertcat(y, ca.vec(dy))
    else:
        z, z_next, out = x, x_next, y
    step = ca.Function("diagnose_step", [z, W, p, ca.vec(Dp)], [z_next, out])
    return step.mapaccum("diagnose_acc", n)


def _input_windows(u: np.ndarray, jmax: int) -> np.ndarray:
    """``(nu (jmax + 1), n)``: for each sample the inputs ``u[k - jmax] .. u[k]`` (first input held before the start)."""
    n, nu = u.shape
    padded = np.vstack([np.repeat(u[:1], jmax, axis=0), u]) if jmax else u
    cols = [padded[j : j + n].T for j in range(jmax + 1)]  # oldest first
    return np.vstack(cols)


def _sensitivity_function(model: PlantModel, dt: float, n: int, nd: int, controller, sim: SimulationConfig) -> ca.Function:
    key = (float(dt), int(n), int(nd), sim.integrator, int(sim.substeps), None if controller is None else id(controller))
    return model.cached(
        Derived.DIAGNOSE_SENSITIVITY, key, lambda: _build_sensitivity_function(model, dt, n, nd, controller, sim)
    )


def _build_sensitivity_function(
    model: PlantModel, dt: float, n: int, nd: int, controller, sim: SimulationConfig
) -> ca.Function:
    x0 = ca.MX.sym("x0", model.nx)
    p = ca.MX.sym("p", model.np_)
    D = ca.MX.sym("D", model.nx + model.np_, nd)
    if controller is None:  # (the open-loop path uses _open_loop_step; kept for checks)
        U = ca.MX.sym("U", model.nu, n)
        X, Y = rollout_function(model, dt, n, method=sim.integrator, substeps=sim.substeps)(x0, U, p)
        ins = [x0, U, p, D]
        Uout = U
    else:
        nc = controller.n_states
        nr = controller.n_reference(model)
        c0 = ca.MX.sym("c0", nc)
        R = ca.MX.sym("R", nr, n)
        Uff = ca.MX.sym("Uff", model.nu, n)
        fun = closed_loop_function(model, controller, dt, n, method=sim.integrator, substeps=sim.substeps)
        X, Y, Uout = fun(x0, c0, R, Uff, p)
        ins = [x0, c0, R, Uff, p, D]
    dY = ca.jtimes(ca.vec(Y), ca.vertcat(x0, p), D) if nd else ca.MX(model.ny * n, 0)
    return ca.Function("diagnose_sens", ins, [X, Y, Uout, dY])


def run_sensitivities(
    model: PlantModel,
    p: Sequence[float],
    runs: Sequence[Run],
    directions: np.ndarray,
    *,
    x0: dict[str, np.ndarray] | None = None,
    controller: "Controller | None" = None,
    simulation: SimulationConfig | None = None,
) -> list[RunSensitivity]:
    """Simulate each run and differentiate its outputs along ``directions``.

    Parameters
    ----------
    model : PlantModel
    p : array, shape (np,)
        Full parameter vector, model order.
    runs : sequence of Run
    directions : ndarray, shape (nx + np, nd) or (n_runs, nx + np, nd)
        Seed directions over ``[x0; p]`` (one set for all runs, or one per run).
    x0 : dict run name -> initial state, optional
        Default: each run's ``x0``.
    controller : Controller, optional
        Closed loop: the controller in the loop, driven by each run's reference
        and feedforward; its initial state from ``controller.initial_state``.
    simulation : SimulationConfig, optional

    Returns
    -------
    list of RunSensitivity
    """
    sim = simulation or SimulationConfig()
    p = np.asarray(p, dtype=float)
    D_all = np.asarray(directions, dtype=float)
    out = []
    for k, run in enumerate(runs):
        D = D_all[k] if D_all.ndim == 3 else D_all
        nd = D.shape[1]
        start = np.asarray((x0 or {}).get(run.name, run.x0), dtype=float)
        n = run.n_samples
        if controller is None:
            nx = model.nx
            L = min(CHUNK, n)
            fun = _open_loop_step(model, run.dt, nd, L, sim)
            jmax = _delay_window(model, run.dt)
            Wd = _input_windows(np.asarray(run.u, dtype=float), jmax)
            z = np.concatenate([start, D[:nx].ravel(order="F")]) if nd else start
            Dp = D[nx:].ravel(order="F")
            P, DP = np.repeat(p[:, None], L, axis=1), np.repeat(Dp[:, None], L, axis=1)
            Zs, Os = [], []
            with np.errstate(all="ignore"):
                for a in range(0, n, L):
                    take = min(L, n - a)
                    W = Wd[:, a : a + take]
                    if take < L:
                        W = np.hstack([W, np.repeat(W[:, -1:], L - take, axis=1)])
                    Zc, Oc = fun(z, W, P, DP)
                    Zc, Oc = np.array(Zc)[:, :take], np.array(Oc)[:, :take]
                    Zs.append(Zc)
                    Os.append(Oc)
                    z = Zc[:, -1]
            Z, O = np.hstack(Zs), np.hstack(Os)
            x = np.vstack([start[None, :], Z[:nx, : n - 1].T])
            y = O[: model.ny].T
            dy = O[model.ny :].T.reshape(n, model.ny, nd, order="F") if nd else np.zeros((n, model.ny, 0))
            out.append(RunSensitivity(run=run, x0=start, x=x, y=y, u=np.asarray(run.u, dtype=float), dy=dy))
            continue
        fun = _sensitivity_function(model, run.dt, n, nd, controller, sim)
        nr = controller.n_reference(model)
        names = controller.reference_names(model)
        R = run.reference_for(names) if run.reference is not None else np.zeros((n, nr))
        Uff = np.zeros((n, model.nu)) if run.feedforward is None else np.asarray(run.feedforward, dtype=float)
        c0 = controller.initial_state(model, p, start, R[0])
        with np.errstate(all="ignore"):
            X, Y, U, dY = fun(start, np.asarray(c0, dtype=float), R.T, Uff.T, p, D)
        dy = np.array(dY).reshape(n, model.ny, nd) if nd else np.zeros((n, model.ny, 0))
        # vec(Y) is column-major over (ny, n): sample-major rows of ny outputs
        out.append(RunSensitivity(run=run, x0=start, x=np.array(X).T, y=np.array(Y).T, u=np.array(U).T, dy=dy))
    return out


def weighted_rows(model: PlantModel, sens: RunSensitivity, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted residual rows, their Jacobian rows, and the (sample, output) index of each row.

    Returns
    -------
    r : ndarray, shape (m,)
        ``sqrt(w_o) (y - yhat)`` over measured, finite samples with positive weight.
    J : ndarray, shape (m, nd)
        ``sqrt(w_o) d yhat / d z`` along the seed directions (the Jacobian of
        the *simulated* output, so that a positive step along a direction
        moves ``yhat`` towards ``y`` when ``r . J > 0``).
    index : ndarray of int, shape (m, 2)
        Sample and output of each row.
    """
    run = sens.run
    w = np.asarray(weights, dtype=float)
    mask = run.output_mask(model) & (w > 0)
    valid = np.isfinite(run.y) & mask[None, :]
    sw = np.sqrt(np.where(w > 0, w, 0.0))
    R = (run.y - sens.y) * sw[None, :]
    Jfull = sens.dy * sw[None, :, None]
    idx = np.argwhere(valid)  # sample-major order
    r = R[valid]
    J = Jfull[valid]
    return r, J, idx
