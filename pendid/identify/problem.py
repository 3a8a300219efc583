"""The simulation-error least-squares problem: residuals, exact Jacobians, segments.

Cost (seed 002 eq. 2.2, weighted and summed over runs and outputs)::

    cost = sum_runs sum_outputs w_o sum_k (y_o[k] - yhat_o[k])^2

where ``yhat`` is the model simulated from the run's initial state with the
run's recorded input (open loop) or with the known controller in the loop
(closed loop: the controller sees the *simulated* outputs, the recorded
reference and feedforward).  The residual vector is ``r = sqrt(w) (y - yhat)``
over every measured output and sample, so ``cost = ||r||^2``.

How residuals and Jacobians are computed
----------------------------------------
One CasADi step function per sample propagates the state ``z`` (the plant
state, plus the controller state in closed loop) *and* its forward
sensitivity ``S = dz / d(directions)`` with respect to the estimated initial
states and the free parameters; the Jacobians of one RK4 step come from
CasADi's AD on the SX expression (forward sensitivity = forward-mode AD of
the rollout).  The step is mapped over a *chunk* of samples with
``mapaccum``; a run is a chain of chunks (the last one padded with zero
weights), so one compiled function serves runs of any length, and the
recorded data are function inputs, never constants baked into the code.
The chunk functions are optionally JIT-compiled (``gcc -O2``), falling back to
CasADi's virtual machine when compilation fails.

Multiple shooting splits each run into segments of ``segment_length`` s,
each starting from its own state ``s_k`` (decision variables), joined by the
continuity constraints ``z_end,k(s_k, q) - s_{k+1} = 0``.  The Gauss-Newton
solver takes constrained Gauss-Newton steps on the sparse system
(:meth:`Problem.sparse_system`) that satisfy the linearised continuity
exactly.  It does not condense (eliminate the segment states by forward
recursion): for an unstable plant that recursion multiplies by the growth
over each segment and is numerically single shooting again.

Scaling: parameters are scaled by :attr:`ParameterSet.scale`; states by the
half range of their reconstruction from the data (at least 1e-2), or 1.

Initial states: each run starts from its ``x0``; the states named in
``estimate_initial_state`` are estimated per run, and in closed loop then
also the controller's states (filter memories: unknown when a recording or
its window starts with the controller running), starting from
:func:`controller_initial_state`.
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Sequence

import casadi as ca
import numpy as np

from pendid.data import Run
from pendid.errors import ConfigError
from pendid.identify.parameters import ParameterSet
from pendid.models.base import PlantModel
from pendid.delay import delayed_input_and_derivative, delayed_inputs
from pendid.discretization import Discretization, step_function
from pendid.simulate import _window_size, closed_loop_initial_buffer, closed_loop_step

if TYPE_CHECKING:  # pragma: no cover
    from pendid.controllers import Controller

__all__ = [
    "Problem",
    "Evaluation",
    "Linearization",
    "CHUNK_SAMPLES",
    "output_state_map",
    "state_guess",
    "run_reference",
    "controller_initial_state",
]

#: samples per chunk function call in single shooting
CHUNK_SAMPLES = 1024
#: JIT compile when (instructions per sample step) x (training samples) exceeds this
JIT_WORK_THRESHOLD = 5e7

def _jit_options() -> dict:
    """CasADi JIT options: gcc -O2 through the shell compiler, temporary files in the temp directory."""
    tmp = tempfile.gettempdir()
    return {
        "jit": True,
        "compiler": "shell",
        "jit_name": "pendid_jit",
        "jit_temp_suffix": True,
        "jit_cleanup": True,
        "jit_options": {"flags": ["-O2"], "verbose": False, "directory": tmp + os.sep},
    }


# ----------------------------------------------------------------- data-side helpers
def output_state_map(model: PlantModel) -> dict[int, int]:
    """``{state index: output index}`` for outputs that are exactly one state (``y_i = x_j``)."""
    key = ("identify", "output_state_map")
    if key in model._cache:
        return model._cache[key]
    jac = ca.Function("jh", [model.x, model.p], [ca.jacobian(model.y, model.x), model.y])
    rng = np.random.default_rng(0)
    xr = rng.normal(size=model.nx)
    J, yr = (np.array(v) for v in jac(xr, model.nominal))
    found: dict[int, int] = {}
    for i in range(model.ny):
        nz = np.flatnonzero(np.abs(J[i]) > 1e-12)
        if nz.size == 1 and abs(J[i, nz[0]] - 1.0) < 1e-12 and abs(yr[i, 0] - xr[nz[0]]) < 1e-9:
            found.setdefault(int(nz[0]), i)
    model._cache[key] = found
    return found


def state_guess(model: PlantModel, run: Run) -> np.ndarray:
    """States reconstructed from a run's measurements, shape (N, nx); NaN where unknown.

    A state that an output measures directly is that output; the velocity of a
    joint whose position is measured is the derivative of a local quadratic
    (Savitzky-Golay) fit over about 20 ms.
    """
    from scipy.signal import savgol_filter

    n = run.n_samples
    guess = np.full((n, model.nx), np.nan)
    measured = run.output_mask(model)
    smap = {j: i for j, i in output_state_map(model).items() if measured[i]}
    for j, i in smap.items():
        col = run.y[:, i]
        if np.all(np.isfinite(col)):
            guess[:, j] = col
    names = model.state_names
    window = max(5, 2 * int(round(0.01 / run.dt)) + 1)
    for joint in model.joints:
        if joint.velocity not in names or joint.position not in names:
            continue
        jp, jv = names.index(joint.position), names.index(joint.velocity)
        if jp in smap and np.all(np.isfinite(guess[:, jp])) and np.all(np.isnan(guess[:, jv])):
            w = min(window, n if n % 2 == 1 else n - 1)
            if w >= 3:
                guess[:, jv] = savgol_filter(guess[:, jp], w, min(2, w - 1), deriv=1, delta=run.dt)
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


# ------------------------------------------------------------------ CasADi functions
def _step_expressions(model: PlantModel, dt: float, disc: Discretization, controller, window: int):
    """Symbols and expressions of one sample: ``z_next(z, v, p)`` and ``y(z, p)``.

    Open loop ``z = x`` and ``v = [u; h]`` (the input already delayed, and
    the interval to the next sample, s); closed loop ``z`` and ``v`` are those
    of :func:`pendid.simulate.closed_loop_step` (the delay from a buffer in
    ``z``, so that a free delay is differentiated by AD).
    """
    if controller is None:
        F = step_function(model, disc)
    else:
        F = closed_loop_step(model, controller, dt, disc, window)
    sym = ca.SX if F.class_name() == "SXFunction" else ca.MX
    p = sym.sym("p", model.np_)
    if controller is None:
        z = sym.sym("z", model.nx)
        v = sym.sym("v", model.nu + 1)
        z_next = F(z, v[: model.nu], p, v[model.nu])
    else:
        z = sym.sym("z", F.size1_in(0))
        v = sym.sym("v", F.size1_in(1))
        z_next, _ = F(z, v, p)
    y = model.h(z[: model.nx], p)
    return sym, z, v, p, z_next, y


def _finalize(name: str, ins, outs, jit: bool, notes: list[str]) -> tuple[ca.Function, float]:
    """A CasADi function, JIT-compiled when asked (VM fallback); returns it and the compile time."""
    if jit:
        t0 = time.perf_counter()
        try:
            fun = ca.Function(name, ins, outs, _jit_options())
            return fun, time.perf_counter() - t0
        except Exception as exc:  # compiler missing or failing: fall back to the VM
            notes.append(f"JIT compilation of {name} failed ({str(exc).splitlines()[0][:120]}); using CasADi's VM")
    return ca.Function(name, ins, outs), 0.0


class _Caller:
    """Zero-copy calls of a CasADi function with dense inputs and outputs (``Function.buffer``).

    Arguments are numpy arrays whose C-order memory is the column-major
    (CasADi) layout of the input, e.g. an ``(L, nv)`` array for an ``nv x L``
    input; outputs come back flat, column-major.
    """

    def __init__(self, fun: ca.Function):
        self.fun = fun
        self.buf, self.trigger = fun.buffer()
        self.sizes = [fun.nnz_out(i) for i in range(fun.n_out())]

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        keep = [np.ascontiguousarray(a, dtype=float) for a in args]
        for i, a in enumerate(keep):
            self.buf.set_arg(i, memoryview(a.reshape(-1)))
        outs = [np.empty(n) for n in self.sizes]
        for i, o in enumerate(outs):
            self.buf.set_res(i, memoryview(o))
        self.trigger()
        return outs


@dataclass
class _ChunkFunctions:
    """Residual-only and residual+Jacobian chunk functions for one problem structure."""

    residual: ca.Function  # (z0, V, Ym, Wt, pb, q) -> (z_hist, R, Ysim)
    jacobian: ca.Function | None  # (z0, S0, V, Ym, Wt, pb, q) -> (z_end, S_end, R, Jv)
    length: int
    n_state_dirs: int
    instructions: int
    compile_time: float
    jit: bool
    _callers: dict = field(default_factory=dict)

    def call_residual(self, *args):
        if "res" not in self._callers:
            self._callers["res"] = _Caller(self.residual)
        return self._callers["res"](*args)

    def call_jacobian(self, *args):
        if "jac" not in self._callers:
            self._callers["jac"] = _Caller(self.jacobian)
        return self._callers["jac"](*args)


def _chunk_functions(
    model: PlantModel,
    dt: float,
    length: int,
    meas: tuple[int, ...],
    T: np.ndarray,
    n_state_dirs: int,
    *,
    disc: Discretization,
    controller,
    jit: bool,
    notes: list[str],
    delay_column: int | None = None,
    window: int = 1,
) -> _ChunkFunctions:
    """Chunk functions; ``delay_column`` (open loop) is the free-parameter column of an input delay.

    ``window`` is the closed loop's input-delay buffer (:func:`pendid.simulate.closed_loop_step`).

    With a free input delay the Jacobian function takes one more input: the
    derivative ``dV`` of the (delayed) input with respect to the delay, and
    adds ``F_v dV`` to the sensitivity in that column.
    """
    key = (
        "identify",
        "chunk",
        delay_column,
        float(dt),
        int(length),
        meas,
        T.shape,
        tuple(map(tuple, np.argwhere(T))),
        int(n_state_dirs),
        disc.resolved(model),
        int(window),
        None if controller is None else (id(controller), repr(controller.describe())),
        bool(jit),
    )
    if key in model._cache:
        return model._cache[key]
    sym, z, v, p, z_next, y = _step_expressions(model, dt, disc, controller, window)
    nz, nv, nq, nm = z.numel(), v.numel(), T.shape[1], len(meas)
    nd = n_state_dirs + nq
    step = ca.Function("step", [z, v, p], [z_next, y[list(meas)] if nm else sym(0, 1)])
    zs = sym.sym("z", nz)
    vs = sym.sym("v", nv)
    ym = sym.sym("ym", nm)
    wt = sym.sym("wt", nm)
    pb = sym.sym("pb", model.np_)
    q = sym.sym("q", nq)
    p_expr = pb + ca.mtimes(ca.DM(T), q) if nq else pb
    zn, yhat = step(zs, vs, p_expr)
    r = wt * (ym - yhat)
    G_res = ca.Function("res_step", [zs, vs, ym, wt, pb, q], [zn, r, yhat])
    S = sym.sym("S", nz, nd)
    Fz = ca.jacobian(zn, zs)
    hz = ca.jacobian(yhat, zs)
    zeros_z = sym.zeros(nz, n_state_dirs)
    zeros_y = sym.zeros(nm, n_state_dirs)
    Fq = ca.jacobian(zn, q) if nq else sym.zeros(nz, 0)
    hq = ca.jacobian(yhat, q) if nq else sym.zeros(nm, 0)
    Sn = ca.mtimes(Fz, S) + ca.horzcat(zeros_z, Fq)
    Jr = -ca.repmat(wt, 1, nd) * (ca.mtimes(hz, S) + ca.horzcat(zeros_y, hq))
    jac_in = [zs, ca.vec(S), vs, ym, wt, pb, q]
    if delay_column is not None:
        dv = sym.sym("dv", nv)
        col = n_state_dirs + delay_column
        Sn = Sn + ca.horzcat(sym.zeros(nz, col), ca.mtimes(ca.jacobian(zn, vs), dv), sym.zeros(nz, nd - col - 1))
        jac_in.append(dv)
    G_jac = ca.Function("jac_step", jac_in, [zn, ca.vec(Sn), r, ca.vec(Jr)])
    instructions = G_jac.n_instructions() if sym is ca.SX else 0

    L = int(length)
    Z0 = ca.MX.sym("z0", nz)
    S0 = ca.MX.sym("S0", nz * nd)
    V = ca.MX.sym("V", nv, L)
    Ym = ca.MX.sym("Ym", nm, L)
    Wt = ca.MX.sym("Wt", nm, L)
    Pb = ca.MX.sym("pb", model.np_)
    Q = ca.MX.sym("q", nq)
    acc_r = G_res.mapaccum("res_acc", L, [0], [0])
    Zh, R, Ys = acc_r(Z0, V, Ym, Wt, ca.repmat(Pb, 1, L), ca.repmat(Q, 1, L))
    total_compile = 0.0
    res_fun, ct = _finalize(
        f"pendid_res_{L}", [Z0, V, Ym, Wt, Pb, Q], [ca.densify(Zh), ca.densify(R), ca.densify(Ys)], jit, notes
    )
    total_compile += ct
    acc_j = G_jac.mapaccum("jac_acc", L, [0, 1], [0, 1])
    ins = [Z0, S0, V, Ym, Wt, Pb, Q]
    args = [Z0, S0, V, Ym, Wt, ca.repmat(Pb, 1, L), ca.repmat(Q, 1, L)]
    if delay_column is not None:
        dV = ca.MX.sym("dV", nv, L)
        ins.append(dV)
        args.append(dV)
    Zj, Sj, Rj, Jj = acc_j(*args)
    jac_fun, ct = _finalize(
        f"pendid_jac_{L}",
        ins,
        [ca.densify(Zj[:, -1]), ca.densify(Sj[:, -1]), ca.densify(Rj), ca.densify(Jj)],
        jit,
        notes,
    )
    total_compile += ct
    out = _ChunkFunctions(
        residual=res_fun,
        jacobian=jac_fun,
        length=L,
        n_state_dirs=n_state_dirs,
        instructions=instructions,
        compile_time=total_compile,
        jit=jit and total_compile > 0.0,
    )
    model._cache[key] = out
    return out


# ------------------------------------------------------------------ problem pieces
@dataclass
class _RunSetup:
    """One training run, on its exogenous signals and residual weights."""

    run: Run
    V: np.ndarray  # (nv, N) exogenous: inputs, or [reference; feedforward]
    Ym: np.ndarray  # (nm, N) measured outputs (0 where missing)
    Wt: np.ndarray  # (nm, N) sqrt weight per sample (0 where missing)
    meas: tuple[int, ...]
    z0: np.ndarray  # (nz,) initial state (plant, then controller)
    guess: np.ndarray  # (N, nz) state reconstruction (NaN where unknown)
    segments: list[tuple[int, int]]  # (start, length) in samples
    U_raw: np.ndarray | None = None  # (N, nu) recorded input (open loop), before any delay
    z_offset: int = 0  # first index of this run's segment states (k >= 1) in z

    def __post_init__(self) -> None:
        # row-major copies: a block of samples is then contiguous memory in CasADi's layout
        self.Vr = np.ascontiguousarray(self.V.T)
        self.Yr = np.ascontiguousarray(self.Ym.T)
        self.Wr = np.ascontiguousarray(self.Wt.T)
        self.dVr: np.ndarray | None = None  # d(delayed input)/d(delay), when the delay is free


@dataclass
class Linearization:
    """Linearised residuals and continuity of one segment (scaled units)."""

    rows: slice
    Jq: np.ndarray  # (n_rows, nq)
    Js: np.ndarray  # (n_rows, ns) w.r.t. the segment's free start state
    e: np.ndarray | None  # (nz,) end state (scaled), None for a run's last segment
    As: np.ndarray | None  # (nz, ns)
    Aq: np.ndarray | None  # (nz, nq)


@dataclass
class Evaluation:
    """Residuals (and optionally linearisations) at one decision vector."""

    r: np.ndarray
    defects: np.ndarray  # scaled continuity defects, all runs (empty in single shooting)
    lin: list[list[Linearization]] | None = None
    simulated: list[np.ndarray] | None = None  # per run (N, nm) segment-wise simulated outputs

    @property
    def cost(self) -> float:
        with np.errstate(over="ignore", invalid="ignore"):
            return float(np.einsum("i,i->", self.r, self.r))  # no BLAS call: see solvers._dot


@dataclass
class Problem:
    """Weighted simulation-error least squares over several runs.

    Build with :meth:`Problem.build`; the decision vector ``z`` (scaled) is
    ``[q_scaled (nq); first-segment free states of every run; states of every
    later segment of every run]``.  Its first :attr:`n_reduced` entries are the
    *reduced* variables in which Gauss-Newton steps are taken.
    """

    model: PlantModel
    params: ParameterSet
    runs: list[_RunSetup]
    weights: np.ndarray  # (ny,) weight per output
    x0_free: tuple[int, ...]  # state indices estimated per run
    shooting: str
    controller: object
    nz: int
    state_scale: np.ndarray  # (nz,)
    functions: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    compile_time: float = 0.0
    jit: bool = False
    n_z: int = 0
    row_groups: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    group_names: list[tuple[str, str]] = field(default_factory=list)
    disc: Discretization = field(default_factory=Discretization)
    delay_column: int | None = None  # open loop: free-parameter column of a free input delay
    window: int = 1  # closed loop: inputs kept for the input delay (1: none)

    # ------------------------------------------------------------------ build
    @classmethod
    def build(
        cls,
        model: PlantModel,
        params: ParameterSet,
        runs: Sequence[Run],
        *,
        weights: np.ndarray,
        estimate_initial_state: Sequence[str] = (),
        shooting: str = "single",
        segment_length: float = 1.0,
        controller: "Controller | None" = None,
        method: str | None = None,
        substeps: int = 4,
        jit: bool | str = "auto",
        chunk_samples: int = CHUNK_SAMPLES,
    ) -> "Problem":
        if shooting not in ("single", "multiple"):
            raise ConfigError(f"identify.shooting: expected 'single' or 'multiple', found {shooting!r}")
        if not runs:
            raise ConfigError("identify: no training runs (every run has role 'validation')")
        disc = Discretization(method, substeps)
        x0_free = tuple(model.state_index(n) for n in estimate_initial_state)
        nx = model.nx
        nc = 0 if controller is None else controller.n_states
        # closed loop with an input delay: the loop state carries the last inputs and intervals
        window = 1 if controller is None else _window_size(model, min(float(np.min(r.intervals)) for r in runs))
        nz = nx + nc + (window - 1) * (model.nu + 1)
        if x0_free and nc:
            # closed loop: the controller's state at the first sample is unknown as well
            x0_free = x0_free + tuple(range(nx, nx + nc))
        delay_column = None
        if model.input_delay is not None and controller is None:
            row = params.T[model.parameter_index(model.input_delay)]
            if row.any():  # open loop: the delayed input is data, its derivative added by hand
                delay_column = int(np.flatnonzero(row)[0])
        notes: list[str] = []
        setups: list[_RunSetup] = []
        for run in runs:
            setups.append(cls._setup_run(model, run, weights, controller, nz, shooting, segment_length, params, window))
        # state scales from the reconstructed states
        scale = np.ones(nz)
        for j in range(nz):
            spans = [np.nanmax(s.guess[:, j]) - np.nanmin(s.guess[:, j]) for s in setups if np.any(np.isfinite(s.guess[:, j]))]
            if spans:
                scale[j] = max(0.5 * max(spans), 1e-2)
        problem = cls(
            model=model,
            params=params,
            runs=setups,
            weights=np.asarray(weights, dtype=float),
            x0_free=x0_free,
            shooting=shooting,
            controller=controller,
            nz=nz,
            state_scale=scale,
            notes=notes,
            disc=disc,
            delay_column=delay_column,
            window=window,
        )
        # chunk lengths
        total = sum(s.run.n_samples for s in setups)
        if shooting == "single":
            length = min(int(chunk_samples), max(s.run.n_samples for s in setups))
            lengths = {length}
            n_dirs = len(x0_free)
        else:
            lengths = {max(ln for _, ln in s.segments) for s in setups}
            n_dirs = nz
        # group runs by (dt, measured outputs): one function set each
        want_jit = jit
        for s in setups:
            L = max(lengths) if shooting == "single" else max(ln for _, ln in s.segments)
            key = (float(s.run.dt), s.meas, L)
            if key in problem.functions:
                continue
            if want_jit == "auto":
                probe = _chunk_functions(
                    model, s.run.dt, L, s.meas, params.T, n_dirs, disc=disc,
                    controller=controller, jit=False, notes=notes, window=window,
                )
                use_jit = probe.instructions * total > JIT_WORK_THRESHOLD
            else:
                use_jit = bool(want_jit)
            funs = _chunk_functions(
                model, s.run.dt, L, s.meas, params.T, n_dirs, disc=disc,
                controller=controller, jit=use_jit, notes=notes, delay_column=delay_column, window=window,
            )
            problem.functions[key] = funs
            problem.compile_time += funs.compile_time
            problem.jit = problem.jit or funs.jit
        problem._layout()
        return problem

    @staticmethod
    def _setup_run(model, run: Run, weights, controller, nz, shooting, segment_length, params, window=1) -> _RunSetup:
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
        guess = np.full((n, nz), np.nan)
        guess[:, :nx] = state_guess(model, run)
        if nc:
            guess[:, nx : nx + nc] = _controller_state_guess(model, controller, run, V, Y, meas)
        z0 = np.zeros(nz)
        z0[:nx] = run.x0
        if nc:
            z0[nx : nx + nc] = controller_initial_state(model, controller, run)
        if window > 1:
            # the delay buffers: the first commanded input held before the run (as simulate does)
            nr = controller.n_reference(model)
            ctrl = controller.step_function(model, run.dt)
            y0 = model.h(run.x0, params.values)
            _, u_first = ctrl(z0[nx : nx + nc], y0, run.x0, V[:nr, 0], V[nr : nr + model.nu, 0])
            z0[nx + nc :] = closed_loop_initial_buffer(model, window, np.array(u_first).ravel(), run.intervals[0])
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
        return _RunSetup(run=run, V=V, Ym=Y, Wt=Wt, meas=meas, z0=z0, guess=guess, segments=segments, U_raw=U_raw)

    def _layout(self) -> None:
        """Place every run's segment states in ``z``; group residual rows by (run, output)."""
        nq = self.params.n_free
        off = nq + len(self.runs) * len(self.x0_free)
        groups: list[tuple[str, str]] = []
        row_groups: list[np.ndarray] = []
        for s in self.runs:
            s.z_offset = off
            off += (len(s.segments) - 1) * self.nz
            gid = []
            for i in s.meas:
                groups.append((s.run.name, self.model.output_names[i]))
                gid.append(len(groups) - 1)
            valid = s.Wt.T > 0  # (N, nm)
            row_groups.append(np.broadcast_to(np.array(gid), valid.shape)[valid])
        self.n_z = off
        self.group_names = groups
        self.row_groups = np.concatenate(row_groups) if row_groups else np.zeros(0, dtype=int)

    def row_samples(self) -> tuple[np.ndarray, np.ndarray]:
        """Run index and sample index of every residual row, shape (n_res,) each (the order of ``Evaluation.r``).

        For covariances that follow the residuals' correlation in time
        (:func:`pendid.identify.uncertainty.robust_covariance`).
        """
        runs, samples = [], []
        for k, s in enumerate(self.runs):
            idx = np.argwhere(s.Wt.T > 0)[:, 0]  # sample-major, as the rows of each chunk
            runs.append(np.full(idx.size, k, dtype=int))
            samples.append(idx)
        if not runs:
            return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
        return np.concatenate(runs), np.concatenate(samples)

    # ------------------------------------------------------------ variables
    @property
    def n_reduced(self) -> int:
        return self.params.n_free + len(self.runs) * len(self.x0_free)

    @property
    def n_residuals(self) -> int:
        return int(sum(int(np.count_nonzero(s.Wt)) for s in self.runs))

    @property
    def n_defects(self) -> int:
        return sum((len(s.segments) - 1) * self.nz for s in self.runs)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Scaled box bounds on ``z`` (infinite for states)."""
        lb = np.full(self.n_z, -np.inf)
        ub = np.full(self.n_z, np.inf)
        nq = self.params.n_free
        lb[:nq] = self.params.q_lower / self.params.scale
        ub[:nq] = self.params.q_upper / self.params.scale
        return lb, ub

    def initial_z(self) -> np.ndarray:
        """Scaled start: initial parameters, run initial states, segment states from the data."""
        z = np.zeros(self.n_z)
        nq = self.params.n_free
        z[:nq] = self.params.q0 / self.params.scale
        q = self.params.q0
        pb = self.params.p_fixed
        self._apply_delay(q)
        for r, s in enumerate(self.runs):
            i0 = nq + r * len(self.x0_free)
            z[i0 : i0 + len(self.x0_free)] = s.z0[list(self.x0_free)] / self.state_scale[list(self.x0_free)]
            if len(s.segments) == 1:
                continue
            funs = self._funs(s)
            state = s.z0.copy()
            for k, (a, ln) in enumerate(s.segments[:-1]):
                end = self._simulate_segment(funs, s, state, a, ln, pb, q)
                b = s.segments[k + 1][0]
                nxt = s.guess[b].copy()
                unknown = ~np.isfinite(nxt)
                nxt[unknown] = end[unknown] if np.all(np.isfinite(end[unknown])) else 0.0
                j0 = s.z_offset + k * self.nz
                z[j0 : j0 + self.nz] = nxt / self.state_scale
                state = nxt
        return z

    def _funs(self, s: _RunSetup) -> _ChunkFunctions:
        if self.shooting == "single":
            L = next(iter({k[2] for k in self.functions}))
            return self.functions[(float(s.run.dt), s.meas, L)]
        return self.functions[(float(s.run.dt), s.meas, max(ln for _, ln in s.segments))]

    def unpack(self, z: np.ndarray) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
        """Physical ``q``, each run's initial state, and each run's segment start states (list of (M, nz))."""
        nq = self.params.n_free
        q = z[:nq] * self.params.scale
        x0s, seg_states = [], []
        for r, s in enumerate(self.runs):
            z0 = s.z0.copy()
            i0 = nq + r * len(self.x0_free)
            idx = list(self.x0_free)
            z0[idx] = z[i0 : i0 + len(idx)] * self.state_scale[idx]
            x0s.append(z0)
            starts = [z0]
            for k in range(len(s.segments) - 1):
                j0 = s.z_offset + k * self.nz
                starts.append(z[j0 : j0 + self.nz] * self.state_scale)
            seg_states.append(np.array(starts))
        return q, x0s, seg_states

    # --------------------------------------------------------------- chunks
    @staticmethod
    def _chunk_data(s: _RunSetup, a: int, ln: int, L: int):
        """Row-major exogenous data, measurements and weights of samples ``a .. a+ln-1``, padded to ``L``."""
        V = s.Vr[a : a + ln]
        Ym = s.Yr[a : a + ln]
        Wt = s.Wr[a : a + ln]
        if ln < L:
            pad = L - ln
            V = np.vstack([V, np.repeat(V[-1:], pad, axis=0)])
            Ym = np.vstack([Ym, np.zeros((pad, Ym.shape[1]))])
            Wt = np.vstack([Wt, np.zeros((pad, Wt.shape[1]))])
        return V, Ym, Wt

    @staticmethod
    def _chunk_dV(s: _RunSetup, a: int, ln: int, L: int) -> np.ndarray:
        dV = s.dVr[a : a + ln]
        if ln < L:
            dV = np.vstack([dV, np.zeros((L - ln, dV.shape[1]))])
        return dV

    def _apply_delay(self, q: np.ndarray) -> None:
        """Recompute every run's delayed input (and its derivative) for the free delay in ``q``."""
        if self.delay_column is None:
            return
        par = self.model.parameter(self.model.input_delay)
        delay = float(q[self.delay_column])
        for s in self.runs:
            Vd, dV = delayed_input_and_derivative(s.U_raw, delay, s.run.timing, par.upper)
            h = s.run.intervals[:, None]  # the interval row of V: no dependence on the delay
            s.Vr = np.ascontiguousarray(np.hstack([Vd, h]))
            s.dVr = np.ascontiguousarray(np.hstack([dV, np.zeros_like(h)]))

    def _simulate_segment(self, funs, s, state, a, ln, pb, q) -> np.ndarray:
        """State at sample ``a + ln`` simulated from ``state`` at ``a`` (residual-only function)."""
        L = funs.length
        pos = a
        z = state
        while pos < a + ln:
            take = min(L, a + ln - pos)
            V, Ym, Wt = self._chunk_data(s, pos, take, L)
            Zh, _, _ = funs.call_residual(z, V, Ym, Wt, pb, q)
            z = Zh.reshape(L, -1)[take - 1]
            pos += take
        return z

    def evaluate(self, z: np.ndarray, *, jacobian: bool = False, keep_outputs: bool = False) -> Evaluation:
        """Weighted residuals (and linearisations) at scaled decision vector ``z``.

        Non-finite simulations give non-finite residuals, and so does an
        implicit integrator that fails (its Newton iteration does not
        converge); callers test with ``np.isfinite``.
        """
        try:
            return self._evaluate(z, jacobian=jacobian, keep_outputs=keep_outputs)
        except RuntimeError:
            # CasADi raises when an implicit integrator's rootfinder fails: a diverged simulation
            return Evaluation(
                r=np.full(self.n_residuals, np.nan),
                defects=np.full(self.n_defects, np.nan),
                lin=None,
                simulated=None,
            )

    def _evaluate(self, z: np.ndarray, *, jacobian: bool, keep_outputs: bool) -> Evaluation:
        q, x0s, seg_states = self.unpack(z)
        self._apply_delay(q)
        pb = self.params.p_fixed
        nq = self.params.n_free
        qs = self.params.scale
        sig = self.state_scale
        res: list[np.ndarray] = []
        defects: list[np.ndarray] = []
        lins: list[list[Linearization]] | None = [] if jacobian else None
        sims: list[np.ndarray] | None = [] if keep_outputs else None
        row = 0
        with np.errstate(all="ignore"):
            for r, s in enumerate(self.runs):
                funs = self._funs(s)
                L = funs.length
                run_lins: list[Linearization] = []
                ysim = np.full((s.run.n_samples, len(s.meas)), np.nan) if keep_outputs else None
                first_dirs = list(self.x0_free)
                for k, (a, ln) in enumerate(s.segments):
                    state = seg_states[r][k]
                    last = k == len(s.segments) - 1
                    if self.shooting == "single":
                        dirs = first_dirs
                    else:
                        dirs = list(range(self.nz))
                    seg_rows: list[np.ndarray] = []
                    seg_J: list[np.ndarray] = []
                    S = None
                    if jacobian:
                        S = np.zeros((self.nz, funs.n_state_dirs + nq))
                        S[dirs, np.arange(len(dirs))] = 1.0
                    pos = a
                    zc = state
                    nm = len(s.meas)
                    while pos < a + ln:
                        take = min(L, a + ln - pos)
                        V, Ym, Wt = self._chunk_data(s, pos, take, L)
                        valid = (Wt[:take] > 0).ravel()
                        if jacobian:
                            # S is carried as S^T (nd x nz, C order) = S column-major
                            extra = () if self.delay_column is None else (self._chunk_dV(s, pos, take, L),)
                            ze, Se, R, Jv = funs.call_jacobian(zc, S.T, V, Ym, Wt, pb, q, *extra)
                            zc = ze
                            nd = S.shape[1]
                            S = Se.reshape(nd, self.nz).T
                            # Jv: sample k, output i, direction j at k*nm*nd + j*nm + i
                            Jk = Jv.reshape(L, nd, nm)[:take].transpose(0, 2, 1).reshape(take * nm, nd)
                            seg_J.append(Jk[valid])
                            Rk = R.reshape(L, nm)[:take]
                        else:
                            Zh, R, Ys = funs.call_residual(zc, V, Ym, Wt, pb, q)
                            zc = Zh.reshape(L, self.nz)[take - 1]
                            Rk = R.reshape(L, nm)[:take]
                            if keep_outputs:
                                ysim[pos : pos + take] = Ys.reshape(L, nm)[:take]
                        seg_rows.append(Rk.ravel()[valid])
                        pos += take
                    rk = np.concatenate(seg_rows)
                    res.append(rk)
                    if not last:
                        nxt = seg_states[r][k + 1]
                        defects.append((zc - nxt) / sig)
                    if jacobian:
                        J = np.vstack(seg_J)
                        Js = J[:, : len(dirs)] * sig[dirs]
                        Jq = J[:, funs.n_state_dirs :] * qs
                        if last:
                            e = As = Aq = None
                        else:
                            e = zc / sig
                            As = S[:, : len(dirs)] * sig[dirs] / sig[:, None]
                            Aq = S[:, funs.n_state_dirs :] * qs / sig[:, None]
                        run_lins.append(Linearization(slice(row, row + rk.size), Jq, Js, e, As, Aq))
                    row += rk.size
                if jacobian:
                    lins.append(run_lins)
                if keep_outputs:
                    sims.append(ysim)
        r_all = np.concatenate(res) if res else np.zeros(0)
        d_all = np.concatenate(defects) if defects else np.zeros(0)
        return Evaluation(r=r_all, defects=d_all, lin=lins, simulated=sims)

    def symbolic(self, w: ca.MX) -> tuple[ca.MX, ca.MX]:
        """Residuals ``r(w)`` and scaled continuity defects ``g(w)`` as CasADi MX expressions.

        Uses the (non-JIT) residual chunk functions, so that CasADi can
        differentiate through them (for ``nlpsol``).
        """
        nq = self.params.n_free
        q = w[:nq] * ca.DM(self.params.scale) if nq else ca.MX(0, 1)
        pb = ca.DM(self.params.p_fixed)
        sig = self.state_scale
        res, defs = [], []
        n0 = len(self.x0_free)
        for r, s in enumerate(self.runs):
            key = next(k for k, v in self.functions.items() if v is self._funs(s))
            funs = _chunk_functions(
                self.model, key[0], key[2], s.meas, self.params.T, self._funs(s).n_state_dirs,
                disc=self.disc, controller=self.controller, jit=False, notes=[],
                delay_column=self.delay_column, window=self.window,
            )
            i0 = nq + r * n0
            entries = []
            for j in range(self.nz):
                if j in self.x0_free:
                    entries.append(w[i0 + self.x0_free.index(j)] * sig[j])
                else:
                    entries.append(ca.MX(float(s.z0[j])))
            starts = [ca.vertcat(*entries)]
            for k in range(len(s.segments) - 1):
                j0 = s.z_offset + k * self.nz
                starts.append(w[j0 : j0 + self.nz] * ca.DM(sig))
            L = funs.length
            V_sym = None
            if self.delay_column is not None:  # the delayed input depends on the free delay
                par = self.model.parameter(self.model.input_delay)
                V_sym = ca.vertcat(
                    delayed_inputs(ca.DM(s.U_raw.T), q[self.delay_column], s.run.timing, par.upper),
                    ca.DM(s.run.intervals).T,
                )
            for k, (a, ln) in enumerate(s.segments):
                zc = starts[k]
                pos = a
                while pos < a + ln:
                    take = min(L, a + ln - pos)
                    V, Ym, Wt = self._chunk_data(s, pos, take, L)
                    valid = np.flatnonzero((Wt[:take] > 0).ravel())
                    Vc = ca.DM(V.T)
                    if V_sym is not None:
                        Vc = V_sym[:, pos : pos + take]
                        if take < L:
                            Vc = ca.horzcat(Vc, ca.repmat(Vc[:, -1], 1, L - take))
                    Zh, R, _ = funs.residual(zc, Vc, ca.DM(Ym.T), ca.DM(Wt.T), pb, q)
                    zc = Zh[:, take - 1]
                    res.append(ca.vec(R[:, :take])[valid.tolist()])
                    pos += take
                if k < len(s.segments) - 1:
                    defs.append((zc - starts[k + 1]) / ca.DM(sig))
        r_all = ca.vertcat(*res)
        g_all = ca.vertcat(*defs) if defs else ca.MX(0, 1)
        return r_all, g_all

    # ------------------------------------------------------------ Jacobians
    def dense_jacobian(self, ev: Evaluation) -> np.ndarray:
        """Single shooting: Jacobian ``(n_res, n_z)`` of the residuals w.r.t. the scaled ``z``."""
        if self.shooting != "single":
            raise ValueError("dense_jacobian is for single shooting; use sparse_system")
        nq = self.params.n_free
        n0 = len(self.x0_free)
        J = np.zeros((ev.r.size, self.n_z))
        for r, lins in enumerate(ev.lin):
            lin = lins[0]
            J[lin.rows, :nq] = lin.Jq
            J[lin.rows, nq + r * n0 : nq + (r + 1) * n0] = lin.Js
        return J

    def segment_columns(self, r: int, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Columns of ``z`` holding segment ``k`` of run ``r``'s start state, and which states they are."""
        s = self.runs[r]
        if k == 0:
            n0 = len(self.x0_free)
            cols = self.params.n_free + r * n0 + np.arange(n0)
            return cols, np.array(self.x0_free, dtype=int)
        j0 = s.z_offset + (k - 1) * self.nz
        return np.arange(j0, j0 + self.nz), np.arange(self.nz)

    def sparse_system(self, ev: Evaluation):
        """Multiple shooting: sparse Jacobians of the residuals ``J (n_res, n_z)`` and defects ``G (n_def, n_z)``.

        Scaled units; the defect of segment ``k`` is ``(z_end,k - s_{k+1}) / sigma``.
        """
        from scipy import sparse

        nq = self.params.n_free
        jr, jc, jv = [], [], []
        gr, gc, gv = [], [], []
        drow = 0
        qcols = np.arange(nq)
        for r, lins in enumerate(ev.lin):
            for k, lin in enumerate(lins):
                cols, states = self.segment_columns(r, k)
                rows = np.arange(lin.rows.start, lin.rows.stop)
                block = np.hstack([lin.Jq, lin.Js[:, states] if lin.Js.shape[1] == self.nz else lin.Js])
                allc = np.concatenate([qcols, cols])
                jr.append(np.repeat(rows, allc.size))
                jc.append(np.tile(allc, rows.size))
                jv.append(block.ravel())
                if lin.e is None:
                    continue
                grow_ = drow + np.arange(self.nz)
                gblock = np.hstack([lin.Aq, lin.As[:, states] if lin.As.shape[1] == self.nz else lin.As])
                gr.append(np.repeat(grow_, allc.size))
                gc.append(np.tile(allc, self.nz))
                gv.append(gblock.ravel())
                ncols, _ = self.segment_columns(r, k + 1)
                gr.append(grow_)
                gc.append(ncols)
                gv.append(-np.ones(self.nz))
                drow += self.nz
        cat = lambda parts, dtype=float: np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype)
        J = sparse.csr_matrix((cat(jv), (cat(jr, int), cat(jc, int))), shape=(ev.r.size, self.n_z))
        G = sparse.csr_matrix((cat(gv), (cat(gr, int), cat(gc, int))), shape=(drow, self.n_z))
        return J, G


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
