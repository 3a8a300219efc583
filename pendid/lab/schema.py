"""The ``record:`` section of an experiment config: the virtual lab's schema and its checks.

:class:`RecordConfig` is the section (the true plant, its integration, the
sensors, the sampling and the runs); :func:`parse_record_config` validates
it against the config's model, runs and controller and answers bad input
with one :class:`~pendid.errors.ConfigError` line naming the file and key.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError, field_validator, model_validator

from pendid.limits import Substeps

from pendid.config import StrictModel
from pendid.errors import ConfigError
from pendid.lab.programmes import PROGRAMME_TYPES, Programme
from pendid.models.base import PlantModel

__all__ = [
    "RunRecordConfig",
    "TruthConfig",
    "SensorConfig",
    "IntegrationConfig",
    "RecordConfig",
    "parse_record_config",
    "truth_model",
]


def _as_list(value: Any) -> Any:
    return [value] if isinstance(value, dict) else value


def _programmes_field(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _as_list(p) for k, p in v.items()}
    return v


class RunRecordConfig(StrictModel):
    """How one run is recorded: its length, initial state and input programme."""

    description: str | None = Field(None, description="one line for the dataset README")
    duration: float = Field(gt=0, description="run length, s")
    initial_state: dict[str, float] = Field(
        default_factory=dict, description="true initial state, state name -> value (others: 0)"
    )
    inputs: dict[str, list[Programme]] = Field(
        default_factory=dict, description="open loop: model input -> programme (a list is summed); none: zero input"
    )
    closed_loop: bool = Field(False, description="run the top-level controller in the loop")
    reference: dict[str, list[Programme]] = Field(
        default_factory=dict, description="closed loop: controller reference name -> programme"
    )
    feedforward: dict[str, list[Programme]] = Field(
        default_factory=dict, description="closed loop: model input -> feedforward programme"
    )

    _lists = field_validator("inputs", "reference", "feedforward", mode="before")(
        lambda cls, v: _programmes_field(v)
    )

    @model_validator(mode="after")
    def _loop(self):
        if self.closed_loop and self.inputs:
            raise ValueError("inputs: a closed-loop run takes reference and feedforward programmes, not inputs")
        if not self.closed_loop and (self.reference or self.feedforward):
            raise ValueError("reference/feedforward programmes need closed_loop: true")
        return self


class TruthConfig(StrictModel):
    """The true plant: a preset, parameter values, and effects with their values."""

    preset: str | None = Field(None, description="parameter preset (default: the config's preset)")
    parameters: dict[str, float] = Field(default_factory=dict, description="true values overriding the preset")
    effects: list[str | dict[str, Any]] = Field(
        default_factory=list, description="effects of pendid.effects, with values ({name, values})"
    )


class SensorConfig(StrictModel):
    """One output's sensor: quantisation step and additive noise."""

    counts_per_rev: int | None = Field(None, ge=1, description="encoder counts per revolution (step 2 pi / counts rad)")
    resolution: float | None = Field(None, gt=0, description="quantisation step in the output's unit")
    noise_std: float = Field(0.0, ge=0, description="standard deviation of additive noise, output unit")

    @model_validator(mode="after")
    def _one_step(self):
        if self.counts_per_rev is not None and self.resolution is not None:
            raise ValueError("give counts_per_rev (encoder) or resolution, not both")
        return self

    @property
    def step(self) -> float | None:
        """Quantisation step in the output's unit, or None for none."""
        if self.counts_per_rev is not None:
            return 2.0 * math.pi / self.counts_per_rev
        return self.resolution


class IntegrationConfig(StrictModel):
    """How finely the true plant is integrated between samples."""

    method: Literal["rk4", "collocation", "cvodes"] | None = Field(
        None, description="default: cvodes (adaptive BDF, tight tolerances) for stiff models, rk4 otherwise"
    )
    substeps: Substeps = Field(
        20, description="RK4 steps or collocation elements per sample (at most pendid.limits.MAX_SUBSTEPS)"
    )


class RecordConfig(StrictModel):
    """The ``record:`` section of an experiment config."""

    seed: int = Field(ge=0, description="seed of the random generators")
    dt: float = Field(gt=0, description="sampling period, s")
    truth: TruthConfig = Field(default_factory=TruthConfig)
    integration: IntegrationConfig = Field(default_factory=IntegrationConfig)
    sensors: dict[str, SensorConfig] = Field(default_factory=dict, description="output name -> sensor")
    time_jitter: float = Field(0.0, ge=0, description="std of the sampling instants, s (clipped at dt/4)")
    notes: str | None = Field(None, description="markdown paragraph for the dataset README")
    runs: dict[str, RunRecordConfig] = Field(min_length=1, description="run name -> how to record it")


# ------------------------------------------------------------ validation
def _format_error(where: str, err: ValidationError) -> str:
    from pendid.config import format_validation_error

    return format_validation_error(where, err, section="record", union_tags=PROGRAMME_TYPES,
                                   union_name="programme type")


def truth_model(base: PlantModel, truth: TruthConfig) -> PlantModel:
    """The base model with the truth's effects applied."""
    from pendid.effects import apply_effects

    return apply_effects(base, truth.effects, lab=True)


def parse_record_config(cfg) -> RecordConfig:
    """Validate the ``record:`` section of a loaded config against its schema and model.

    Raises
    ------
    ConfigError
        One line naming the config file and the key, for unknown keys,
        wrong types, names the model, the runs or the controller lack, true
        values outside a parameter's hard limits, and recordings larger than
        the caps of :mod:`pendid.limits` (samples per run, integrator steps).
    """
    from pendid.config import config_base_model
    from pendid.limits import check_integrator_steps

    where = str(cfg.path) if cfg.path is not None else "<config>"
    if cfg.record is None:
        raise ConfigError(f"{where}: record: section missing (pendid record needs it)")
    try:
        rec = RecordConfig.model_validate(cfg.record)
    except ValidationError as err:
        raise ConfigError(_format_error(where, err)) from None

    try:
        model = truth_model(config_base_model(cfg), rec.truth)
    except ConfigError as exc:
        raise ConfigError(f"{where}: record.truth.effects: {exc}") from None
    _check_truth(where, cfg, rec, model)
    _check_runs(where, cfg, rec, model)
    samples = sum(spec.duration / rec.dt + 1 for spec in rec.runs.values())
    check_integrator_steps(samples * rec.integration.substeps, where=f"{where}: record.integration.substeps",
                           what=f"{len(rec.runs)} run(s), {samples:.0f} samples x {rec.integration.substeps} substeps")
    return rec


def _check_truth(where: str, cfg, rec: RecordConfig, model: PlantModel) -> None:
    """The true plant's preset and values, the sensors and the jitter against the true model."""
    preset = rec.truth.preset or cfg.preset
    if preset is not None and preset not in model.presets:
        raise ConfigError(
            f"{where}: record.truth.preset: model {model.name} has no preset {preset!r} (have: {', '.join(model.presets)})"
        )
    for name, value in rec.truth.parameters.items():
        if name not in model.parameter_names:
            raise ConfigError(
                f"{where}: record.truth.parameters.{name}: the true model has no such parameter "
                f"(have: {', '.join(model.parameter_names)})"
            )
        model.parameter(name).check_limits(value, key=f"{where}: record.truth.parameters.{name}")
    for name, sensor in rec.sensors.items():
        if name not in model.output_names:
            raise ConfigError(
                f"{where}: record.sensors.{name}: model {model.name} has no output {name!r} (have: {', '.join(model.output_names)})"
            )
        unit = model.outputs[model.output_index(name)].unit
        if sensor.counts_per_rev is not None and unit != "rad":
            raise ConfigError(
                f"{where}: record.sensors.{name}.counts_per_rev: an encoder measures an angle in rad, "
                f"output {name!r} is in {unit}; give resolution instead"
            )
    if not rec.time_jitter < rec.dt:
        raise ConfigError(f"{where}: record.time_jitter: expected below dt = {rec.dt:g} s, found {rec.time_jitter:g}")


def _check_runs(where: str, cfg, rec: RecordConfig, model: PlantModel) -> None:
    """Every recorded run against the config's runs, the model's names and the controller."""
    from pendid.limits import check_samples

    run_names = [r.display_name for r in cfg.runs]
    stems = [Path(r.file).name for r in cfg.runs]
    for i, stem in enumerate(stems):
        if stems.index(stem) != i:
            raise ConfigError(f"{where}: runs[{i}].file: file name {stem!r} used by two runs")
    for i, name in enumerate(run_names):
        if name not in rec.runs:
            raise ConfigError(f"{where}: runs[{i}]: no record.runs.{name} entry says how to record run {name!r}")
    controller_refs: list[str] | None = None
    for name, spec in rec.runs.items():
        key = f"{where}: record.runs.{name}"
        if name not in run_names:
            raise ConfigError(f"{key}: no top-level run named {name!r} (have: {', '.join(run_names)})")
        run_cfg = cfg.runs[run_names.index(name)]
        if spec.duration < 2 * rec.dt:
            raise ConfigError(f"{key}.duration: expected at least two samples ({2 * rec.dt:g} s), found {spec.duration:g}")
        check_samples(spec.duration / rec.dt + 1, where=f"{key}.duration",
                      what=f"{spec.duration:g} s at dt = {rec.dt:g} s")
        for state in spec.initial_state:
            if state not in model.state_names:
                raise ConfigError(
                    f"{key}.initial_state.{state}: model has no state {state!r} (have: {', '.join(model.state_names)})"
                )
        for block in ("inputs", "feedforward"):
            for inp in getattr(spec, block):
                if inp not in model.input_names:
                    raise ConfigError(
                        f"{key}.{block}.{inp}: model has no input {inp!r} (have: {', '.join(model.input_names)})"
                    )
        for inp in spec.feedforward:
            if inp not in run_cfg.feedforward:
                raise ConfigError(
                    f"{key}.feedforward.{inp}: runs[{run_names.index(name)}].feedforward needs a column for it"
                )
        if spec.closed_loop:
            if cfg.controller is None:
                raise ConfigError(f"{key}.closed_loop: needs the top-level controller section")
            if controller_refs is None:
                controller_refs = _reference_names(cfg, model)
            for ref in spec.reference:
                if ref not in controller_refs:
                    raise ConfigError(
                        f"{key}.reference.{ref}: the controller has no reference {ref!r} (have: {', '.join(controller_refs)})"
                    )
                if ref not in run_cfg.reference:
                    raise ConfigError(
                        f"{key}.reference.{ref}: runs[{run_names.index(name)}].reference needs a column for it"
                    )
        missing = [n for n in model.input_names if n not in run_cfg.inputs]
        if missing:
            raise ConfigError(
                f"{where}: runs[{run_names.index(name)}].inputs: a recorded run needs a column for input(s) {', '.join(missing)}"
            )


def _reference_names(cfg, model: PlantModel) -> list[str]:
    spec = cfg.controller
    if spec.type == "filtered_pd":
        return list(spec.outputs)
    return list(model.state_names)


