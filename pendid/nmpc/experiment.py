"""A swing-up experiment from its config: controller model, true plant, controllers, runs.

The controller's model is the config's model (``model`` with its
``extensions``) with the config's parameter values (``preset``, effect
values, ``parameters.*.value``), then the values of an identification
``result.json`` (``swingup.controller_model.result``), then the factors of
``swingup.controller_model.scale``.  The true plant is ``swingup.plant``
(:func:`pendid.nmpc.plant.true_plant`).  Both controllers of a config run on
the same plant, from the same initial state, with the same noise draws.

A tracking NMPC's plan (``nmpc.plan``) is solved when the run starts, or,
with ``plan.reference``, read from a CSV planned offline by
``scripts/plan_swingup.py`` (:mod:`pendid.nmpc.plans`);
its continuity gap under the NMPC's own step is reported
(``plan_reference.max_gap``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from pendid.errors import ConfigError
from pendid.models.base import PlantModel
from pendid.nmpc.harness import ClosedLoopResult, closed_loop, swingup_metrics
from pendid.nmpc.ocp import NMPC
from pendid.nmpc.plans import build_planner, nmpc_settings, plan_values, read_plan_reference, read_trajectory_guess, reference_gap
from pendid.nmpc.plant import TruePlant, make_observer, true_plant
from pendid.nmpc.policies import EnergySwingup, NMPCPolicy, SwingupController, design_catch
from pendid.nmpc.tvlqr import TVLQRCatch, TVLQRPolicy, plan_feedback

__all__ = [
    "SwingupSetup",
    "controller_parameters",
    "setup_swingup",
    "build_controller",
    "run_controller",
    "SEED002_SWINGUP",
    "seed002_row",
]


@dataclass
class SwingupSetup:
    """Everything a swing-up run needs, built once from a config.

    Attributes
    ----------
    cfg : ExperimentConfig
    sw : SwingupConfig
    model : PlantModel
        The controller's model.
    p : ndarray
        Its parameter values.
    plant : TruePlant
    x0 : ndarray
        True initial state.
    x_ref, u_ref : ndarray
        Target equilibrium.
    u_limits : list of float
    """

    cfg: object
    sw: object
    model: PlantModel
    p: np.ndarray
    plant: TruePlant
    x0: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    u_limits: list

    @property
    def positions(self) -> list[str]:
        """Joint positions that are not pendulum angles (arm angle, cart position)."""
        return [j.position for j in self.model.joints if j.position not in self.sw.angles]


def controller_parameters(cfg, sw, model: PlantModel, scale: Mapping[str, float] | None = None) -> np.ndarray:
    """The controller's parameter vector (module docstring); ``scale`` replaces the config's factors.

    The config's values (:func:`pendid.parameters.config_parameter_values`), with those of
    ``controller_model.result`` (the parameters the controller model has) put in.
    """
    from pendid.parameters import config_parameter_values, result_values

    cm = sw.controller_model
    result = None
    if cm.result is not None:
        result = result_values(cfg.resolve(cm.result), model, key="swingup.controller_model.result",
                               where=str(cfg.path or "<config>"), unknown="ignore")
    p = config_parameter_values(cfg, model, result=result)
    for name, factor in (cm.scale if scale is None else scale).items():
        p[model.parameter_index(name)] *= float(factor)
    return p


def setup_swingup(cfg, sw, *, x0: Sequence[float] | None = None, scale: Mapping[str, float] | None = None,
                  plant_scale: Mapping[str, float] | None = None) -> SwingupSetup:
    """Build the controller model, its parameters and the true plant of a config.

    Parameters
    ----------
    x0 : array, optional
        True initial state (default: ``start`` with ``initial_state`` applied).
    scale : dict, optional
        Parameter factors replacing ``controller_model.scale`` (robustness studies).
    plant_scale : dict, optional
        Factors on the true plant's parameter values (a rig that is not the model; the
        controller keeps its own values).
    """
    from pendid.config import config_model

    model = config_model(cfg)
    p = controller_parameters(cfg, sw, model, scale)
    plant = true_plant(cfg, sw)
    if plant_scale:
        values = dict(sw.plant.parameters)
        for name, factor in plant_scale.items():
            values[name] = float(plant.p[plant.model.parameter_index(name)]) * float(factor)
        sw = sw.model_copy(update={"plant": sw.plant.model_copy(update={"parameters": values})})
        plant = true_plant(cfg, sw)
    if x0 is None:
        x0 = np.array(model.equilibrium(sw.start).x, dtype=float)
        for name, value in sw.initial_state.items():
            x0[model.state_index(name)] = value
    eq = model.equilibrium(sw.target)
    return SwingupSetup(
        cfg=cfg,
        sw=sw,
        model=model,
        p=p,
        plant=plant,
        x0=np.asarray(x0, dtype=float),
        x_ref=np.array(eq.x, dtype=float),
        u_ref=np.array(eq.u, dtype=float),
        u_limits=sw.input_limits(model.nu),
    )


def _nmpc_swing(s: SwingupSetup, nc, reference=None) -> tuple:
    """The swing policy of ``controllers.nmpc``, the plan's TVLQR at the plant's sample, the NMPC.

    The policy is the NMPC's, or the plan's TVLQR (``plan.tracker: tvlqr``); the TVLQR at the
    plant's sample is ``None`` unless a policy acts with it (that tracker, ``balance: tvlqr``).
    ``reference``: a plan ``(X, U)`` at the NMPC's nodes tracked instead of ``plan.reference``'s.
    """
    sw = s.sw
    nmpc = NMPC(
        s.model,
        s.p,
        horizon=nc.horizon,
        terminal_scale=nc.terminal.scale,
        solver=nc.solver.type,
        max_iter=nc.solver.max_iter,
        first_max_iter=nc.solver.first_max_iter,
        hessian=nc.solver.hessian,
        **nmpc_settings(s, nc),
    )
    planner = None
    plan_guess = None
    replan = None
    if reference is None and nc.plan is not None and nc.plan.reference is not None:
        reference = read_plan_reference(s, nc)
    elif reference is None and nc.plan is not None:
        planner = build_planner(s, nc)
        if nc.plan.guess is not None:
            plan_guess = read_trajectory_guess(s.cfg.resolve(nc.plan.guess), planner)
        if nc.plan.replan is not None:
            replan = max(1, int(round(nc.plan.replan / nc.dt)))
    # the plan's TVLQR (pendid.nmpc.tvlqr; the config checks that the plan is offline): at the NMPC's
    # nodes for its terminal cost, at the plant's sample for a TVLQR that acts on the plant
    tvlqr_tracker = nc.plan is not None and nc.plan.tracker == "tvlqr"
    fine = None
    if nc.balance.type == "tvlqr" or tvlqr_tracker:
        q = r = None  # the catch's own weights (balance.lqr_q, lqr_r), else the NMPC's
        if nc.balance.type == "tvlqr" and nc.balance.lqr_q is not None:
            q = np.asarray(nc.balance.lqr_q, dtype=float)[nmpc.dyn.slow]
            r = np.atleast_1d(np.asarray(nc.balance.lqr_r if nc.balance.lqr_r is not None else 1.0, dtype=float))
        fine = plan_feedback(nmpc, *reference, dt=sw.dt, p_plan=plan_values(s, nc), q=q, r=r)
    if tvlqr_tracker:
        return TVLQRPolicy(fine, nmpc.dyn.slow, nmpc.is_angle, s.u_limits, sw.dt), fine, nmpc
    coarse = plan_feedback(nmpc, *reference) if nc.terminal.type == "riccati" else None
    policy = NMPCPolicy(nmpc, sw.dt, planner, replan, plan_guess, reference=reference, feedback=coarse,
                        adaptive=nc.adapt)
    return policy, fine, nmpc


def build_controller(s: SwingupSetup, name: str):
    """The controller ``name`` (``nmpc`` or ``energy``) of the config, with its catch.

    With ``controllers.nmpc.identify``: that controller run first as the excitation of
    :class:`pendid.nmpc.dual.IdentifyThenSwing`, which re-plans for the EKF's estimates.
    """
    controller = _build_controller(s, name)
    ident = getattr(getattr(s.sw.controllers, name), "identify", None)
    if ident is None:
        return controller
    from pendid.nmpc.dual import identify_then_swing

    return identify_then_swing(s, controller, ident)


def _build_controller(s: SwingupSetup, name: str, reference=None) -> SwingupController:
    """:func:`build_controller` without ``identify``; ``reference``: the NMPC's plan ``(X, U)`` (see :func:`_nmpc_swing`)."""
    sw = s.sw
    section = getattr(sw.controllers, name)
    if section is None:
        raise ConfigError(f"swingup.controllers.{name}: not in the config")
    fast = sw.controller_model.fast_states
    fine = nmpc = None
    if name == "nmpc":
        swing, fine, nmpc = _nmpc_swing(s, section, reference)
    else:
        swing = EnergySwingup(
            s.model,
            s.p,
            gain=section.gain,
            kp=section.kp,
            kd=section.kd,
            kick_voltage=section.kick_voltage,
            kick_duration=section.kick_duration,
            pfl=section.pfl,
            u_limit=s.u_limits[0],
        )
    bal = section.balance
    catch = None
    if bal.type == "tvlqr":  # the plan's TVLQR on the run's clock, into the upright LQR past the plan
        catch = TVLQRCatch(fine, nmpc.dyn.slow, nmpc.is_angle, s.u_limits)
    elif bal.type == "lqr":
        catch = design_catch(
            bal, s.model, s.p, x_ref=s.x_ref, u_ref=s.u_ref, angles=sw.angles, u_limits=s.u_limits, fast_states=fast
        )
    return SwingupController(
        swing=swing,
        catch=catch,
        angle_index=[s.model.state_index(a) for a in sw.angles],
        target=s.x_ref,
        switch_angle=bal.switch_angle,
        release_angle=bal.release_angle,
    )


def run_controller(s: SwingupSetup, name: str, *, controller: SwingupController | None = None) -> tuple[ClosedLoopResult, dict]:
    """Run controller ``name`` on the setup's true plant; returns the trajectory and its metrics."""
    sw = s.sw
    controller = controller or build_controller(s, name)
    observer = make_observer(sw, s.model, s.p)
    if hasattr(controller.swing, "attach"):  # an adaptive NMPC predicts with the observer's estimates
        controller.swing.attach(observer)
    res = closed_loop(s.plant, observer, controller, s.x0, sw.duration, seed=sw.seed)
    period = getattr(getattr(controller.swing, "nmpc", None), "dt", None)
    metrics = swingup_metrics(
        res.t,
        res.x,
        res.u,
        state_names=s.model.state_names,
        input_names=s.model.input_names,
        angles=sw.angles,
        target=s.x_ref,
        tolerance=sw.tolerance,
        hold=sw.hold,
        u_limits=s.u_limits,
        state_bounds=sw.state_bounds,
        positions=s.positions,
        limit_time_spec=sw.limit_time_spec,
        solves=res.solves,
        period=period,
        switch_times=res.switch_times,
        diverged=res.diverged,
        catch_angle=sw.catch_angle,
        plans=res.plans,
    )
    filtered = getattr(getattr(observer, "kf", None), "parameters", ())
    if filtered:  # the EKF's parameter estimates at the run's end: the values to re-plan with
        p_hat = observer.parameter_estimate()
        metrics["parameter_estimates"] = {
            ap.name: {"estimate": float(p_hat[i]), "model": float(s.p[i]), "factor": float(p_hat[i] / s.p[i])}
            for ap, i in ((ap, s.model.parameter_index(ap.name)) for ap in filtered)
        }
    if hasattr(controller, "report"):  # identify, then swing: the phases and the re-plan
        metrics["identify_then_swing"] = controller.report(metrics["swingup_time"])
    reference = getattr(controller.swing, "reference", None)
    if reference is not None:
        nc = sw.controllers.nmpc
        metrics["plan_reference"] = {
            "file": nc.plan.reference,
            "duration": nc.plan.duration,
            "max_gap": reference_gap(controller.swing.nmpc, *reference),
        }
    return res, metrics


SEED002_SWINGUP = {
    "source": "seed 002 §5.3.2, Tables 5.1 (voltage), 5.2 (theta), 5.3 (alpha); energy swing-up with LQ catch",
    "simulation": {
        "V_max": 6.58, "V_min": -10.0, "time_at_10V": 0.032,
        "theta_max": 0.99, "theta_min": -0.95, "theta_ref": 0.51,
        "theta_dot_max": 8.83, "theta_dot_min": -11.23,
        "alpha_min": 2.53, "t_switch": 1.74, "alpha_dot_max": 12.98, "alpha_dot_min": -13.36,
    },
    "experiment": {
        "V_max": 5.37, "V_min": -10.0, "time_at_10V": 0.06,
        "theta_max": 1.06, "theta_min": -1.01, "theta_ref": -0.65,
        "theta_dot_max": 6.60, "theta_dot_min": -13.19,
        "alpha_min": 2.34, "t_switch": 1.05, "alpha_dot_max": 12.59, "alpha_dot_min": -4.69,
    },
}
"""Seed 002's published swing-up numbers (V, rad, rad/s, s).  ``t_switch``: hand-over to the LQ
controller (``|alpha| <= 0.3`` rad); ``theta_ref``: the arm angle at that instant."""


def seed002_row(metrics: dict) -> dict:
    """Our numbers of one Furuta run in the layout of :data:`SEED002_SWINGUP`.

    ``t_switch`` is the catch time (first instant within 0.3 rad of upright),
    which is the hand-over instant for a controller with an LQR catch.
    """
    ex = metrics["state_extremes"]
    return {
        "V_max": metrics["input_max"]["V"], "V_min": metrics["input_min"]["V"],
        "time_at_10V": metrics["time_at_input_limit"]["V"],
        "theta_max": ex["theta"][1], "theta_min": ex["theta"][0],
        "theta_ref": (metrics["state_at_catch"] or {}).get("theta"),
        "theta_dot_max": ex["theta_dot"][1], "theta_dot_min": ex["theta_dot"][0],
        "alpha_min": ex["alpha"][0], "t_switch": metrics["catch_time"],
        "alpha_dot_max": ex["alpha_dot"][1], "alpha_dot_min": ex["alpha_dot"][0],
        "swingup_time": metrics["swingup_time"],
    }
