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
The chunk functions are compiled to machine code as ``jit`` says
(:class:`pendid.compile.OnDemand`), falling back to CasADi's virtual machine
when compilation fails.  A Jacobian chunk is differentiated from its own start
state (with respect to every loop state and every free parameter) and the
chunks are chained after, so that the chunks of a run, like the runs, can be
evaluated in parallel (``threads``, :class:`~pendid.identify.evaluation.ChunkChain`),
with the same result to the last bit on any number of threads.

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

Parameters per run: a free parameter marked ``per_run`` has one entry of
``z`` per training series (a run, or the pieces of a ``split`` run
together), shared parameters one entry.  Run ``r`` simulates with
``q_r = q_z[q_columns[r]]`` (its own copies and the shared values), so its
chunk functions still take the full ``q`` and its Jacobian columns, from
CasADi's AD as for every parameter, are scattered onto ``q_columns[r]``.
Every copy has the parameter's bounds and scale.

Initial states: each run starts from its ``x0``; the states named in
``estimate_initial_state`` are estimated per run, and in closed loop then
also the controller's states (filter memories: unknown when a recording or
its window starts with the controller running), starting from
:func:`controller_initial_state`.

Where the pieces live: :mod:`pendid.identify.runs` turns each run into its
signals, guesses and initial loop state; :mod:`pendid.identify.chunks`
builds and compiles the chunk functions; :mod:`pendid.identify.evaluation`
walks each run's chain of chunks (residuals, sensitivities, defects);
:mod:`pendid.identify.linearization`
assembles the Jacobians; :mod:`pendid.identify.symbolic` writes the problem
as MX expressions for ``nlpsol``; this module holds the :class:`Problem`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Sequence

import casadi as ca
import numpy as np

from pendid.data import Run
from pendid.discretization import Discretization
from pendid.errors import ConfigError
from pendid.identify.chunks import CHUNK_SAMPLES, ChunkFunctions, chunk_functions
from pendid.identify.evaluation import ChunkChain, resolve_threads
from pendid.identify.linearization import (
    Evaluation,
    Linearization,
    dense_jacobian,
    segment_columns,
    sparse_system,
)
from pendid.identify.parameters import ParameterEntries, ParameterSet
from pendid.identify.runs import (
    RunSetup,
    controller_initial_state,
    output_state_map,
    run_reference,
    setup_run,
    state_guess,
)
from pendid.identify.symbolic import symbolic_residuals
from pendid.models.base import PlantModel
from pendid.simulate import _window_size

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

@dataclass
class Problem(ChunkChain, ParameterEntries):
    """Weighted simulation-error least squares over several runs.

    Build with :meth:`Problem.build`; the decision vector ``z`` (scaled) is
    ``[q_scaled (n_q); first-segment free states of every run; states of every
    later segment of every run]``, of length :attr:`n_z`.  ``q`` holds each
    shared free parameter once and each per-run one once per training series
    (:attr:`q_names`, :attr:`q_columns`).  Its first
    :attr:`n_reduced` entries are the *reduced* variables in which
    Gauss-Newton steps are taken.  ``z`` means only this vector; the
    simulated state (plant, controller, input-delay buffers) is the *loop
    state*, of size :attr:`n_loop_states` (``xl`` in code).
    """

    model: PlantModel
    params: ParameterSet
    runs: list[RunSetup]
    weights: np.ndarray  # (ny,) weight per output
    x0_free: tuple[int, ...]  # state indices estimated per run
    shooting: str
    controller: object
    n_loop_states: int  # plant states, then controller states, then input-delay buffers
    state_scale: np.ndarray  # (n_loop_states,)
    functions: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    n_z: int = 0
    row_groups: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    group_names: list[tuple[str, str]] = field(default_factory=list)
    disc: Discretization = field(default_factory=Discretization)
    delay_column: int | None = None  # open loop: free-parameter column of a free input delay
    window: int = 1  # closed loop: inputs kept for the input delay (1: none)
    q_columns: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=int))  # (n_runs, n_free)
    q_free: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))  # (n_q,) index into params.free
    q_names: tuple[str, ...] = ()  # (n_q,) "name" or "name[series]"
    series: tuple[str, ...] = ()  # training series, in the order of the per-run copies
    threads: int = 1  # chunks evaluated in parallel (runs, and a run's sensitivity directions)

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
        threads: int | None = 1,
    ) -> "Problem":
        """The problem of ``runs``; ``threads``: chunks evaluated in parallel (None: :func:`resolve_threads`'s default)."""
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
        n_loop = nx + nc + (window - 1) * (model.nu + 1)
        if x0_free and nc:
            # closed loop: the controller's state at the first sample is unknown as well
            x0_free = x0_free + tuple(range(nx, nx + nc))
        delay_column = None
        if model.input_delay is not None and controller is None:
            row = params.T[model.parameter_index(model.input_delay)]
            if row.any():  # open loop: the delayed input is data, its derivative added by hand
                delay_column = int(np.flatnonzero(row)[0])
        notes: list[str] = []
        setups: list[RunSetup] = []
        for run in runs:
            setups.append(setup_run(model, run, weights, controller, n_loop, shooting, segment_length, params, window))
        problem = cls(
            model=model,
            params=params,
            runs=setups,
            weights=np.asarray(weights, dtype=float),
            x0_free=x0_free,
            shooting=shooting,
            controller=controller,
            n_loop_states=n_loop,
            state_scale=_loop_state_scale(setups, n_loop),
            notes=notes,
            disc=disc,
            delay_column=delay_column,
            window=window,
            threads=resolve_threads(threads),
        )
        problem._parameter_layout()
        problem._compile_chunks(int(chunk_samples), jit)
        problem._layout()
        return problem

    def _parameter_layout(self) -> None:
        """Decision parameters: each shared free parameter once, each per-run one once per training series."""
        layout = self.params.entries([s.run.series or s.run.name for s in self.runs])
        self.q_columns, self.q_free, self.q_names, self.series = layout

    # ------------------------------------------------ decision parameters
    @property
    def n_q(self) -> int:
        """Parameter entries of ``z``: the shared free parameters and every per-run copy."""
        return int(self.q_free.size)

    def run_q(self, q: np.ndarray, r: int) -> np.ndarray:
        """Free values run ``r`` simulates with (``params.free`` order), from the parameter entries ``q`` (physical)."""
        return np.asarray(q, dtype=float)[self.q_columns[r]]

    def run_parameters(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Run name -> full parameter vector (model order) for the parameter entries ``q`` (physical)."""
        return {s.run.name: self.params.full(self.run_q(q, r)) for r, s in enumerate(self.runs)}

    def _compile_chunks(self, chunk_samples: int, jit: bool | str) -> None:
        """One set of chunk functions per (dt, measured outputs, chunk length); compiled as ``jit`` says (:class:`~pendid.compile.OnDemand`)."""
        model, params, setups, shooting = self.model, self.params, self.runs, self.shooting
        disc, controller, notes, window = self.disc, self.controller, self.notes, self.window
        delay_column = self.delay_column
        # every loop state a direction: each chunk is differentiated from its own start state and the
        # chunks chained after (ChunkChain._join_chunks), so that they can run in parallel; when every run is
        # one chunk, the chain starts each from ones at the estimated states only, and only those are propagated
        n_dirs = self.n_loop_states
        columns = None
        if shooting == "single":
            length = min(int(chunk_samples), max(s.run.n_samples for s in setups))
            lengths = {length}
            if max(s.run.n_samples for s in setups) <= length:
                columns = tuple(self.x0_free)
        else:
            lengths = {_segment_chunk_length(s) for s in setups}
        # group runs by (dt, measured outputs): one function set each
        for s in setups:
            L = max(lengths) if shooting == "single" else _segment_chunk_length(s)
            key = (float(s.run.dt), s.meas, L)
            if key in self.functions:
                continue
            self.functions[key] = chunk_functions(
                model, s.run.dt, L, s.meas, params.T, n_dirs, disc=disc,
                controller=controller, jit=jit, notes=notes, delay_column=delay_column, window=window,
                state_columns=columns,
            )

    @property
    def compile_time(self) -> float:
        """Wall time spent compiling this problem's chunk functions so far, s (they compile on demand)."""
        return sum(f.compile_time for f in self.functions.values())

    @property
    def jit(self) -> bool:
        """Whether any of this problem's chunk functions runs as machine code now."""
        return any(f.jit for f in self.functions.values())

    def _layout(self) -> None:
        """Place every run's segment states in ``z``; group residual rows by (run, output)."""
        off = self.n_q + len(self.runs) * len(self.x0_free)
        groups: list[tuple[str, str]] = []
        row_groups: list[np.ndarray] = []
        for s in self.runs:
            s.z_offset = off
            off += (len(s.segments) - 1) * self.n_loop_states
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
        return self.n_q + len(self.runs) * len(self.x0_free)

    @property
    def n_residuals(self) -> int:
        return int(sum(int(np.count_nonzero(s.Wt)) for s in self.runs))

    @property
    def n_defects(self) -> int:
        return sum((len(s.segments) - 1) * self.n_loop_states for s in self.runs)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Scaled box bounds on ``z`` (infinite for states)."""
        lb = np.full(self.n_z, -np.inf)
        ub = np.full(self.n_z, np.inf)
        nq = self.n_q
        lb[:nq] = self.q_lower / self.q_scale
        ub[:nq] = self.q_upper / self.q_scale
        return lb, ub

    def initial_z(self) -> np.ndarray:
        """Scaled start: initial parameters, run initial states, segment states from the data."""
        z = np.zeros(self.n_z)
        nq = self.n_q
        z[:nq] = self.params.q0[self.q_free] / self.q_scale
        pb = self.params.p_fixed
        self._apply_delay(self.params.q0[self.q_free])
        for r, s in enumerate(self.runs):
            q = self.run_q(self.params.q0[self.q_free], r)
            i0 = nq + r * len(self.x0_free)
            z[i0 : i0 + len(self.x0_free)] = s.loop0[list(self.x0_free)] / self.state_scale[list(self.x0_free)]
            if len(s.segments) == 1:
                continue
            funs = self._funs(s)
            state = s.loop0.copy()
            for k, (a, ln) in enumerate(s.segments[:-1]):
                end = self._simulate_segment(funs, s, state, a, ln, pb, q)
                b = s.segments[k + 1][0]
                nxt = s.guess[b].copy()
                unknown = ~np.isfinite(nxt)
                nxt[unknown] = end[unknown] if np.all(np.isfinite(end[unknown])) else 0.0
                j0 = s.z_offset + k * self.n_loop_states
                z[j0 : j0 + self.n_loop_states] = nxt / self.state_scale
                state = nxt
        return z

    def _funs(self, s: RunSetup) -> ChunkFunctions:
        if self.shooting == "single":
            L = next(iter({k[2] for k in self.functions}))
            return self.functions[(float(s.run.dt), s.meas, L)]
        return self.functions[(float(s.run.dt), s.meas, _segment_chunk_length(s))]

    def unpack(self, z: np.ndarray) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
        """Physical parameter entries ``q`` (n_q,: :meth:`run_q` gives a run's), each run's initial state, and
        each run's segment start states (list of (M, n_loop_states))."""
        nq = self.n_q
        q = z[:nq] * self.q_scale
        x0s, seg_states = [], []
        for r, s in enumerate(self.runs):
            loop0 = s.loop0.copy()
            i0 = nq + r * len(self.x0_free)
            idx = list(self.x0_free)
            loop0[idx] = z[i0 : i0 + len(idx)] * self.state_scale[idx]
            x0s.append(loop0)
            starts = [loop0]
            for k in range(len(s.segments) - 1):
                j0 = s.z_offset + k * self.n_loop_states
                starts.append(z[j0 : j0 + self.n_loop_states] * self.state_scale)
            seg_states.append(np.array(starts))
        return q, x0s, seg_states

    def symbolic(self, w: ca.MX) -> tuple[ca.MX, ca.MX]:
        """Residuals ``r(w)`` and scaled continuity defects ``g(w)`` as CasADi MX expressions (for ``nlpsol``)."""
        return symbolic_residuals(self, w)

    def continuity_growth(self, ev: Evaluation) -> dict[str, float]:
        """Multiple shooting: per run, the factor its linearised continuity multiplies a state error by.

        The 2-norm of the product of the run's segment transition matrices
        (scaled loop states, from ``ev``'s linearisation); empty without one.
        Over an unstable stretch it grows geometrically (the balanced
        cart-pole: about 23 per 0.5 s segment, 1e6-1e7 over a run): a step
        that joins the segments then moves the later segment states by that
        factor times the defects it closes.
        """
        if self.shooting != "multiple" or ev.lin is None:
            return {}
        out = {}
        for s, lins in zip(self.runs, ev.lin):
            product = np.eye(self.n_loop_states)
            for lin in lins:
                if lin.As is not None:
                    product = lin.As @ product
            out[s.run.name] = float(np.linalg.norm(product, 2)) if np.all(np.isfinite(product)) else float("inf")
        return out

    # ------------------------------------------------------------ Jacobians
    def dense_jacobian(self, ev: Evaluation) -> np.ndarray:
        """Single shooting: Jacobian ``(n_res, n_z)`` of the residuals w.r.t. the scaled ``z``."""
        return dense_jacobian(self, ev)

    def segment_columns(self, r: int, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Columns of ``z`` holding segment ``k`` of run ``r``'s start state, and which states they are."""
        return segment_columns(self, r, k)

    def sparse_system(self, ev: Evaluation):
        """Multiple shooting: sparse Jacobians ``J (n_res, n_z)`` and ``G (n_def, n_z)`` (:func:`sparse_system`)."""
        return sparse_system(self, ev)


def _segment_chunk_length(s: RunSetup) -> int:
    """Multiple shooting: samples per chunk of a run, the length of its segments before the last.

    The Jacobian chunk function returns the loop state and sensitivity after
    all its samples, padding included, so a segment whose end enters a
    continuity defect must fill its chunk exactly; only the last segment
    (one sample longer when the remainder is a single sample) may span a
    padded chunk.  With the longest segment as the chunk length every other
    segment's end state and sensitivity came one sample late.
    """
    inner = {ln for _, ln in s.segments[:-1]}
    return max(inner) if inner else s.segments[-1][1]


def _loop_state_scale(setups: Sequence[RunSetup], n_loop: int) -> np.ndarray:
    """Scale of each loop state: half the widest range of its reconstruction over the runs (at least 1e-2), or 1."""
    scale = np.ones(n_loop)
    for j in range(n_loop):
        spans = [np.nanmax(s.guess[:, j]) - np.nanmin(s.guess[:, j]) for s in setups if np.any(np.isfinite(s.guess[:, j]))]
        if spans:
            scale[j] = max(0.5 * max(spans), 1e-2)
    return scale

