"""The time-varying LQR along a plan: the backward Riccati recursion, its gains and cost-to-go.

Along a planned swing-up ``(X_k, U_k)``, ``k = 0 .. N`` (NMPC nodes, reduced
states), the controller model's step ``F`` (the NMPC's own RK4 map) is
linearised at every node by CasADi's AD::

    A_k = dF/dx (X_k, U_k),   B_k = dF/du (X_k, U_k)

and the discrete time-varying LQR of the tracker's stage weights
(``Q = dt diag(q)``, ``R = dt diag(r)``, the same scaling as the NMPC's stage
cost ``dt l(x, u)``) runs backwards from the cost-to-go at the target,
``P_N = P_inf`` of the discrete algebraic Riccati equation at upright (the
NMPC's ``lqr`` terminal weight)::

    K_k = (R + B_k' P_{k+1} B_k)^-1 B_k' P_{k+1} A_k
    P_k = Q + K_k' R K_k + (A_k - B_k K_k)' P_{k+1} (A_k - B_k K_k)     (Joseph form: symmetric, PSD)

Past the plan's end the plan is the target, so ``P_k = P_inf`` and
``K_k = K_inf`` there.  Two consumers:

* :class:`TVLQRPolicy`: ``u = sat(U_k - K_k (x - X_k))`` (angle errors wrapped),
  the TVLQR tracker of the plan with no MPC; :class:`TVLQRCatch`, the same law
  engaged near the end, the funnel into the upright LQR (the same recursion
  continued into ``K_inf``);
* the NMPC's ``riccati`` terminal cost: at step ``j`` the horizon-``N`` RTI ends
  with ``e' P_{j+N} e``, the cost-to-go of the rest of the plan (MPC with an LQR
  terminal cost, Rawlings, Mayne and Diehl 2017 §2.5; along a trajectory the
  TVLQR's cost-to-go, Tedrake's LQR-trees, 2010).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from pendid.nmpc.dynamics import wrap_angle

__all__ = ["step_jacobians", "riccati_recursion", "PlanFeedback", "plan_feedback", "TVLQRPolicy", "TVLQRCatch"]


def step_jacobians(F: ca.Function, X: np.ndarray, U: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``A_k = dF/dx``, ``B_k = dF/du`` of the step ``F(x, u, p)`` at the nodes ``(X_k, U_k)``, by AD.

    Parameters
    ----------
    F : casadi.Function
        Discrete step ``x_{k+1} = F(x_k, u_k, p)``.
    X : ndarray, shape (N + 1, nx) or (N, nx)
        States at the nodes (only the first ``N`` are used).
    U : ndarray, shape (N, nu)
        Inputs over the intervals.
    p : array
        Model parameter values.

    Returns
    -------
    A : ndarray, shape (N, nx, nx)
    B : ndarray, shape (N, nx, nu)
    """
    nx, nu = F.size1_in(0), F.size1_in(1)
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", nu)
    Fx = F(x, u, ca.DM(np.asarray(p, dtype=float)))
    jac = ca.Function("step_jacobians", [x, u], [ca.jacobian(Fx, x), ca.jacobian(Fx, u)])
    N = np.asarray(U).shape[0]
    many = jac.map(N)
    A, B = many(np.asarray(X, dtype=float)[:N].T, np.asarray(U, dtype=float).T)
    A = np.array(A, dtype=float).reshape(nx, N, nx).transpose(1, 0, 2)
    B = np.array(B, dtype=float).reshape(nx, N, nu).transpose(1, 0, 2)
    return A, B


def riccati_recursion(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
                      P_end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Backward Riccati recursion of the discrete time-varying LQR (module docstring).

    Minimises ``sum_{k<N} (e_k' Q e_k + v_k' R v_k) + e_N' P_end e_N`` subject to
    ``e_{k+1} = A_k e_k + B_k v_k``; the optimum is ``v_k = -K_k e_k`` with cost
    ``e_0' P_0 e_0``.

    Parameters
    ----------
    A : ndarray, shape (N, nx, nx)
    B : ndarray, shape (N, nx, nu)
    Q : ndarray, shape (nx, nx)
        Stage state weight (symmetric, PSD).
    R : ndarray, shape (nu, nu)
        Stage input weight (symmetric, positive definite).
    P_end : ndarray, shape (nx, nx)
        Terminal weight.

    Returns
    -------
    P : ndarray, shape (N + 1, nx, nx)
        Cost-to-go at every node, ``P[N] = P_end``.
    K : ndarray, shape (N, nu, nx)
        Feedback gains.
    """
    N, nx, nu = B.shape
    P = np.empty((N + 1, nx, nx))
    K = np.empty((N, nu, nx))
    P[N] = 0.5 * (P_end + P_end.T)
    for k in range(N - 1, -1, -1):
        Pn = P[k + 1]
        BtP = B[k].T @ Pn
        K[k] = np.linalg.solve(R + BtP @ B[k], BtP @ A[k])
        Acl = A[k] - B[k] @ K[k]
        Pk = Q + K[k].T @ R @ K[k] + Acl.T @ Pn @ Acl
        P[k] = 0.5 * (Pk + Pk.T)
    return P, K


@dataclass(frozen=True)
class PlanFeedback:
    """A plan with its TVLQR: nodes, gains and cost-to-go, the target's past its end.

    Attributes
    ----------
    X : ndarray, shape (N + 1, nx)
        Planned (reduced) states.
    U : ndarray, shape (N, nu)
        Planned inputs.
    K : ndarray, shape (N, nu, nx)
    P : ndarray, shape (N + 1, nx, nx)
    K_inf, P_inf : ndarray
        The upright LQR's gain and cost-to-go (used past the plan's end).
    x_ref, u_ref : ndarray
        The target (reduced state) and its input.
    dt : float
        The node spacing, s (the NMPC's, or the plant's sample for a refined plan).
    """

    X: np.ndarray
    U: np.ndarray
    K: np.ndarray
    P: np.ndarray
    K_inf: np.ndarray
    P_inf: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    dt: float

    @property
    def N(self) -> int:
        return self.U.shape[0]

    def node(self, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference state, input and gain at plan node ``j`` (the target's LQR past the end)."""
        if j < self.N:
            return self.X[j], self.U[j], self.K[j]
        return self.x_ref, self.u_ref, self.K_inf

    def cost_to_go(self, j: int) -> np.ndarray:
        """``P_j``: ``P_inf`` from the plan's last node on."""
        return self.P[j] if j <= self.N else self.P_inf


def plan_feedback(nmpc, X: np.ndarray, U: np.ndarray, *, dt: float | None = None,
                  p_plan: np.ndarray | None = None, q: np.ndarray | None = None,
                  r: np.ndarray | None = None) -> PlanFeedback:
    """The TVLQR along the plan ``(X, U)`` with ``nmpc``'s model, weights and upright LQR.

    Parameters
    ----------
    nmpc : pendid.nmpc.ocp.NMPC
        The tracker: its controller model and step ``F``, ``dt``, stage weights ``q``,
        ``r``, target and parameter values (the Jacobians' and the LQR's).
    X, U : ndarray
        The plan at ``nmpc``'s nodes (reduced states (N + 1, nx), inputs (N, nu)).
    dt : float, optional
        The feedback's own period, s, a whole fraction of ``nmpc.dt`` (default: ``nmpc.dt``,
        the NMPC's nodes).  A finer one (the plant's sample) refines the plan: each interval
        is rolled out from its node under its held input with the model's RK4 at that step
        (sub-steps no longer than the NMPC's), and the recursion runs at every fine node.
    p_plan : array, optional
        The plan's own model values for that rollout (``plan.parameters``, e.g. its lower
        current limit; default the tracker's), so the fine nodes join up as the plan does.
    q, r : array, optional
        State (reduced order) and input weights of the recursion (default the NMPC's stage weights).
    """
    from pendid.nmpc.transcription import upright_riccati

    X = np.asarray(X, dtype=float)
    U = np.asarray(U, dtype=float)
    F, h = nmpc.F, nmpc.dt
    if dt is not None and abs(dt - nmpc.dt) > 1e-12:
        m = int(round(nmpc.dt / dt))
        if m < 1 or abs(m * dt - nmpc.dt) > 1e-9 * nmpc.dt:
            raise ValueError(f"plan_feedback: dt {dt:g} s is not a whole fraction of the NMPC's {nmpc.dt:g} s")
        h = nmpc.dt / m
        F = nmpc.dyn.step(h, max(1, -(-nmpc.substeps // m)))
        X, U = _refine(F, X, U, m, nmpc.p if p_plan is None else np.asarray(p_plan, dtype=float))
    A, B = step_jacobians(F, X, U, nmpc.p)
    q = nmpc.q if q is None else np.asarray(q, dtype=float)
    r = nmpc.r if r is None else np.asarray(r, dtype=float)
    Q = np.diag(h * q)
    R = np.diag(h * np.maximum(r, 1e-12))
    P_inf, A_inf, B_inf = upright_riccati(nmpc, q, r, F=F, dt=h)
    P, K = riccati_recursion(A, B, Q, R, P_inf)
    BtP = B_inf.T @ P_inf
    K_inf = np.linalg.solve(R + BtP @ B_inf, BtP @ A_inf)
    return PlanFeedback(X, U, K, P, K_inf, P_inf, nmpc.x_ref.copy(), nmpc.u_ref.copy(), h)


def _refine(F: ca.Function, X: np.ndarray, U: np.ndarray, m: int, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The plan at ``m`` fine nodes per interval: each interval rolled out from its node, its input held."""
    roll = F.mapaccum(m)
    N, nx = U.shape[0], X.shape[1]
    Xf = np.empty((N * m + 1, nx))
    for k in range(N):
        Xf[k * m] = X[k]
        Xf[k * m + 1:(k + 1) * m + 1] = np.array(roll(X[k], np.tile(U[k][:, None], (1, m)), p), dtype=float).T
    Xf[N * m] = X[N]
    return Xf, np.repeat(U, m, axis=0)


class _PlanLaw:
    """``u = sat(U_j - K_j (x - X_j))`` at plan node ``j``, angle errors wrapped into ``[-pi, pi)``.

    Parameters
    ----------
    feedback : PlanFeedback
    slow : list of int
        Indices of the reduced states in the model's state order.
    is_angle : ndarray of bool
        Reduced states that are angles.
    u_limits : array
        Symmetric input bounds.
    """

    def __init__(self, feedback: PlanFeedback, slow, is_angle, u_limits):
        self.fb = feedback
        self.slow = list(slow)
        self.angle = np.asarray(is_angle, dtype=bool)
        self.u_limits = np.asarray(u_limits, dtype=float)
        self.period = float(feedback.dt)

    def law(self, j: int, x_full: np.ndarray) -> np.ndarray:
        """The input at plan node ``j`` for the (full) state ``x_full``."""
        xr, ur, K = self.fb.node(j)
        e = np.asarray(x_full, dtype=float)[self.slow] - xr
        e[self.angle] = wrap_angle(e[self.angle])
        return np.clip(ur - K @ e, -self.u_limits, self.u_limits)


class TVLQRPolicy(_PlanLaw):
    """The plan's TVLQR as the swing policy (:class:`_PlanLaw`), a new input every period, held in between.

    ``j`` counts the periods since the policy started (its first call).  The
    period is the feedback's node spacing ``feedback.dt``, a whole multiple of
    the plant's sampling period ``plant_dt`` (s).
    """

    name = "tvlqr"

    def __init__(self, feedback: PlanFeedback, slow, is_angle, u_limits, plant_dt: float):
        super().__init__(feedback, slow, is_angle, u_limits)
        self.ratio = int(round(self.period / plant_dt))
        self.solves: list = []
        self.plans: list = []
        self.reset()

    def reset(self) -> None:
        self._k0 = None
        self._u = np.asarray(self.fb.u_ref, dtype=float).copy()

    def step(self, k: int, t: float, y: np.ndarray, x: np.ndarray) -> np.ndarray:
        """A new input every period (plan node ``(k - k_0) / ratio``), held in between."""
        if self._k0 is None:
            self._k0 = k
        if (k - self._k0) % self.ratio == 0:
            self._u = self.law((k - self._k0) // self.ratio, x)
        return self._u


class TVLQRCatch(_PlanLaw):
    """The plan's TVLQR as the catch of :class:`pendid.nmpc.policies.SwingupController` (a funnel).

    On the run's clock: called at time ``t`` it acts at plan node ``floor(t / period)``,
    so engaged near the plan's end it follows the rest of the plan into the upright
    LQR past it; a new input once per period (zero-order hold, as the gains were designed).
    """

    def __init__(self, feedback: PlanFeedback, slow, is_angle, u_limits):
        super().__init__(feedback, slow, is_angle, u_limits)
        self.engage(None)

    def engage(self, x) -> None:
        """Compute a new input at the next call (the catch's first)."""
        self._j = None
        self._u = np.asarray(self.fb.u_ref, dtype=float).copy()

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray:
        """The input at plan node ``floor(t / period)`` for the state ``x``."""
        j = int(np.floor(t / self.period + 1e-9))
        if self._j != j:
            self._j = j
            self._u = self.law(j, x)
        return self._u
