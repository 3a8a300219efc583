"""YAML experiment configs: typed, frozen, unknown keys refused.

A config names the model and preset, parameter overrides and which
parameters are free, the effects added to the model (``extensions``), the
recorded runs with their column mappings, and the options of each command.
Every section is a pydantic model with ``extra="forbid"``: a misspelled key is
an error naming the file and the key, never silently ignored.

Loading turns every problem into one :class:`~pendid.errors.ConfigError`
line: ``configs/x.yaml: runs[0].outputs.theta.scale: expected a number, found 'abc'``.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, PrivateAttr, ValidationError, field_validator, model_validator

from pendid.config_io import (  # noqa: F401 - re-exported: pendid.config is where callers import them from
    StrictModel, check_document, file_sha256, format_validation_error, read_text, read_yaml,
)
from pendid.config_runs import (  # noqa: F401 - re-exported: pendid.config is where callers import them from
    COLUMN_UNITS, TIME_UNITS, Column, RunConfig, check_column_unit, expand_run_files,
)
from pendid.errors import ConfigError, have
from pendid.executor import ExecutorConfig
from pendid.limits import Substeps

log = logging.getLogger(__name__)  # phases for `pendid -v`

__all__ = [
    "StrictModel",
    "Column",
    "COLUMN_UNITS",
    "TIME_UNITS",
    "check_column_unit",
    "RunConfig",
    "ParameterConfig",
    "ControllerConfig",
    "SimulationConfig",
    "FleetConfig",
    "IdentifyConfig",
    "ProcessNoiseConfig",
    "MeasurementNoiseConfig",
    "ExperimentConfig",
    "load_config",
    "expand_run_files",
    "config_model",
    "config_model_source",
    "config_base_model",
    "config_base_dir",
    "file_sha256",
    "read_yaml",
    "read_text",
    "check_document",
    "format_validation_error",
]


class ParameterConfig(StrictModel):
    """Override a parameter's value or bounds; make it free, fixed or tied."""

    value: float | None = Field(None, description="initial / fixed value (default: the preset's)")
    lower: float | None = Field(None, description="lower bound (default: the model's)")
    upper: float | None = Field(None, description="upper bound (default: the model's)")
    free: bool = Field(False, description="estimated by identify")
    tie: str | None = Field(None, description="name of a free parameter whose value this one shares")
    per_run: bool = Field(
        False, description="fitted with one value per training run (an offset, a gain that differs between "
        "experiments); needs free: true",
    )

    @model_validator(mode="after")
    def _bounds(self):
        if self.lower is not None and self.upper is not None and self.lower > self.upper:
            raise ValueError(f"lower bound {self.lower:g} > upper bound {self.upper:g}")
        if self.tie is not None and self.free:
            raise ValueError("a tied parameter cannot also be free")
        return self


class ControllerConfig(StrictModel):
    """The controller in the loop (closed-loop simulation and identification)."""

    type: Literal["state_feedback", "filtered_pd"]
    # state feedback
    K: list[float] | list[list[float]] | None = Field(None, description="gain, model state order")
    equilibrium: str = Field("upright", description="operating point x_ref, u_ref")
    lqr_q: list[float] | None = Field(None, description="LQR state weights (diagonal)")
    lqr_r: float | None = Field(None, description="LQR input weight")
    poles: list[float] | None = Field(None, description="closed-loop poles for pole placement")
    # filtered PD
    outputs: list[str] = Field(default_factory=list, description="controlled outputs")
    kp: list[float] = Field(default_factory=list)
    kd: list[float] = Field(default_factory=list)
    tau: float = Field(50.0, description="derivative filter constant (1/s)")
    sign: float = Field(-1.0, description="u = sign * (kp e + kd D e), e = r - y")
    u_limit: float | None = Field(None, gt=0, description="symmetric actuator limit")

    @model_validator(mode="after")
    def _complete(self):
        if self.type == "filtered_pd" and not self.outputs:
            raise ValueError("filtered_pd needs outputs, kp and kd")
        return self


class SimulationConfig(StrictModel):
    """How runs are simulated."""

    integrator: Literal["rk4", "collocation", "cvodes"] | None = Field(
        None, description="default: collocation for stiff models, rk4 otherwise"
    )
    substeps: Substeps = Field(4, description="integrator steps per sample (at most pendid.limits.MAX_SUBSTEPS)")
    closed_loop: bool = Field(False, description="simulate with the controller in the loop")


class FleetConfig(StrictModel):
    """``identify.fleet``: each run refitted alone for its own parameters; the population reported.

    Stage 1 is the config's identification on its training runs (a fleet
    parameter marked ``per_run: true`` gets one value per training run, else
    one shared value); stage 2 refits every run of the config, training and
    validation, for the fleet parameters alone, every other parameter fixed
    at its stage-1 value (:mod:`pendid.identify.fleet`).
    """

    parameters: list[str] = Field(min_length=1, description="free parameters refitted on each run alone")
    outlier_z: float = Field(3.5, gt=0, description="a run is outlying when the robust z-score of one of its "
                             "values, (value - median) / (1.4826 MAD), exceeds this in magnitude")


def _positive_spreads(v):
    """A standard deviation > 0, or a mapping name -> standard deviation > 0."""
    for name, value in (v.items() if isinstance(v, dict) else [(None, v)]):
        if not value > 0:
            raise ValueError(f"expected a standard deviation > 0{'' if name is None else ' for ' + name}, "
                             f"found {value!r}")
    return v


class ProcessNoiseConfig(StrictModel):
    """``identify.process_noise``: the diffusion of the prediction-error objective's filter (:mod:`pendid.identify.prediction_error`)."""

    initial: float | dict[str, float] = Field(
        0.01, description="start: diffusion standard deviation per state, state unit/sqrt(s); a number for every "
        "state, or a mapping state -> value (the states it leaves out get no process noise)",
    )
    free: bool = Field(True, description="estimated (log-scaled) with the parameters; false: kept at initial")

    @field_validator("initial")
    @classmethod
    def _positive(cls, v):
        return _positive_spreads(v)


class MeasurementNoiseConfig(StrictModel):
    """``identify.measurement_noise``: the prediction-error objective's measurement noise."""

    initial: Literal["auto"] | dict[str, float] = Field(
        "auto", description="start: standard deviation per output, output unit; 'auto': one over the square root "
        "of the output weights (identify.weights)",
    )
    free: bool = Field(False, description="estimated (log-scaled) with the parameters; false: kept at initial")

    @field_validator("initial")
    @classmethod
    def _positive(cls, v):
        return v if v == "auto" else _positive_spreads(v)


class IdentifyConfig(StrictModel):
    """Options of ``pendid identify``."""

    objective: Literal["simulation_error", "prediction_error"] = Field(
        "simulation_error", description="simulation_error: outputs simulated over each run; prediction_error: "
        "maximum likelihood of the extended Kalman filter's one-step innovations (solver: ipopt)",
    )
    process_noise: ProcessNoiseConfig = Field(default_factory=ProcessNoiseConfig)
    measurement_noise: MeasurementNoiseConfig = Field(default_factory=MeasurementNoiseConfig)
    solver: Literal["gauss_newton", "sqp", "ipopt"] = Field(
        "gauss_newton", description="default: gauss_newton, ipopt with objective: prediction_error"
    )
    shooting: Literal["single", "multiple"] = Field("single")
    segment_length: float = Field(1.0, gt=0, description="multiple shooting: segment length in s")
    weights: Literal["auto"] | dict[str, float] = Field(
        "auto", description="per-output weights, or 'auto' (1 / noise variance estimate)"
    )
    estimate_initial_state: list[str] = Field(
        default_factory=list, description="states whose initial value is estimated per run"
    )
    max_iterations: int = Field(100, ge=1)
    tolerance: float = Field(1e-9, gt=0, description="relative cost decrease for convergence")
    seed: int = Field(0, description="random seed (multi-start)")
    starts: int = Field(1, ge=1, description="multi-start: fits from space-filling starts, the best kept")
    bootstrap: int = Field(0, ge=0, description="refits on resamples of the runs (or of one run's pieces)")
    executor: ExecutorConfig = Field(default_factory=ExecutorConfig, description="where parallel fits run")
    threads: int | None = Field(
        None, ge=1, description="threads one fit evaluates its runs and sensitivity columns with (default: "
        "$PENDID_THREADS, else the usable cores less the load average; 1 in a process pool's workers); the "
        "result does not depend on it",
    )
    fleet: FleetConfig | None = Field(
        None, description="refit every run alone for these parameters, the others fixed at the joint fit, and "
        "report the population (pendid.identify.fleet)",
    )

    @model_validator(mode="before")
    @classmethod
    def _likelihood_solver(cls, data):
        """The prediction-error likelihood is no least-squares cost: its default solver is ipopt."""
        if isinstance(data, dict) and data.get("objective") == "prediction_error" and "solver" not in data:
            data = {**data, "solver": "ipopt"}
        return data

    @field_validator("solver")
    @classmethod
    def _likelihood_needs_nlpsol(cls, v, info):
        if info.data.get("objective") == "prediction_error" and v != "ipopt":
            raise ValueError(f"{v} is not available with objective: prediction_error; it needs ipopt (the "
                             "default there: exact gradient, the Fisher information as its Hessian)")
        return v


class ExperimentConfig(StrictModel):
    """A whole experiment: model, parameters, effects, runs and command options."""

    name: str | None = None
    description: str | None = None
    model: str = Field(description="built-in rig name, Python file (relative to the config) or package.module:function")
    preset: str | None = None
    extensions: list[str | dict[str, Any]] = Field(default_factory=list, description="effects added to the model")
    parameters: dict[str, ParameterConfig] = Field(default_factory=dict)
    parameters_from: str | None = Field(
        None, description="result.json of pendid identify (relative to the config): its values replace the "
        "preset's and parameters.*.value on every command (the CLI's --params)",
    )
    runs: list[RunConfig] = Field(min_length=1)
    controller: ControllerConfig | None = None
    simulation: SimulationConfig = Field(default_factory=SimulationConfig)
    identify: IdentifyConfig = Field(default_factory=IdentifyConfig)
    # sections owned by other commands, validated by their modules
    record: dict[str, Any] | None = None
    diagnose: dict[str, Any] | None = None
    estimate: dict[str, Any] | None = None
    swingup: dict[str, Any] | None = None
    checks: dict[str, Any] | None = Field(
        None, description="what a good identification is (pendid.checks.ChecksConfig); identify exits 1 when one fails"
    )

    # filled by load_config
    path: Path | None = Field(None, exclude=True)
    sha256: str | None = Field(None, exclude=True)
    #: a PlantModel object standing for ``model:`` (the Python API's in-memory configs, :mod:`pendid.api`)
    _plant: Any = PrivateAttr(default=None)

    def resolve(self, relative: str) -> Path:
        base = self.path.parent if self.path is not None else Path.cwd()
        return (base / relative).resolve()


def load_config(path: str | Path, *, params: str | Path | None = None) -> ExperimentConfig:
    """Read and validate a YAML experiment config; every problem is one ConfigError line.

    ``params``: a ``result.json`` (relative to the working directory) whose
    values every command uses, replacing the config's ``parameters_from``.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found")
    log.info("reading the config %s", path)
    raw = read_yaml(path)
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping of keys at the top, found {type(raw).__name__}")
    for key in ("path", "sha256"):
        if key in raw:
            raise ConfigError(f"{path}: {key}: unknown key")
    try:
        cfg = ExperimentConfig.model_validate(raw)
    except ValidationError as err:
        raise ConfigError(format_validation_error(path, err)) from None
    cfg = cfg.model_copy(update={"path": path.resolve(), "sha256": file_sha256(path)})
    cfg = cfg.model_copy(update={"runs": expand_run_files(cfg.runs, path.resolve().parent, path)})
    if params is not None:
        if not Path(params).is_file():
            raise ConfigError(f"--params: file not found: {params}")
        cfg = cfg.model_copy(update={"parameters_from": str(Path(params).resolve())})
    _check_against_model(cfg)
    return cfg


def config_base_dir(cfg: ExperimentConfig) -> Path:
    """The folder a config's relative paths (runs, a rig file in ``model:``) are taken from."""
    return cfg.path.parent if cfg.path is not None else Path.cwd()


def config_base_model(cfg: ExperimentConfig):
    """The rig named by the config's ``model:``, without extensions (:func:`pendid.models.resolve_model`);
    an in-memory config of the Python API carries its model object instead."""
    from pendid.models import resolve_model

    if cfg._plant is not None:
        return cfg._plant
    return resolve_model(cfg.model, config_base_dir(cfg))


def config_model(cfg: ExperimentConfig, runs=None):
    """The config's model: the rig named by ``model:`` with the config's ``extensions`` applied.

    ``model:`` is resolved by :func:`pendid.models.resolve_model` (a built-in
    name, a Python file relative to the config, ``package.module:function``
    or an entry point).  Given the loaded ``runs``, the effects' bounds follow
    the data's scale (:func:`pendid.effects.scale.with_scale`).
    """
    from pendid.effects import apply_effects
    from pendid.effects.scale import with_scale

    return apply_effects(with_scale(config_base_model(cfg), runs, cfg.preset), cfg.extensions)


def config_model_source(cfg: ExperimentConfig) -> dict:
    """Where the config's model comes from, with the SHA-256 of its file (for provenance)."""
    from pendid.models import model_source

    return model_source(cfg.model, config_base_dir(cfg)).to_json()


def per_run_tied(name: str, target: str) -> str:
    """The message for ``per_run: true`` on a parameter tied to another."""
    return (f"a tied parameter follows {target!r} and has no values of its own; put per_run: true on {target!r} "
            f"and {name} follows it run by run")


def _check_per_run(cfg: ExperimentConfig, name: str, pc: ParameterConfig) -> None:
    """``parameters.<name>.per_run: true`` needs a free parameter and at least two training runs."""
    where = f"{cfg.path}: parameters.{name}.per_run"
    if pc.tie is not None:
        raise ConfigError(f"{where}: {per_run_tied(name, pc.tie)}")
    if not pc.free:
        raise ConfigError(f"{where}: a fixed parameter has one value for every run; per_run: true needs free: true")
    train = [run.name or Path(run.file).stem for run in cfg.runs if run.role == "train"]
    if len(train) < 2:
        raise ConfigError(f"{where}: one value per training run needs at least two training runs, found "
                          f"{len(train)}{' (' + ', '.join(train) + ')' if train else ''}; make it shared (drop per_run)")


def check_fleet(cfg: ExperimentConfig, names: list[str]) -> None:
    """``identify.fleet.parameters``: free parameters of the model (``names``), each named once."""
    where = (f"{cfg.path}: " if cfg.path is not None else "") + "identify.fleet.parameters"
    for name in cfg.identify.fleet.parameters:
        if name not in names:
            raise ConfigError(f"{where}: model has no parameter {name!r} {have(name, names)}")
        pc = cfg.parameters.get(name)
        if pc is None or not pc.free:
            raise ConfigError(f"{where}: {name!r} is refitted on each run, which needs parameters.{name}.free: true "
                              f"(found {'tied to ' + repr(pc.tie) if pc is not None and pc.tie else 'fixed'})")
    if len(set(cfg.identify.fleet.parameters)) != len(cfg.identify.fleet.parameters):
        raise ConfigError(f"{where}: a parameter is named twice ({', '.join(cfg.identify.fleet.parameters)})")


def _check_against_model(cfg: ExperimentConfig) -> None:
    """Check names against the model: parameters, inputs, outputs, states, preset."""
    from pendid.parameters import config_result

    path = cfg.path
    try:
        model = config_model(cfg)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    if cfg.preset is not None and cfg.preset not in model.presets:
        raise ConfigError(f"{path}: preset: model {cfg.model} has no preset {cfg.preset!r} {have(cfg.preset, model.presets)}")
    names = model.parameter_names
    for pname, pc in cfg.parameters.items():
        if pname not in names:
            raise ConfigError(f"{path}: parameters.{pname}: model {model.name} has no such parameter {have(pname, names)}")
        par = model.parameter(pname)
        for key in ("value", "lower", "upper"):
            if getattr(pc, key) is not None:
                par.check_limits(getattr(pc, key), key=f"{path}: parameters.{pname}.{key}")
        lo = par.lower if pc.lower is None else pc.lower
        hi = par.upper if pc.upper is None else pc.upper
        if lo > hi:
            raise ConfigError(f"{path}: parameters.{pname}: lower bound {lo:g} > upper bound {hi:g}")
        if pc.value is not None and not lo <= pc.value <= hi:
            raise ConfigError(f"{path}: parameters.{pname}.value: expected within [{lo:g}, {hi:g}], found {pc.value:g}")
        if pc.tie is not None:
            if pc.tie not in names:
                raise ConfigError(f"{path}: parameters.{pname}.tie: no parameter {pc.tie!r} {have(pc.tie, names)}")
            target = cfg.parameters.get(pc.tie)
            if target is None or not target.free:
                raise ConfigError(f"{path}: parameters.{pname}.tie: expected a free parameter, {pc.tie!r} is not free")
        if pc.per_run:
            _check_per_run(cfg, pname, pc)
    if cfg.identify.fleet is not None:
        check_fleet(cfg, names)
    for i, run in enumerate(cfg.runs):
        for key, allowed, kind in (
            ("inputs", model.input_names, "input"),
            ("outputs", model.output_names, "output"),
            ("initial_state", model.state_names, "state"),
            ("feedforward", model.input_names, "input"),
        ):
            for name in getattr(run, key):
                if name not in allowed:
                    raise ConfigError(
                        f"{path}: runs[{i}].{key}.{name}: model {model.name} has no {kind} {name!r} {have(name, allowed)}"
                    )
        for key, signals in (("inputs", model.inputs), ("outputs", model.outputs), ("feedforward", model.inputs)):
            for signal in signals:
                spec = getattr(run, key).get(signal.name)
                if spec is not None:
                    check_column_unit(spec, signal.unit, f"{path}: runs[{i}].{key}.{signal.name}.unit")
        missing = [n for n in model.input_names if n not in run.inputs]
        if missing and not cfg.simulation.closed_loop:
            raise ConfigError(f"{path}: runs[{i}].inputs: missing model input(s) {', '.join(missing)}")
        if not run.outputs:
            raise ConfigError(f"{path}: runs[{i}].outputs: expected at least one output")
    config_result(cfg, model)  # a parameters_from that cannot be read is refused before any work
    if cfg.simulation.closed_loop and cfg.controller is None:
        raise ConfigError(f"{path}: simulation.closed_loop: true needs a controller section")
    if isinstance(cfg.identify.weights, dict):
        for name in cfg.identify.weights:
            if name not in model.output_names:
                raise ConfigError(f"{path}: identify.weights.{name}: model has no output {name!r}")
    for name in cfg.identify.estimate_initial_state:
        if name not in model.state_names:
            raise ConfigError(f"{path}: identify.estimate_initial_state: model has no state {name!r}")
