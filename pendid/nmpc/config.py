"""The ``swingup:`` section of an experiment config: schema and checks against the model.

A swing-up config is an ordinary experiment config (:mod:`pendid.config`).
Its top-level ``model``, ``preset``, ``extensions`` and ``parameters`` are the
*controller's* model (what the lab knows, e.g. the identified preset); its
``runs:`` name the closed-loop trajectories the command writes, one per
controller (``nmpc``, ``energy``), in the run format, so that ``pendid
simulate`` or ``identify`` can read them back.  The ``swingup:`` section,
validated here with unknown keys refused, says everything else::

    swingup:
      duration: 5.0                 # s of closed loop
      dt: 0.002                     # plant sampling period, s (seed 002 §1.4.2: Ts = 2 ms)
      start: down                   # equilibrium the run starts from ...
      initial_state: {alpha: 3.2}   # ... with these states changed
      target: upright               # equilibrium to swing up to
      angles: [alpha]               # pendulum angles: judged modulo 2 pi
      tolerance: 0.1                # rad: "upright" is within this of the target ...
      hold: 1.0                     # ... for this long, s
      input_limit: 10.0             # symmetric bound of every input (seed 002: +-10 V)
      state_bounds: {theta: [-1.047, 1.047]}
      plant:                        # the true plant (the virtual lab's)
        preset: srv02_seed002_identified
        effects: [{name: "coulomb_friction:arm", values: {Fc_arm: 0.004}}]
        integration: {method: rk4, substeps: 4}
        sensors: {theta: {counts_per_rev: 4096}, alpha: {counts_per_rev: 4096}}
      controller_model: {result: ../results/id/result.json, scale: {Jp: 1.2}}
      observer: {type: encoder, cutoff: 125.0}   # or {type: ekf, ekf: {augment_parameters: {Jp: {std: 1e-5}}}}
      controllers:
        nmpc: {dt: 0.03, horizon: 30, weights: {...}, solver: {type: ipopt}, balance: {type: none}}
        # adapt: true  (with the ekf's augment_parameters: every solve predicts with their latest estimates)
        energy: {balance: {type: lqr, K: [-20.66, 66.53, -7.84, 9.77]}}

Every problem is one :class:`~pendid.errors.ConfigError` line naming the
file and the key: ``configs/x.yaml: swingup.controllers.nmpc.horizon: ...``.
"""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import Field, ValidationError, model_validator

from pendid.limits import Substeps
from pendid.config import StrictModel, format_validation_error
from pendid.errors import ConfigError
from pendid.estimate.config import AugmentedParameterConfig
from pendid.lab.schema import IntegrationConfig, SensorConfig

__all__ = [
    "SwingupConfig",
    "PlantConfig",
    "ControllerModelConfig",
    "ObserverConfig",
    "EKFConfig",
    "BalanceConfig",
    "IdentifyConfig",
    "SolverConfig",
    "TerminalConfig",
    "InitialGuessConfig",
    "NMPCConfig",
    "PlanConfig",
    "EnergyConfig",
    "ControllersConfig",
    "parse_swingup_config",
    "CONTROLLER_NAMES",
]

CONTROLLER_NAMES = ("nmpc", "energy")
"""Controllers a swing-up config can run (each writes the run of the same name)."""

QP_SOLVERS = ("qrqp", "osqp", "qpoases", "proxqp")


class PlantConfig(StrictModel):
    """The true plant: the rig's base model with effects, its values, integration and sensors."""

    preset: str | None = Field(None, description="parameter preset (default: the config's preset)")
    parameters: dict[str, float] = Field(default_factory=dict, description="true values overriding the preset")
    effects: list[str | dict[str, Any]] = Field(
        default_factory=list, description="effects of pendid.effects with their true values ({name, values})"
    )
    integration: IntegrationConfig = Field(
        default_factory=lambda: IntegrationConfig(substeps=4),
        description="integration between samples (RK4 sub-steps, or an implicit method for stiff rigs)",
    )
    sensors: dict[str, SensorConfig] = Field(
        default_factory=dict, description="output name -> sensor (encoder counts, resolution, noise)"
    )


class ControllerModelConfig(StrictModel):
    """Where the controller's parameter values come from, beyond the config's preset and parameters."""

    result: str | None = Field(
        None, description="identification result.json for the controller's model alone (its parameters' values "
        "override the preset and the top-level parameters_from / --params, which sets controller and plant alike)"
    )
    scale: dict[str, float] = Field(
        default_factory=dict, description="parameter -> factor applied last (robustness studies: 0.8, 1.2)"
    )
    fast_states: list[str] = Field(
        default_factory=list,
        description="states the NMPC treats as quasi-steady (d/dt = 0), e.g. a motor current",
    )


class EKFConfig(StrictModel):
    """The extended Kalman filter of :mod:`pendid.estimate` as the controllers' observer.

    Measurement variances come from ``plant.sensors`` (the lab knows its
    sensors): ``(0.5 * step)^2 + noise_std^2`` (seed 004 §2).
    """

    input_std: dict[str, float] = Field(
        default_factory=dict, description="input -> std of white input noise per sample (model error), input unit"
    )
    process_variance: dict[str, float] = Field(
        default_factory=dict, description="state -> variance added per sample, unit^2"
    )
    substeps: Substeps = Field(2, description="integrator steps of the filter's prediction per sample")
    method: Literal["rk4", "collocation", "cvodes"] | None = Field(
        None, description="integrator of the prediction (default: the filter's own, implicit for a stiff model; "
        "rk4 with enough substeps where Radau's Newton fails at a clamp)"
    )
    jit: bool = Field(False, description="compile the filter step with the C compiler")
    augment_parameters: dict[str, AugmentedParameterConfig] = Field(
        default_factory=dict, description="parameter -> estimated as a random-walk state ({std, initial, "
        "random_walk}, parameter unit), as in the estimate section; the NMPC's adapt uses the estimates"
    )


class ObserverConfig(StrictModel):
    """What the controllers see of the plant."""

    type: Literal["true_state", "encoder", "ekf"] = Field(
        "true_state",
        description="true_state: the plant's state; encoder: quantised positions and filtered derivatives; "
        "ekf: the extended Kalman filter of pendid.estimate on the controller model",
    )
    cutoff: float = Field(
        125.0, gt=0, description="encoder: derivative filter s / (1 + s / cutoff), rad/s (seed 002 §4.1: 125)"
    )
    ekf: EKFConfig = Field(default_factory=EKFConfig, description="ekf: the filter's noise model")


class BalanceConfig(StrictModel):
    """Balancing near the target: by the swing-up controller itself, or by an LQR it hands over to."""

    type: Literal["none", "lqr", "tvlqr"] = Field(
        "none", description="none: the swing-up controller balances too; lqr: an LQR at the target; tvlqr: the "
        "time-varying LQR along the offline plan (plan.reference) on the plan's clock, into the upright LQR "
        "past its end (the NMPC's weights, pendid.nmpc.tvlqr)")
    K: list[float] | list[list[float]] | None = Field(None, description="state-feedback gain, model state order")
    lqr_q: list[float] | None = Field(None, description="LQR state weights (diagonal), when K is not given "
                                      "(tvlqr: the recursion's, default the NMPC's stage weights)")
    lqr_r: list[float] | float | None = Field(None, description="LQR input weight(s)")
    switch_angle: float = Field(0.3, gt=0, description="hand over when every angle is this close, rad (seed 002 §5.2.1)")
    release_angle: float = Field(0.5, gt=0, description="hand back when an angle is this far, rad (seed 002 §5.2.1)")
    hold_states: list[str] = Field(
        default_factory=list,
        description="states whose value at the hand-over becomes the LQR's set point (seed 002: theta)",
    )

    @model_validator(mode="after")
    def _complete(self):
        if self.type == "lqr" and self.K is None and self.lqr_q is None:
            raise ValueError("an lqr balance needs K or lqr_q (and lqr_r)")
        if self.release_angle < self.switch_angle:
            raise ValueError(f"release_angle {self.release_angle:g} < switch_angle {self.switch_angle:g}")
        return self


class SolverConfig(StrictModel):
    """The NLP solver behind the NMPC (CasADi nlpsol)."""

    type: Literal["ipopt", "sqp", "rti"] = Field(
        "ipopt", description="interior point, SQP (sqpmethod) with a QP solver, or the real-time iteration "
        "(Gauss-Newton SQP, max_iter full steps, one QP each; needs hessian gauss-newton)"
    )
    qp_solver: Literal["qrqp", "osqp", "qpoases", "proxqp"] = Field("qrqp", description="sqp, rti: the QP solver")
    max_iter: int = Field(
        100, ge=1, description="iterations per step (rti: Gauss-Newton steps, 1 for the real-time iteration)"
    )
    first_max_iter: int = Field(1000, ge=1, description="iterations of the first solve (cold start)")
    tol: float = Field(1e-6, gt=0, description="convergence tolerance")
    hessian: Literal["exact", "limited-memory", "gauss-newton"] = Field(
        "exact", description="exact Hessian (AD; sqp: convexified), L-BFGS (cheaper iterations for an expensive "
        "model), or Gauss-Newton (2 J_r' J_r of the least-squares cost, no second derivatives)"
    )

    @model_validator(mode="after")
    def _rti_needs_gauss_newton(self):
        if self.type == "rti" and self.hessian != "gauss-newton":
            raise ValueError("type rti needs hessian gauss-newton (its QP's Hessian)")
        return self


class TerminalConfig(StrictModel):
    """Terminal cost: the LQR cost-to-go at the target, the plan's time-varying one, diagonal weights, or none."""

    type: Literal["lqr", "riccati", "weights", "none"] = Field(
        "lqr", description="lqr: the upright LQR's cost-to-go; riccati: tracking a plan, the cost-to-go of the "
        "plan's time-varying LQR at the horizon's end (pendid.nmpc.tvlqr), the upright LQR's past the plan"
    )
    scale: float = Field(1.0, gt=0, description="factor on the terminal cost")
    weights: dict[str, float] = Field(default_factory=dict, description="type weights: state -> weight")


class InitialGuessConfig(StrictModel):
    """Guess for the first (cold) solve."""

    type: Literal["sine", "energy", "zero"] = Field(
        "sine", description="sine rollout, energy-pumping rollout (towards the target's energy), or zero input"
    )
    amplitude: float = Field(0.3, ge=0, le=1, description="fraction of the input limit")
    frequency: float | None = Field(None, gt=0, description="Hz (default: the model's linearised 'start' frequency)")


class PlanConfig(StrictModel):
    """Tracking mode: a long-horizon swing-up planned once at the start, then tracked by the NMPC."""

    duration: float = Field(gt=0, description="planning horizon, s (a whole number of NMPC intervals)")
    terminal_scale: float = Field(10.0, gt=0, description="factor on the planner's terminal cost")
    max_iter: int = Field(3000, ge=1, description="iterations of the plan (IPOPT's or Gauss-Newton's)")
    hessian: Literal["exact", "limited-memory", "gauss-newton"] = Field(
        "exact", description="IPOPT's Hessian for the plan"
    )
    solver: Literal["ipopt", "gauss-newton"] = Field(
        "ipopt", description="ipopt: IPOPT on the inlined (SX) problem; gauss-newton: full Gauss-Newton SQP steps, "
        "one sparse QP each, iterated to tol on the structured (MX) problem, from plan.guess or the planner's guess"
    )
    tol: float = Field(1e-6, gt=0, description="gauss-newton: largest step and continuity gap at convergence")
    parameters: dict[str, float] = Field(
        default_factory=dict, description="the plan's model values overriding the controller's, e.g. {I_max: 6.5}: "
        "a plan inside a lower current limit than the rig's leaves the tracking NMPC authority to correct"
    )
    guess: str | None = Field(
        None, description="CSV (t and the planned states and inputs by name, e.g. a trajectory this command wrote) "
        "to start the first plan from, relative to the config"
    )
    replan: float | None = Field(
        None, gt=0, description="re-plan from the current state every this many s (a multiple of the NMPC's dt)"
    )
    input_limit: float | list[float] | None = Field(
        None, description="the plan's bound of each input (default swingup.input_limit): a plan inside the "
        "actuator limit leaves the tracking NMPC room to correct"
    )
    constraint_margin: float | None = Field(
        None, ge=0, description="the plan's state bounds tightened by this (default: the NMPC's constraint_margin)"
    )
    reference: str | None = Field(
        None, description="CSV of a swing-up planned offline with this section's settings "
        "(scripts/plan_swingup.py), relative to the config: tracked as it is, no planner is built at run time"
    )
    tracker: Literal["nmpc", "tvlqr"] = Field(
        "nmpc", description="what tracks the offline plan (reference): the NMPC, or the plan's time-varying LQR "
        "alone (the NMPC's weights, no optimisation at run time; pendid.nmpc.tvlqr)"
    )

    @model_validator(mode="after")
    def _offline(self):
        if self.reference is not None and self.replan is not None:
            raise ValueError("replan needs a planner at run time; a reference planned offline cannot be re-planned")
        if self.tracker == "tvlqr" and self.reference is None:
            raise ValueError("tracker tvlqr needs a plan planned offline (reference)")
        return self


class IdentifyConfig(StrictModel):
    """Identify, then swing up (pendid.nmpc.dual): excite, back to rest, re-plan for the EKF's estimates, swing."""

    excite: float = Field(gt=0, description="s of excitation while the EKF estimates")
    signal: Literal["plan", "chirp"] = Field(
        "plan", description="plan: the config's controller on its plan; chirp: a linear chirp of the input from f0 "
        "to f1 (amplitude V) added to the LQR at the start (rest_q, for the controller model)")
    amplitude: float = Field(2.0, gt=0, description="chirp: amplitude of the input, its unit")
    f0: float = Field(0.3, gt=0, description="chirp: start frequency, Hz")
    f1: float = Field(2.0, gt=0, description="chirp: end frequency, Hz")
    rest_q: list[float] = Field(description="weights of the LQR at the start that brings the rig back to rest "
                                "(model state order)")
    rest_r: float = Field(1.0, gt=0, description="its input weight")
    excite_q: list[float] | None = Field(None, description="chirp: weights of the LQR the chirp is added to "
                                         "(default rest_q; the input weight is rest_r)")
    rest_tolerance: float = Field(0.02, gt=0, description="at rest: every slow state of the estimate this close "
                                  "to the start (m, rad, m/s, rad/s)")
    max_rest: float = Field(5.0, gt=0, description="re-plan at the latest this many s after the excitation")
    max_iter: int | None = Field(None, ge=1, description="Gauss-Newton iterations of the re-plan (default plan.max_iter)")


class NMPCConfig(StrictModel):
    """Nonlinear MPC: multiple shooting over a horizon of RK4 intervals."""

    dt: float = Field(gt=0, description="control period, s (a multiple of the plant's dt)")
    horizon: int = Field(ge=2, description="number of intervals; the horizon is horizon * dt s")
    substeps: Substeps = Field(2, description="integrator steps per interval")

    weights: dict[str, float] = Field(
        description="stage weights: state or input name -> weight (angles: 2 (1 - cos e) instead of e^2)"
    )
    terminal: TerminalConfig = Field(default_factory=TerminalConfig)
    solver: SolverConfig = Field(default_factory=SolverConfig)
    initial_guess: InitialGuessConfig = Field(default_factory=InitialGuessConfig)
    constraint_margin: float = Field(0.0, ge=0, description="state bounds tightened by this inside the NMPC")
    energy_weight: float = Field(0.0, ge=0, description="weight of ((E - E_target) / E_target)^2 in the stage cost")
    plan: PlanConfig | None = Field(None, description="tracking mode: plan the swing-up once, then track it")
    adapt: bool = Field(
        False, description="certainty-equivalence adaptive NMPC: every solve predicts with the EKF's current "
        "estimates of observer.ekf.augment_parameters, held over the horizon (the plan and the catch keep the "
        "controller model's values)"
    )
    balance: BalanceConfig = Field(default_factory=BalanceConfig)
    identify: IdentifyConfig | None = Field(
        None, description="one run that identifies, then swings up: the plan re-made for the EKF's estimates "
        "after an excitation and a return to rest (pendid.nmpc.dual)"
    )

    @model_validator(mode="after")
    def _plan_feedback(self):
        offline = self.plan is not None and self.plan.reference is not None
        if self.identify is not None and not (offline and self.plan.solver == "gauss-newton"):
            raise ValueError("identify re-plans by Gauss-Newton from the offline plan: needs plan.reference and "
                             "plan.solver gauss-newton")
        if self.terminal.type == "riccati" and not offline:
            raise ValueError("terminal type riccati needs a plan planned offline (plan.reference)")
        if self.balance.type == "tvlqr" and not offline:
            raise ValueError("balance type tvlqr needs a plan planned offline (plan.reference)")
        return self


class EnergyConfig(StrictModel):
    """Seed 002's energy swing-up with partial feedback linearisation (§5.1-5.3, eqs. 5.4-5.6)."""

    gain: float = Field(400.0, description="energy gain k_E of eq. 5.4-5.5 (1/(J s))")
    kp: float = Field(100.0, description="arm PD, proportional (eq. 5.5), 1/s^2")
    kd: float = Field(2.0, description="arm PD, derivative (eq. 5.5), 1/s")
    kick_voltage: float = Field(0.1, description="initial pulse, V (§5.3.1)")
    kick_duration: float = Field(0.01, ge=0, description="initial pulse duration, s (§5.3.1)")
    pfl: Literal["arm_equation", "exact"] = Field(
        "arm_equation",
        description="arm_equation: tau(u) of seed 002's arm equation without the pendulum's reaction; "
        "exact: the model's full collocated linearisation",
    )
    balance: BalanceConfig = Field(
        default_factory=lambda: BalanceConfig(type="lqr", K=[-20.66, 66.53, -7.84, 9.77], hold_states=["theta"]),
        description="the LQR catch (default: seed 002 eq. 4.7 gain, arm held where it is caught)",
    )


class ControllersConfig(StrictModel):
    """The swing-up controllers to run on the same plant."""

    nmpc: NMPCConfig | None = None
    energy: EnergyConfig | None = None

    @model_validator(mode="after")
    def _one(self):
        if self.nmpc is None and self.energy is None:
            raise ValueError("expected at least one controller (nmpc, energy)")
        return self


class SwingupConfig(StrictModel):
    """The ``swingup:`` section of an experiment config."""

    duration: float = Field(gt=0, description="closed-loop run length, s")
    dt: float = Field(gt=0, description="plant sampling period, s (sensors, observer, LQR)")
    seed: int = Field(0, ge=0, description="seed of the sensor-noise generator")
    start: str = Field("down", description="equilibrium the run starts from")
    initial_state: dict[str, float] = Field(default_factory=dict, description="state -> value replacing the start's")
    target: str = Field("upright", description="equilibrium to swing up to")
    angles: list[str] = Field(min_length=1, description="pendulum angle states, judged modulo 2 pi")
    tolerance: float = Field(0.1, gt=0, description="rad: swung up when every angle is within this of the target ...")
    hold: float = Field(1.0, gt=0, description="... and stays there this long, s")
    input_limit: float | list[float] = Field(description="symmetric bound of each input, in its unit")
    limit_time_spec: float | None = Field(
        0.1, ge=0, description="allowed time at the input limit, s (seed 002 §4: 0.1 s at 10 V)"
    )
    state_bounds: dict[str, tuple[float, float]] = Field(
        default_factory=dict, description="state -> [lower, upper], hard constraints (arm travel, track)"
    )
    plant: PlantConfig = Field(default_factory=PlantConfig)
    controller_model: ControllerModelConfig = Field(default_factory=ControllerModelConfig)
    observer: ObserverConfig = Field(default_factory=ObserverConfig)
    controllers: ControllersConfig
    animation: bool = Field(True, description="write an animation of the rig (<run>.gif) per controller")
    reference: Literal["seed002"] | None = Field(
        None, description="seed002: put seed 002's swing-up numbers (Tables 5.1-5.3) beside ours"
    )
    catch_angle: float = Field(
        0.3, gt=0, description="rad: the catch time is the first instant every angle is this close "
        "(seed 002 §5.2.1's switching angle)"
    )

    @model_validator(mode="after")
    def _checks(self):
        for name, (lo, hi) in self.state_bounds.items():
            if not lo < hi:
                raise ValueError(f"state_bounds.{name}: expected lower < upper, found [{lo:g}, {hi:g}]")
        limits = self.input_limit if isinstance(self.input_limit, list) else [self.input_limit]
        if any(not (v > 0 and math.isfinite(v)) for v in limits):
            raise ValueError("input_limit: expected positive finite bounds")
        plan = self.controllers.nmpc.plan if self.controllers.nmpc is not None else None
        if plan is not None and plan.input_limit is not None:
            inner = plan.input_limit if isinstance(plan.input_limit, list) else [plan.input_limit] * len(limits)
            if len(inner) != len(limits) or any(not 0 < a <= b for a, b in zip(inner, limits)):
                raise ValueError("controllers.nmpc.plan.input_limit: expected positive bounds within input_limit")
        if self.controllers.nmpc is not None and not _multiple(self.controllers.nmpc.dt, self.dt):
            raise ValueError(
                f"controllers.nmpc.dt: expected a multiple of the plant's dt = {self.dt:g} s, "
                f"found {self.controllers.nmpc.dt:g}"
            )
        return self

    def input_limits(self, nu: int) -> list[float]:
        """The bound of each of ``nu`` inputs."""
        return list(self.input_limit) if isinstance(self.input_limit, list) else [float(self.input_limit)] * nu


def _multiple(value: float, step: float) -> bool:
    ratio = value / step
    return abs(ratio - round(ratio)) < 1e-9 * max(1.0, ratio) and round(ratio) >= 1


# ------------------------------------------------------------ validation
class _Section(StrictModel):
    swingup: SwingupConfig


def parse_swingup_config(cfg) -> SwingupConfig:
    """Validate the ``swingup:`` section of a loaded config against its schema, model and runs.

    Parameters
    ----------
    cfg : pendid.config.ExperimentConfig

    Returns
    -------
    SwingupConfig

    Raises
    ------
    ConfigError
        One line naming the config file and the key: unknown keys, wrong
        types, states, outputs, parameters, presets or equilibria the model
        lacks, a run per controller missing.
    """
    from pendid.config import config_model

    where = str(cfg.path) if cfg.path is not None else "<config>"
    if cfg.swingup is None:
        raise ConfigError(f"{where}: swingup: section missing (pendid swingup needs it)")
    try:
        sw = _Section.model_validate({"swingup": cfg.swingup}).swingup
    except ValidationError as err:
        raise ConfigError(format_validation_error(where, err)) from None

    def fail(key: str, msg: str) -> None:
        raise ConfigError(f"{where}: swingup.{key}: {msg}")

    from pendid.nmpc.config_checks import check_controllers, check_model_names, check_plant

    model = config_model(cfg)
    check_model_names(cfg, sw, model, fail)
    check_plant(cfg, sw, fail)
    check_controllers(cfg, sw, model, fail, where)
    return sw
