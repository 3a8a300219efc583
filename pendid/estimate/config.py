"""The ``estimate:`` section of an experiment config, and the filters it describes.

Schema (every key optional unless marked; unknown keys are errors)::

    estimate:
      parameters_from: ../results/identify_qube/result.json   # identified values (else preset)
      integrator: rk4             # default: the simulation section's
      substeps: 1                 # default: the simulation section's
      jit: false                  # compile the filter step with the C compiler
      measurement_noise:          # REQUIRED: every output a run measures
        theta: {counts_per_rev: 2048}          # seed 004 section 2: (0.5 * 2 pi / counts)^2
        x: {resolution: 0.0032, noise_std: 1e-4}   # (0.5 * resolution)^2 + noise_std^2
        alpha: {variance: 1.0e-6}              # or directly, unit^2
      process_noise:              # per model state: std or variance per sample, or density (unit^2/s)
        theta_dot: {density: 0.5}              # variance per sample = density * dt
      input_noise:                # per input: white zero-order-hold noise, std or variance per sample
        V: {std: 0.1}                          # Q += G diag(var) G', G = dF/du (AD)
      initial_covariance:         # per filtered state: std or variance
        theta_dot: {std: 2.0}
      augment_parameters:         # parameters estimated as random-walk states
        Bp: {std: 0.001, initial: 0.002, random_walk: 0.0}   # random_walk in unit/sqrt(s)
      input_disturbance:          # additive input disturbances d (plant sees u + d)
        V: {std: 0.5, random_walk: 0.05}
      linear_kf: {equilibrium: upright}       # also run the linear KF at this equilibrium
      reference_states:           # independent measurements of states in the run files
        q_dot: velocity                        # column name or a full column mapping
      nis_confidence: 0.95        # two-sided chi-square band of the per-sample NIS
      settle_time: 0.0            # s from the start excluded from the summary numbers
      derivative_cutoff: 125.0    # rad/s, seed 002 section 4.1's s / (1 + s / 125)
      derivative_discretisation: tustin   # or backward_euler
      figures: true

Errors are one :class:`~pendid.errors.ConfigError` line naming the config
file and the key, in the style of :mod:`pendid.config`.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import Field, ValidationError, field_validator, model_validator

from pendid.limits import Substeps
from pendid.config import Column, StrictModel
from pendid.config import format_validation_error as _format_error
from pendid.errors import ConfigError
from pendid.estimate.baseline import DERIVATIVE_CUTOFF
from pendid.estimate.ekf import AugmentedParameter, ExtendedKalmanFilter, InputDisturbance, KalmanFilter
from pendid.estimate.linear_kf import LinearKalmanFilter
from pendid.models.base import PlantModel

__all__ = [
    "MeasurementNoiseConfig",
    "ProcessNoiseConfig",
    "VarianceConfig",
    "AugmentedParameterConfig",
    "InputDisturbanceConfig",
    "LinearKFConfig",
    "EstimateConfig",
    "parse_estimate_config",
    "read_parameters_from",
    "build_filter",
    "initial_variances",
]


class MeasurementNoiseConfig(StrictModel):
    """Variance of one measured output: from its quantisation step and noise, or given."""

    counts_per_rev: int | None = Field(
        None, ge=1, description="encoder counts per revolution: step 2 pi / counts rad"
    )
    resolution: float | None = Field(None, gt=0, description="quantisation step in the output's unit")
    noise_std: float | None = Field(None, ge=0, description="standard deviation of additive noise, output unit")
    variance: float | None = Field(None, gt=0, description="the variance itself, output unit squared")

    @model_validator(mode="after")
    def _one_source(self):
        if self.variance is not None and (
            self.counts_per_rev is not None or self.resolution is not None or self.noise_std is not None
        ):
            raise ValueError("give variance alone, or counts_per_rev / resolution with an optional noise_std")
        if self.counts_per_rev is not None and self.resolution is not None:
            raise ValueError("give counts_per_rev (encoder) or resolution, not both")
        if self.value() <= 0:
            raise ValueError("expected one of variance, counts_per_rev, resolution or a noise_std > 0")
        return self

    def value(self) -> float:
        """Variance in the output's unit squared (seed 004 section 2: half a step is the largest error)."""
        if self.variance is not None:
            return float(self.variance)
        step = 2.0 * math.pi / self.counts_per_rev if self.counts_per_rev is not None else self.resolution
        quantisation = (0.5 * step) ** 2 if step is not None else 0.0
        return quantisation + (self.noise_std or 0.0) ** 2


class VarianceConfig(StrictModel):
    """A variance given as a standard deviation or as the variance itself."""

    std: float | None = Field(None, ge=0, description="standard deviation, unit")
    variance: float | None = Field(None, ge=0, description="variance, unit squared")

    @model_validator(mode="after")
    def _exactly_one(self):
        given = [k for k in ("std", "variance", "density") if getattr(self, k, None) is not None]
        if len(given) != 1:
            keys = ", ".join(k for k in ("std", "variance", "density") if k in type(self).model_fields)
            raise ValueError(f"expected exactly one of {keys}, found {len(given)}")
        return self

    def value(self, dt: float | None = None) -> float:
        if self.std is not None:
            return float(self.std) ** 2
        return float(self.variance)


class ProcessNoiseConfig(VarianceConfig):
    """Process noise on one model state: per sample (std, variance) or per second (density)."""

    density: float | None = Field(None, ge=0, description="variance per second, unit^2/s (per sample: density * dt)")

    def value(self, dt: float | None = None) -> float:
        if self.density is not None:
            return float(self.density) * float(dt)
        return super().value(dt)


class AugmentedParameterConfig(StrictModel):
    """A parameter estimated alongside the states."""

    std: float = Field(gt=0, description="initial standard deviation, parameter unit")
    initial: float | None = Field(None, description="initial estimate (default: the filter's value)")
    random_walk: float = Field(0.0, ge=0, description="random walk, parameter unit / sqrt(s); 0: constant")


class InputDisturbanceConfig(StrictModel):
    """An additive disturbance on one input, estimated alongside the states."""

    std: float = Field(gt=0, description="initial standard deviation, input unit")
    initial: float = Field(0.0, description="initial estimate, input unit")
    random_walk: float = Field(0.0, ge=0, description="random walk, input unit / sqrt(s)")


class LinearKFConfig(StrictModel):
    """The linear Kalman filter run for comparison."""

    equilibrium: str = Field(description="equilibrium of the model at which the step is linearised")


def _column(value: Any) -> Any:
    return {"column": value} if isinstance(value, str) else value


class EstimateConfig(StrictModel):
    """Options of ``pendid estimate`` (see the module docstring)."""

    parameters_from: str | None = Field(
        None, description="alias of the top-level parameters_from (which wins when both are given): "
        "result.json of pendid identify, relative to the config")
    integrator: Literal["rk4", "collocation", "cvodes"] | None = Field(None, description="default: simulation's")
    substeps: Substeps | None = Field(None, description="integrator steps per sample; default: simulation's")
    jit: bool = Field(False, description="compile the filter step with the system's C compiler")
    measurement_noise: dict[str, MeasurementNoiseConfig] = Field(min_length=1)
    process_noise: dict[str, ProcessNoiseConfig] = Field(default_factory=dict)
    input_noise: dict[str, VarianceConfig] = Field(default_factory=dict)
    initial_covariance: dict[str, VarianceConfig] = Field(default_factory=dict)
    augment_parameters: dict[str, AugmentedParameterConfig] = Field(default_factory=dict)
    input_disturbance: dict[str, InputDisturbanceConfig] = Field(default_factory=dict)
    linear_kf: LinearKFConfig | None = None
    reference_states: dict[str, Column] = Field(
        default_factory=dict, description="state name -> column of the run file measuring it independently"
    )
    nis_confidence: float = Field(0.95, gt=0, lt=1)
    settle_time: float = Field(0.0, ge=0, description="s from the start left out of the summary numbers")
    derivative_cutoff: float = Field(DERIVATIVE_CUTOFF, gt=0, description="rad/s, seed 002 section 4.1")
    derivative_discretisation: Literal["tustin", "backward_euler"] = "tustin"
    figures: bool = True

    _wrap = field_validator("reference_states", mode="before")(
        lambda cls, v: {k: _column(c) for k, c in v.items()} if isinstance(v, dict) else v
    )


class _Section(StrictModel):
    estimate: EstimateConfig


def parse_estimate_config(cfg) -> EstimateConfig:
    """Validate ``cfg.estimate`` and check its names against the config's model.

    Raises
    ------
    ConfigError
        ``<config>: estimate.<key>: <problem>`` for a missing section, an
        unknown key, a bad value, or a name the model does not have.
    """
    from pendid.config import config_model

    path = cfg.path or "<config>"
    if cfg.estimate is None:
        raise ConfigError(f"{path}: estimate: section missing; pendid estimate needs at least estimate.measurement_noise")
    try:
        est = _Section.model_validate({"estimate": cfg.estimate}).estimate
    except ValidationError as err:
        raise ConfigError(_format_error(path, err)) from None
    model = config_model(cfg)
    _check_names(path, est, model)
    for i, run in enumerate(cfg.runs):
        missing = [n for n in model.input_names if n not in run.inputs]
        if missing:
            raise ConfigError(
                f"{path}: runs[{i}].inputs: pendid estimate needs the applied input of every run, "
                f"missing {', '.join(missing)}"
            )
        unknown = [n for n in run.outputs if n not in est.measurement_noise]
        if unknown:
            raise ConfigError(
                f"{path}: estimate.measurement_noise: no noise given for {', '.join(unknown)}, "
                f"measured by runs[{i}] ({run.display_name})"
            )
    return est


def _check_names(path, est: EstimateConfig, model: PlantModel) -> None:
    def check(key: str, names, allowed, kind: str) -> None:
        for name in names:
            if name not in allowed:
                raise ConfigError(
                    f"{path}: estimate.{key}.{name}: model {model.name} has no {kind} {name!r} "
                    f"(have: {', '.join(allowed)})"
                )

    check("measurement_noise", est.measurement_noise, model.output_names, "output")
    check("process_noise", est.process_noise, model.state_names, "state")
    check("input_noise", est.input_noise, model.input_names, "input")
    check("augment_parameters", est.augment_parameters, model.parameter_names, "parameter")
    check("input_disturbance", est.input_disturbance, model.input_names, "input")
    check("reference_states", est.reference_states, model.state_names, "state")
    filtered = (
        model.state_names + [f"d_{n}" for n in est.input_disturbance] + list(est.augment_parameters)
    )
    check("initial_covariance", est.initial_covariance, filtered, "filtered state")
    if model.input_delay is not None and model.input_delay in est.augment_parameters:
        raise ConfigError(f"{path}: estimate.augment_parameters.{model.input_delay}: the input delay cannot be estimated by the filter")
    if est.linear_kf is not None:
        if est.linear_kf.equilibrium not in model.equilibria:
            raise ConfigError(
                f"{path}: estimate.linear_kf.equilibrium: model {model.name} has no equilibrium "
                f"{est.linear_kf.equilibrium!r} (have: {', '.join(model.equilibria)})"
            )
    for name, ap in est.augment_parameters.items():
        par = model.parameter(name)
        if ap.initial is not None and not par.lower <= ap.initial <= par.upper:
            raise ConfigError(
                f"{path}: estimate.augment_parameters.{name}.initial: expected within "
                f"[{par.lower:g}, {par.upper:g}] {par.unit}, found {ap.initial:g}"
            )


def read_parameters_from(cfg, est: EstimateConfig, model: PlantModel, p: np.ndarray) -> tuple[np.ndarray, str | None]:
    """``p`` with the identified values of the config's ``parameters_from`` (``--params``) or of
    ``estimate.parameters_from``, its older alias (relative to the config), put in.

    The file holds ``{"parameters": {name: {"value": v, ...}}}`` (``pendid
    identify``'s result) or ``{"parameters": {name: v}}``
    (:func:`pendid.parameters.result_values`).  Returns the new vector and the
    file's resolved path (None when no file is named).
    """
    from pendid.parameters import result_values

    if cfg.parameters_from is not None:  # the top-level key (and --params) wins over the alias
        key, path = "parameters_from", cfg.resolve(cfg.parameters_from)
    elif est.parameters_from is not None:
        key, path = "estimate.parameters_from", cfg.resolve(est.parameters_from)
    else:
        return p, None
    p = np.array(p, dtype=float)
    for name, value in result_values(path, model, key=key, where=str(cfg.path or "<config>")).items():
        p[model.parameter_index(name)] = value
    return p, str(path)


def build_filter(
    cfg,
    est: EstimateConfig,
    model: PlantModel,
    p: np.ndarray,
    dt: float,
    measured: tuple[str, ...],
    *,
    linear: bool = False,
) -> KalmanFilter:
    """The EKF (or, ``linear=True``, the linear KF) the config describes, for runs measuring ``measured``."""
    sim = cfg.simulation
    kwargs = dict(
        measurement_variance={name: est.measurement_noise[name].value() for name in measured},
        process_variance={name: spec.value(dt) for name, spec in est.process_noise.items()},
        input_variance={name: spec.value(dt) for name, spec in est.input_noise.items()},
        disturbances=[
            InputDisturbance(name, std=d.std, initial=d.initial, random_walk=d.random_walk)
            for name, d in est.input_disturbance.items()
        ],
        method=est.integrator if est.integrator is not None else sim.integrator,
        substeps=est.substeps if est.substeps is not None else sim.substeps,
        jit=est.jit,
    )
    if linear:
        return LinearKalmanFilter(model, p, dt, at=est.linear_kf.equilibrium, **kwargs)
    kwargs["parameters"] = [
        AugmentedParameter(name, std=a.std, initial=a.initial, random_walk=a.random_walk)
        for name, a in est.augment_parameters.items()
    ]
    return ExtendedKalmanFilter(model, p, dt, **kwargs)


def initial_variances(est: EstimateConfig) -> dict[str, float]:
    """``estimate.initial_covariance`` as name -> variance."""
    return {name: spec.value() for name, spec in est.initial_covariance.items()}


def filter_run(kf, run_, est: EstimateConfig):
    """Filter one run with ``kf``, from the run's initial state and the config's initial variances.

    Parameters
    ----------
    kf : pendid.estimate.ekf.KalmanFilter
    run_ : pendid.data.Run
    est : EstimateConfig

    Returns
    -------
    pendid.estimate.result.FilterResult
    """
    overrides = {k: v for k, v in initial_variances(est).items() if k in kf.names}
    P0 = kf.initial_covariance(overrides)
    return kf.filter(run_.y, run_.u, x0=run_.x0, P0=P0, t=run_.t)
