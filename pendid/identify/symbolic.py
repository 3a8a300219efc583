"""The identification problem as CasADi expressions, for the ``nlpsol`` path.

:func:`symbolic_residuals` chains the (non-JIT) residual chunk functions of
:mod:`pendid.identify.chunks` over every run and segment in MX, so that
CasADi differentiates the whole simulation error for an NLP solver; with a
free input delay the delayed input is itself an expression of the delay.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from pendid.delay import delayed_inputs
from pendid.identify.chunks import chunk_functions

if TYPE_CHECKING:  # pragma: no cover
    from pendid.identify.problem import Problem

__all__ = ["symbolic_residuals"]


def symbolic_residuals(problem: "Problem", w: ca.MX) -> tuple[ca.MX, ca.MX]:
    """Residuals ``r(w)`` and scaled continuity defects ``g(w)`` as CasADi MX expressions.

    Uses the (non-JIT) residual chunk functions, so that CasADi can
    differentiate through them (for ``nlpsol``).
    """
    nq = problem.n_q
    q_all = w[:nq] * ca.DM(problem.q_scale) if nq else ca.MX(0, 1)
    pb = ca.DM(problem.params.p_fixed)
    sig = problem.state_scale
    res, defs = [], []
    n0 = len(problem.x0_free)
    for r, s in enumerate(problem.runs):
        key = next(k for k, v in problem.functions.items() if v is problem._funs(s))
        funs = chunk_functions(
            problem.model, key[0], key[2], s.meas, problem.params.T, problem._funs(s).n_state_dirs,
            disc=problem.disc, controller=problem.controller, jit=False, notes=[],
            delay_column=problem.delay_column, window=problem.window,
        )
        # the run's free values: its own copy of a per-run parameter (Problem.run_q)
        q = q_all[problem.q_columns[r].tolist()] if problem.params.n_free else ca.MX(0, 1)
        i0 = nq + r * n0
        entries = []
        for j in range(problem.n_loop_states):
            if j in problem.x0_free:
                entries.append(w[i0 + problem.x0_free.index(j)] * sig[j])
            else:
                entries.append(ca.MX(float(s.loop0[j])))
        starts = [ca.vertcat(*entries)]
        for k in range(len(s.segments) - 1):
            j0 = s.z_offset + k * problem.n_loop_states
            starts.append(w[j0 : j0 + problem.n_loop_states] * ca.DM(sig))
        L = funs.length
        V_sym = None
        if problem.delay_column is not None:  # the delayed input depends on the free delay
            par = problem.model.parameter(problem.model.input_delay)
            V_sym = ca.vertcat(
                delayed_inputs(ca.DM(s.U_raw.T), q[problem.delay_column], s.run.timing, par.upper),
                ca.DM(s.run.intervals).T,
            )
        for k, (a, ln) in enumerate(s.segments):
            xl = starts[k]
            pos = a
            while pos < a + ln:
                take = min(L, a + ln - pos)
                V, Ym, Wt = problem._chunk_data(s, pos, take, L)
                valid = np.flatnonzero((Wt[:take] > 0).ravel())
                Vc = ca.DM(V.T)
                if V_sym is not None:
                    Vc = V_sym[:, pos : pos + take]
                    if take < L:
                        Vc = ca.horzcat(Vc, ca.repmat(Vc[:, -1], 1, L - take))
                XLh, R = funs.residual(xl, Vc, ca.DM(Ym.T), ca.DM(Wt.T), pb, q)[:2]
                xl = XLh[:, take - 1]
                res.append(ca.vec(R[:, :take])[valid.tolist()])
                pos += take
            if k < len(s.segments) - 1:
                defs.append((xl - starts[k + 1]) / ca.DM(sig))
    r_all = ca.vertcat(*res)
    g_all = ca.vertcat(*defs) if defs else ca.MX(0, 1)
    return r_all, g_all
