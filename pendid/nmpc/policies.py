"""Swing-up policies: the NMPC, seed 002's energy controller, the LQR catch and the switch between them.

Every policy implements the one controller protocol
(:class:`pendid.controllers.Policy`): ``reset()``, then ``step(k, t, y, x)``
once per plant sample with the sample index ``k``, its time ``t`` (s), the
measured outputs ``y`` and the state estimate ``x`` (model order); it returns
the input to hold until the next sample.  The NMPC solves only every
``period`` s and holds its input in between; the energy controller and the
LQR act at every sample.

Seed 002's energy swing-up (§5.1-5.3)
-------------------------------------
Partial feedback linearisation (§5.1): the voltage is chosen so that the
arm's acceleration is the desired ``u``, ``V = a_1 tau(u) + a_2 theta'`` (eq. 5.6,
``a_1 = R_m / (eta_g eta_m K_g k_t)``, ``a_2 = K_g k_m``).  Seed 002 does not print
``tau(u)``; the torque of its arm equation (eq. 1.13) with ``theta'' = u`` and the
pendulum's reaction term left out reproduces its simulated swing-up (Tables
5.1-5.3: switch after 1.77 s against 1.74 s, arm within [-1.03, 1.04] rad against
[-0.95, 0.99] rad) on the ``srv02_seed002_identified`` model, while the exact
collocated linearisation (``pfl="exact"``, the reaction included) swings the arm
three times as far.  The desired acceleration is eq. 5.5::

    u = -k_E alpha' cos(alpha) (E_p - E_d) - (l_p / r) theta'^2 sin(alpha) - K_p theta - K_d theta'

with the pendulum's energy ``E_p = J'_p alpha'^2 / 2 + m_p g l_p (1 + cos alpha)``
(eq. 5.3, ``J'_p = J_p + m_p l_p^2``), ``E_d = 2 m_p g l_p`` (0.073 J, §5.2),
``k_E = 400``, ``K_p = 100``, ``K_d = 2``, and a 0.1 V, 0.01 s kick at the
start (§5.3.1).  Seed 002 §5.2.1: the LQ controller takes over when
``|alpha| <= 0.3`` rad and keeps it while ``|alpha| < 0.5`` rad, holding the
arm where it was caught.  Its eq. 4.7 gain
``K = [-20.66, 66.53, -7.84, 9.77]`` with ``V = -K (x - x_0)`` stabilises
the model at upright (closed-loop eigenvalues -13.0 +- 19.4j, -6.0 +- 2.3j with
the ``srv02_seed002_identified`` preset); eq. 5.6 prints ``-K (x_0 - x)``,
whose sign is unstable here, and the tracking gain of eq. 4.14 stabilises
neither sign of it, so the default catch is eq. 4.7's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import casadi as ca
import numpy as np

from pendid import progress
from pendid.errors import ConfigError
from pendid.models.base import PlantModel
from pendid.nmpc.ocp import NMPC, ReducedDynamics, wrap_angle

__all__ = [
    "SolveRecord",
    "NMPCPolicy",
    "EnergySwingup",
    "LQRCatch",
    "design_catch",
    "SwingupController",
]


@dataclass(frozen=True)
class SolveRecord:
    """One NMPC solve in a closed loop."""

    t: float
    solve_time: float
    iterations: int
    success: bool
    status: str
    fallback: bool
    cold: bool


class NMPCPolicy:
    """The NMPC in the loop: solves every ``period`` s, holds its input in between.

    Parameters
    ----------
    nmpc : NMPC
    plant_dt : float
        Plant sampling period, s (the NMPC's ``dt`` is a whole multiple of it).
    planner : NMPC, optional
        A long-horizon problem of the same model and step, solved when the
        NMPC starts (cold): its optimal swing-up becomes the NMPC's
        time-varying reference and first guess (tracking mode).  Past the end
        of the plan the reference is the target.  Without a planner the NMPC
        regulates to the target directly.
    replan_every : int, optional
        Re-solve the plan from the current state every this many NMPC
        intervals (warm-started from the previous plan moved on), so the
        reference follows a plant that falls behind it.
    plan_guess : (X, U), optional
        Starting point of the first plan (planner nodes), instead of the
        planner's own cold guess.
    reference : (X, U), optional
        A swing-up planned offline (NMPC nodes), tracked instead of a plan
        solved at the start (no ``planner``).
    feedback : pendid.nmpc.tvlqr.PlanFeedback, optional
        The reference's time-varying LQR: at step ``j`` the NMPC's terminal
        weight is its cost-to-go ``P_{j+N}`` (terminal ``riccati``).
    adaptive : bool
        Certainty-equivalence adaptive NMPC: before every solve the NMPC's parameter
        values become the observer's latest estimates (:meth:`attach`; the EKF's
        augmented parameters, held constant over the horizon), so its prediction
        follows a plant that is not the model.  Without an attached observer, the
        controller model's values.
    """

    name = "nmpc"

    def __init__(
        self,
        nmpc: NMPC,
        plant_dt: float,
        planner: NMPC | None = None,
        replan_every: int | None = None,
        plan_guess: tuple[np.ndarray, np.ndarray] | None = None,
        reference: tuple[np.ndarray, np.ndarray] | None = None,
        feedback=None,
        adaptive: bool = False,
    ):
        if planner is not None and reference is not None:
            raise ValueError("NMPCPolicy: a planner or an offline reference, not both")
        self.nmpc = nmpc
        self.adaptive = bool(adaptive)
        self.p_model = np.asarray(nmpc.p, dtype=float).copy()
        self.estimates = None
        self.adapted: list = []  # (t, parameter values) of every solve that predicted with estimates (as solves: kept)
        self.feedback = feedback
        self.reference = reference
        self.planner = planner
        self.replan_every = replan_every
        self.plan_guess = plan_guess
        self.ratio = int(round(nmpc.dt / plant_dt))
        self.period = nmpc.dt
        self.solves: list[SolveRecord] = []
        self.plans: list[SolveRecord] = []
        self.reset()

    def attach(self, observer) -> None:
        """Predict with ``observer.parameter_estimate()`` at every solve (``adaptive`` only)."""
        self.estimates = observer.parameter_estimate if self.adaptive else None

    def reset(self) -> None:
        """Start afresh (a new plan and a cold solve at the next call, the controller model's values)."""
        self.nmpc.p = self.p_model.copy()
        self.nmpc.reset()
        self._k0: int | None = None
        self._u = np.zeros(self.nmpc.nu)
        self.plan = None
        self.guide = self.reference
        self._j0 = 0

    def _replan(self, t: float, x: np.ndarray) -> None:
        cold = self.planner.cold
        step = self.planner.solve(x, guess=self.plan_guess if cold else None)
        self.plans.append(
            SolveRecord(t, step.solve_time, step.iterations, step.success, step.status, step.used_fallback, cold)
        )
        self.guide = (step.X, step.U)

    def _references(self, j: int) -> tuple[np.ndarray | None, np.ndarray | None]:
        """References of the NMPC's nodes ``j .. j + N`` from the plan (target past its end)."""
        if self.guide is None:
            return None, None
        Xg, Ug = self.guide
        N = self.nmpc.N
        Xr, Ur = self.nmpc.references()
        nx_ = max(0, min(N + 1, Xg.shape[0] - j))
        nu_ = max(0, min(N, Ug.shape[0] - j))
        Xr[:nx_] = Xg[j : j + nx_]
        Ur[:nu_] = Ug[j : j + nu_]
        return Xr, Ur

    def step(self, k: int, t: float, y: np.ndarray, x: np.ndarray) -> np.ndarray:
        """The NMPC's input: a new solve every ``period`` s, held in between."""
        if self._k0 is None:
            self._k0 = k
            if self.planner is not None:
                self.planner.reset()
                self._replan(t, x)
        if (k - self._k0) % self.ratio == 0:
            j = (k - self._k0) // self.ratio
            if self.replan_every and self.planner is not None and j > 0 and j % self.replan_every == 0:
                self.planner.advance(self.replan_every)
                self._replan(t, x)
                self._j0 = j
            j -= self._j0
            cold = self.nmpc.cold
            Xr, Ur = self._references(j)
            guess = (Xr, Ur) if (cold and Xr is not None) else None
            P_end = None if self.feedback is None else self.feedback.cost_to_go(j + self.nmpc.N)
            if self.estimates is not None:
                self.nmpc.p = np.asarray(self.estimates(), dtype=float)
                self.adapted.append((t, self.nmpc.p.copy()))
            step = self.nmpc.solve(x, Xr, Ur, guess=guess, P_end=P_end)
            self.solves.append(
                SolveRecord(t, step.solve_time, step.iterations, step.success, step.status, step.used_fallback, cold)
            )
            self._u = step.u
            self.plan = step
        return self._u


class EnergySwingup:
    """Seed 002's energy swing-up of the Furuta pendulum (module docstring; eqs. 5.3-5.6).

    Parameters
    ----------
    model : PlantModel
        The Furuta model (states ``theta, alpha, theta_dot, alpha_dot``, input ``V``).
    p : array
        Controller-model parameter values.
    gain, kp, kd : float
        ``k_E``, ``K_p``, ``K_d`` of eq. 5.5.
    kick_voltage, kick_duration : float
        Initial pulse (§5.3.1), V and s.
    u_limit : float
        Voltage bound, V.
    pfl : {"arm_equation", "exact"}
        How the desired arm acceleration ``u`` becomes a voltage.
        ``arm_equation``: the torque of seed 002's arm equation (eq. 1.13) with
        ``theta'' = u`` and the pendulum's reaction ``-m_p l_p r cos(alpha) alpha''``
        left out, then ``V = a_1 tau + a_2 theta'`` (eq. 5.6); this reproduces
        seed 002's simulated swing-up (Tables 5.1-5.3) closely.  ``exact``: the
        voltage that makes the model's ``theta''`` equal ``u`` (full collocated
        linearisation, reaction included).
    """

    name = "energy"

    def __init__(
        self,
        model: PlantModel,
        p: Sequence[float],
        *,
        gain: float = 400.0,
        kp: float = 100.0,
        kd: float = 2.0,
        kick_voltage: float = 0.1,
        kick_duration: float = 0.01,
        u_limit: float = 10.0,
        pfl: str = "arm_equation",
    ):
        from pendid.models.furuta import GRAVITY

        p = np.asarray(p, dtype=float)
        ix = {n: model.state_index(n) for n in ("theta", "alpha", "theta_dot", "alpha_dot")}
        q = {n: float(p[model.parameter_index(n)]) for n in
             ("mp", "lp", "Jp", "r", "Jarm", "Br", "Rm", "eta_g", "eta_m", "Kg", "kt", "km")}
        x = ca.SX.sym("x", model.nx)
        th, al, thd, ald = (x[ix[n]] for n in ("theta", "alpha", "theta_dot", "alpha_dot"))
        mp, lp, Jp, r = q["mp"], q["lp"], q["Jp"], q["r"]
        self.E_d = 2.0 * mp * GRAVITY * lp  # seed 002 §5.2: 0.073 J
        E_p = 0.5 * (Jp + mp * lp**2) * ald**2 + mp * GRAVITY * lp * (1 + ca.cos(al))  # eq. 5.3
        u_acc = (
            -gain * ald * ca.cos(al) * (E_p - self.E_d)
            - (lp / r) * thd**2 * ca.sin(al)
            - kp * th
            - kd * thd
        )  # eq. 5.5
        if pfl == "arm_equation":
            # eq. 1.13 with theta'' = u, the alpha'' term left out; eq. 5.6's a_1, a_2
            tau = (
                (q["Jarm"] + mp * r**2 + mp * lp**2 * ca.sin(al) ** 2) * u_acc
                + mp * lp**2 * ca.sin(2 * al) * thd * ald
                + mp * lp * r * ca.sin(al) * ald**2
                + q["Br"] * thd
            )
            a1 = q["Rm"] / (q["eta_g"] * q["eta_m"] * q["Kg"] * q["kt"])
            a2 = q["Kg"] * q["km"]
            V = a1 * tau + a2 * thd
        elif pfl == "exact":
            Vs = ca.SX.sym("V", model.nu)
            acc = model.f(x, Vs, p)[ix["theta_dot"]]
            b = ca.jacobian(acc, Vs)
            a = ca.substitute(acc, Vs, ca.DM.zeros(model.nu))
            V = (u_acc - a) / b
        else:
            raise ConfigError(f"energy.pfl: expected arm_equation or exact, found {pfl!r}")
        self.law = ca.Function("energy_swingup", [x], [V, E_p])
        self.kick_voltage = float(kick_voltage)
        self.kick_duration = float(kick_duration)
        self.u_limit = float(u_limit)

    def reset(self) -> None:
        pass

    def energy(self, x: np.ndarray) -> float:
        """The pendulum's energy ``E_p`` (J, eq. 5.3) at state ``x``."""
        return float(self.law(x)[1])

    def step(self, k: int, t: float, y: np.ndarray, x: np.ndarray) -> np.ndarray:
        """The kick, then eq. 5.5-5.6's voltage at state ``x``, saturated."""
        if t < self.kick_duration - 1e-12:
            return np.array([self.kick_voltage])
        V = float(self.law(x)[0])
        return np.array([np.clip(V, -self.u_limit, self.u_limit)])


class LQRCatch:
    """``u = sat(u_ref - K (x - x_set))`` with angle errors wrapped into ``[-pi, pi)``.

    ``x_set`` is the target, with the ``hold`` states replaced by their values
    when the catch engages (seed 002 §5.2.1 holds the arm where it is caught).
    """

    name = "lqr"

    def __init__(self, K, x_ref, u_ref, angle_mask, hold: Sequence[int], u_limits):
        self.K = np.atleast_2d(np.asarray(K, dtype=float))
        self.x_ref = np.asarray(x_ref, dtype=float)
        self.u_ref = np.asarray(u_ref, dtype=float)
        self.angle = np.asarray(angle_mask, dtype=bool)
        self.hold = list(hold)
        self.u_limits = np.asarray(u_limits, dtype=float)
        self.x_set = self.x_ref.copy()

    def engage(self, x: np.ndarray) -> None:
        self.x_set = self.x_ref.copy()
        self.x_set[self.hold] = np.asarray(x, dtype=float)[self.hold]

    def __call__(self, x: np.ndarray, t: float | None = None) -> np.ndarray:
        """The input at state ``x`` (``t``, s, unused: the gain is constant)."""
        e = np.asarray(x, dtype=float) - self.x_set
        e[self.angle] = wrap_angle(e[self.angle])
        return np.clip(self.u_ref - self.K @ e, -self.u_limits, self.u_limits)


def design_catch(balance, model: PlantModel, p, *, x_ref, u_ref, angles, u_limits, fast_states=()) -> LQRCatch:
    """The LQR catch of a ``balance:`` section (explicit ``K``, or LQR on the controller model).

    With fast states the LQR is designed on the quasi-steady reduced model and
    the fast states get zero gain (a current loop faster than the sampling
    cannot be fed back usefully).
    """
    from pendid.linear import LinearModel, lqr

    nx = model.nx
    angle_mask = np.array([n in angles for n in model.state_names])
    hold = [model.state_index(n) for n in balance.hold_states]
    if balance.K is not None:
        K = np.atleast_2d(np.asarray(balance.K, dtype=float))
        if K.shape != (model.nu, nx):
            raise ConfigError(f"balance.K: expected shape ({model.nu}, {nx}) for {model.name}, found {K.shape}")
        return LQRCatch(K, x_ref, u_ref, angle_mask, hold, u_limits)
    dyn = ReducedDynamics(model, fast_states)
    x_r = np.asarray(x_ref, dtype=float)[dyn.slow]
    A, B = dyn.linearize(x_r, np.asarray(u_ref, dtype=float), np.asarray(p, dtype=float))
    q = np.asarray(balance.lqr_q, dtype=float)[dyn.slow]
    r = balance.lqr_r if balance.lqr_r is not None else 1.0
    lin = LinearModel(A=A, B=B, C=np.eye(dyn.nx), D=np.zeros((dyn.nx, model.nu)), x0=x_r, u0=np.asarray(u_ref))
    Kr = lqr(lin, q, r)
    K = np.zeros((model.nu, nx))
    K[:, dyn.slow] = Kr
    return LQRCatch(K, x_ref, u_ref, angle_mask, hold, u_limits)


@dataclass
class SwingupController:
    """A swing-up policy with an optional LQR catch and seed 002 §5.2.1's switching.

    The catch engages when every angle is within ``switch_angle`` of the
    target and hands back to the swing-up policy (which restarts cold) when
    one leaves ``release_angle``.
    """

    swing: object
    catch: LQRCatch | None
    angle_index: list
    target: np.ndarray
    switch_angle: float = 0.3
    release_angle: float = 0.5
    mode: str = field(default="swing", init=False)
    switch_times: list = field(default_factory=list, init=False)
    release_times: list = field(default_factory=list, init=False)

    @property
    def name(self) -> str:
        return self.swing.name

    def reset(self) -> None:
        self.mode = "swing"
        self.switch_times = []
        self.release_times = []
        self.swing.reset()

    def _angle_error(self, x: np.ndarray) -> float:
        idx = self.angle_index
        return float(np.max(np.abs(wrap_angle(x[idx] - self.target[idx]))))

    def step(self, k: int, t: float, y: np.ndarray, x: np.ndarray) -> np.ndarray:
        """The catch's input once engaged (module docstring), else the swing-up policy's."""
        progress.update(unit="steps")  # one more step of an open phase counting steps (pendid.progress)
        if self.catch is not None:
            err = self._angle_error(x)
            if self.mode == "swing" and err <= self.switch_angle:
                self.mode = "balance"
                self.catch.engage(x)
                self.switch_times.append(t)
            elif self.mode == "balance" and err >= self.release_angle:
                self.mode = "swing"
                self.release_times.append(t)
                self.swing.reset()
        if self.mode == "balance":
            return self.catch(x, t)
        return self.swing.step(k, t, y, x)
