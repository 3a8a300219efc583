"""Residuals, sensitivities and continuity defects of a :class:`~pendid.identify.Problem`, chunk by chunk.

:class:`ChunkChain` is the evaluating half of :class:`~pendid.identify.Problem`
(which inherits it): it walks each run's segments through its chunk
functions (:mod:`pendid.identify.chunks`), carrying the loop state and, when
a Jacobian is asked for, its forward sensitivity from chunk to chunk, and
returns an :class:`~pendid.identify.linearization.Evaluation`.  The problem's
structure (layout of ``z``, bounds, scaling, parameters per run) stays in
:mod:`pendid.identify.problem`.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from pendid.delay import delayed_input_and_derivative
from pendid.identify.chunks import chain_chunk
from pendid.identify.linearization import Evaluation, Linearization, place_run_rows
from pendid.identify.pieces import ChunkCosts, differentiate_pieces, plan_pieces, timed
from pendid.identify.runs import RunSetup

__all__ = ["ChunkChain", "DenseRows", "map_threads", "resolve_threads"]

_POOLS: dict[int, ThreadPoolExecutor] = {}  # one pool per thread count, kept
_POOL_LOCK = threading.Lock()


def resolve_threads(threads: int | None) -> int:
    """Threads a fit evaluates its chunks with: ``threads``, or by default ``$PENDID_THREADS`` or the idle cores.

    The idle cores: the usable ones less the 1-minute load average, rounded,
    at least 1 (a second thread on a core another process keeps busy costs
    its rollout pass and gains nothing: 1.22 times one thread's CPU,
    measured).  Safe to depend on the load: the result does not depend on
    the threads.  A process pool's workers get ``PENDID_THREADS=1``
    (:mod:`pendid.executor`): parallel fits use the cores already.
    """
    if threads is not None:
        return max(1, int(threads))
    env = os.environ.get("PENDID_THREADS", "").strip()
    if env.isdigit() and int(env) >= 1:
        return int(env)
    from pendid.executor import idle_cores, usable_cores

    cores, idle = usable_cores(), idle_cores()
    return max(1, min(cores, round(cores if idle is None else idle)))  # no load average: every core


def _pool(n: int) -> ThreadPoolExecutor:
    """The shared pool of ``n`` threads (one per thread count, kept for the process)."""
    with _POOL_LOCK:
        pool = _POOLS.get(n)
        if pool is None:
            pool = _POOLS[n] = ThreadPoolExecutor(max_workers=n, thread_name_prefix=f"pendid-chunks-{n}")
        return pool


def map_threads(fn, tasks: list, threads: int) -> list:
    """``[fn(t) for t in tasks]``, on up to ``threads`` threads (one shared pool), in the order of ``tasks``."""
    n = min(int(threads), len(tasks))
    if n <= 1:
        return [fn(t) for t in tasks]
    return list(_pool(n).map(fn, tasks))


class ChunkChain:
    """Evaluation of the least-squares problem along each run's chain of chunks (mixed into ``Problem``).

    ``threads`` (set by the problem) evaluates runs, and the Jacobian chunks
    of a run, in parallel (:meth:`_linearised_segments`); the results do not
    depend on it.
    """

    threads: int = 1

    @staticmethod
    def _chunk_data(s: RunSetup, a: int, ln: int, L: int):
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
    def _chunk_dV(s: RunSetup, a: int, ln: int, L: int) -> np.ndarray:
        dV = s.dVr[a : a + ln]
        if ln < L:
            dV = np.vstack([dV, np.zeros((L - ln, dV.shape[1]))])
        return dV

    def _apply_delay(self, q: np.ndarray) -> None:
        """Recompute every run's delayed input (and its derivative) for the free delay in ``q`` (parameter entries)."""
        if self.delay_column is None:
            return
        par = self.model.parameter(self.model.input_delay)
        for r, s in enumerate(self.runs):
            delay = float(self.run_q(q, r)[self.delay_column])
            Vd, dV = delayed_input_and_derivative(s.U_raw, delay, s.run.timing, par.upper)
            h = s.run.intervals[:, None]  # the interval row of V: no dependence on the delay
            s.Vr = np.ascontiguousarray(np.hstack([Vd, h]))
            s.dVr = np.ascontiguousarray(np.hstack([dV, np.zeros_like(h)]))

    def _simulate_segment(self, funs, s, state, a, ln, pb, q) -> np.ndarray:
        """Loop state at sample ``a + ln`` simulated from ``state`` at ``a`` (residual-only function)."""
        L = funs.length
        pos = a
        xl = state
        while pos < a + ln:
            take = min(L, a + ln - pos)
            V, Ym, Wt = self._chunk_data(s, pos, take, L)
            XLh = funs.call_residual(xl, V, Ym, Wt, pb, q)[0]
            xl = XLh.reshape(L, -1)[take - 1]
            pos += take
        return xl

    def evaluate(self, z: np.ndarray, *, jacobian: bool = False, keep_outputs: bool = False) -> Evaluation:
        """Weighted residuals (and linearisations) at scaled decision vector ``z``.

        ``keep_outputs``: the simulated outputs too (``Evaluation.simulated``);
        a ``jacobian`` evaluation always has them (its chunks compute them).
        Non-finite simulations give non-finite residuals, and so does an
        implicit integrator that fails (its Newton iteration does not
        converge); callers test with ``np.isfinite``.
        """
        try:
            with np.errstate(all="ignore"):  # this thread's; the pool's threads set their own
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
        q_all, x0s, seg_states = self.unpack(z)
        self._apply_delay(q_all)
        pb = self.params.p_fixed
        qs = [self.run_q(q_all, r) for r in range(len(self.runs))]
        if jacobian:
            segments, dense, sims = self._linearised_segments(z, qs, seg_states, pb)
        else:
            done = map_threads(lambda r: self._run_residuals(r, qs[r], seg_states[r], pb, keep_outputs),
                               list(range(len(self.runs))), self.threads)
            segments, dense = [d[0] for d in done], None
            sims = [d[1] for d in done] if keep_outputs else None
            # the chunk start states, for a Jacobian at this z on several threads (the accepted trial's)
            self._chunk_starts = (np.array(z, copy=True), [[seg[2] for seg in run] for run in segments])
        sig = self.state_scale
        res: list[np.ndarray] = []
        defects: list[np.ndarray] = []
        lins: list[list[Linearization]] | None = [] if jacobian else None
        row = 0
        for r, s in enumerate(self.runs):
            run_lins: list[Linearization] = []
            for k, seg in enumerate(segments[r]):
                xl, rk = seg[0], seg[1]
                last = k == len(s.segments) - 1
                res.append(rk)
                if not last:
                    defects.append((xl - seg_states[r][k + 1]) / sig)
                if jacobian:
                    rows = slice(row, row + rk.size)
                    if dense is not None:  # single shooting: the rows are scaled and placed already
                        run_lins.append(Linearization(rows, *dense.blocks(r, rows), None, None, None))
                    else:
                        run_lins.append(self._linearization(self._directions(), seg[3],
                                                            None if last else (xl, seg[2]), rows))
                row += rk.size
            if jacobian:
                lins.append(run_lins)
        r_all = np.concatenate(res) if res else np.zeros(0)
        d_all = np.concatenate(defects) if defects else np.zeros(0)
        return Evaluation(r=r_all, defects=d_all, lin=lins, simulated=sims,
                          dense=dense.finish() if dense is not None else None)

    def _directions(self) -> list[int]:
        """Loop states whose start is a decision variable: a run's estimated ones (single shooting), or all."""
        return list(self.x0_free) if self.shooting == "single" else list(range(self.n_loop_states))

    @staticmethod
    def _chunk_spans(a: int, ln: int, L: int) -> list[tuple[int, int]]:
        """``(first sample, samples)`` of each chunk of samples ``a .. a+ln-1``."""
        return [(pos, min(L, a + ln - pos)) for pos in range(a, a + ln, L)]

    def _run_residuals(self, r: int, q, starts, pb, keep_outputs: bool):
        """Run ``r`` simulated segment by segment with the residual chunks (one task of :func:`map_threads`).

        Returns per segment ``(xl_end, residuals of the measured samples, start state of every chunk)``,
        and the simulated outputs (``keep_outputs``) or None.
        """
        s = self.runs[r]
        funs = self._funs(s)
        L, nm = funs.length, len(s.meas)
        ysim = np.full((s.run.n_samples, nm), np.nan) if keep_outputs else None
        out = []
        with np.errstate(all="ignore"):  # per thread
            for k, (a, ln) in enumerate(s.segments):
                xl, rows, chunk_starts = starts[k], [], []
                for pos, take in self._chunk_spans(a, ln, L):
                    chunk_starts.append(xl)
                    V, Ym, Wt = self._chunk_data(s, pos, take, L)
                    XLh, R, Ys, _ = funs.call_residual(xl, V, Ym, Wt, pb, q)
                    xl = XLh.reshape(L, self.n_loop_states)[take - 1]
                    rows.append(R.reshape(L, nm)[:take].ravel()[(Wt[:take] > 0).ravel()])
                    if ysim is not None:
                        ysim[pos : pos + take] = Ys.reshape(L, nm)[:take]
                out.append((xl, np.concatenate(rows), chunk_starts))
        return out, ysim

    def _chunk_jacobian(self, job):
        """One chunk from loop state ``xl`` with the sensitivity seeded at ``[I 0]`` (every loop state, every parameter).

        ``job = (run, first sample, samples, q of the run, xl)``.  Returns ``(xl_end, [Phi Psi], residuals,
        [Jx Jq], simulated outputs (samples, nm))``: the end state's derivatives with respect to the start
        state and the parameters, and the measured rows' likewise; :class:`_SegmentJoin` chains them.
        """
        r, pos, take, q, xl = job
        s = self.runs[r]
        funs = self._funs(s)
        L, nl, nm = funs.length, self.n_loop_states, len(s.meas)
        nd = nl + self.params.n_free
        S0 = np.zeros((nd, nl))  # S^T, C order = S column-major
        S0[:nl, :nl] = np.eye(nl)
        V, Ym, Wt = self._chunk_data(s, pos, take, L)
        valid = (Wt[:take] > 0).ravel()
        extra = () if self.delay_column is None else (self._chunk_dV(s, pos, take, L),)
        with np.errstate(all="ignore"):
            xl_end, Se, R, Jv, _, Ys = funs.call_jacobian(xl, S0, V, Ym, Wt, self.params.p_fixed, q, *extra)
        # Jv: sample k, output i, direction j at k*nm*nd + j*nm + i
        Jk = Jv.reshape(L, nd, nm)[:take].transpose(0, 2, 1).reshape(take * nm, nd)
        Rk = R.reshape(L, nm)[:take].ravel()
        if not valid.all():  # masked samples: their rows left out (a copy; without any, none)
            Jk, Rk = Jk[valid], Rk[valid]
        return xl_end, Se.reshape(nd, nl).T, Rk, Jk, Ys.reshape(L, nm)[:take]

    def _linearised_segments(self, z, qs, seg_states, pb):
        """Every run's segments with their sensitivities: ``(xl_end, residuals, S_end, Jacobian rows per chunk)``,
        (single shooting) the dense Jacobian filled as they came (:class:`DenseRows`, else None), and every
        run's simulated outputs ``(N, nm)`` (segment by segment).

        Each chunk is differentiated from its own start state (:meth:`_chunk_jacobian`),
        along the pieces of :func:`~pendid.identify.pieces.plan_pieces`: on one
        thread the chunks in order, each from the last one's end; on several,
        pieces of consecutive chunks, this thread's first, the pool threads'
        started by their rollouts with the (cheaper) residual chunks, or from
        the start states of a residual evaluation at the same ``z`` (a trial's)
        when there was one.  Either
        way each chunk sees the same inputs, and the sensitivities are chained
        in order (:class:`_SegmentJoin`): the result does not depend on the threads.
        """
        cached = getattr(self, "_chunk_starts", None)
        known = cached[1] if cached is not None and cached[0].shape == z.shape and np.array_equal(cached[0], z) else None
        jobs, starts, counts = [], [], []
        for r, s in enumerate(self.runs):
            funs = self._funs(s)
            run_counts = []
            for k, (a, ln) in enumerate(s.segments):
                spans = self._chunk_spans(a, ln, funs.length)
                run_counts.append(len(spans))
                for c, (pos, take) in enumerate(spans):
                    jobs.append((r, pos, take, qs[r]))
                    starts.append(known[r][k][c] if known is not None else (seg_states[r][k] if c == 0 else None))
            counts.append(run_counts)
        costs = self._costs()
        made: list[_SegmentJoin] = []
        sims = [np.full((s.run.n_samples, len(s.meas)), np.nan) for s in self.runs]

        def consume(res) -> None:
            r, pos, take, _ = jobs[res[5]]
            sims[r][pos : pos + take] = res[4]
            made[0].add(res[:4])

        def prepare() -> None:  # while the pool threads start on their pieces
            made.append(_SegmentJoin(self, counts, DenseRows(self) if self.shooting == "single" else None))

        def rollout(c, xl):
            r, pos, take, q = jobs[c]
            s = self.runs[r]
            funs = self._funs(s)
            V, Ym, Wt = self._chunk_data(s, pos, take, funs.length)
            return funs.call_residual(xl, V, Ym, Wt, pb, q)[0].reshape(funs.length, self.n_loop_states)[take - 1]

        plan = plan_pieces([x is not None for x in starts], self.threads, costs.ratio("residual"),
                           costs.ratio("chain"))
        differentiate_pieces(starts, plan,
                             timed(costs, "jacobian", lambda c, xl: (*self._chunk_jacobian((*jobs[c], xl)), c)),
                             timed(costs, "residual", rollout), timed(costs, "chain", consume),
                             _pool(self.threads - 1) if len(plan) > 1 else None, prepare)
        if not made:  # no chunks
            prepare()
        return made[0].out, made[0].dense, sims

    def _costs(self) -> ChunkCosts:
        """The measured costs of this problem's chunks (:class:`~pendid.identify.pieces.ChunkCosts`)."""
        costs = self.__dict__.get("_chunk_costs")
        if costs is None:
            costs = self.__dict__["_chunk_costs"] = ChunkCosts()
        return costs

    def _linearization(self, dirs: list[int], seg_J: list[np.ndarray], end, rows: slice):
        """One segment's :class:`Linearization` in scaled units; ``end`` is ``(xl_end, S_end)``, None for the last."""
        sig = self.state_scale
        qs = self.params.scale
        n0 = len(dirs)
        J = np.vstack(seg_J)
        Js = J[:, :n0] * sig[dirs]
        Jq = J[:, n0:] * qs
        if end is None:
            e = As = Aq = None
        else:
            xl, S = end
            e = xl / sig
            As = S[:, :n0] * sig[dirs] / sig[:, None]
            Aq = S[:, n0:] * qs / sig[:, None]
        return Linearization(rows, Jq, Js, e, As, Aq)


class _SegmentJoin:
    """Chains each segment's chunks, in order, as :func:`~pendid.identify.pieces.differentiate_pieces` hands them over.

    :func:`~pendid.identify.chunks.chain_chunk` per chunk, from ``S`` at the
    segment's start (ones at its free states).  ``out[r]`` collects run
    ``r``'s segments as ``(xl_end, residuals, S_end, Jacobian rows per chunk)``;
    ``dense`` (single shooting): each chunk's rows go into the dense Jacobian
    (:class:`DenseRows`) at once.
    """

    def __init__(self, chain: "ChunkChain", counts: list[list[int]], dense: "DenseRows | None") -> None:
        self.dirs = chain._directions()
        self.nl, self.nq = chain.n_loop_states, chain.params.n_free
        self.dense = dense
        self.todo = [(r, count) for r, run in enumerate(counts) for count in run]
        self.out: list[list[tuple]] = [[] for _ in counts]
        self.segment = -1
        self.left = 0
        self._next_segment()

    def _next_segment(self) -> None:
        self.segment += 1
        if self.segment < len(self.todo):
            n0 = len(self.dirs)
            self.S = np.zeros((self.nl, n0 + self.nq))
            self.S[self.dirs, np.arange(n0)] = 1.0
            self.left = self.todo[self.segment][1]
            self.rows, self.seg_J = [], []

    def add(self, result: tuple) -> None:
        """The next chunk's :meth:`ChunkChain._chunk_jacobian` result."""
        xl_end, Se, Rk, Jk = result
        r = self.todo[self.segment][0]
        J, self.S = chain_chunk(self.S, len(self.dirs), Se, Jk)
        self.rows.append(Rk)
        self.seg_J.append(J)
        if self.dense is not None:
            self.dense.add(r, J, Rk)
        self.left -= 1
        if self.left == 0:
            self.out[r].append((xl_end, np.concatenate(self.rows), self.S, self.seg_J))
            self._next_segment()


class DenseRows:
    """Single shooting: the dense Jacobian (scaled ``z``) and the first level of its TSQR, filled chunk by chunk.

    :class:`_SegmentJoin` hands over each chunk's chained rows as they come
    (on several threads, ``identify.threads``, while the later chunks are
    still evaluated); their columns scaled and placed as
    :meth:`~pendid.identify.problem.Problem.dense_jacobian` places them, and
    each complete block of ``[J r]`` of :data:`~pendid.identify.steps.TSQR_BLOCK`
    rows factored as :func:`~pendid.identify.steps._tall_qr_r` would factor it
    first: the step generator (:class:`~pendid.identify.steps._DenseSteps`)
    then has only the rest of the factorisation to do, and the same numbers.
    """

    def __init__(self, problem) -> None:
        from pendid.identify.steps import TSQR_BLOCK, _qr_r

        self.qr_r = _qr_r
        n, nz = problem.n_residuals, problem.n_z
        self.problem, self.block = problem, TSQR_BLOCK
        self.A = np.zeros((n, nz + 1))  # [J r], row-major: a block of rows is contiguous, as _tall_qr_r's
        self.filled = 0
        self.first: list[np.ndarray] | None = [] if n > 2 * TSQR_BLOCK else None  # the first level, when there is one
        dirs = problem._directions()
        self.n0, self.x_scale, self.q_scale = len(dirs), problem.state_scale[dirs], problem.params.scale

    def add(self, r: int, J: np.ndarray, Rk: np.ndarray) -> None:
        """Rows ``J`` (unscaled, ``[state directions, parameters]``) and residuals ``Rk`` of the next chunk of run ``r``."""
        n0, a = self.n0, self.filled
        b = a + Rk.size
        place_run_rows(self.problem, self.A, slice(a, b), r, J[:, n0:] * self.q_scale, J[:, :n0] * self.x_scale)
        self.A[a:b, -1] = Rk
        self.filled = b
        while self.first is not None and (len(self.first) + 1) * self.block <= self.filled:
            i = len(self.first) * self.block
            self.first.append(self.qr_r(self.A[i : i + self.block]))

    def blocks(self, r: int, rows: slice) -> tuple[np.ndarray, np.ndarray]:
        """Run ``r``'s rows of the scaled Jacobian as a :class:`Linearization` holds them: ``(Jq, Js)``.

        Views into the dense Jacobian when the run's parameter columns are the
        first ones in order (no per-run parameter), else ``Jq`` is a copy.
        """
        p, n0 = self.problem, self.n0
        nq, cols = p.n_q, p.q_columns[r]
        Jq = self.A[rows, :nq] if np.array_equal(cols, np.arange(nq)) else self.A[rows][:, cols]
        return Jq, self.A[rows, nq + r * n0 : nq + (r + 1) * n0]

    def finish(self) -> tuple[np.ndarray, list[np.ndarray] | None] | None:
        """``(J, first level of the TSQR of [J r] or None)`` once every row is in, else None."""
        if self.filled != self.A.shape[0]:
            return None
        i = len(self.first) * self.block if self.first is not None else 0
        if self.first is not None and i < self.filled:
            self.first.append(self.qr_r(self.A[i:]))
        return self.A[:, :-1], self.first
