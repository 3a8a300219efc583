"""Solvers of the simulation-error least-squares problem.

``gauss_newton``
    A bounded Levenberg-Marquardt method on CasADi's exact Jacobians.  Each
    step solves the damped, *bounded* linear least-squares subproblem

        min_d ||r + J d||^2 + lambda ||D d||^2   s.t.  lb - z <= d <= ub - z

    exactly (``scipy.optimize.lsq_linear``, method ``bvls``, on the QR factor
    of ``J``), so an active bound stops a parameter without distorting the
    step of the others (not clipping).  ``D`` is Moré's scaling (largest
    column norm of ``J`` seen so far).  A trial step whose simulation gives
    NaN or inf, or a cost that does not decrease, is rejected and the
    damping grows (Nielsen's update).  In multiple shooting each step solves
    the damped Gauss-Newton subproblem subject to the linearised continuity
    constraints (sparse KKT system, bounds by an active set), and a
    backtracking line search along it accepts on the exact-penalty merit
    ``0.5 ||r||^2 + nu ||defects||_1``, ``nu`` above the continuity
    multipliers (Nocedal & Wright §18.3).

``sqp`` and ``ipopt``
    CasADi ``nlpsol`` (``sqpmethod`` with the ``qrqp`` QP solver, or IPOPT) on
    ``min 0.5 ||r(w)||^2`` subject to the continuity constraints and the
    bounds, with the Gauss-Newton Hessian ``lam_f J^T J`` supplied as the
    ``hess_lag`` function (constraint curvature neglected: the constrained
    Gauss-Newton method).

The step subproblems are :mod:`pendid.identify.steps`.  Both solvers report
their iterations (cost and step) as the ``fitting`` phase of
:mod:`pendid.progress`.

Every solver reports why it stopped, as text: ``converged``,
``iteration limit``, ``step too small``, ``simulation diverged`` (the
simulation at the start gave NaN/inf, or every trial step did), or
``failed: <solver message>``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np
from pendid import progress
from pendid.identify.problem import Evaluation, Problem
from pendid.identify.steps import (  # noqa: F401  (_tall_qr_r: used from here)
    _DenseSteps, _KKTSteps, _dot, _tall_qr_r, continuity_hint,
)

__all__ = ["SolverOutcome", "gauss_newton", "nlp_solve", "STATUSES", "continuity_hint"]

STATUSES = ("converged", "iteration limit", "step too small", "simulation diverged")

#: defects below this (scaled state units) count as continuous
FEASIBILITY_TOLERANCE = 1e-8
#: above this damping an accepted step too short to decrease the cost is not taken for convergence: the undamped
#: Gauss-Newton step at the new point decides (a fit stuck at a damping of 1.5e8 with steps of 7e-11, 27 000 % off
#: the runs, had been reported "converged"); the damping is relative to Moré's scaling, so 1 is curvature's size
STALL_DAMPING = 1e3
#: costs above this multiple of the initial cost are treated like a diverged simulation
HUGE_COST_FACTOR = 1e12


@dataclass
class SolverOutcome:
    """Where a solver stopped, and why."""

    z: np.ndarray
    status: str
    message: str
    iterations: int
    evaluations: int
    diverged_trials: int = 0
    history: list[float] = field(default_factory=list)
    solve_time: float = 0.0
    evaluation: Evaluation | None = None


def _finite(ev: Evaluation) -> bool:
    return bool(np.all(np.isfinite(ev.r)) and np.all(np.isfinite(ev.defects)))


@dataclass
class _Iterate:
    """The state of a Gauss-Newton run between steps: the iterate, its linearisation and the damping."""

    z: np.ndarray
    ev: Evaluation
    lam: float
    grow: float = 2.0
    nu: float = 0.0  # weight of the l1 continuity penalty in the merit
    dmax: np.ndarray | None = None
    steps: object = None  # _DenseSteps or _KKTSteps at z
    rr: float = 0.0  # ||r||^2 at z
    dl1: float = 0.0  # ||defects||_1 at z
    iterations: int = 0
    trials: int = 0
    evaluations: int = 1
    diverged: int = 0
    rejected_since_accept: int = 0
    diverged_since_accept: int = 0
    step: float = 0.0  # largest change of the last trial step
    history: list[float] = field(default_factory=list)
    stalled_at: float = 0.0  # the damping of an accepted step too short to decrease the cost, above STALL_DAMPING


@dataclass
class _Trial:
    """The outcome of one line search along a damped step."""

    accepted: bool
    z: np.ndarray | None = None
    alpha: float = 1.0
    ratio: float = -np.inf
    pred: float = 0.0  # predicted merit decrease
    phi: float = 0.0  # merit at the iterate
    phit: float = 0.0  # merit at the accepted point
    ev: Evaluation | None = None  # residuals (and, speculated, the linearisation) at the accepted point


def _linearise(problem: Problem, it: _Iterate, Steps, lb, ub, tolerance: float) -> tuple[str, str] | None:
    """Build the step generator at ``it.z``; ``(status, message)`` when the iterate is final, else None."""
    it.steps = Steps(problem, it.ev, lb - it.z, ub - it.z, it.dmax)
    if not it.steps.finite:
        return "simulation diverged", "the sensitivities became NaN or inf"
    it.dmax = it.steps.dmax
    r = it.ev.r
    it.rr = _dot(r, r)
    it.dl1 = float(np.sum(np.abs(it.ev.defects)))
    dinf = float(np.max(np.abs(it.ev.defects))) if it.ev.defects.size else 0.0
    # first-order test: the (almost) undamped Gauss-Newton step
    d_gn, _ = it.steps.step(1e-12)
    pred_gn = it.steps.decrease(d_gn)
    if dinf <= FEASIBILITY_TOLERANCE and pred_gn <= tolerance * max(0.5 * it.rr, 1e-300):
        return "converged", f"the Gauss-Newton step predicts a relative decrease of the cost below {tolerance:g}"
    if it.stalled_at:
        return "step too small", (
            f"stalled, not at a minimum: the damping grew to {it.stalled_at:.1e} and the steps to {it.step:.1e} "
            f"(largest change) without a relative decrease of the cost above {tolerance:g}, while the Gauss-Newton "
            f"step still predicts one of {pred_gn / max(0.5 * it.rr, 1e-300):.2g}"
        )
    return None


def _line_search(problem: Problem, it: _Iterate, lb, ub, alphas, cost0: float, multiple: bool, log) -> _Trial:
    """Try the damped step ``steps.step(lam)`` at the step lengths ``alphas`` on the merit function.

    Single shooting: ``alphas = [1]`` (pure Levenberg-Marquardt, merit = cost);
    multiple shooting: backtracking on ``0.5 ||r||^2 + nu ||defects||_1``.
    """
    dz, mult = it.steps.step(it.lam)
    if multiple:
        # the step must descend on the merit: nu above the continuity multipliers and above 2 r.Jdz / ||defects||_1
        it.nu = max(it.nu, 1.01 * mult)
        if it.dl1 > 0:
            it.nu = max(it.nu, 2.0 * it.steps.r_dot_jd(dz) / it.dl1)
    phi = 0.5 * it.rr + it.nu * it.dl1
    trial = _Trial(accepted=False, phi=phi)
    for alpha in alphas:
        zt = np.clip(it.z + alpha * dz, lb, ub)
        it.step = float(np.max(np.abs(zt - it.z))) if zt.size else 0.0
        if it.step <= 1e-14 * (1.0 + float(np.max(np.abs(it.z)))):
            break
        pred = it.steps.decrease(dz, alpha) + it.nu * alpha * it.dl1
        # single shooting after an accepted step: the trial is linearised at once (one Jacobian
        # evaluation, which gives the residuals too, instead of a residual evaluation and then a
        # Jacobian one); after a rejection only its residuals, as a rejected trial's Jacobian is wasted
        speculate = not multiple and it.rejected_since_accept == 0
        evt = problem.evaluate(zt, jacobian=speculate)
        it.evaluations += 1
        it.trials += 1
        ok = _finite(evt) and evt.cost < HUGE_COST_FACTOR * cost0
        phit = 0.0
        if ok:
            phit = 0.5 * evt.cost + it.nu * float(np.sum(np.abs(evt.defects)))
            ratio = (phi - phit) / pred if pred > 0 else -np.inf
        else:
            it.diverged += 1
            it.diverged_since_accept += 1
            ratio = -np.inf
        if log is not None:
            log(
                f"trial {it.trials:3d}: cost {evt.cost if ok else float('nan'):.6e} "
                f"lambda {it.lam:.2e} alpha {alpha:.3g} ratio {ratio:.3g}"
            )
        if ratio > 1e-4:
            return _Trial(True, zt, alpha, ratio, pred, phi, phit, evt)
        trial = _Trial(False, None, alpha, ratio, pred, phi, phit)
    return trial


def _accept(problem: Problem, it: _Iterate, trial: _Trial, tolerance: float, max_iterations: int,
            final_jacobian: bool = True) -> tuple[str, str] | None:
    """Move to the accepted point, update the damping (Nielsen); ``(status, message)`` when done.

    A trial evaluated with its linearisation (single shooting, see
    :func:`_line_search`) keeps it.  Otherwise, without ``final_jacobian`` and
    without defects (single shooting), the linearisation at the accepted point
    is computed only when the solver goes on: a final iterate keeps the
    trial's residual-only evaluation.
    """
    it.z = trial.z
    it.iterations += 1
    it.rejected_since_accept = it.diverged_since_accept = 0
    ev = trial.ev if trial.ev is not None and getattr(trial.ev, "lin", None) is not None else None
    if ev is None and (final_jacobian or trial.ev is None or trial.ev.defects.size):
        ev = problem.evaluate(it.z, jacobian=True)
        it.evaluations += 1
    defects = (ev if ev is not None else trial.ev).defects
    decrease = trial.phi - trial.phit
    dinf = float(np.max(np.abs(defects))) if defects.size else 0.0
    done = None
    small = decrease <= tolerance * trial.phi and trial.pred <= tolerance * trial.phi and dinf <= FEASIBILITY_TOLERANCE
    if small and it.lam <= STALL_DAMPING:
        done = "converged", f"relative decrease of the cost below {tolerance:g}"
    elif it.iterations >= max_iterations:
        done = "iteration limit", f"stopped after {max_iterations} iterations"
    elif small:  # heavily damped: the undamped step at the new point tells a minimum from a stall (_linearise)
        it.stalled_at = it.lam
    if ev is None and done is None:
        ev = problem.evaluate(it.z, jacobian=True)
        it.evaluations += 1
    it.ev = ev if ev is not None else trial.ev
    it.history.append(it.ev.cost)
    if trial.alpha == 1.0:
        it.lam *= max(1.0 / 3.0, 1.0 - (2.0 * trial.ratio - 1.0) ** 3)
        it.grow = 2.0
    else:
        it.lam *= 2.0
    return done


def _reject(it: _Iterate, max_trials: int) -> tuple[str, str] | None:
    """Grow the damping after a rejected step; ``(status, message)`` when no step can be found."""
    it.rejected_since_accept += 1
    if it.step <= 1e-14 * (1.0 + float(np.max(np.abs(it.z)))) and it.lam > 1e10:
        return "step too small", (
            f"the step became smaller than 1e-14 (relative) after {it.iterations} iterations"
        )
    it.lam *= it.grow
    it.grow *= 2.0
    if it.lam > 1e16 or it.trials >= max_trials:
        if it.diverged_since_accept > 0 and it.diverged_since_accept >= it.rejected_since_accept:
            return "simulation diverged", (
                f"every trial step after iteration {it.iterations} gave a diverging simulation"
            )
        return "step too small", "no step decreasing the cost was found (damping at its limit)"
    return None


def gauss_newton(
    problem: Problem,
    z0: np.ndarray,
    *,
    max_iterations: int = 100,
    tolerance: float = 1e-9,
    initial_damping: float = 1e-3,
    log: Callable[[str], None] | None = None,
    final_jacobian: bool = True,
) -> SolverOutcome:
    """Bounded Levenberg-Marquardt / constrained Gauss-Newton (see the module docstring).

    Parameters
    ----------
    problem : Problem
        Or any object with the least-squares interface the solver uses:
        ``n_z``, ``shooting``, ``bounds()``, ``evaluate(z, jacobian=...)``
        returning an :class:`~pendid.identify.problem.Evaluation`, and
        ``dense_jacobian(ev)`` (single shooting) or ``sparse_system(ev)``
        (multiple shooting).
    z0 : ndarray
        Scaled start (clipped into the bounds).
    max_iterations : int
        Accepted steps allowed.
    tolerance : float
        Convergence when the (undamped) Gauss-Newton step predicts a relative
        decrease of the cost below ``tolerance`` with the defects closed, or
        an accepted step achieved and predicted one below it with the damping
        at most :data:`STALL_DAMPING`.  Above it the undamped step at the new
        point decides, and a fit whose undamped step still predicts a larger
        decrease stops as ``step too small`` (stalled, not at a minimum).
    initial_damping : float
        Initial ``lambda`` (dimensionless: the damping term is ``lambda ||D d||^2``).
    log : callable, optional
        Called with one line per trial step (default: the notes of the
        ``fitting`` phase, :mod:`pendid.progress`, when someone listens).
    final_jacobian : bool
        False: the returned ``evaluation`` may lack the linearisation (``lin``
        None) when it is not needed otherwise; for a fit whose intervals are
        not used.  The iterates and the status are the same.
    """
    t0 = time.perf_counter()
    lb, ub = problem.bounds()
    z = np.clip(np.asarray(z0, dtype=float), lb, ub)
    ev = problem.evaluate(z, jacobian=True)
    if not _finite(ev):
        return SolverOutcome(
            z, "simulation diverged", "the simulation at the initial values gives NaN or inf", 0, 1,
            history=[ev.cost], solve_time=time.perf_counter() - t0,
        )
    if problem.n_z == 0:
        return SolverOutcome(z, "converged", "nothing to estimate", 0, 1, history=[ev.cost],
                             solve_time=time.perf_counter() - t0, evaluation=ev)
    it = _Iterate(z=z, ev=ev, lam=float(initial_damping), dmax=np.zeros(problem.n_z), history=[ev.cost])
    with progress.phase("fitting", unit="iterations") as ph:
        ph.update(0, f"cost {ev.cost:.6g}")
        status, message = _iterate(problem, it, lb, ub, max_iterations, tolerance, log, final_jacobian, ph)
        if status != "converged":
            message += continuity_hint(problem, it.ev)
        ph.summary = _summary(status, it.iterations, it.ev.cost)
    return SolverOutcome(
        z=it.z,
        status=status,
        message=message,
        iterations=it.iterations,
        evaluations=it.evaluations,
        diverged_trials=it.diverged,
        history=it.history,
        solve_time=time.perf_counter() - t0,
        evaluation=it.ev,
    )


def _summary(status: str, iterations: int, cost: float) -> str:
    """The last line of a fit's progress phase."""
    return f"{status} after {iterations} iteration{'s' if iterations != 1 else ''}, cost {cost:.6g}"


def _iterate(problem: Problem, it: _Iterate, lb, ub, max_iterations: int, tolerance: float, log,
             final_jacobian: bool, ph: progress.Phase) -> tuple[str, str]:
    """Step from ``it`` until the solver stops; ``(status, message)``.  Each accepted step is one unit of ``ph``."""
    cost0 = max(it.ev.cost, 1e-300)
    multiple = problem.shooting == "multiple"
    Steps = _KKTSteps if multiple else _DenseSteps
    alphas = [0.5**k for k in range(11)] if multiple else [1.0]
    max_trials = 10 * max_iterations + 50
    if log is None and progress.active():
        log = ph.note  # the trial lines of a verbose listener
    recompute = True
    while True:
        if recompute:
            done = _linearise(problem, it, Steps, lb, ub, tolerance)
            if done is not None:
                return done
            recompute = False
        trial = _line_search(problem, it, lb, ub, alphas, cost0, multiple, log)
        if trial.accepted:
            done = _accept(problem, it, trial, tolerance, max_iterations, final_jacobian)
            ph.update(1, f"cost {it.ev.cost:.6g}, step {it.step:.2g}, lambda {it.lam:.1e}")
            recompute = True
        else:
            done = _reject(it, max_trials)
        if done is not None:
            return done


# ----------------------------------------------------------------------- nlpsol
_IPOPT_STATUS = {
    "Solve_Succeeded": "converged",
    "Solved_To_Acceptable_Level": "converged",
    "Maximum_Iterations_Exceeded": "iteration limit",
    "Search_Direction_Becomes_Too_Small": "step too small",
    "Invalid_Number_Detected": "simulation diverged",
    "Error_In_Step_Computation": "step too small",
    "Restoration_Failed": "step too small",
}


def nlp_solve(
    problem: Problem,
    z0: np.ndarray,
    *,
    solver: str = "sqp",
    max_iterations: int = 100,
    tolerance: float = 1e-9,
    verbose: bool = False,
) -> SolverOutcome:
    """Solve with CasADi ``nlpsol`` (``sqp``: sqpmethod + qrqp; ``ipopt``) and a Gauss-Newton Hessian.

    Each iteration is one unit of the ``fitting`` phase (:mod:`pendid.progress`),
    with its cost and step, when someone listens.
    """
    t0 = time.perf_counter()
    lb, ub = problem.bounds()
    z0 = np.clip(np.asarray(z0, dtype=float), lb, ub)
    ev0 = problem.evaluate(z0)
    if not _finite(ev0):
        return SolverOutcome(z0, "simulation diverged", "the simulation at the initial values gives NaN or inf", 0, 1,
                             solve_time=time.perf_counter() - t0)
    f_ref = max(0.5 * abs(ev0.cost), 1e-300)
    w = ca.MX.sym("w", problem.n_z)
    f, g, hess = _objective(problem, w)
    ng = g.numel()
    with progress.phase(f"fitting ({solver})", unit="iterations") as ph:
        ph.update(0, f"cost {ev0.cost:.6g}")
        report = _Iterations(problem.n_z, ng, 2.0 * f_ref, ph) if progress.active() else None
        name, opts = _nlp_options(w, hess, g, f_ref, solver, max_iterations, tolerance, verbose, report)

        S = ca.nlpsol("pendid_identify", name, {"x": w, "f": f / f_ref, "g": g}, opts)
        try:
            sol = S(x0=z0, lbx=lb, ubx=ub, lbg=np.zeros(ng), ubg=np.zeros(ng))
            z = np.array(sol["x"]).ravel()
            stats = S.stats()
        except RuntimeError as exc:
            return SolverOutcome(z0, "failed: " + str(exc).splitlines()[0][:200], str(exc)[:500], 0, 1,
                                 solve_time=time.perf_counter() - t0)
        rs = str(stats.get("return_status", ""))
        status = "converged" if stats.get("success", False) else _IPOPT_STATUS.get(rs, f"failed: {rs}")
        if status == "converged" and rs not in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
            status = _IPOPT_STATUS.get(rs, "converged")
        z = np.clip(z, lb, ub)
        ev = problem.evaluate(z, jacobian=True)
        if not _finite(ev):
            status = "simulation diverged"
        iterations = int(stats.get("iter_count", 0))
        ph.done = iterations
        ph.summary = _summary(status, iterations, ev.cost)
    return SolverOutcome(
        z=z,
        status=status,
        message=f"{name}: {rs}" + (continuity_hint(problem, ev) if status != "converged" else ""),
        iterations=iterations,
        evaluations=int(stats.get("n_call_nlp_f", 0)) if "n_call_nlp_f" in stats else 0,
        history=[ev0.cost, ev.cost],
        solve_time=time.perf_counter() - t0,
        evaluation=ev,
    )


def _objective(problem, w: ca.MX) -> tuple:
    """The objective ``f(w)`` (half the cost), the constraints ``g(w)`` and the Hessian of ``f`` the solver uses.

    A least-squares problem (``symbolic``): ``f = 0.5 ||r||^2`` and the
    Gauss-Newton Hessian ``J^T J``.  A problem with ``nlp_objective`` (the
    prediction-error likelihood, :mod:`pendid.identify.prediction_error`)
    gives all three, its Hessian the Fisher information.  ``nlpsol``
    differentiates ``f`` (CasADi AD) for the gradient.
    """
    if hasattr(problem, "nlp_objective"):
        return problem.nlp_objective(w)
    r, g = problem.symbolic(w)
    J = ca.jacobian(r, w)
    return 0.5 * ca.sumsqr(r), g, ca.mtimes(J.T, J)


def _nlp_options(w, hess_f, g, f_ref: float, solver: str, max_iterations: int, tolerance: float, verbose: bool,
                 report) -> tuple[str, dict]:
    """The ``nlpsol`` plugin name and options: ``lam_f hess_f`` (Gauss-Newton or Fisher) as ``hess_lag``."""
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", g.numel())
    p = ca.MX.sym("p", 0)
    H = lam_f * hess_f / f_ref
    extra = {"iteration_callback": report} if report is not None else {}
    if solver == "sqp":
        hess = ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [H], ["x", "p", "lam_f", "lam_g"], ["H"])
        return "sqpmethod", {
            "hess_lag": hess,
            "qpsol": "qrqp",
            "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False},
            "max_iter": int(max_iterations),
            "print_header": verbose,
            "print_iteration": verbose,
            "print_status": verbose,
            "print_time": False,
            "show_eval_warnings": verbose,  # a NaN trial point is expected and rejected by the solver
            "tol_pr": FEASIBILITY_TOLERANCE,
            "tol_du": max(tolerance, 1e-14),
            "min_step_size": 1e-14,
            "error_on_fail": False,
            **extra,
        }
    if solver == "ipopt":
        hess = ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [ca.triu(H)], ["x", "p", "lam_f", "lam_g"], ["H"])
        return "ipopt", {
            "hess_lag": hess,
            "print_time": False,
            "show_eval_warnings": verbose,  # IPOPT cuts the step back from a NaN trial point (invalid number)
            "error_on_fail": False,
            "ipopt.print_level": 5 if verbose else 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": int(max_iterations),
            "ipopt.tol": max(tolerance, 1e-14),
            "ipopt.acceptable_iter": 0,
            # the monotone (Fiacco-McCormick) barrier update took 95 iterations on the QUBE prediction-error fit,
            # most of them at a fixed mu with halved steps; the adaptive update (Nocedal, Waechter & Waltz 2009)
            # took 20 to the same optimum (parameters within 2e-10 relative)
            "ipopt.mu_strategy": "adaptive",
            **extra,
        }
    raise ValueError(solver)  # pragma: no cover - checked by the caller


class _Iterations(ca.Callback):
    """``nlpsol``'s iteration callback: each iteration one unit of the progress phase, with its cost and step."""

    def __init__(self, nx: int, ng: int, cost_scale: float, ph: progress.Phase):
        ca.Callback.__init__(self)
        self.nx, self.ng, self.cost_scale, self.ph = nx, ng, cost_scale, ph
        self.previous: np.ndarray | None = None
        self.construct("pendid_iterations", {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int):
        n = ca.nlpsol_out(i)
        if n == "f":
            return ca.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        x = np.array(arg[ca.nlpsol_out().index("x")]).ravel()
        cost = float(arg[ca.nlpsol_out().index("f")]) * self.cost_scale  # f = 0.5 ||r||^2 / f_ref
        step = float(np.max(np.abs(x - self.previous))) if self.previous is not None and x.size else 0.0
        first, self.previous = self.previous is None, x
        self.ph.update(0 if first else 1, f"cost {cost:.6g}, step {step:.2g}")  # the first call: the start
        return [0]
