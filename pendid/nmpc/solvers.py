"""The NMPC's solvers: IPOPT and ``sqpmethod`` set up, the real-time iteration, quiet QP options."""

from __future__ import annotations

import casadi as ca
import numpy as np

from pendid.errors import ConfigError

__all__ = ["RealTimeIteration", "nlp_solver", "qp_options"]


def qp_options(qp_solver: str) -> dict:
    """Quiet options of a CasADi QP solver (``conic``)."""
    opts: dict = {"error_on_fail": False}
    if qp_solver == "qrqp":
        opts.update({"print_iter": False, "print_header": False})
    elif qp_solver == "osqp":
        opts.update({"osqp": {"verbose": False, "eps_abs": 1e-7, "eps_rel": 1e-7, "polish": True}})
    elif qp_solver == "qpoases":
        opts.update({"printLevel": "none"})
    return opts


class RealTimeIteration:
    """Gauss-Newton SQP with full steps: the real-time iteration of Diehl et al. (2002, 2005).

    Each iteration linearises the continuity constraints ``g(w) = 0`` and the
    least-squares residuals ``r(w)`` of the cost (``J = |r|^2``) at the current
    iterate and solves one sparse QP::

        min_d  d' J_r' J_r d + 2 r' J_r d    s.t.  g + J_g d = 0,  lbx - w <= d <= ubx - w

    then ``w <- w + d`` (no line search) and the QP's multipliers become the
    NLP's.  One iteration from the shifted previous solution is the
    real-time iteration proper: the problem is never solved to convergence,
    the iterate follows the moving optimum from step to step.  The iterate is
    always returned (``success`` means the QP was solved); one Jacobian
    evaluation per iteration, where ``sqpmethod`` evaluates it again at the
    new point for its convergence test.

    With ``tol`` the Gauss-Newton steps are iterated to convergence (up to
    ``max_iter``), the offline planner's solver: each QP step is shortened by
    a backtracking line search on the l1 merit function ``f + sigma |g|_1``
    (``sigma`` above the largest continuity multiplier, so that the merit's
    minima are the NLP's; Nocedal and Wright 2006, §18.3), and it stops when the
    full step and the continuity gaps are below ``tol`` (``success``: it converged).
    The QP's Hessian is ``J_r' J_r + mu I`` (Levenberg-Marquardt; ``mu`` divided
    by 10 after a full step, multiplied by 10 after a step shortened below
    half): full steps alone diverged from the double pendulum's L-BFGS guess
    (non-finite states after 6 steps), and without ``mu`` its QP steps reached
    1e4 in the stiff tacho loop's directions.

    Called like a CasADi ``nlpsol`` (``x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0``;
    ``lbg = ubg = 0``) and with its ``stats()``.
    """

    def __init__(self, nlp: dict, residual: ca.Function, qp_solver: str, qp_options: dict, max_iter: int = 1,
                 tol: float | None = None):
        w, p = nlp["x"], nlp["p"]
        g = nlp["g"]
        R = residual(w, p)
        JR = ca.jacobian(R, w)
        H = 2.0 * ca.mtimes(JR.T, JR)
        grad = 2.0 * ca.mtimes(JR.T, R)
        Jg = ca.jacobian(g, w)
        if tol is not None:  # Levenberg-Marquardt: H + mu I, mu adapted to the line search's step
            mu = type(w).sym("mu")
            H = H + mu * type(w).eye(w.shape[0])
            self._lin = ca.Function("gn_linearisation", [w, p, mu], [H, grad, g, Jg])
        else:
            self._lin = ca.Function("rti_linearisation", [w, p], [H, grad, g, Jg])
        self._merit = ca.Function("rti_merit", [w, p], [nlp["f"], g])
        self._qp = ca.conic("rti_qp", qp_solver, {"h": H.sparsity(), "a": Jg.sparsity()}, qp_options)
        self.max_iter = int(max_iter)
        self.tol = tol
        self._stats: dict = {}

    def stats(self) -> dict:
        return dict(self._stats)

    def __call__(self, *, x0, p, lbx, ubx, lbg=0.0, ubg=0.0, lam_x0=None, lam_g0=None) -> dict:
        w = np.asarray(x0, dtype=float).copy()
        lbx = np.asarray(lbx, dtype=float)
        ubx = np.asarray(ubx, dtype=float)
        lam_x = np.zeros(w.size) if lam_x0 is None else np.asarray(lam_x0, dtype=float)
        lam_g = None if lam_g0 is None else np.asarray(lam_g0, dtype=float)
        ok, status, iterations, converged = True, "RTI_Step", 0, False
        sigma = 0.0  # penalty of the l1 merit function (line search of the converging form)
        mu = 1e-2  # its Levenberg-Marquardt term
        for _ in range(self.max_iter):
            iterations += 1
            H, grad, g, Jg = self._lin(w, p) if self.tol is None else self._lin(w, p, mu)
            g = np.array(g, dtype=float).ravel()
            if not (np.all(np.isfinite(g)) and np.all(np.isfinite(np.array(grad)))
                    and np.all(np.isfinite(Jg.nonzeros())) and np.all(np.isfinite(H.nonzeros()))):
                ok, status = False, "RTI_Nonfinite"
                break
            args = dict(h=H, g=grad, a=Jg, lba=-g, uba=-g, lbx=lbx - w, ubx=ubx - w, x0=np.zeros(w.size),
                        lam_x0=lam_x)
            if lam_g is not None:
                args["lam_a0"] = lam_g
            sol = self._qp(**args)
            ok = bool(self._qp.stats().get("success", False))
            d = np.array(sol["x"], dtype=float).ravel()
            if not np.all(np.isfinite(d)):
                ok, status = False, "RTI_QP_Failed"
                break
            qp_lam_x = np.array(sol["lam_x"], dtype=float).ravel()
            qp_lam_g = np.array(sol["lam_a"], dtype=float).ravel()
            alpha = 1.0
            if self.tol is not None:
                sigma = max(sigma, 1.1 * float(np.max(np.abs(qp_lam_g), initial=0.0)))
                alpha = self._line_search(w, d, p, g, np.array(grad, dtype=float).ravel(), sigma)
                mu = max(1e-9, mu / 10) if alpha == 1.0 else (min(1e6, mu * 10) if alpha < 0.5 else mu)
            w = w + alpha * d
            lam_x = qp_lam_x if lam_g is None or alpha == 1.0 else (1 - alpha) * lam_x + alpha * qp_lam_x
            lam_g = qp_lam_g if lam_g is None or alpha == 1.0 else (1 - alpha) * lam_g + alpha * qp_lam_g
            if not ok:
                status = "RTI_QP_Failed"
                break
            if (self.tol is not None and alpha == 1.0
                    and max(np.max(np.abs(d)), np.max(np.abs(g), initial=0.0)) < self.tol):
                converged, status = True, "GN_Converged"
                break
        if self.tol is not None:
            if ok and not converged:
                status = "GN_Maximum_Iterations_Exceeded"
            ok = ok and converged
        self._stats = {"return_status": status, "success": ok, "iter_count": iterations}
        if lam_g is None:
            lam_g = np.zeros(int(self._lin.size1_out(2)))
        return {"x": w, "lam_x": lam_x, "lam_g": lam_g}

    def _line_search(self, w, d, p, g, grad, sigma: float) -> float:
        """Backtracking on the l1 merit ``f + sigma |g|_1`` (Armijo, 1e-4), halving from the full step.

        The directional derivative of the merit along the QP step is
        ``grad' d - sigma |g|_1`` (the step zeroes the linearised gaps).
        """
        def merit(v):
            f, gv = self._merit(v, p)
            val = float(f) + sigma * float(np.sum(np.abs(np.array(gv, dtype=float))))
            return val if np.isfinite(val) else np.inf

        phi0 = merit(w)
        slope = float(grad @ d) - sigma * float(np.sum(np.abs(g)))
        alpha = 1.0
        for _ in range(30):
            if merit(w + alpha * d) <= phi0 + 1e-4 * alpha * min(slope, 0.0):
                return alpha
            alpha *= 0.5
        return alpha


def nlp_solver(
    nlp: dict, kind: str, qp_solver: str, max_iter: int, tol: float, *, warm: bool, hessian: str,
    gn_hessian: dict | None, residual: ca.Function, expand: bool = True, converge: bool = False,
):
    """The NMPC's solver of ``nlp``: IPOPT, CasADi's ``sqpmethod``, or the real-time iteration.

    Parameters
    ----------
    kind : {"ipopt", "sqp", "rti"}
    qp_solver : str
        QP solver of ``sqp`` and ``rti``.
    max_iter : int
    tol : float
    warm : bool
        IPOPT options for a warm-started solve.
    hessian : {"exact", "limited-memory", "gauss-newton"}
    gn_hessian : dict, optional
        Gauss-Newton Hessians of the Lagrangian by solver (``"ipopt"``, ``"sqp"``), when ``hessian`` is that.
    residual : casadi.Function
        ``R(w, p)``, the cost's least-squares residuals (for ``rti``).
    expand : bool
        Expand an MX NLP to SX (False for a structured MX transcription).
    converge : bool
        ``rti``: iterate the Gauss-Newton steps until they are below ``tol``.
    """
    if kind == "ipopt":
        gn = gn_hessian is not None
        ipopt = {"print_level": 0, "sb": "yes", "max_iter": int(max_iter), "tol": tol, "acceptable_tol": 1e-4,
                 "hessian_approximation": "exact" if gn else hessian}
        if warm:
            ipopt.update({"warm_start_init_point": "yes", "mu_init": 1e-3, "warm_start_bound_push": 1e-6,
                          "warm_start_mult_bound_push": 1e-6})
        opts = {"expand": expand, "print_time": False, "ipopt": ipopt}
        if gn:
            opts["hess_lag"] = gn_hessian["ipopt"]
        return ca.nlpsol("nmpc_ipopt", "ipopt", nlp, opts)
    if kind == "rti":
        if gn_hessian is None:
            raise ConfigError("nmpc.solver: type rti needs hessian gauss-newton")
        return RealTimeIteration(nlp, residual, qp_solver, qp_options(qp_solver), max_iter, tol if converge else None)
    if kind == "sqp":
        qp_opts = qp_options(qp_solver)
        opts = {
            "expand": expand,
            "print_time": False,
            "qpsol": qp_solver,
            "qpsol_options": qp_opts,
            "max_iter": int(max_iter),
            "tol_pr": tol,
            "tol_du": max(tol, 1e-4),
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "error_on_fail": False,
        }
        if gn_hessian is not None:
            opts["hess_lag"] = gn_hessian["sqp"]
        elif hessian == "limited-memory":
            opts["hessian_approximation"] = "limited-memory"
        else:
            opts["convexify_strategy"] = "eigen-clip"
        if int(max_iter) == 1:
            opts["max_iter_ls"] = 0
        return ca.nlpsol("nmpc_sqp", "sqpmethod", nlp, opts)
    raise ConfigError(f"nmpc.solver.type: expected ipopt, sqp or rti, found {kind!r}")
