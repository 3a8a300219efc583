"""Linearised residuals of the identification problem and the Jacobians assembled from them.

:meth:`pendid.identify.problem.Problem.evaluate` returns an
:class:`Evaluation`: residuals, continuity defects and, when asked, one
:class:`Linearization` per segment of every run (scaled units).  Single
shooting assembles them into a dense Jacobian (:func:`dense_jacobian`),
multiple shooting into the sparse residual and continuity Jacobians the
constrained Gauss-Newton step solves with (:func:`sparse_system`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from pendid.identify.problem import Problem

__all__ = ["Linearization", "Evaluation", "dense_jacobian", "place_run_rows", "segment_columns", "sparse_system"]


@dataclass
class Linearization:
    """Linearised residuals and continuity of one segment (scaled units)."""

    rows: slice
    Jq: np.ndarray  # (n_rows, n_free): the run's free values, params.free order (z columns: problem.q_columns[r])
    Js: np.ndarray  # (n_rows, ns) w.r.t. the segment's free start state
    e: np.ndarray | None  # (n_loop_states,) end loop state (scaled), None for a run's last segment
    As: np.ndarray | None  # (n_loop_states, ns)
    Aq: np.ndarray | None  # (n_loop_states, n_free), as Jq


@dataclass
class Evaluation:
    """Residuals (and optionally linearisations) at one decision vector."""

    r: np.ndarray
    defects: np.ndarray  # scaled continuity defects, all runs (empty in single shooting)
    lin: list[list[Linearization]] | None = None
    simulated: list[np.ndarray] | None = None  # per run (N, nm) segment-wise simulated outputs
    # single shooting with a linearisation: (dense Jacobian, first level of its TSQR or None), see evaluation.DenseRows
    dense: tuple | None = None

    @property
    def cost(self) -> float:
        with np.errstate(over="ignore", invalid="ignore"):
            return float(np.einsum("i,i->", self.r, self.r))  # no BLAS call: see solvers._dot


def dense_jacobian(problem: "Problem", ev: Evaluation) -> np.ndarray:
    """Single shooting: Jacobian ``(n_res, n_z)`` of the residuals w.r.t. the scaled ``z``."""
    if problem.shooting != "single":
        raise ValueError("dense_jacobian is for single shooting; use sparse_system")
    J = np.zeros((ev.r.size, problem.n_z))
    for r, lins in enumerate(ev.lin):
        lin = lins[0]
        place_run_rows(problem, J, lin.rows, r, lin.Jq, lin.Js)
    return J


def place_run_rows(problem: "Problem", J: np.ndarray, rows, r: int, Jq: np.ndarray, Js: np.ndarray) -> None:
    """Single shooting: rows of run ``r`` into the dense Jacobian ``J``, at the columns of ``z`` they belong to.

    ``Jq``: derivatives along the parameters (a per-run parameter's go to this
    run's copy), ``Js``: along the run's free start states (its block after
    the parameters).  :func:`dense_jacobian` and
    :class:`pendid.identify.evaluation.DenseRows` both place rows this way.
    """
    n0, nq = len(problem.x0_free), problem.n_q
    J[rows, problem.q_columns[r]] = Jq
    J[rows, nq + r * n0 : nq + (r + 1) * n0] = Js


def segment_columns(problem: "Problem", r: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Columns of ``z`` holding segment ``k`` of run ``r``'s start state, and which states they are."""
    s = problem.runs[r]
    if k == 0:
        n0 = len(problem.x0_free)
        cols = problem.n_q + r * n0 + np.arange(n0)
        return cols, np.array(problem.x0_free, dtype=int)
    j0 = s.z_offset + (k - 1) * problem.n_loop_states
    return np.arange(j0, j0 + problem.n_loop_states), np.arange(problem.n_loop_states)


def sparse_system(problem: "Problem", ev: Evaluation):
    """Multiple shooting: sparse Jacobians of the residuals ``J (n_res, n_z)`` and defects ``G (n_def, n_z)``.

    Scaled units; the defect of segment ``k`` is ``(z_end,k - s_{k+1}) / sigma``.
    """
    from scipy import sparse

    jr, jc, jv = [], [], []
    gr, gc, gv = [], [], []
    drow = 0
    for r, lins in enumerate(ev.lin):
        qcols = problem.q_columns[r]  # the run's free values in z (its own copy of a per-run parameter)
        for k, lin in enumerate(lins):
            cols, states = segment_columns(problem, r, k)
            rows = np.arange(lin.rows.start, lin.rows.stop)
            block = np.hstack([lin.Jq, lin.Js[:, states] if lin.Js.shape[1] == problem.n_loop_states else lin.Js])
            allc = np.concatenate([qcols, cols])
            jr.append(np.repeat(rows, allc.size))
            jc.append(np.tile(allc, rows.size))
            jv.append(block.ravel())
            if lin.e is None:
                continue
            grow_ = drow + np.arange(problem.n_loop_states)
            gblock = np.hstack([lin.Aq, lin.As[:, states] if lin.As.shape[1] == problem.n_loop_states else lin.As])
            gr.append(np.repeat(grow_, allc.size))
            gc.append(np.tile(allc, problem.n_loop_states))
            gv.append(gblock.ravel())
            ncols, _ = segment_columns(problem, r, k + 1)
            gr.append(grow_)
            gc.append(ncols)
            gv.append(-np.ones(problem.n_loop_states))
            drow += problem.n_loop_states
    cat = lambda parts, dtype=float: np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype)
    J = sparse.csr_matrix((cat(jv), (cat(jr, int), cat(jc, int))), shape=(ev.r.size, problem.n_z))
    G = sparse.csr_matrix((cat(gv), (cat(gr, int), cat(gc, int))), shape=(drow, problem.n_z))
    return J, G
