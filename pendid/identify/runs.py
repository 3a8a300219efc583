"""The data side of identification: each training run turned into the problem's signals.

A run gives the problem its exogenous data ``V`` (the recorded input, or in
closed loop the reference and feedforward, and the sampling intervals), its
measured outputs and residual weights, a reconstruction of the states from
the measurements (for scaling and for multiple shooting's segment starts),
and the initial *loop state*: the plant state, then the controller's state,
then (closed loop with an input delay) the delay buffers.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from pendid.data import Run
from pendid.delay import delayed_input_and_derivative
from pendid.errors import ConfigError
from pendid.identify.parameters import ParameterSet
from pendid.models.base import Derived, PlantModel
from pendid.simulate import closed_loop_initial_buffer

__all__ = [
    "RunSetup",
    "setup_run",
    "output_state_map",
    "state_guess",
    "run_reference",
    "controller_initial_state",
]


def output_state_map(model: PlantModel) -> dict[int, int]:
    """``{state index: output index}`` for outputs that are exactly one state (``y_i = x_j``)."""
    return model.cached(Derived.OUTPUT_STATE_MAP, None, lambda: _build_output_state_map(model))


def _build_output_state_map(model: PlantModel) -> dict[int, int]:
    jac = ca.Function("jh", [model.x, model.p], [ca.jacobian(model.y, model.x), model.y])
    rng = np.random.default_rng(0)
    xr = rng.normal(size=model.nx)
    J, yr = (np.array(v) for v in jac(xr, model.nominal))
    found: dict[int, int] = {}
    for i in range(model.ny):
        nonzero = np.flatnonzero(np.abs(J[i]) > 1e-12)
        if nonzero.size == 1 and abs(J[i, nonzero[0]] - 1.0) < 1e-12 and abs(yr[i, 0] - xr[nonzero[0]]) < 1e-9:
            found.setdefault(int(nonzero[0]), i)
    return found


def state_guess(model: PlantModel, run: Run) -> np.ndarray:
    """States reconstructed from a run's measurements, shape (N, nx); NaN where unknown.

    A state that an output measures directly is that output; the velocity of a
    joint whose position is measured is the derivative of a local quadratic
    (Savitzky-Golay) fit over about 20 ms (at least 5 samples).  A sample a
    mask excludes (NaN, :mod:`pendid.masks`) leaves the state NaN there, and
    the velocity NaN wherever its fit window holds one.
    """
    from scipy.signal import savgol_filter

    n = run.n_samples
    guess = np.full((n, model.nx), np.nan)
    measured = run.output_mask(model)
    smap = {j: i for j, i in output_state_map(model).items() if measured[i]}
    for j, i in smap.items():
        guess[:, j] = run.y[:, i]
    names = model.state_names
    window = max(5, 2 * int(round(0.01 / run.dt)) + 1)
    for joint in model.joints:
        if joint.velocity not in names or joint.position not in names:
            continue
        jp, jv = names.index(joint.position), names.index(joint.velocity)
        known = np.isfinite(guess[:, jp]) if jp in smap else np.zeros(n, dtype=bool)
        if known.sum() >= 2 and np.all(np.isnan(guess[:, jv])):
            w = min(window, n if n % 2 == 1 else n - 1)
            if w >= 3:
                k = np.arange(n)
                position = np.interp(k, k[known], guess[known, jp])  # bridges masked samples for the filter
                velocity = savgol_filter(position, w, min(2, w - 1), deriv=1, delta=run.dt)
                if not known.all():
                    near_masked = np.convolve((~known).astype(float), np.ones(w), mode="same") > 0
                    velocity[near_masked] = np.nan
                guess[:, jv] = velocity
    return guess


def run_reference(run: Run, controller, model: PlantModel) -> np.ndarray:
    """A run's reference in the controller's order, shape (N, nr); zeros where not recorded."""
    n = run.n_samples
    names = list(controller.reference_names(model))
    if run.reference is None:
        return np.zeros((n, len(names)))
    recorded = tuple(getattr(run, "reference_names", ()) or ())
    if recorded:
        unknown = [r for r in recorded if r not in names]
        if unknown:
            raise ConfigError(
                f"run {run.name}: reference {', '.join(unknown)} is not one of the controller's "
                f"({', '.join(names)})"
            )
        return run.reference_for(names)
    R = np.asarray(run.reference, dtype=float)
    if R.shape != (n, len(names)):
        raise ConfigError(
            f"run {run.name}: the controller needs {len(names)} reference signal(s) ({', '.join(names)}), "
            f"the run has {R.shape[1] if R.ndim == 2 else 0}"
        )
    return R




@dataclass
class RunSetup:
    """One training run, on its exogenous signals and residual weights."""

    run: Run
    V: np.ndarray  # (nv, N) exogenous: inputs, or [reference; feedforward]
    Ym: np.ndarray  # (nm, N) measured outputs (0 where missing)
    Wt: np.ndarray  # (nm, N) sqrt weight per sample (0 where missing)
    meas: tuple[int, ...]
    loop0: np.ndarray  # (n_loop_states,) initial loop state (plant, then controller, then delay buffers)
    guess: np.ndarray  # (N, n_loop_states) loop-state reconstruction (NaN where unknown)
    segments: list[tuple[int, int]]  # (start, length) in samples
    U_raw: np.ndarray | None = None  # (N, nu) recorded input (open loop), before any delay
    z_offset: int = 0  # first index of this run's segment states (k >= 1) in the decision vector z

    def __post_init__(self) -> None:
        # row-major copies: a block of samples is then contiguous memory in CasADi's layout
        self.Vr = np.ascontiguousarray(self.V.T)
        self.Yr = np.ascontiguousarray(self.Ym.T)
        self.Wr = np.ascontiguousarray(self.Wt.T)
        self.dVr: np.ndarray | None = None  # d(delayed input)/d(delay), when the delay is free



def setup_run(
    model: PlantModel, run: Run, weights, controller, n_loop_states: int, shooting: str, segment_length: float,
    params: ParameterSet, window: int = 1,
) -> RunSetup:
    """One training run's signals for the problem: exogenous data, measurements, weights, guesses, segments.

    ``n_loop_states`` is the size of the simulated loop state (plant, then
    controller, then input-delay buffers); ``window`` the closed loop's
    input-delay buffer (:func:`pendid.simulate.closed_loop_step`);
    ``segment_length`` in s (multiple shooting).
    """
    n = run.n_samples
    if run.u.shape != (n, model.nu) or run.y.shape != (n, model.ny):
        raise ConfigError(
            f"run {run.name}: expected u of shape ({n}, {model.nu}) and y of shape ({n}, {model.ny}), "
            f"found {run.u.shape} and {run.y.shape}"
        )
    meas_mask = run.output_mask(model) & (np.asarray(weights) > 0)
    meas = tuple(int(i) for i in np.flatnonzero(meas_mask))
    if not meas:
        raise ConfigError(f"run {run.name}: no measured output with a positive weight")
    Y = run.y[:, meas].T.copy()
    finite = np.isfinite(Y)
    Wt = np.sqrt(np.asarray(weights, dtype=float)[list(meas)])[:, None] * finite
    Y[~finite] = 0.0
    U_raw = None
    H = np.asarray(run.intervals, dtype=float)[None, :]  # the recorded interval after each sample, s
    if controller is None:
        U = np.asarray(run.u, dtype=float)
        U_raw = U.copy()
        if model.input_delay is not None:
            delay = params.values[model.parameter_index(model.input_delay)]
            U, _ = delayed_input_and_derivative(U, delay, run.timing, model.parameter(model.input_delay).upper)
        V = np.vstack([U.T, H])
    else:
        R = run_reference(run, controller, model)
        Uff = np.zeros((n, model.nu)) if run.feedforward is None else np.asarray(run.feedforward, dtype=float)
        V = np.vstack([R.T, Uff.T, H])
    if not np.all(np.isfinite(V)):
        raise ConfigError(f"run {run.name}: input, reference or feedforward contains NaN")
    nx, nc = model.nx, 0 if controller is None else controller.n_states
    guess = np.full((n, n_loop_states), np.nan)
    guess[:, :nx] = state_guess(model, run)
    if nc:
        guess[:, nx : nx + nc] = _controller_state_guess(model, controller, run, V, Y, meas)
    loop0 = np.zeros(n_loop_states)
    loop0[:nx] = run.x0
    if nc:
        loop0[nx : nx + nc] = controller_initial_state(model, controller, run)
    if window > 1:
        # the delay buffers: the first commanded input held before the run (as simulate does)
        nr = controller.n_reference(model)
        ctrl = controller.step_function(model, run.dt)
        y0 = model.h(run.x0, params.values)
        _, u_first = ctrl(loop0[nx : nx + nc], y0, run.x0, V[:nr, 0], V[nr : nr + model.nu, 0])
        loop0[nx + nc :] = closed_loop_initial_buffer(model, window, np.array(u_first).ravel(), run.intervals[0])
        nb = (window - 1) * model.nu
        for k in range(n):  # the interval buffer is known data
            past = run.intervals[max(k - window + 1, 0) : k][::-1]
            guess[k, nx + nc + nb :] = np.concatenate([past, np.full(window - 1 - past.size, run.intervals[0])])
    if shooting == "single":
        segments = [(0, n)]
    else:
        seg = max(2, int(round(segment_length / run.dt)))  # in samples of the nominal period
        starts = list(range(0, n, seg))
        if len(starts) > 1 and n - starts[-1] < 2:
            starts.pop()
        segments = [(a, (starts[i + 1] if i + 1 < len(starts) else n) - a) for i, a in enumerate(starts)]
    return RunSetup(run=run, V=V, Ym=Y, Wt=Wt, meas=meas, loop0=loop0, guess=guess, segments=segments, U_raw=U_raw)


def controller_initial_state(model: PlantModel, controller, run: Run, warmup: float = 0.5) -> np.ndarray:
    """Controller state at a run's first sample, from a warm-up on the extrapolated past.

    A recording (or its window) starts with the controller running; its
    state then is unknown, and zero would make a filtered derivative see a
    step from 0 to the first error and miss the error's rate.  The controller
    is run from zero over ``warmup`` s of a pre-history that continues the
    first samples' trend backwards (each measured output's value and slope
    at the first sample from a quadratic fit over about 20 ms; reference and
    feedforward held at their first values).  For
    :class:`~pendid.controllers.FilteredPD` this gives the first error and
    its rate (the filter settles in a few ``1/tau``).
    """
    nc = controller.n_states
    if nc == 0:
        return np.zeros(0)
    n = run.n_samples
    m = min(n, max(5, 2 * int(round(0.01 / run.dt)) + 1))
    tt = np.arange(m) * run.dt
    y0 = np.zeros(model.ny)
    slope = np.zeros(model.ny)
    for i in range(model.ny):
        col = np.asarray(run.y[:m, i], dtype=float)
        if np.all(np.isfinite(col)):
            if m >= 3:
                coef = np.polyfit(tt, col, 2)
                y0[i], slope[i] = coef[2], coef[1]
            else:
                y0[i] = col[0]
    k = max(1, int(round(warmup / run.dt)))
    back = -run.dt * np.arange(k, 0, -1)  # times before the first sample
    Y = (y0[:, None] + slope[:, None] * back[None, :])
    r0 = run_reference(run, controller, model)[0]
    uff0 = np.zeros(model.nu) if run.feedforward is None else np.asarray(run.feedforward[0], dtype=float)
    ctrl = controller.step_function(model, run.dt)
    acc = ctrl.mapaccum("warmup", k, [0], [0])
    C, _ = acc(np.zeros(nc), Y, ca.repmat(ca.DM(run.x0), 1, k), ca.repmat(ca.DM(r0), 1, k),
               ca.repmat(ca.DM(uff0), 1, k))
    c = np.array(C)[:, -1]
    return c if np.all(np.isfinite(c)) else np.zeros(nc)


def _controller_state_guess(model, controller, run: Run, V: np.ndarray, Y: np.ndarray, meas) -> np.ndarray:
    """Controller states along a run, from running the controller on the measured outputs."""
    ctrl = controller.step_function(model, run.dt)
    nc = controller.n_states
    nr = controller.n_reference(model)
    n = run.n_samples
    y_full = np.zeros((model.ny, n))
    y_full[list(meas)] = Y
    c = np.zeros(nc)
    out = np.zeros((n, nc))
    x_dummy = np.zeros(model.nx)
    acc = ctrl.mapaccum("ctrl_acc", n, [0], [0])
    C, _ = acc(c, ca.DM(y_full), ca.repmat(ca.DM(x_dummy), 1, n), ca.DM(V[:nr]), ca.DM(V[nr : nr + model.nu]))
    C = np.array(C)
    out[0] = c
    out[1:] = C[:, : n - 1].T
    return out
