"""Whole-run simulation of a plant model with CasADi, open or closed loop.

Recorded runs hold a zero-order-hold input: ``u[k]`` acts on
``[t_k, t_{k+1})``, of length ``h_k`` (the recorded interval; a constant
``dt`` on a regular grid).  The step over one interval is the one
discretisation of :mod:`pendid.discretization` (``F(x, u, p, h)``); an input
delay is the one definition of :mod:`pendid.delay` (the mean over the
interval of the delayed held input), applied from a window of past inputs
and intervals, open loop and closed loop alike.  :func:`rollout_function`
maps the step over a whole run with ``mapaccum`` inside CasADi, so a run
costs one CasADi call and its sensitivities come from AD.

Sample convention: ``y[k] = h(x[k], p)`` for ``k = 0 .. N-1``; ``x[0]`` is the
initial state; ``u[:, k]`` is applied between samples ``k`` and ``k+1``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import casadi as ca
import numpy as np

from pendid.accumulate import mapaccum
from pendid.delay import buffered_delayed_input, delay_window, delayed_inputs, sample_intervals
from pendid.discretization import INTEGRATORS, Discretization, fixed_step, step_function
from pendid.errors import ConfigError
from pendid.models.base import Derived, PlantModel

if TYPE_CHECKING:  # pragma: no cover
    from pendid.controllers import Controller

__all__ = [
    "INTEGRATORS",
    "discretize",
    "delayed_inputs",
    "rollout_function",
    "interval_rollout_function",
    "closed_loop_function",
    "interval_closed_loop_function",
    "plant_step",
    "closed_loop_step",
    "closed_loop_initial_buffer",
    "simulate",
    "simulate_closed_loop",
    "SimulationResult",
    "departure",
]


def discretize(model: PlantModel, dt: float, *, method: str | None = None, substeps: int = 4) -> ca.Function:
    """Zero-order-hold step map ``F(x, u, p) -> x_next`` over one sample ``dt`` (s).

    A thin wrapper of :func:`pendid.discretization.fixed_step` (methods and
    the default for stiff models: :mod:`pendid.discretization`).
    """
    return fixed_step(model, Discretization(method, substeps), dt)


def _window_size(model: PlantModel, min_interval: float) -> int:
    """Inputs kept for the input delay (1 without one): :func:`pendid.delay.delay_window`."""
    if model.input_delay is None:
        return 1
    return delay_window(model.parameter(model.input_delay).upper, min_interval)


def plant_step(model: PlantModel, disc: Discretization, window: int) -> ca.Function:
    """``G(x, ubuf, hbuf, h, p) -> x_next``: one interval of the plant with its input delay.

    ``ubuf`` (``nu * window``) holds the current input and the ``window - 1``
    before it, newest first; ``hbuf`` (``window - 1``) the intervals before
    the current one, newest first; ``h`` is the current interval, s.
    Without an input delay ``window`` is 1 and ``hbuf`` empty.
    """
    return model.cached(
        Derived.PLANT_STEP, (disc.resolved(model), int(window)), lambda: _build_plant_step(model, disc, window)
    )


def _build_plant_step(model: PlantModel, disc: Discretization, window: int) -> ca.Function:
    F = step_function(model, disc)
    sym = ca.SX if F.class_name() == "SXFunction" else ca.MX
    x, ub = sym.sym("x", model.nx), sym.sym("ubuf", model.nu * window)
    hb, h, p = sym.sym("hbuf", window - 1), sym.sym("h"), sym.sym("p", model.np_)
    if window > 1:
        delay = p[model.parameter_index(model.input_delay)]
        u = buffered_delayed_input(ca.reshape(ub, model.nu, window), hb, h, delay)
    else:
        u = ub
    return ca.Function("G", [x, ub, hb, h, p], [F(x, u, p, h)], ["x", "ubuf", "hbuf", "h", "p"], ["x_next"])


def _history(M: ca.MX, window: int, first) -> ca.MX:
    """Rows ``[M[:, k]; M[:, k-1]; ...]`` (``window`` blocks) for every column ``k``, ``first`` before the start."""
    n = M.shape[1]
    blocks = []
    for j in range(window):
        if j == 0:
            blocks.append(M)
        else:
            pad = ca.repmat(first, 1, min(j, n))
            blocks.append(ca.horzcat(pad, M[:, : n - j]) if n > j else pad[:, :n])
    return ca.vertcat(*blocks)


#: the longest ``mapaccum`` built in one piece.  CasADi nests a ``mapaccum`` of ``N >= 10**k`` steps k levels
#: deep, which costs far more to build than to evaluate: measured on the Furuta RK4 step (1 232 instructions),
#: 10 ms for 999 steps, 53 ms for 1 000, 0.52 s for 10 000 (its VM evaluation: 0.09 s for 10 500 steps)
ACCUMULATE_BLOCK = 999


def _accumulate(F: ca.Function, name: str, m: int, x0, columns, constants=()) -> list:
    """``F.mapaccum(name, m, [0], [0])(x0, *columns, *constants)`` built as a chain of short ``mapaccum`` blocks.

    Each block of at most :data:`ACCUMULATE_BLOCK` steps starts from the last
    accumulated state of the one before, so the steps, and every number they
    give, are the ones of one long ``mapaccum``; only the building is cheaper.

    Parameters
    ----------
    F : casadi.Function
        ``F(x, *column inputs, *constant inputs) -> (x_next, ...)``.
    m : int
        Steps.
    x0 : casadi.MX
        The accumulated input at the first step.
    columns : sequence of casadi.MX
        Inputs with one column per step (``m`` columns).
    constants : sequence of casadi.MX
        Inputs the same at every step (one column; repeated per block).

    Returns
    -------
    list of casadi.MX
        Every output of ``F`` over the ``m`` steps, one column per step.
    """
    block = min(m, ACCUMULATE_BLOCK)
    full = mapaccum(F, name, block)
    pieces: list[list] = []
    x = x0
    for a in range(0, m, block):
        k = min(block, m - a)
        acc = full if k == block else mapaccum(F, name, k)
        outs = acc(x, *[c[:, a : a + k] for c in columns], *[ca.repmat(c, 1, k) for c in constants])
        outs = list(outs) if isinstance(outs, (list, tuple)) else [outs]
        pieces.append(outs)
        x = outs[0][:, k - 1]
    return [ca.horzcat(*[piece[i] for piece in pieces]) for i in range(len(pieces[0]))]


def interval_rollout_function(
    model: PlantModel, n_samples: int, disc: Discretization, min_interval: float
) -> ca.Function:
    """``sim(x0, U, p, H) -> (X, Y)`` over one run with the per-sample intervals ``H`` (``1 x n_samples``, s).

    ``min_interval`` (s) sizes the input-delay window: no interval of ``H``
    may be shorter.  ``U`` is ``nu x n_samples``; ``X`` is ``nx x n_samples``
    (``X[:, 0] = x0``) and ``Y = h(X)`` is ``ny x n_samples``.
    """
    if n_samples < 2:
        raise ConfigError(f"run length: expected at least 2 samples, found {n_samples}")
    W = _window_size(model, min_interval)
    return model.cached(
        Derived.ROLLOUT, (disc.resolved(model), int(n_samples), W), lambda: _build_rollout(model, n_samples, disc, W)
    )


def _build_rollout(model: PlantModel, n_samples: int, disc: Discretization, W: int) -> ca.Function:
    G = plant_step(model, disc, W)
    m = n_samples - 1
    x0 = ca.MX.sym("x0", model.nx)
    U = ca.MX.sym("U", model.nu, n_samples)
    p = ca.MX.sym("p", model.np_)
    H = ca.MX.sym("H", 1, n_samples)
    Ub = _history(U[:, :m], W, U[:, 0])
    Hb = _history(H[:, :m], W, H[:, 0])[1:, :] if W > 1 else ca.MX(0, m)
    (Xn,) = _accumulate(G, "acc", m, x0, [Ub, Hb, H[:, :m]], [p])
    X = ca.horzcat(x0, Xn)
    Y = model.h.map(n_samples)(X, ca.repmat(p, 1, n_samples))
    return ca.Function("sim", [x0, U, p, H], [X, Y], ["x0", "U", "p", "H"], ["X", "Y"])


def rollout_function(
    model: PlantModel,
    dt: float,
    n_samples: int,
    *,
    method: str | None = None,
    substeps: int = 4,
) -> ca.Function:
    """``sim(x0, U, p) -> (X, Y)`` over one run of ``n_samples`` samples ``dt`` s apart.

    :func:`interval_rollout_function` with every interval ``dt``.
    """
    disc = Discretization(method, substeps)
    if not dt > 0:
        raise ConfigError(f"dt: expected a positive sampling period, found {dt!r}")
    return model.cached(
        Derived.FIXED_ROLLOUT,
        (disc.resolved(model), float(dt), int(n_samples)),
        lambda: _build_fixed_rollout(model, dt, n_samples, disc),
    )


def _build_fixed_rollout(model: PlantModel, dt: float, n_samples: int, disc: Discretization) -> ca.Function:
    sim = interval_rollout_function(model, n_samples, disc, dt)
    x0, U, p = ca.MX.sym("x0", model.nx), ca.MX.sym("U", model.nu, n_samples), ca.MX.sym("p", model.np_)
    X, Y = sim(x0, U, p, ca.DM.ones(1, n_samples) * float(dt))
    return ca.Function("sim", [x0, U, p], [X, Y], ["x0", "U", "p"], ["X", "Y"])


def closed_loop_step(
    model: PlantModel, controller: "Controller", dt: float, disc: Discretization, window: int
) -> ca.Function:
    """``cl_step(z, v, p) -> (z_next, u)``: one sample of plant and controller.

    The loop state is ``z = [x; c; ubuf; hbuf]``: plant state, controller
    state, and (with an input delay, ``window > 1``) the ``window - 1``
    previous inputs (newest first) and their intervals; the exogenous data
    ``v = [r; uff; h]`` are the reference, the feedforward and the interval
    to the next sample (s).  ``u`` is the controller's saturated output at
    the sample.  SX when the plant's step is SX.
    """
    key = (disc.resolved(model), float(dt), int(window), id(controller), repr(controller.describe()))
    # the controller is kept beside the function, alive, so that its id stays its own
    def build():
        return controller, _build_closed_loop_step(model, controller, dt, disc, window)

    return model.cached(Derived.CLOSED_LOOP_STEP, key, build)[1]


def _build_closed_loop_step(
    model: PlantModel, controller: "Controller", dt: float, disc: Discretization, window: int
) -> ca.Function:
    G = plant_step(model, disc, window)
    sym = ca.SX if G.class_name() == "SXFunction" else ca.MX
    ctrl = controller.step_function(model, dt)
    nr, nc, nu, W = controller.n_reference(model), controller.n_states, model.nu, int(window)
    x, c = sym.sym("x", model.nx), sym.sym("c", nc)
    ub, hb = sym.sym("ubuf", nu * (W - 1)), sym.sym("hbuf", W - 1)
    r, uff, h, p = sym.sym("r", nr), sym.sym("uff", nu), sym.sym("h"), sym.sym("p", model.np_)
    c_next, u = ctrl(c, model.h(x, p), x, r, uff)
    ubuf = ca.vertcat(u, ub)  # the current input first
    x_next = G(x, ubuf, hb, h, p)
    buf_next = ca.vertcat(ubuf[: nu * (W - 1), 0], ca.vertcat(h, hb)[: W - 1, 0]) if W > 1 else sym(0, 1)
    z_next = ca.vertcat(x_next, c_next, buf_next)
    return ca.Function("cl_step", [ca.vertcat(x, c, ub, hb), ca.vertcat(r, uff, h), p], [z_next, u])


def closed_loop_initial_buffer(model: PlantModel, window: int, u_first: np.ndarray, h_first: float) -> np.ndarray:
    """Delay buffers at the first sample: the first commanded input held before the run, intervals ``h_first``."""
    W = int(window)
    return np.concatenate([np.tile(np.asarray(u_first, dtype=float).reshape(-1), W - 1), np.full(W - 1, float(h_first))])


def interval_closed_loop_function(
    model: PlantModel,
    controller: "Controller",
    dt: float,
    n_samples: int,
    disc: Discretization,
    min_interval: float,
) -> ca.Function:
    """``sim(x0, c0, R, Uff, p, H) -> (X, Y, U)`` with ``controller`` in the loop, intervals ``H`` (s).

    At each sample the controller (discretised for its own period ``dt``)
    sees the model's outputs ``y[k]`` (and, for state feedback, the state),
    the reference ``R[:, k]`` and the feedforward ``Uff[:, k]``; its
    saturated output ``U[:, k]`` drives the plant over the next interval
    ``H[k]``, delayed by ``model.input_delay`` (:mod:`pendid.delay`, from a
    buffer of past inputs and intervals in the loop state; before the run
    the first commanded input is taken as held, as in open loop).  ``U`` is
    the controller's output before the delay.
    """
    W = _window_size(model, min_interval)
    step = closed_loop_step(model, controller, dt, disc, W)
    ctrl = controller.step_function(model, dt)
    nr = controller.n_reference(model)
    nc = controller.n_states
    nu = model.nu
    m = n_samples - 1
    x0, c0 = ca.MX.sym("x0", model.nx), ca.MX.sym("c0", nc)
    R, Uff = ca.MX.sym("R", nr, n_samples), ca.MX.sym("Uff", nu, n_samples)
    ps, H = ca.MX.sym("p", model.np_), ca.MX.sym("H", 1, n_samples)
    if W > 1:
        _, u_first = ctrl(c0, model.h(x0, ps), x0, R[:, 0], Uff[:, 0])
        buf0 = ca.vertcat(ca.repmat(u_first, W - 1, 1), ca.repmat(H[0, 0], W - 1, 1))
    else:
        buf0 = ca.MX(0, 1)
    Z, Uc = _accumulate(step, "cl_acc", m, ca.vertcat(x0, c0, buf0), [ca.vertcat(R, Uff, H)[:, :m]], [ps])
    X = ca.horzcat(x0, Z[: model.nx, :])
    Cs = ca.horzcat(c0, Z[model.nx : model.nx + nc, :])
    Y = model.h.map(n_samples)(X, ca.repmat(ps, 1, n_samples))
    # the input at the last sample, for a full-length record
    _, u_last = ctrl(Cs[:, -1], Y[:, -1], X[:, -1], R[:, -1], Uff[:, -1])
    U = ca.horzcat(Uc, u_last)
    return ca.Function(
        "cl_sim", [x0, c0, R, Uff, ps, H], [X, Y, U], ["x0", "c0", "R", "Uff", "p", "H"], ["X", "Y", "U"]
    )


def closed_loop_function(
    model: PlantModel,
    controller: "Controller",
    dt: float,
    n_samples: int,
    *,
    method: str | None = None,
    substeps: int = 4,
) -> ca.Function:
    """``sim(x0, c0, R, Uff, p) -> (X, Y, U)``: :func:`interval_closed_loop_function` with every interval ``dt``."""
    sim = interval_closed_loop_function(model, controller, dt, n_samples, Discretization(method, substeps), dt)
    nr, nc = controller.n_reference(model), controller.n_states
    x0, c0 = ca.MX.sym("x0", model.nx), ca.MX.sym("c0", nc)
    R, Uff = ca.MX.sym("R", nr, n_samples), ca.MX.sym("Uff", model.nu, n_samples)
    ps = ca.MX.sym("p", model.np_)
    X, Y, U = sim(x0, c0, R, Uff, ps, ca.DM.ones(1, n_samples) * float(dt))
    return ca.Function("cl_sim", [x0, c0, R, Uff, ps], [X, Y, U], ["x0", "c0", "R", "Uff", "p"], ["X", "Y", "U"])


def _intervals(dt: float, intervals, n: int) -> np.ndarray | None:
    """Per-sample intervals (n,) from ``intervals`` (n - 1 or n values), or None for a uniform ``dt``."""
    if intervals is None:
        return None
    h = np.asarray(intervals, dtype=float).reshape(-1)
    if h.size == n - 1:
        h = sample_intervals(np.concatenate([[0.0], np.cumsum(h)]), n)
    if h.size != n or not np.all(h > 0):
        raise ConfigError(f"simulate: expected {n - 1} positive sample intervals, found {h.size}")
    return h


@dataclass(frozen=True)
class SimulationResult:
    """States, outputs and inputs of one simulated run.

    Attributes
    ----------
    t : ndarray, shape (N,)
    x : ndarray, shape (N, nx)
    y : ndarray, shape (N, ny)
    u : ndarray, shape (N, nu)
        Input that drove the plant (after the controller and its saturation).
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    u: np.ndarray

    @property
    def diverged(self) -> bool:
        return not (np.all(np.isfinite(self.x)) and np.all(np.isfinite(self.y)))


def departure(t: np.ndarray, y_sim: np.ndarray, y_measured: np.ndarray, names: Sequence[str],
              recorded: np.ndarray | None = None) -> dict[str, str]:
    """Outputs whose simulation left what the run recorded: output name -> when and how (empty: none did).

    A simulated output *departs* when it stops being finite, or when it
    leaves the recorded range ``[min, max]`` of that output by more than the
    range's own width (``max - min``): a pendulum balanced within +-0.05 rad
    that the model lets fall leaves it at once, a model that is merely off
    by a few per cent does not.  Outputs not measured (all NaN) are not judged.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times, s.
    y_sim, y_measured : ndarray, shape (N, ny)
    names : sequence of str
        Output names, model order.
    recorded : ndarray, shape (M, ny), optional
        The measurements whose range counts (default ``y_measured``): the
        whole recorded run for one piece of a split run.
    """
    out: dict[str, str] = {}
    rec = y_measured if recorded is None else recorded
    for i, name in enumerate(names):
        ym = rec[:, i]
        ym = ym[np.isfinite(ym)]
        if ym.size == 0:
            continue
        lo, hi = float(ym.min()), float(ym.max())
        width = hi - lo
        ys = y_sim[:, i]
        bad = ~np.isfinite(ys) | (ys < lo - width) | (ys > hi + width)
        if np.any(bad):
            k = int(np.argmax(bad))
            what = "is no longer finite" if not np.isfinite(ys[k]) else (
                f"reaches {ys[k]:.4g}, outside the recorded range [{lo:.4g}, {hi:.4g}] by more than its width")
            out[name] = f"{what} at t = {t[k] - t[0]:.4g} s"
    return out


def simulate(
    model: PlantModel,
    p: Sequence[float],
    x0: Sequence[float],
    u: np.ndarray,
    dt: float,
    *,
    method: str | None = None,
    substeps: int = 4,
    intervals: np.ndarray | None = None,
) -> SimulationResult:
    """Open-loop simulation over a whole run.

    Parameters
    ----------
    u : ndarray, shape (N, nu) or (N,)
        Zero-order-hold input, one row per sample.
    dt : float
        Sampling period in s.
    intervals : ndarray, shape (N - 1,), optional
        The recorded sample intervals ``t[k+1] - t[k]`` (s) of a run with
        irregular time stamps; default: every interval ``dt``.
    """
    u = np.asarray(u, dtype=float)
    if u.ndim == 1:
        u = u[:, None]
    n = u.shape[0]
    if u.shape[1] != model.nu:
        raise ConfigError(f"simulate: model {model.name} has {model.nu} inputs, found {u.shape[1]} columns")
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    if x0.size != model.nx:
        raise ConfigError(f"simulate: model {model.name} has {model.nx} states, initial state has {x0.size}")
    p = np.asarray(p, dtype=float)
    h = _intervals(dt, intervals, n)
    if h is None:
        X, Y = rollout_function(model, dt, n, method=method, substeps=substeps)(x0, u.T, p)
        t = np.arange(n) * dt
    else:
        fun = interval_rollout_function(model, n, Discretization(method, substeps), float(np.min(h)))
        X, Y = fun(x0, u.T, p, h[None, :])
        t = np.concatenate([[0.0], np.cumsum(h[:-1])])
    return SimulationResult(t=t, x=np.array(X).T, y=np.array(Y).T, u=u)


def simulate_closed_loop(
    model: PlantModel,
    controller: "Controller",
    p: Sequence[float],
    x0: Sequence[float],
    dt: float,
    n_samples: int,
    *,
    reference: np.ndarray | None = None,
    feedforward: np.ndarray | None = None,
    c0: Sequence[float] | None = None,
    method: str | None = None,
    substeps: int = 4,
    intervals: np.ndarray | None = None,
) -> SimulationResult:
    """Closed-loop simulation with ``controller`` (see :func:`interval_closed_loop_function`).

    ``dt`` is the controller's period; ``intervals`` (``n_samples - 1``
    values, s) the recorded sample intervals (default: every one ``dt``).
    """
    nr = controller.n_reference(model)
    R = np.zeros((n_samples, nr)) if reference is None else np.asarray(reference, dtype=float).reshape(n_samples, nr)
    Uff = (
        np.zeros((n_samples, model.nu))
        if feedforward is None
        else np.asarray(feedforward, dtype=float).reshape(n_samples, model.nu)
    )
    p = np.asarray(p, dtype=float)
    if c0 is None:
        c0 = controller.initial_state(model, p, x0, R[0])
    c0 = np.asarray(c0, dtype=float)
    h = _intervals(dt, intervals, n_samples)
    if h is None:
        fun = closed_loop_function(model, controller, dt, n_samples, method=method, substeps=substeps)
        X, Y, U = fun(np.asarray(x0, dtype=float), c0, R.T, Uff.T, p)
        t = np.arange(n_samples) * dt
    else:
        disc = Discretization(method, substeps)
        fun = interval_closed_loop_function(model, controller, dt, n_samples, disc, float(np.min(h)))
        X, Y, U = fun(np.asarray(x0, dtype=float), c0, R.T, Uff.T, p, h[None, :])
        t = np.concatenate([[0.0], np.cumsum(h[:-1])])
    return SimulationResult(t=t, x=np.array(X).T, y=np.array(Y).T, u=np.array(U).T)


# ``pendid.simulate`` is this module once anything imports it: callable as :func:`simulate` all the same
import sys as _sys  # noqa: E402

from pendid._callable import callable_package as _callable_package  # noqa: E402

_callable_package(_sys.modules[__name__], simulate)
