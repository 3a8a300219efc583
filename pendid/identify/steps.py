"""The steps of :func:`pendid.identify.solvers.gauss_newton`: damped, bounded Gauss-Newton subproblems.

``_DenseSteps`` (single shooting) solves

    min_d ||r + J d||^2 + lambda ||D d||^2   s.t.  lo <= d <= hi

on the QR factor of the dense Jacobian (``scipy.optimize.lsq_linear``,
method ``bvls``); ``_KKTSteps`` (multiple shooting) solves the damped
subproblem subject to the linearised continuity constraints by a sparse KKT
system, the bounds by an active set.  Both take the step generator's
scaling ``D`` (Moré: the largest column norm of ``J`` seen so far) from the
solver; ``step(lam)`` returns ``(step, largest continuity multiplier)``,
``decrease(step, alpha)`` the decrease of ``0.5 ||r||^2`` the linearisation
predicts along it and ``r_dot_jd(step)`` the product ``r . J step`` (the
merit's penalty weight).  :func:`continuity_hint` says why a
multiple-shooting step could not join a run's segments.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack
from scipy.optimize import lsq_linear

from pendid.identify.problem import Evaluation, Problem

__all__ = ["_DenseSteps", "_KKTSteps", "_bounded_step", "_tall_qr_r", "_qr_r", "_dot", "continuity_hint",
           "CONTINUITY_GROWTH_HINT"]

#: a multiple-shooting fit that fails names a run whose continuity grows a state error more than this
CONTINUITY_GROWTH_HINT = 1e4


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    """``a . b`` without BLAS: a multithreaded OpenBLAS makes such small calls slow when a core is busy."""
    with np.errstate(over="ignore", invalid="ignore"):
        return float(np.einsum("i,i->", a, b))


def _bounded_step(R, a, D, lam, lo, hi) -> np.ndarray:
    """argmin ||a + R d||^2 + lam ||D d||^2 over lo <= d <= hi (solved in the variables D d)."""
    n = R.shape[1]
    A = np.vstack([R / D, np.sqrt(lam) * np.eye(n)])
    b = np.concatenate([-a, np.zeros(n)])
    if np.all(np.isinf(lo)) and np.all(np.isinf(hi)):
        return np.linalg.lstsq(A, b, rcond=None)[0] / D
    lo = np.minimum(lo, 0.0)
    hi = np.maximum(hi, 0.0)
    # lsq_linear wants lo < hi strictly; a variable pinned at both bounds cannot move
    pinned = ~(lo < hi)
    if pinned.any():
        d = np.zeros(n)
        keep = ~pinned
        if keep.any():
            d[keep] = _bounded_step(R[:, keep], a, D[keep], lam, lo[keep], hi[keep])
        return d
    lb, ub = lo * D, hi * D
    # lsq_linear's first move, without its checks (0.2 ms of a 0.3 ms step): the unbounded solution, kept when
    # it is inside the bounds; else the active set of bvls from it
    x = np.linalg.lstsq(A, b, rcond=-1)[0]
    if not np.all((x >= lb) & (x <= ub)):
        x = lsq_linear(A, b, bounds=(lb, ub), method="bvls", tol=1e-12, max_iter=None).x
    return np.clip(x / D, lo, hi)


#: rows per block of :func:`_tall_qr_r`
TSQR_BLOCK = 512


def _qr_r(A: np.ndarray) -> np.ndarray:
    """R factor ``(min(m, n), n)`` of ``A`` by LAPACK's ``dgeqrf``: ``np.linalg.qr(A, mode="r")`` without its overhead.

    numpy's wrapper costs about 30 us a call around a 13 us factorisation of a
    512 x 8 block (measured), and a fit factors some 400 of them.  The
    workspace is ample for a blocked factorisation (64 columns a block).
    """
    m, n = A.shape
    if m == 0 or n == 0:
        return np.zeros((min(m, n), n))
    qr, _, _, info = lapack.dgeqrf(A, lwork=max(1, 64 * n))
    if info != 0:  # pragma: no cover - only for an invalid argument
        raise ValueError(f"dgeqrf: argument {-info} invalid")
    return np.triu(qr[: min(m, n)])


def _tall_qr_r(A: np.ndarray, block: int = TSQR_BLOCK, first: list[np.ndarray] | None = None) -> np.ndarray:
    """R factor of a tall matrix by blocks (TSQR): QR of each block, then of the stacked R's.

    With ``A = [J, r]`` the last column of ``R`` holds ``Q^T r`` (no ``Q`` is formed).
    Small blocks also keep clear of a multithreaded OpenBLAS whose QR of a
    few thousand rows can take seconds instead of milliseconds.  ``first``:
    the R's of the first level, already computed block by block
    (:class:`pendid.identify.evaluation.DenseRows`); ``A`` is then not read
    but for its number of columns.
    """
    n = A.shape[1]
    if first is not None:
        A = np.vstack(first)
    while A.shape[0] > 2 * block:
        A = np.vstack([_qr_r(A[i : i + block]) for i in range(0, A.shape[0], block)])
    R = _qr_r(A)
    if R.shape[0] < n:  # fewer rows than columns
        R = np.vstack([R, np.zeros((n - R.shape[0], n))])
    return R


class _DenseSteps:
    """Single shooting: bounded LM steps from the QR factor of the dense Jacobian.

    After the factorisation everything is done in the ``n_z`` space of
    ``Q^T [J r] = [R a; 0 rho]``: ``||r + J d||^2 = rho^2 + ||a + R d||^2``, so
    a step's predicted decrease of ``0.5 ||r||^2`` is
    ``0.5 (||a||^2 - ||a + R d||^2)`` (no product with the tall ``J``, and no
    cancellation against ``||r||^2``), and the column norms of ``J`` (Moré's
    scaling) are those of ``R``.
    """

    def __init__(self, problem: Problem, ev: Evaluation, lo, hi, dmax):
        dense = getattr(ev, "dense", None)  # built while the Jacobian chunks were evaluated (DenseRows)
        J, first = dense if dense is not None else (problem.dense_jacobian(ev), None)
        n = J.shape[1]
        A = np.empty((0, n + 1)) if first is not None else np.column_stack([J, ev.r])  # [J r]
        Raug = _tall_qr_r(A, first=first)
        self.R, self.a = Raug[:n, :n], Raug[:n, n]
        # a NaN or inf in J reaches R (the reflector of its column has an infinite or NaN norm); the residuals
        # are finite here (the solver rejects a trial before)
        self.finite = bool(np.all(np.isfinite(Raug)))
        self.dmax = dmax
        if self.finite:
            self.dmax = np.maximum(dmax, np.sqrt(np.einsum("ij,ij->j", self.R, self.R)))
        top = float(self.dmax.max()) if self.dmax.size else 1.0
        self.D = np.maximum(self.dmax, 1e-12 * (top if top > 0 else 1.0))
        self.D = np.where(self.D > 0, self.D, 1.0)
        self.lo, self.hi = lo, hi

    def step(self, lam: float):
        """The damped, bounded step ``d`` for damping ``lam``, and the largest continuity multiplier (none: 0)."""
        return _bounded_step(self.R, self.a, self.D, lam, self.lo, self.hi), 0.0

    def decrease(self, d: np.ndarray, alpha: float = 1.0) -> float:
        """Decrease of ``0.5 ||r||^2`` the linearisation predicts for the step ``alpha d``."""
        ra = self.a + alpha * np.einsum("ij,j->i", self.R, d)
        return 0.5 * (_dot(self.a, self.a) - _dot(ra, ra))

    def r_dot_jd(self, d: np.ndarray) -> float:
        """``r . (J d)``."""
        return _dot(self.a, np.einsum("ij,j->i", self.R, d))


class _KKTSteps:
    """Multiple shooting: constrained Gauss-Newton steps from the sparse KKT system.

    ``min 0.5 ||r + J dw||^2 + 0.5 lam ||D dw||^2  s.t.  d + G dw = 0,  lo <= dw <= hi``;
    the bounds (on parameters only) by a primal active-set loop, each
    equality-constrained subproblem by a sparse LU of its KKT matrix.
    """

    def __init__(self, problem: Problem, ev: Evaluation, lo, hi, dmax):
        from scipy import sparse

        self.sparse = sparse
        self.J, self.G = problem.sparse_system(ev)
        self.finite = bool(np.all(np.isfinite(self.J.data)) and np.all(np.isfinite(self.G.data)))
        self.H = (self.J.T @ self.J).tocsc()
        self.g = self.J.T @ ev.r
        self.r, self._last = ev.r, None
        self.d = ev.defects
        diag = np.sqrt(np.abs(self.H.diagonal()))
        self.dmax = np.maximum(dmax, diag) if self.finite else dmax
        top = float(self.dmax.max()) if self.dmax.size else 1.0
        self.D = np.maximum(self.dmax, 1e-12 * (top if top > 0 else 1.0))
        self.D = np.where(self.D > 0, self.D, 1.0)
        self.lo, self.hi = lo, hi
        self.bounded = np.flatnonzero(np.isfinite(lo) | np.isfinite(hi))

    def _solve(self, lam: float, active: dict[int, float]):
        from scipy.sparse.linalg import splu

        sp = self.sparse
        n, m = self.H.shape[0], self.G.shape[0]
        idx = sorted(active)
        E = sp.csr_matrix((np.ones(len(idx)), (np.arange(len(idx)), idx)), shape=(len(idx), n))
        A = sp.vstack([self.G, E]).tocsr()
        Hl = self.H + sp.diags(lam * self.D**2)
        K = sp.bmat([[Hl, A.T], [A, None]], format="csc")
        rhs = np.concatenate([-self.g, -self.d, [active[i] for i in idx]])
        sol = splu(K).solve(rhs)
        return sol[:n], sol[n : n + m], dict(zip(idx, sol[n + m :]))

    def step(self, lam: float):
        active: dict[int, float] = {}
        dw = np.zeros(self.H.shape[0])
        mu = np.zeros(self.G.shape[0])
        for _ in range(2 * self.bounded.size + 2):
            dw, mu, eta = self._solve(lam, active)
            tol = 1e-12 * (1.0 + np.abs(dw))
            low = [i for i in self.bounded if i not in active and dw[i] < self.lo[i] - tol[i]]
            high = [i for i in self.bounded if i not in active and dw[i] > self.hi[i] + tol[i]]
            if low or high:
                for i in low:
                    active[i] = float(self.lo[i])
                for i in high:
                    active[i] = float(self.hi[i])
                continue
            # release bounds whose multiplier has the wrong sign (they pull inward)
            wrong = {
                i: abs(v) for i, v in eta.items()
                if (active[i] == self.lo[i] and v > 0) or (active[i] == self.hi[i] and v < 0)
            }
            if wrong:
                del active[max(wrong, key=wrong.get)]
                continue
            break
        dw = np.clip(dw, np.minimum(self.lo, 0.0), np.maximum(self.hi, 0.0))
        return dw, float(np.max(np.abs(mu))) if mu.size else 0.0

    def _jd(self, d: np.ndarray) -> np.ndarray:
        """``J d``, kept for the last ``d`` (a line search asks for several step lengths along one)."""
        if self._last is None or self._last[0] is not d:
            self._last = (d, self.J @ d)
        return self._last[1]

    def decrease(self, d: np.ndarray, alpha: float = 1.0) -> float:
        """Decrease of ``0.5 ||r||^2`` the linearisation predicts for the step ``alpha d``."""
        rt = self.r + alpha * self._jd(d)
        return 0.5 * (_dot(self.r, self.r) - _dot(rt, rt))

    def r_dot_jd(self, d: np.ndarray) -> float:
        """``r . (J d)``."""
        return _dot(self.r, self._jd(d))


def continuity_hint(problem, ev: Evaluation | None) -> str:
    """Why a multiple-shooting fit cannot join its segments, when a run's continuity is that unstable; else "".

    Appended to the message of a fit that did not converge: over a run whose
    linearised continuity multiplies a state error by more than
    :data:`CONTINUITY_GROWTH_HINT` (:meth:`Problem.continuity_growth`), the
    constrained Gauss-Newton step moves the later segment states by as much,
    and the simulation from them diverges.  Such a run (an unstable plant
    held by a controller that is not simulated) is fitted in short pieces.
    """
    growth_of = getattr(problem, "continuity_growth", None)
    if ev is None or ev.lin is None or growth_of is None:
        return ""
    growth = growth_of(ev)
    if not growth:
        return ""
    name, factor = max(growth.items(), key=lambda item: item[1])
    if not factor > CONTINUITY_GROWTH_HINT:
        return ""
    return (f"; the linearised continuity multiplies a state error by {factor:.2g} over run {name} (an unstable "
            "stretch simulated open loop), so a step joining its segments moves the later segment states as "
            "much: fit short pieces instead (the runs' split with identify.estimate_initial_state)")
