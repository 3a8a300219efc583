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

import numpy as np

from pendid.delay import delayed_input_and_derivative
from pendid.identify.chunks import ChunkFunctions
from pendid.identify.linearization import Evaluation, Linearization
from pendid.identify.runs import RunSetup

__all__ = ["ChunkChain"]


class ChunkChain:
    """Evaluation of the least-squares problem along each run's chain of chunks (mixed into ``Problem``)."""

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
        q_all, x0s, seg_states = self.unpack(z)
        self._apply_delay(q_all)
        pb = self.params.p_fixed
        nq = self.params.n_free
        sig = self.state_scale
        res: list[np.ndarray] = []
        defects: list[np.ndarray] = []
        lins: list[list[Linearization]] | None = [] if jacobian else None
        sims: list[np.ndarray] | None = [] if keep_outputs else None
        row = 0
        with np.errstate(all="ignore"):
            for r, s in enumerate(self.runs):
                funs = self._funs(s)
                q = self.run_q(q_all, r)
                run_lins: list[Linearization] = []
                ysim = np.full((s.run.n_samples, len(s.meas)), np.nan) if keep_outputs else None
                for k, (a, ln) in enumerate(s.segments):
                    last = k == len(s.segments) - 1
                    dirs = list(self.x0_free) if self.shooting == "single" else list(range(self.n_loop_states))
                    S = None
                    if jacobian:
                        S = np.zeros((self.n_loop_states, funs.n_state_dirs + nq))
                        S[dirs, np.arange(len(dirs))] = 1.0
                    xl, S, rk, seg_J = self._segment(funs, s, a, ln, seg_states[r][k], S, pb, q, ysim)
                    res.append(rk)
                    if not last:
                        defects.append((xl - seg_states[r][k + 1]) / sig)
                    if jacobian:
                        rows = slice(row, row + rk.size)
                        run_lins.append(self._linearization(funs, dirs, seg_J, None if last else (xl, S), rows))
                    row += rk.size
                if jacobian:
                    lins.append(run_lins)
                if keep_outputs:
                    sims.append(ysim)
        r_all = np.concatenate(res) if res else np.zeros(0)
        d_all = np.concatenate(defects) if defects else np.zeros(0)
        return Evaluation(r=r_all, defects=d_all, lin=lins, simulated=sims)

    def _segment(self, funs: ChunkFunctions, s: RunSetup, a: int, ln: int, xl: np.ndarray, S: np.ndarray | None,
                 pb: np.ndarray, q: np.ndarray, ysim: np.ndarray | None):
        """Samples ``a .. a+ln-1`` of one run simulated from loop state ``xl``, chunk by chunk.

        Returns the end loop state, the end sensitivity (``S`` given: the
        residual+Jacobian functions) or None, the weighted residuals of the
        measured samples, and their Jacobian rows per chunk.  Without ``S``
        the simulated outputs are written into ``ysim`` when given.
        """
        L = funs.length
        nm = len(s.meas)
        seg_rows: list[np.ndarray] = []
        seg_J: list[np.ndarray] = []
        pos = a
        while pos < a + ln:
            take = min(L, a + ln - pos)
            V, Ym, Wt = self._chunk_data(s, pos, take, L)
            valid = (Wt[:take] > 0).ravel()
            if S is not None:
                # S is carried as S^T (nd x n_loop_states, C order) = S column-major
                extra = () if self.delay_column is None else (self._chunk_dV(s, pos, take, L),)
                xl_end, Se, R, Jv, _ = funs.call_jacobian(xl, S.T, V, Ym, Wt, pb, q, *extra)
                xl = xl_end
                nd = S.shape[1]
                S = Se.reshape(nd, self.n_loop_states).T
                # Jv: sample k, output i, direction j at k*nm*nd + j*nm + i
                Jk = Jv.reshape(L, nd, nm)[:take].transpose(0, 2, 1).reshape(take * nm, nd)
                seg_J.append(Jk[valid])
                Rk = R.reshape(L, nm)[:take]
            else:
                XLh, R, Ys, _ = funs.call_residual(xl, V, Ym, Wt, pb, q)
                xl = XLh.reshape(L, self.n_loop_states)[take - 1]
                Rk = R.reshape(L, nm)[:take]
                if ysim is not None:
                    ysim[pos : pos + take] = Ys.reshape(L, nm)[:take]
            seg_rows.append(Rk.ravel()[valid])
            pos += take
        return xl, S, np.concatenate(seg_rows), seg_J

    def _linearization(self, funs: ChunkFunctions, dirs: list[int], seg_J: list[np.ndarray], end, rows: slice):
        """One segment's :class:`Linearization` in scaled units; ``end`` is ``(xl_end, S_end)``, None for the last."""
        sig = self.state_scale
        qs = self.params.scale
        J = np.vstack(seg_J)
        Js = J[:, : len(dirs)] * sig[dirs]
        Jq = J[:, funs.n_state_dirs :] * qs
        if end is None:
            e = As = Aq = None
        else:
            xl, S = end
            e = xl / sig
            As = S[:, : len(dirs)] * sig[dirs] / sig[:, None]
            Aq = S[:, funs.n_state_dirs :] * qs / sig[:, None]
        return Linearization(rows, Jq, Js, e, As, Aq)
