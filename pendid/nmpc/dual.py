"""Identify, then swing up: one run that learns the rig's parameters before it plans the swing for them.

Issue #18's double pendulum on a cart swings up on most plants whose parameters are off by
+-10 % when the tracking NMPC predicts with the EKF's estimates (``controllers.nmpc.adapt``),
but the cases left need a plan made for the rig, not for the preset.  A lab would identify
first and plan for what it found; :class:`IdentifyThenSwing` does that in one closed loop
(``controllers.nmpc.identify``):

1. **excite** for ``identify.excite`` s: the config's controller (the adaptive RTI on the
   config's plan, ``plan.reference``) runs the first part of its swing while the EKF estimates
   the augmented parameters (``observer.ekf.augment_parameters``);
2. **rest**: an LQR at the start equilibrium, designed for the estimates at that instant on the
   reduced model (:func:`pendid.nmpc.policies.design_catch`), brings the cart and both links
   back to rest; the EKF keeps estimating;
3. **re-plan**, once the estimated state is within ``identify.rest_tolerance`` of the start (or
   ``identify.max_rest`` s into the rest): the plan is re-made for the estimates by the config's
   planner (:func:`replan_for`, Gauss-Newton from the config's plan) while
   the rig hangs at rest (the closed loop waits for it: its wall time is reported, not simulated);
4. **swing**: the controller of the config built for the estimates and the new plan (the
   adaptive RTI and its TVLQR funnel), on a clock that starts at the swing's first sample.

``report()`` gives the phases' instants, the estimates the plan was made for and the re-plan's
iterations, gap and wall time; :func:`pendid.nmpc.experiment.run_controller` puts it into the
metrics as ``identify_then_swing``, with the swing-up time counted from the swing's start.
"""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np

from pendid.nmpc.ocp import wrap_angle
from pendid.nmpc.policies import SolveRecord, design_catch

__all__ = ["IdentifyThenSwing", "identify_then_swing", "replan_for", "estimate_factors"]


class IdentifyThenSwing:
    """The phases of the module docstring as one :class:`pendid.controllers.Policy`.

    Parameters
    ----------
    setup : pendid.nmpc.experiment.SwingupSetup
        The config's setup (controller model, start and target).
    first : pendid.nmpc.policies.SwingupController
        The config's controller, run during the excitation.
    rebuild : callable
        ``rebuild(p_hat) -> (controller, info)``: the re-plan for the parameter values
        ``p_hat`` and the controller that tracks it (:func:`replan_for`).
    excite : float
        Length of the excitation, s.
    rest_q, rest_r : array, float
        Weights of the LQR at the start (model state order; the fast states' are not used).
    rest_tolerance : float
        At rest: every slow state of the estimate within this of the start (m, rad, m/s, rad/s).
    max_rest : float
        Re-plan at the latest this many s after the excitation, at rest or not.
    chirp : (amplitude, f0, f1), optional
        Excite with ``amplitude sin(2 pi (f0 t + (f1 - f0) t^2 / (2 excite)))`` (input unit, Hz) added
        to the LQR at the start designed for the controller model, instead of ``first``.
    excite_q : array, optional
        That LQR's state weights (default ``rest_q``).
    """

    name = "nmpc"

    def __init__(self, setup, first, rebuild, *, excite: float, rest_q, rest_r: float, rest_tolerance: float,
                 max_rest: float, chirp: tuple | None = None, excite_q=None):
        self.s = setup
        self.first = first
        self.rebuild = rebuild
        self.excite = float(excite)
        self.rest_q = list(rest_q)
        self.rest_r = float(rest_r)
        self.rest_tolerance = float(rest_tolerance)
        self.max_rest = float(max_rest)
        self.x_start = np.asarray(setup.x0, dtype=float)
        self.u_start = np.array(setup.model.equilibrium(setup.sw.start).u, dtype=float)
        fast = set(setup.sw.controller_model.fast_states)
        self._slow = [i for i, n in enumerate(setup.model.state_names) if n not in fast]
        self._angle = np.array([n in setup.sw.angles for n in setup.model.state_names])
        self.chirp = chirp
        self.excite_law = self._rest_law(setup.p, excite_q) if chirp else None
        self.observer = None
        self.reset()

    # the harness reads these of a controller and of its swing policy
    @property
    def swing(self):
        return self

    @property
    def mode(self) -> str:
        if self.phase == "swing":
            return self.second.mode
        return self.phase

    @property
    def nmpc(self):
        """The NMPC acting now, the re-plan's once the swing has started (its ``dt`` is the solve period)."""
        return (self.second or self.first).swing.nmpc

    @property
    def solves(self) -> list:
        return list(self.first.swing.solves) + (list(self.second.swing.solves) if self.second else [])

    @property
    def plans(self) -> list:
        return list(self._plans)

    @property
    def adapted(self) -> list:
        return list(getattr(self.first.swing, "adapted", [])) + (
            list(getattr(self.second.swing, "adapted", [])) if self.second else [])

    @property
    def switch_times(self) -> list:
        return [self.t_swing + t for t in self.second.switch_times] if self.second else []

    @property
    def release_times(self) -> list:
        return [self.t_swing + t for t in self.second.release_times] if self.second else []

    def attach(self, observer) -> None:
        """The EKF whose parameter estimates every phase uses."""
        self.observer = observer
        if hasattr(self.first.swing, "attach"):
            self.first.swing.attach(observer)

    def reset(self) -> None:
        self.phase = "excite"
        self.first.reset()
        self.first.swing.solves.clear()
        self.first.swing.plans.clear()
        getattr(self.first.swing, "adapted", []).clear()
        self.second = None
        self.rest_law = None
        self.t_rest = self.t_swing = None
        self.k_swing = None
        self.info: dict = {}
        self.excite_factors = None
        self._plans: list = []

    def _estimates(self) -> np.ndarray:
        return np.asarray(self.observer.parameter_estimate(), dtype=float) if self.observer else self.s.p.copy()

    def _at_rest(self, x: np.ndarray) -> bool:
        e = np.asarray(x, dtype=float) - self.x_start
        e[self._angle] = wrap_angle(e[self._angle])
        return bool(np.max(np.abs(e[self._slow])) <= self.rest_tolerance)

    def _rest_law(self, p: np.ndarray, q=None):
        """The LQR at the start for parameter values ``p`` (weights ``q``, default rest_q, and rest_r; reduced model)."""
        bal = SimpleNamespace(K=None, lqr_q=list(q) if q is not None else self.rest_q, lqr_r=self.rest_r, hold_states=[])
        s = self.s
        return design_catch(bal, s.model, p, x_ref=self.x_start, u_ref=self.u_start, angles=s.sw.angles,
                            u_limits=s.u_limits, fast_states=s.sw.controller_model.fast_states)

    def _excitation(self, k: int, t: float, y: np.ndarray, x: np.ndarray) -> np.ndarray:
        if self.chirp is None:
            return self.first.step(k, t, y, x)
        a, f0, f1 = self.chirp
        phase = 2 * np.pi * (f0 * t + 0.5 * (f1 - f0) * t * t / self.excite)
        u = self.excite_law(x) + a * np.sin(phase)
        return np.clip(u, -np.asarray(self.s.u_limits), np.asarray(self.s.u_limits))

    def _start_rest(self, t: float) -> None:
        p_hat = self._estimates()
        self.rest_law = self._rest_law(p_hat)
        self.t_rest = t
        self.phase = "rest"
        self.excite_factors = estimate_factors(self.s, p_hat)

    def _replan(self, k: int, t: float, x: np.ndarray) -> None:
        p_hat = self._estimates()
        t0 = time.perf_counter()
        self.second, info = self.rebuild(p_hat)
        wall = time.perf_counter() - t0
        if self.observer is not None and hasattr(self.second.swing, "attach"):
            self.second.swing.attach(self.observer)
        self.second.reset()
        self._plans.append(SolveRecord(t, wall, info["iterations"], info["success"], info["status"], False, True))
        self.info = {**info, "replan_wall_time": wall, "at_rest": self._at_rest(x), "factors": estimate_factors(self.s, p_hat)}
        self.t_swing, self.k_swing = t, k
        self.phase = "swing"

    def step(self, k: int, t: float, y: np.ndarray, x: np.ndarray) -> np.ndarray:
        """The input of the current phase (module docstring) at sample ``k``, time ``t`` (s)."""
        if self.phase == "excite" and t >= self.excite - 1e-9:
            self._start_rest(t)
        if self.phase == "excite":
            return self._excitation(k, t, y, x)
        if self.phase == "rest":
            waited = t - self.t_rest
            if (waited > 0 and self._at_rest(x)) or waited >= self.max_rest - 1e-9:
                self._replan(k, t, x)
            else:
                return self.rest_law(x)
        return self.second.step(k - self.k_swing, t - self.t_swing, y, x)

    def report(self, swingup_time: float | None) -> dict:
        """The phases of the last run (s of the run's clock), the re-plan and the swing-up time from the swing's start."""
        return {
            "excite": self.excite,
            "rest_start": self.t_rest,
            "swing_start": self.t_swing,
            "excite_factors": self.excite_factors,
            "swingup_time_from_swing_start": (
                None if swingup_time is None or self.t_swing is None else swingup_time - self.t_swing),
            **self.info,
        }


def estimate_factors(s, p_hat) -> dict:
    """``{name: p_hat / model value}`` of the parameters the setup's EKF estimates (``augment_parameters``)."""
    names = list(s.sw.observer.ekf.augment_parameters)
    return {n: float(p_hat[i] / s.p[i]) for n, i in ((n, s.model.parameter_index(n)) for n in names)}


def identify_then_swing(s, controller, ident) -> IdentifyThenSwing:
    """The config's ``controller`` as the excitation of an :class:`IdentifyThenSwing` (``ident``: its identify section)."""

    def rebuild(p_hat):
        ctrl, info, _ = replan_for(s, p_hat, ident.max_iter)
        return ctrl, info

    chirp = (ident.amplitude, ident.f0, ident.f1) if ident.signal == "chirp" else None
    return IdentifyThenSwing(s, controller, rebuild, excite=ident.excite, rest_q=ident.rest_q, rest_r=ident.rest_r,
                             rest_tolerance=ident.rest_tolerance, max_rest=ident.max_rest, chirp=chirp,
                             excite_q=ident.excite_q)


def replan_for(s, p_hat, max_iter: int | None = None) -> tuple:
    """The config's plan re-made for the parameter values ``p_hat``, and the controller that tracks it.

    The config's planner (``plan.solver: gauss-newton``, :func:`pendid.nmpc.plans.build_planner`)
    with the controller model's values replaced by ``p_hat`` (the plan's own ``plan.parameters``
    kept), ``max_iter`` Gauss-Newton iterations (default ``plan.max_iter``) from the config's plan
    (``plan.reference``), from the config's start; then the config's controller for ``p_hat``
    tracking the new plan (its funnel re-made along it).

    Parameters
    ----------
    s : pendid.nmpc.experiment.SwingupSetup
    p_hat : array, shape (np,)
        The model's parameter values to plan for (e.g. the EKF's estimates).
    max_iter : int, optional

    Returns
    -------
    controller : pendid.nmpc.policies.SwingupController
    info : dict
        ``status``, ``success``, ``iterations``, ``gap`` (largest continuity gap of the new plan),
        ``plan_time`` (s, the Gauss-Newton iterations alone).
    plan : (X, U)
        The new plan at its nodes.
    """
    import dataclasses

    from pendid.nmpc.experiment import _build_controller
    from pendid.nmpc.plans import build_planner, read_plan_reference, reference_gap

    nc = s.sw.controllers.nmpc
    s2 = dataclasses.replace(s, p=np.asarray(p_hat, dtype=float).copy())
    if max_iter is not None:
        nc = nc.model_copy(update={"plan": nc.plan.model_copy(update={"max_iter": int(max_iter)})})
    planner = build_planner(s2, nc)
    t0 = time.perf_counter()
    step = planner.solve(s2.x0, guess=read_plan_reference(s, nc))
    plan_time = time.perf_counter() - t0
    plan = (step.X, step.U)
    info = {"status": step.status, "success": bool(step.success), "iterations": int(step.iterations),
            "gap": reference_gap(planner, *plan), "plan_time": plan_time}
    return _build_controller(s2, "nmpc", reference=plan), info, plan
