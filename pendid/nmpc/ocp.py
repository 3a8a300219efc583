"""Nonlinear MPC on a plant model: multiple shooting with CasADi ``nlpsol``.

The optimal control problem solved at every control instant, with the
current state estimate ``x_init``::

    minimise    sum_{k=0}^{N-1} dt l(x_k, u_k) + V_f(x_N)
    subject to  x_0 = x_init
                x_{k+1} = F(x_k, u_k, p)            (RK4, ``substeps`` per interval)
                -u_max <= u_k <= u_max              (hard: actuator limit)
                x_lo <= x_k <= x_hi, k = 1..N       (hard: arm travel, cart track)

Multiple shooting: every ``x_k`` is a decision variable and continuity is a
constraint, which keeps the swing-up problem well conditioned (a
single-shooting rollout of an unstable pendulum over a second is not).
``F`` is built from the model's own CasADi ``f``; every derivative the solver
needs comes from CasADi's automatic differentiation, and the NLP is expanded
to SX (``expand=True``) so its functions are evaluated without MX overhead.
The model's parameters are an NLP parameter, so a controller built once can
be given other values.

Stage cost, with ``e = x - x_ref_k``::

    l(x, u) = sum_i q_i c_i(e_i) + sum_j r_j (u_j - u_ref_k,j)^2 [+ w_E ((E(x) - E_ref) / E_ref)^2],
    c_i(e) = 2 (1 - cos e) for a pendulum angle (periodic, ~ e^2 near 0), e^2 otherwise.

The references ``x_ref_k, u_ref_k`` are NLP parameters: the target at every
node (regulation), or a time-varying swing-up planned over a long horizon
(tracking; :class:`pendid.nmpc.policies.NMPCPolicy`).  The optional energy
term uses the model's own total energy.

Terminal cost ``lqr``: the cost-to-go ``e' P e`` of the discrete LQR of the
same weights at the target (``P`` from the discrete algebraic Riccati
equation of the exact Jacobians of ``F``), made periodic in the angles:
``e_i -> sin e_i`` and ``+ P_ii (1 - cos e_i)^2``, which equals ``e' P e`` to
second order near the target and is ``4 P_ii`` (not zero) hanging down.

Terminal cost ``riccati``: the same periodic form with ``P`` an NLP parameter
(``solve(..., P_end=...)``, the upright LQR's ``P`` when not given): a tracker of
a plan sets it at every step to the cost-to-go of the plan's time-varying LQR at
the horizon's end (:mod:`pendid.nmpc.tvlqr`).

Fast states (``fast_states``, e.g. a motor current with a 0.1 ms time
constant) are replaced by their quasi-steady value: one Newton step on
``f_z(x, z, u) = 0`` from ``z = 0``, which is exact when ``f_z`` is affine in
``z`` (a current relaxing to its demanded value is).  The NMPC then plans
over the slow states only, with RK4 at its own coarse step.

Warm start: the last solution shifted by one interval (the last input held,
the last state propagated), primal and dual.  The first solve (cold) starts
from a rollout of a sine input at the hanging pendulum's frequency, or of
energy pumping, which breaks the symmetry of the hanging rest state (a
stationary point of the problem), and uses IPOPT; a cold solve given a guess
(the plan a tracking NMPC follows) starts from it with the configured solver
when that is SQP or RTI.  Solvers are built when first needed.

Solvers: IPOPT (interior point, exact Hessian by default), SQP
(``sqpmethod``) with a QP solver (``qrqp``, ``osqp``, ``qpoases``,
``proxqp``), exact Hessian convexified block by block (``eigen-clip``:
regularising the whole Hessian instead made it take 20 and more
iterations per step on the Furuta problem), or the real-time iteration
(:class:`RealTimeIteration`: Gauss-Newton, full steps, one QP and one
Jacobian per iteration, the iterate applied whether converged or not).

Hessians: exact (AD), limited-memory (L-BFGS), or Gauss-Newton.  The cost is
a sum of squares, ``J = |r(w)|^2`` (``2 (1 - cos e) = (2 sin(e / 2))^2``, the
LQR terminal cost ``|diag(sqrt(lambda)) V' e_s|^2`` from ``P = V diag(lambda) V'``),
so ``2 J_r' J_r`` approximates the Lagrangian's Hessian without second
derivatives of the dynamics; for the double pendulum's RK4 step with 40
substeps those cost 2.5 ms per interval, its Jacobian 1 ms.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from pendid.errors import ConfigError
from pendid.models.base import PlantModel
from pendid.nmpc.dynamics import ReducedDynamics, wrap_angle
from pendid.nmpc.solvers import RealTimeIteration, nlp_solver
from pendid.nmpc.transcription import gauss_newton_hessians, terminal_root, transcribe

__all__ = ["ReducedDynamics", "NMPC", "NMPCStep", "RealTimeIteration", "wrap_angle"]


@dataclass(frozen=True)
class NMPCStep:
    """One NMPC solve.

    Attributes
    ----------
    u : ndarray, shape (nu,)
        First input of the plan (applied).
    success : bool
        The solver converged.
    status : str
        The solver's return status, in words.
    iterations : int
    solve_time : float
        Wall time of the solver call, s.
    used_fallback : bool
        The solve failed and the shifted previous plan was used.
    X : ndarray, shape (N + 1, nx)
        Planned (reduced) states.
    U : ndarray, shape (N, nu)
        Planned inputs.
    """

    u: np.ndarray
    success: bool
    status: str
    iterations: int
    solve_time: float
    used_fallback: bool
    X: np.ndarray
    U: np.ndarray


class NMPC:
    """Multiple-shooting NMPC of a plant model (see the module docstring).

    Parameters
    ----------
    model : PlantModel
    p : array, shape (np,)
        Controller-model parameter values.
    dt : float
        Control period (interval length), s.
    horizon : int
        Number of intervals ``N``.
    weights : dict
        State or input name -> stage weight (missing: 0).
    x_ref, u_ref : array
        Target state (full model order) and input.
    angles : sequence of str
        Pendulum angle states (periodic cost terms).
    u_limits : sequence of float
        Symmetric bound of each input.
    state_bounds : dict
        State name -> ``(lower, upper)``, hard on nodes ``1..N``.
    substeps : int
        Integrator steps per interval.
    hessian : {"exact", "limited-memory", "gauss-newton"}
        Exact (AD), L-BFGS (cheaper iterations for an expensive model, more
        of them), or Gauss-Newton of the least-squares cost (no second
        derivatives; required by ``rti``).
    terminal : {"lqr", "riccati", "weights", "none"}
    terminal_scale : float
    terminal_weights : dict
        For ``terminal="weights"``: state -> weight.
    fast_states : sequence of str
        Quasi-steady states (see :class:`ReducedDynamics`).
    solver : {"ipopt", "sqp", "rti"}
    qp_solver : str
        QP solver of ``sqp`` and ``rti`` (``qrqp``, ``osqp``, ``qpoases``, ``proxqp``).
    max_iter, first_max_iter : int
        Iterations per warm-started solve and for the cold first solve.
    tol : float
    constraint_margin : float
        State bounds tightened by this much inside the problem.
    guess : {"sine", "energy", "zero"}
    guess_amplitude : float
        Sine guess amplitude, fraction of the input limit.
    guess_frequency : float
        Sine guess frequency, Hz.
    structured : bool
        Transcribe in MX with the step ``F`` called once per interval instead of
        inlined in SX (:func:`pendid.nmpc.transcription.transcribe`): a long plan
        of a stiff rig (the double pendulum's 80 intervals of 40 RK4 steps) in
        little memory.
    converge : bool
        ``rti``: iterate the Gauss-Newton steps to convergence (``tol``, at most
        ``max_iter``): the Gauss-Newton SQP of an offline or re-solved plan.
    """

    def __init__(
        self,
        model: PlantModel,
        p: Sequence[float],
        *,
        dt: float,
        horizon: int,
        weights: Mapping[str, float],
        x_ref: Sequence[float],
        u_ref: Sequence[float],
        angles: Sequence[str],
        u_limits: Sequence[float],
        state_bounds: Mapping[str, tuple[float, float]] | None = None,
        substeps: int = 2,
        terminal: str = "lqr",
        terminal_scale: float = 1.0,
        terminal_weights: Mapping[str, float] | None = None,
        fast_states: Sequence[str] = (),
        solver: str = "ipopt",
        qp_solver: str = "qrqp",
        max_iter: int = 100,
        first_max_iter: int = 1000,
        tol: float = 1e-6,
        constraint_margin: float = 0.0,
        guess: str = "sine",
        guess_amplitude: float = 0.3,
        guess_frequency: float = 1.0,
        energy_weight: float = 0.0,
        hessian: str = "exact",
        structured: bool = False,
        converge: bool = False,
    ):
        self.model = model
        self.p = np.asarray(p, dtype=float)
        self.dt = float(dt)
        self.N = int(horizon)
        self.dyn = ReducedDynamics(model, fast_states)
        self.nx, self.nu = self.dyn.nx, model.nu
        self._set_targets_and_weights(weights, x_ref, u_ref, angles, u_limits)
        self.substeps = int(substeps)
        self.F = self.dyn.step(self.dt, substeps)
        self.hessian = hessian
        self.solver_name = solver
        self.guess = guess
        self.guess_amplitude = float(guess_amplitude)
        self.guess_frequency = float(guess_frequency)
        self.x_lo, self.x_hi = _state_bounds(self.dyn.names, state_bounds, constraint_margin)
        self.terminal = terminal
        nlp = self._build_nlp(energy_weight, terminal, terminal_scale, terminal_weights, structured)
        _check_solver_choice(hessian, solver, self._gn_hessian is not None)
        # solvers are built when first needed: a tracking SQP/RTI may never solve cold, a plan never warm
        self._solvers: dict = {}
        self._solver_args = {"cold": ("ipopt", qp_solver, first_max_iter, tol, False),
                             "warm": (solver, qp_solver, max_iter, tol, True)}
        self._expand = not structured
        self._converge = bool(converge)
        self._nlp = nlp
        self._g_fun = ca.Function("g", [nlp["x"], nlp["p"]], [nlp["g"]])
        self.reset()

    def _set_targets_and_weights(self, weights: Mapping[str, float], x_ref: Sequence[float],
                                 u_ref: Sequence[float], angles: Sequence[str], u_limits: Sequence[float]) -> None:
        """The target (``x_ref_full``, and ``x_ref`` of the planned states), the input limits, which
        states are angles, and the stage weights ``q`` (states) and ``r`` (inputs); a weight on a name
        that is neither a planned state nor an input is a ConfigError."""
        names = self.dyn.names
        for key in weights:
            if key not in names and key not in self.model.input_names:
                raise ConfigError(
                    f"nmpc.weights.{key}: not a state the NMPC plans over or an input (have: {', '.join(names + self.model.input_names)})"
                )
        x_ref = np.asarray(x_ref, dtype=float)
        self.x_ref_full = x_ref
        self.x_ref = x_ref[self.dyn.slow]
        self.u_ref = np.asarray(u_ref, dtype=float).reshape(self.nu)
        self.u_limits = np.asarray(u_limits, dtype=float).reshape(self.nu)
        self.is_angle = np.array([n in angles for n in names])
        self.q = np.array([float(weights.get(n, 0.0)) for n in names])
        self.r = np.array([float(weights.get(n, 0.0)) for n in self.model.input_names])

    def _build_nlp(self, energy_weight: float, terminal: str, terminal_scale: float,
                   terminal_weights: Mapping[str, float] | None, structured: bool) -> dict:
        """The NLP (:func:`transcribe`, in MX when ``structured``, else SX), its sizes, its residual
        function and, for ``hessian="gauss-newton"``, the Gauss-Newton Hessians; sets ``P_terminal``."""
        nlp, R, self.P_terminal = transcribe(self, energy_weight, terminal, terminal_scale, terminal_weights,
                                             sym=ca.MX if structured else ca.SX)
        self._nw = nlp["x"].shape[0]
        self._ng = nlp["g"].shape[0]
        self._residual = ca.Function("residuals", [nlp["x"], nlp["p"]], [R])
        self._gn_hessian = gauss_newton_hessians(nlp, R) if self.hessian == "gauss-newton" else None
        return nlp

    def _solver(self, which: str):
        if which not in self._solvers:
            kind, qp_solver, max_iter, tol, warm = self._solver_args[which]
            self._solvers[which] = nlp_solver(
                self._nlp, kind, qp_solver, max_iter, tol, warm=warm, hessian=self.hessian,
                gn_hessian=self._gn_hessian, residual=self._residual, expand=self._expand, converge=self._converge,
            )
        return self._solvers[which]

    @property
    def _cold(self):
        """IPOPT for cold solves."""
        return self._solver("cold")

    @property
    def _warm(self):
        """The configured solver for warm-started solves."""
        return self._solver("warm")

    # ------------------------------------------------------------ packing
    def _pack(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        Z = np.hstack([X[:-1], U]).ravel()
        return np.concatenate([Z, X[-1]])

    def _unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = self.nx + self.nu
        Z = w[: self.N * n].reshape(self.N, n)
        X = np.vstack([Z[:, : self.nx], w[self.N * n :][None, :]])
        return X, Z[:, self.nx :]

    def _bounds(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lo_x = np.tile(self.x_lo, (self.N + 1, 1))
        hi_x = np.tile(self.x_hi, (self.N + 1, 1))
        lo_x[0] = hi_x[0] = x0
        lo_u = np.tile(-self.u_limits, (self.N, 1))
        hi_u = np.tile(self.u_limits, (self.N, 1))
        return self._pack(lo_x, lo_u), self._pack(hi_x, hi_u)

    def rollout(self, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
        """States of the controller model from ``x0`` (reduced) under ``U`` (N, nu)."""
        X = [np.asarray(x0, dtype=float)]
        for k in range(U.shape[0]):
            X.append(np.array(self.F(X[-1], U[k], self.p)).ravel())
        return np.array(X)

    def _pumping_law(self) -> ca.Function:
        """``u(x) = a u_max sign(dE/du) sign(E_ref - E)``: pump the model's energy towards the target's."""
        E = self.model.energy_function
        if E is None or self.dyn.fast:
            raise ConfigError(
                f"nmpc.initial_guess.type: energy needs a model energy and no fast states ({self.model.name})"
            )
        x = ca.SX.sym("x", self.nx)
        u = ca.SX.sym("u", self.nu)
        Ex = E(x, self.p)
        power = ca.mtimes(ca.jacobian(Ex, x), self.dyn.f(x, u, self.p))
        gain = ca.jacobian(power, u).T
        E_ref = float(E(self.x_ref_full, self.p))
        direction = ca.if_else(gain >= 0, 1, -1)  # at rest (no power either way) push forwards
        law = self.guess_amplitude * ca.DM(self.u_limits) * direction * ca.sign(E_ref - Ex)
        return ca.Function("energy_pumping", [x], [law])

    def initial_guess(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The cold-start guess, states clipped to the bounds.

        ``sine``: rollout of a sine input at ``guess_frequency``; ``energy``:
        rollout of energy pumping, full input in the direction that drives the
        model's energy towards the target's (Åström and Furuta's swing-up idea),
        which follows the swing as its frequency changes; ``zero``: no input.
        """
        t = np.arange(self.N) * self.dt
        if self.guess == "energy":
            law = self._pumping_law()
            X = [np.asarray(x0, dtype=float)]
            U = np.zeros((self.N, self.nu))
            for k in range(self.N):
                U[k] = np.array(law(X[-1]), dtype=float).ravel()
                X.append(np.array(self.F(X[-1], U[k], self.p)).ravel())
            X = np.array(X)
        else:
            if self.guess == "sine":
                U = self.guess_amplitude * self.u_limits[None, :] * np.sin(2 * np.pi * self.guess_frequency * t)[:, None]
            else:
                U = np.zeros((self.N, self.nu))
            X = self.rollout(x0, U)
        if not np.all(np.isfinite(X)):
            X = np.tile(x0, (self.N + 1, 1))
        X = np.clip(X, self.x_lo, self.x_hi)
        X[0] = x0
        return X, U

    # -------------------------------------------------------------- solve
    def reset(self) -> None:
        """Forget the warm start: the next solve is a cold one."""
        self._w = None
        self._lam_x = None
        self._lam_g = None

    @property
    def cold(self) -> bool:
        """True when the next solve starts cold (no warm start stored)."""
        return self._w is None

    def reduce(self, x_full: Sequence[float]) -> np.ndarray:
        """The planned-over (slow) part of a full model state."""
        return np.asarray(x_full, dtype=float)[self.dyn.slow]

    def references(self, X_ref: np.ndarray | None = None, U_ref: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """State (N+1, nx) and input (N, nu) references: the given ones, or the target at every node."""
        Xr = np.tile(self.x_ref, (self.N + 1, 1)) if X_ref is None else np.asarray(X_ref, dtype=float)
        Ur = np.tile(self.u_ref, (self.N, 1)) if U_ref is None else np.asarray(U_ref, dtype=float)
        if Xr.shape != (self.N + 1, self.nx) or Ur.shape != (self.N, self.nu):
            raise ValueError(f"references: expected shapes {(self.N + 1, self.nx)} and {(self.N, self.nu)}")
        return Xr, Ur

    def solve(
        self,
        x_full: Sequence[float],
        X_ref: np.ndarray | None = None,
        U_ref: np.ndarray | None = None,
        *,
        guess: tuple[np.ndarray, np.ndarray] | None = None,
        P_end: np.ndarray | None = None,
    ) -> NMPCStep:
        """Solve the problem from the full state estimate ``x_full``; returns the first input and the plan.

        Parameters
        ----------
        x_full : array, shape (model nx,)
        X_ref, U_ref : ndarray, optional
            Time-varying references over the horizon (default: the target).
        guess : (X, U), optional
            Initial guess of a cold solve (default: :meth:`initial_guess`).
        P_end : ndarray, shape (nx, nx), optional
            Terminal ``riccati``: the cost-to-go at the horizon's end (default: the upright LQR's).
        """
        x0 = self.reduce(x_full)
        Xr, Ur = self.references(X_ref, U_ref)
        params = [self.p, Xr.ravel(), Ur.ravel()]
        if self.terminal == "riccati":
            params.append(terminal_root(self.P_terminal if P_end is None else P_end))
        params = np.concatenate(params)
        lbx, ubx = self._bounds(x0)
        cold = self._w is None
        if cold:
            Xg, Ug = self.initial_guess(x0) if guess is None else guess
            w0 = self._pack(Xg, Ug)
            args = {}
            # a given guess (the plan a tracking NMPC follows) is a good start for SQP too
            solver = self._warm if (guess is not None and self.solver_name in ("sqp", "rti")) else self._cold
        else:
            w0 = self._w.copy()
            w0[: self.nx] = x0
            args = {"lam_x0": self._lam_x, "lam_g0": self._lam_g}
            solver = self._warm
        w0 = np.clip(w0, lbx, ubx)
        t0 = time.perf_counter()
        sol = solver(x0=w0, p=params, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0, **args)
        elapsed = time.perf_counter() - t0
        stats = solver.stats()
        status = str(stats.get("return_status", "unknown"))
        success = bool(stats.get("success", False))
        iterations = int(stats.get("iter_count", -1))
        w = np.array(sol["x"], dtype=float).ravel()
        usable = np.all(np.isfinite(w))
        if usable and not success:
            # accept an unconverged iterate only if it is (nearly) dynamically consistent
            gap = np.max(np.abs(np.array(self._g_fun(w, params)).ravel())) if self._ng else 0.0
            usable = gap < 1e-3
        fallback = False
        if usable:
            X, U = self._unpack(w)
            self._lam_x = np.array(sol["lam_x"], dtype=float).ravel()
            self._lam_g = np.array(sol["lam_g"], dtype=float).ravel()
        elif not cold:
            X, U = self._unpack(self._w)
            fallback = True
        else:
            X, U = self._unpack(w0)
            fallback = True
        u = np.clip(U[0], -self.u_limits, self.u_limits)
        self._shift(X, U)
        return NMPCStep(u=u, success=success, status=status, iterations=iterations, solve_time=elapsed,
                        used_fallback=fallback, X=X, U=U)

    def _shift(self, X: np.ndarray, U: np.ndarray) -> None:
        """Store the plan shifted by one interval as the next warm start."""
        self._plan = (X, U)
        self._w = self._shifted(X, U, 1)
        self._lam_shifted = self._lam_x, self._lam_g
        self._shift_multipliers(1)

    def _shifted(self, X: np.ndarray, U: np.ndarray, m: int) -> np.ndarray:
        """Primal warm start ``m`` intervals later: the last input held, the last state propagated."""
        X, U = X.copy(), U.copy()
        for _ in range(m):
            x_last = np.array(self.F(X[-1], U[-1], self.p)).ravel()
            if not np.all(np.isfinite(x_last)):
                x_last = X[-1]
            X = np.vstack([X[1:], x_last[None, :]])
            U = np.vstack([U[1:], U[-1:]])
        return self._pack(X, U)

    def _shift_multipliers(self, m: int) -> None:
        if self._lam_x is None:
            return
        n = self.nx + self.nu
        m = min(m, self.N)
        lx = self._lam_x
        body = lx[: self.N * n].reshape(self.N, n)
        tail = lx[self.N * n :]
        body = np.vstack([body[m:], np.repeat(body[-1:], m, axis=0)])
        self._lam_x = np.concatenate([body.ravel(), tail])
        lg = self._lam_g.reshape(self.N, self.nx)
        self._lam_g = np.vstack([lg[m:], np.repeat(lg[-1:], m, axis=0)]).ravel()

    def advance(self, m: int) -> None:
        """Move the warm start ``m`` intervals on from the last solution (a problem solved every ``m`` intervals)."""
        if self._w is None or m <= 0:
            return
        X, U = self._plan
        self._w = self._shifted(X, U, m)
        self._lam_x, self._lam_g = self._lam_shifted
        self._shift_multipliers(m)

def _state_bounds(names: Sequence[str], state_bounds: Mapping[str, tuple[float, float]] | None,
                  margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bound of each planned state on nodes ``1..N`` (``-inf``/``inf`` when not bounded), in the
    state's unit, tightened by ``margin`` (same unit); a bound on a state not planned over is ignored."""
    lo = np.full(len(names), -np.inf)
    hi = np.full(len(names), np.inf)
    for name, (a, b) in (state_bounds or {}).items():
        if name in names:
            i = names.index(name)
            lo[i], hi[i] = a + margin, b - margin
    return lo, hi


def _check_solver_choice(hessian: str, solver: str, gauss_newton: bool) -> None:
    """ConfigError for an unknown Hessian or solver, or ``rti`` without the Gauss-Newton Hessians."""
    if hessian not in ("exact", "limited-memory", "gauss-newton"):
        raise ConfigError(f"nmpc.solver.hessian: expected exact, limited-memory or gauss-newton, found {hessian!r}")
    if solver not in ("ipopt", "sqp", "rti"):
        raise ConfigError(f"nmpc.solver.type: expected ipopt, sqp or rti, found {solver!r}")
    if solver == "rti" and not gauss_newton:
        raise ConfigError("nmpc.solver: type rti needs hessian gauss-newton")
