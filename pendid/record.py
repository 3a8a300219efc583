"""The virtual lab: record runs of a rig's "true" plant as a real rig would.

``pendid record CONFIG --out DIR`` simulates a plant that is more faithful
than the nominal model (a parameter set plus named effects from
:mod:`pendid.effects`), drives it with an input programme, samples it like a
real rig and writes the runs as CSV files in the conventions of the real
recordings, with the truth in a separate ``truth.yaml``.  Seed 003's virtual
laboratory stands in for hardware in the same way.

A record config is an ordinary experiment config (:mod:`pendid.config`): its
``runs:`` name the CSV files the recording produces and how their columns
map to the model, so the same file can be simulated and identified against
the recorded runs.  Its ``record:`` section, validated here, says how to
record each run::

    record:
      seed: 2                      # numpy Generator seed: same seed, same bytes
      dt: 0.002                    # sampling period, s
      truth:                       # the true plant
        preset: srv02_seed002_nominal
        parameters: {Bp: 4.0e-4}   # true values overriding the preset
        effects: [{name: "coulomb_friction:arm", values: {Fc_arm: 0.02}}]
      integration: {method: rk4, substeps: 20}
      sensors:
        theta: {counts_per_rev: 4096}              # encoder: steps of 2 pi / 4096 rad
        x: {resolution: 0.0032, noise_std: 1e-4}   # linear sensor, m
      time_jitter: 0.0             # std of the sampling instants, s
      runs:
        train:                     # a run name of the top-level runs:
          duration: 8.0
          initial_state: {alpha: 3.141592653589793}
          inputs:
            V: {type: pulses, times: [1, 3.5, 6], amplitudes: [2, 3, 2.5], width: 0.1}

Sampling model
--------------
* The plant is integrated between sampling instants with a step much finer
  than the sampling period: ``substeps`` RK4 steps per sample (explicit), or
  an implicit integrator for stiff models: CVODES (adaptive BDF, relative
  tolerance 1e-9, the default for a model marked stiff) or Radau collocation
  with ``substeps`` elements.
* Zero-order hold: the input computed at ``t_k`` acts on ``[t_k, t_{k+1})``.
  A continuous input delay ``d`` (the ``input_delay`` effect) is applied
  exactly: each sample interval is split where the delayed held input
  switches (``t_j + d``): the finer form of the one delay definition of
  :mod:`pendid.delay`, whose interval means are what the identification
  simulator applies.
* Sensors: additive Gaussian noise of standard deviation ``noise_std`` is
  added to the true output *before* quantisation (electrical noise in front
  of the converter, or chatter at an encoder's count edges), then the value
  is rounded to a whole number of steps: ``2 pi / counts_per_rev`` rad for an
  encoder, ``resolution`` (in the output's unit) otherwise.  A recorded
  value is therefore always an integer multiple of its step.
* Time-stamp jitter: the sampling instants are ``t_k = k dt + e_k`` with
  ``e_k`` Gaussian of standard deviation ``time_jitter``, clipped to
  ``±dt/4`` (so time stays increasing) and rounded to 1 µs, the resolution
  of a typical logger; ``t_0 = 0``.  The plant really is sampled, and the
  input really switches, at those instants; the CSV holds them.
* Closed loop: the controller of the top-level ``controller:`` section sees
  the *measured* (noisy, quantised) outputs (a state-feedback controller
  sees the true state, as with a perfect observer); a linear-quadratic or
  pole-placement gain is designed on the config's nominal model
  (``preset`` and ``parameters.*.value``), as a lab designs on its own model.

Randomness comes from one :class:`numpy.random.Generator` per run and
purpose, seeded from ``record.seed`` and the run's name (CRC-32), so the same
seed gives the same files byte for byte, and adding or reordering runs does
not change the others.  Numbers are written with :func:`repr`, which is exact
(round trip) and reproducible.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import casadi as ca
import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from pendid._version import __version__
from pendid.delay import delayed_pieces
from pendid.discretization import Discretization, step_function
from pendid.errors import ConfigError
from pendid.models.base import PlantModel

__all__ = [
    "RecordConfig",
    "TruthConfig",
    "SensorConfig",
    "IntegrationConfig",
    "RunRecordConfig",
    "Recording",
    "RecordedRun",
    "parse_record_config",
    "truth_model",
    "programme_values",
    "prbs_sequence",
    "record",
    "format_csv",
    "write_recording",
]


# ---------------------------------------------------------------- schema
class _Strict(BaseModel):
    # allow_inf_nan=False: every number of the section is finite (NaN or inf given as text is refused too)
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False)


class _Window(_Strict):
    start: float = Field(0.0, ge=0, description="time the programme starts, s")
    duration: float | None = Field(None, gt=0, description="how long it lasts, s (default: to the end of the run)")

    def active(self, t: np.ndarray) -> np.ndarray:
        end = math.inf if self.duration is None else self.start + self.duration
        return (t >= self.start - 1e-12) & (t < end - 1e-12)


class ConstantProgramme(_Window):
    """A constant ``value`` over the window (zero outside)."""

    type: Literal["constant"]
    value: float


class PulsesProgramme(_Strict):
    """Rectangular pulses: amplitude ``amplitudes[i]`` from ``times[i]`` for ``width`` s."""

    type: Literal["pulses"]
    times: list[float] = Field(min_length=1, description="pulse start times, s")
    amplitudes: float | list[float] = Field(description="one amplitude, or one per pulse (input unit)")
    width: float | list[float] = Field(description="pulse duration(s), s")

    @model_validator(mode="after")
    def _lengths(self):
        for key in ("amplitudes", "width"):
            value = getattr(self, key)
            if isinstance(value, list) and len(value) != len(self.times):
                raise ValueError(f"{key}: expected one value per pulse ({len(self.times)}), found {len(value)}")
        widths = self.width if isinstance(self.width, list) else [self.width]
        if any(w <= 0 for w in widths):
            raise ValueError("width: expected positive pulse durations")
        return self


class StepsProgramme(_Strict):
    """Piecewise constant: ``levels[i]`` from ``times[i]`` until the next time; ``initial`` before."""

    type: Literal["steps"]
    times: list[float] = Field(min_length=1, description="switching times, s, increasing")
    levels: list[float] = Field(min_length=1, description="level after each switching time (input unit)")
    initial: float = Field(0.0, description="level before the first switching time")

    @model_validator(mode="after")
    def _lengths(self):
        if len(self.levels) != len(self.times):
            raise ValueError(f"levels: expected one level per time ({len(self.times)}), found {len(self.levels)}")
        if any(b <= a for a, b in zip(self.times, self.times[1:])):
            raise ValueError("times: expected strictly increasing switching times")
        return self


class ChirpProgramme(_Window):
    """A swept sine ``offset + amplitude sin(phi(tau))`` from ``f0`` to ``f1`` Hz over ``duration`` s.

    ``linear``: instantaneous frequency ``f0 + (f1 - f0) tau / duration``;
    ``logarithmic``: ``f0 (f1 / f0)^(tau / duration)`` (needs ``f0 > 0``).
    Seed 002 §2.1.3 sweeps "from nearly 0 Hz up to 12 Hz".
    """

    type: Literal["chirp"]
    amplitude: float
    f0: float = Field(0.0, ge=0, description="start frequency, Hz")
    f1: float = Field(gt=0, description="end frequency, Hz")
    duration: float = Field(gt=0, description="sweep duration, s")
    sweep: Literal["linear", "logarithmic"] = "linear"
    offset: float = 0.0

    @model_validator(mode="after")
    def _log(self):
        if self.sweep == "logarithmic" and self.f0 <= 0:
            raise ValueError("f0: a logarithmic sweep needs f0 > 0")
        return self


class PRBSProgramme(_Window):
    """Pseudo-random binary sequence ``offset ± amplitude`` from a maximal-length LFSR.

    One bit lasts ``clock`` s; ``order`` n gives a period of ``2^n - 1`` bits.
    Deterministic (the register starts at all ones): the seed does not change it.
    """

    type: Literal["prbs"]
    amplitude: float
    clock: float = Field(gt=0, description="bit duration, s")
    order: int = Field(9, ge=3, le=16, description="shift-register length n (period 2^n - 1 bits)")
    offset: float = 0.0


class MultisineProgramme(_Window):
    """A sum of sines at ``frequencies`` Hz, scaled so its peak over the window is ``amplitude``.

    ``schroeder`` phases (``-pi k (k - 1) / K``) give a low crest factor and are
    deterministic; ``random`` phases are drawn from the run's generator.
    """

    type: Literal["multisine"]
    amplitude: float
    frequencies: list[float] = Field(min_length=1, description="component frequencies, Hz")
    phases: Literal["schroeder", "random"] = "schroeder"
    offset: float = 0.0

    @field_validator("frequencies")
    @classmethod
    def _positive(cls, v):
        if any(f <= 0 for f in v):
            raise ValueError("expected positive frequencies")
        return v


class RandomLevelsProgramme(_Window):
    """Random levels held for ``hold`` s, optionally low-pass filtered (the QUBE data's feedforward).

    Each level is drawn uniformly from ``levels`` if given, else uniformly in
    ``[-amplitude, amplitude]``; a first-order filter of time constant
    ``time_constant`` s smooths the switches (``0``: none).  The recorded
    QUBE-Servo 2 runs (``shared/data/README.md``) add such a ±0.5 V random
    feedforward while balancing.
    """

    type: Literal["random_levels"]
    hold: float = Field(gt=0, description="time each level is held, s")
    amplitude: float | None = Field(None, ge=0)
    levels: list[float] | None = Field(None, min_length=1)
    time_constant: float = Field(0.0, ge=0, description="first-order smoothing time constant, s")

    @model_validator(mode="after")
    def _one_source(self):
        if (self.amplitude is None) == (self.levels is None):
            raise ValueError("expected exactly one of amplitude and levels")
        return self


Programme = Annotated[
    Union[
        ConstantProgramme,
        PulsesProgramme,
        StepsProgramme,
        ChirpProgramme,
        PRBSProgramme,
        MultisineProgramme,
        RandomLevelsProgramme,
    ],
    Field(discriminator="type"),
]


def _as_list(value: Any) -> Any:
    return [value] if isinstance(value, dict) else value


def _programmes_field(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _as_list(p) for k, p in v.items()}
    return v


class RunRecordConfig(_Strict):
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


class TruthConfig(_Strict):
    """The true plant: a preset, parameter values, and effects with their values."""

    preset: str | None = Field(None, description="parameter preset (default: the config's preset)")
    parameters: dict[str, float] = Field(default_factory=dict, description="true values overriding the preset")
    effects: list[str | dict[str, Any]] = Field(
        default_factory=list, description="effects of pendid.effects, with values ({name, values})"
    )


class SensorConfig(_Strict):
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


class IntegrationConfig(_Strict):
    """How finely the true plant is integrated between samples."""

    method: Literal["rk4", "collocation", "cvodes"] | None = Field(
        None, description="default: cvodes (adaptive BDF, tight tolerances) for stiff models, rk4 otherwise"
    )
    substeps: int = Field(
        20, ge=1, description="RK4 steps or collocation elements per sample (at most pendid.limits.MAX_SUBSTEPS)"
    )

    @field_validator("substeps")
    @classmethod
    def _substeps_cap(cls, v):
        from pendid.limits import substeps_problem

        problem = substeps_problem(v)
        if problem:
            raise ValueError(problem)
        return v


class RecordConfig(_Strict):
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

    return format_validation_error(where, err, section="record", union_tags=_PROGRAMME_TYPES,
                                   union_name="programme type")


_PROGRAMME_TYPES = ("constant", "pulses", "steps", "chirp", "prbs", "multisine", "random_levels")


def truth_model(base: PlantModel, truth: TruthConfig) -> PlantModel:
    """The base model with the truth's effects applied."""
    from pendid.effects import apply_effects

    return apply_effects(base, truth.effects)


def truth_parameters(cfg, model: PlantModel, rec: RecordConfig) -> np.ndarray:
    """True parameter vector: preset, then the effects' values, then the identified values of the
    config's ``parameters_from`` (``--params``; those the true plant has), then ``truth.parameters``."""
    from pendid.config import result_values

    overrides: dict[str, float] = {}
    if rec.truth.effects:
        from pendid.effects import effect_values

        overrides.update(effect_values(rec.truth.effects))
    if cfg.parameters_from is not None:
        overrides.update(result_values(cfg.resolve(cfg.parameters_from), model,
                                       f"{cfg.path or '<config>'}: parameters_from", strict=False))
    overrides.update(rec.truth.parameters)
    return model.parameter_vector(rec.truth.preset or cfg.preset, overrides)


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
    from pendid.limits import check_integrator_steps, check_samples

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
    samples = sum(spec.duration / rec.dt + 1 for spec in rec.runs.values())
    check_integrator_steps(samples * rec.integration.substeps, where=f"{where}: record.integration.substeps",
                           what=f"{len(rec.runs)} run(s), {samples:.0f} samples x {rec.integration.substeps} substeps")
    return rec


def _reference_names(cfg, model: PlantModel) -> list[str]:
    spec = cfg.controller
    if spec.type == "filtered_pd":
        return list(spec.outputs)
    return list(model.state_names)


# ------------------------------------------------------------ programmes
# Maximal-length Fibonacci LFSR taps (1-indexed), Xilinx XAPP052 Table 3.
_LFSR_TAPS = {
    3: (3, 2),
    4: (4, 3),
    5: (5, 3),
    6: (6, 5),
    7: (7, 6),
    8: (8, 6, 5, 4),
    9: (9, 5),
    10: (10, 7),
    11: (11, 9),
    12: (12, 6, 4, 1),
    13: (13, 4, 3, 1),
    14: (14, 5, 3, 1),
    15: (15, 14),
    16: (16, 15, 13, 4),
}


def prbs_sequence(order: int, n_bits: int) -> np.ndarray:
    """``n_bits`` bits (0/1) of the maximal-length LFSR of length ``order`` (period ``2^order - 1``).

    The register starts at all ones; bit ``k`` is the register's output before
    its ``k``-th shift (XNOR-free Fibonacci form with the taps of Xilinx
    XAPP052 Table 3).
    """
    if order not in _LFSR_TAPS:
        raise ConfigError(f"prbs order: expected one of {min(_LFSR_TAPS)}..{max(_LFSR_TAPS)}, found {order}")
    taps = _LFSR_TAPS[order]
    state = [1] * order
    out = np.empty(n_bits, dtype=np.int8)
    for k in range(n_bits):
        out[k] = state[-1]
        fb = 0
        for tap in taps:
            fb ^= state[tap - 1]
        state = [fb] + state[:-1]
    return out


def _phase_chirp(p: ChirpProgramme, tau: np.ndarray) -> np.ndarray:
    T = p.duration
    if p.sweep == "linear":
        return 2 * math.pi * (p.f0 * tau + 0.5 * (p.f1 - p.f0) * tau**2 / T)
    k = math.log(p.f1 / p.f0)
    return 2 * math.pi * p.f0 * T / k * (np.exp(tau * k / T) - 1.0)


def programme_values(programme, t: np.ndarray, rng: np.random.Generator | None = None, dt: float | None = None) -> np.ndarray:
    """Value of one input programme at the sampling instants ``t`` (s).

    Parameters
    ----------
    programme : one of the programme models of :data:`Programme`
    t : ndarray, shape (N,)
        Sampling instants in s, increasing.
    rng : numpy.random.Generator, optional
        Needed by ``random_levels`` and by ``multisine`` with random phases.
    dt : float, optional
        Nominal sampling period in s (for the ``random_levels`` filter;
        default: the median step of ``t``).
    """
    t = np.asarray(t, dtype=float)
    if isinstance(programme, ConstantProgramme):
        return np.where(programme.active(t), programme.value, 0.0)
    if isinstance(programme, PulsesProgramme):
        n = len(programme.times)
        amps = programme.amplitudes if isinstance(programme.amplitudes, list) else [programme.amplitudes] * n
        widths = programme.width if isinstance(programme.width, list) else [programme.width] * n
        u = np.zeros_like(t)
        for t0, a, w in zip(programme.times, amps, widths):
            u += np.where((t >= t0 - 1e-12) & (t < t0 + w - 1e-12), a, 0.0)
        return u
    if isinstance(programme, StepsProgramme):
        times = np.asarray(programme.times)
        idx = np.searchsorted(times, t + 1e-12, side="right") - 1
        levels = np.concatenate([[programme.initial], programme.levels])
        return levels[idx + 1]
    if isinstance(programme, ChirpProgramme):
        tau = t - programme.start
        active = programme.active(t)
        phase = _phase_chirp(programme, np.clip(tau, 0.0, programme.duration))
        return np.where(active, programme.offset + programme.amplitude * np.sin(phase), 0.0)
    if isinstance(programme, PRBSProgramme):
        active = programme.active(t)
        k = np.floor((t - programme.start) / programme.clock + 1e-9).astype(int)
        k = np.clip(k, 0, None)
        bits = prbs_sequence(programme.order, int(k.max()) + 1 if k.size else 1)
        level = programme.offset + programme.amplitude * (2.0 * bits[k] - 1.0)
        return np.where(active, level, 0.0)
    if isinstance(programme, MultisineProgramme):
        active = programme.active(t)
        freqs = np.asarray(programme.frequencies)
        K = freqs.size
        if programme.phases == "schroeder":
            kk = np.arange(1, K + 1)
            phases = -math.pi * kk * (kk - 1) / K
        else:
            if rng is None:
                raise ConfigError("multisine: random phases need a random generator")
            phases = rng.uniform(0.0, 2 * math.pi, size=K)
        tau = t - programme.start
        raw = np.sin(2 * math.pi * np.outer(tau, freqs) + phases).sum(axis=1)
        peak = np.max(np.abs(raw[active])) if np.any(active) else 1.0
        scale = programme.amplitude / peak if peak > 0 else 0.0
        return np.where(active, programme.offset + scale * raw, 0.0)
    if isinstance(programme, RandomLevelsProgramme):
        if rng is None:
            raise ConfigError("random_levels: needs a random generator")
        active = programme.active(t)
        k = np.floor(np.clip(t - programme.start, 0.0, None) / programme.hold + 1e-9).astype(int)
        n_levels = int(k.max()) + 1 if k.size else 1
        if programme.levels is not None:
            draws = np.asarray(programme.levels)[rng.integers(0, len(programme.levels), size=n_levels)]
        else:
            draws = rng.uniform(-programme.amplitude, programme.amplitude, size=n_levels)
        raw = np.where(active, draws[k], 0.0)
        if programme.time_constant > 0:
            step = dt if dt is not None else float(np.median(np.diff(t))) if t.size > 1 else 1.0
            a = math.exp(-step / programme.time_constant)
            out = np.empty_like(raw)
            acc = 0.0
            for i, v in enumerate(raw):
                acc = a * acc + (1.0 - a) * v
                out[i] = acc
            return out
        return raw
    raise ConfigError(f"unknown programme {programme!r}")  # pragma: no cover - schema forbids it


def _signal(programmes: list, t: np.ndarray, rng: np.random.Generator, dt: float) -> np.ndarray:
    out = np.zeros_like(t)
    for programme in programmes:
        out = out + programme_values(programme, t, rng, dt)
    return out


# ----------------------------------------------------------- integration
def _step_function(model: PlantModel, method: str, substeps: int) -> ca.Function:
    """``G(x, u, p, h) -> x(h)``: the true plant over a span ``h`` s with constant input.

    The one discretisation (:func:`pendid.discretization.step_function`),
    as a reference solution (CVODES with tight tolerances by default for a
    stiff model).
    """
    return step_function(model, Discretization(method, substeps), reference=True)


def _sampling_instants(n: int, dt: float, jitter: float, rng: np.random.Generator) -> np.ndarray:
    k = np.arange(n)
    t = np.round(k * dt, 12)
    if jitter > 0:
        e = np.clip(rng.normal(0.0, jitter, size=n), -dt / 4, dt / 4)
        e[0] = 0.0
        t = np.round(t + e, 6)
    return t


@dataclass(frozen=True)
class RecordedRun:
    """One recorded run, in the model's signal order and units.

    Attributes
    ----------
    name : str
    file : str
        CSV file name inside the output directory.
    t : ndarray, shape (N,)
        Sampling instants, s.
    u : ndarray, shape (N, nu)
        Input applied from each instant to the next (zero-order hold).
    y : ndarray, shape (N, ny)
        Measured outputs (noise, quantisation).
    y_true : ndarray, shape (N, ny)
        Outputs of the true plant at the instants.
    x : ndarray, shape (N, nx)
        True states.
    reference : ndarray, shape (N, nr) or None
    feedforward : ndarray, shape (N, nu) or None
    columns : list of str
        CSV header.
    table : ndarray, shape (N, len(columns))
        CSV values (in the columns' units, mapping inverted).
    """

    name: str
    file: str
    role: str
    closed_loop: bool
    description: str | None
    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    y_true: np.ndarray
    x: np.ndarray
    reference: np.ndarray | None
    feedforward: np.ndarray | None
    reference_names: tuple[str, ...]
    columns: tuple[str, ...]
    table: np.ndarray


@dataclass(frozen=True)
class Recording:
    """All runs of a record config, the true model and parameters."""

    model: PlantModel
    p: np.ndarray
    config: RecordConfig
    method: str
    runs: tuple[RecordedRun, ...]
    truth: dict


def _to_column(values: np.ndarray, spec) -> np.ndarray:
    """Invert a config column mapping ``value = sign * scale * column + offset``."""
    if spec.scale == 1.0 and spec.offset == 0.0 and spec.sign == 1:
        return values
    return (values - spec.offset) / (spec.sign * spec.scale)


#: the exact delayed held input over one interval: the one delay definition's finer form
_delayed_pieces = delayed_pieces


def _quantise(y: np.ndarray, stds: np.ndarray, steps: list, noise: np.ndarray) -> np.ndarray:
    """Measured outputs: ``y + std * noise``, rounded to whole quantisation steps."""
    ym = y + stds * noise
    for i, step in enumerate(steps):
        if step is not None:
            ym[..., i] = step * np.floor(ym[..., i] / step + 0.5)
    return ym


def _diverged(X: np.ndarray, t: np.ndarray) -> None:
    bad = ~np.all(np.isfinite(X), axis=1)
    if np.any(bad):
        from pendid.errors import IdentificationError

        k = int(np.flatnonzero(bad)[0])
        raise IdentificationError(
            f"record: the true plant diverged at t = {t[k]:.6g} s; shorten the run or reduce the input"
        )


def _simulate_run(
    model: PlantModel,
    p: np.ndarray,
    G: ca.Function,
    t: np.ndarray,
    x0: np.ndarray,
    u_open: np.ndarray | None,
    sensors: dict[str, SensorConfig],
    noise_rng: np.random.Generator,
    controller=None,
    ctrl_fun: ca.Function | None = None,
    reference: np.ndarray | None = None,
    feedforward: np.ndarray | None = None,
):
    """Integrate one run; returns true states, true outputs, measured outputs and inputs.

    Open loop, the whole run is one ``mapaccum`` over the integration pieces
    (one per sample interval, more where a delayed input switches inside
    one); closed loop, the controller needs each measurement before the next
    input, so the run is stepped sample by sample.
    """
    n = t.size
    delay = 0.0
    if model.input_delay is not None:
        delay = float(p[model.parameter_index(model.input_delay)])
    names = model.output_names
    # measurement noise drawn up front, so the stream does not depend on the loop
    noise = noise_rng.standard_normal(size=(n, model.ny))
    stds = np.array([sensors[k].noise_std if k in sensors else 0.0 for k in names])
    steps = [sensors[k].step if k in sensors else None for k in names]
    x0 = np.asarray(x0, dtype=float)
    pd_ = ca.DM(p)

    if controller is None:
        U = np.asarray(u_open, dtype=float).reshape(n, model.nu)
        spans: list[float] = []
        inputs: list[np.ndarray] = []
        ends = np.empty(n - 1, dtype=int)
        for k in range(n - 1):
            pieces = [(t[k + 1] - t[k], U[k])] if delay == 0.0 else _delayed_pieces(t, U, k, delay)
            for span, u in pieces:
                spans.append(span)
                inputs.append(u)
            ends[k] = len(spans) - 1
        m = len(spans)
        acc = G.mapaccum("record_acc", m)
        Xp = np.array(acc(x0, np.array(inputs).T, np.repeat(np.asarray(p)[:, None], m, axis=1), np.array(spans)[None, :]))
        X = np.vstack([x0[None, :], Xp.T[ends]])
        _diverged(X, t)
        Y = np.array(model.h.map(n)(X.T, np.repeat(np.asarray(p)[:, None], n, axis=1))).T
        return X, Y, _quantise(Y.copy(), stds, steps, noise), U

    X = np.zeros((n, model.nx))
    U = np.zeros((n, model.nu))
    Y = np.zeros((n, model.ny))
    Ym = np.zeros((n, model.ny))
    h = model.h
    c = np.zeros(controller.n_states)
    x = x0
    for k in range(n):
        X[k] = x
        Y[k] = np.array(h(x, pd_)).reshape(-1)
        Ym[k] = _quantise(Y[k].copy(), stds, steps, noise[k])
        c_next, u = ctrl_fun(c, Ym[k], x, reference[k], feedforward[k])
        c = np.array(c_next).reshape(-1)
        U[k] = np.array(u).reshape(-1)
        if k == n - 1:
            break
        pieces = [(t[k + 1] - t[k], U[k])] if delay == 0.0 else _delayed_pieces(t, U, k, delay)
        for span, u_piece in pieces:
            x = np.array(G(x, u_piece, pd_, span)).reshape(-1)
        if not np.all(np.isfinite(x)):
            _diverged(np.vstack([X[: k + 1], x[None, :]]), t)
    return X, Y, Ym, U


def _rng(seed: int, run_name: str, purpose: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, zlib.crc32(run_name.encode()), purpose]))


def record(cfg, rec: RecordConfig | None = None) -> Recording:
    """Record every run of a loaded config (see the module docstring).

    Parameters
    ----------
    cfg : pendid.config.ExperimentConfig
        A config with a ``record:`` section.
    rec : RecordConfig, optional
        The parsed section (default: parsed from ``cfg``).

    Returns
    -------
    Recording
    """
    from pendid.config import config_base_model

    if rec is None:
        rec = parse_record_config(cfg)
    base = config_base_model(cfg)
    model = truth_model(base, rec.truth)
    p = truth_parameters(cfg, model, rec)
    method = Discretization(rec.integration.method, rec.integration.substeps).resolved(model, reference=True).method
    G = _step_function(model, method, rec.integration.substeps)

    controller = ctrl_fun = None
    run_names = [r.display_name for r in cfg.runs]
    if any(spec.closed_loop for spec in rec.runs.values()):
        controller, ctrl_fun = _controller(cfg, model, rec.dt)

    runs = []
    for name, spec in rec.runs.items():
        run_cfg = cfg.runs[run_names.index(name)]
        n = int(math.floor(spec.duration / rec.dt + 1e-9)) + 1
        t = _sampling_instants(n, rec.dt, rec.time_jitter, _rng(rec.seed, name, 1))
        prog_rng = _rng(rec.seed, name, 0)
        x0 = np.zeros(model.nx)
        for state, value in spec.initial_state.items():
            x0[model.state_index(state)] = value
        reference = feedforward = None
        ref_names: tuple[str, ...] = ()
        if spec.closed_loop:
            ref_names = tuple(controller.reference_names(model))
            reference = np.column_stack(
                [_signal(spec.reference.get(r, []), t, prog_rng, rec.dt) for r in ref_names]
            ) if ref_names else np.zeros((n, 0))
            feedforward = np.column_stack(
                [_signal(spec.feedforward.get(i, []), t, prog_rng, rec.dt) for i in model.input_names]
            )
            u_open = None
        else:
            u_open = np.column_stack([_signal(spec.inputs.get(i, []), t, prog_rng, rec.dt) for i in model.input_names])
        X, Y, Ym, U = _simulate_run(
            model, p, G, t, x0, u_open, rec.sensors, _rng(rec.seed, name, 2),
            controller=controller, ctrl_fun=ctrl_fun, reference=reference, feedforward=feedforward,
        )
        columns = ["t"]
        table = [t]
        for i, inp in enumerate(model.input_names):
            col = run_cfg.inputs[inp]
            columns.append(col.column)
            table.append(_to_column(U[:, i], col))
        for i, out in enumerate(model.output_names):
            if out in run_cfg.outputs:
                col = run_cfg.outputs[out]
                columns.append(col.column)
                table.append(_to_column(Ym[:, i], col))
        if spec.closed_loop:
            for j, r in enumerate(ref_names):
                if r in run_cfg.reference:
                    col = run_cfg.reference[r]
                    columns.append(col.column)
                    table.append(_to_column(reference[:, j], col))
            for i, inp in enumerate(model.input_names):
                if inp in run_cfg.feedforward:
                    col = run_cfg.feedforward[inp]
                    columns.append(col.column)
                    table.append(_to_column(feedforward[:, i], col))
        if len(set(columns)) != len(columns):
            dup = sorted({c for c in columns if columns.count(c) > 1})
            raise ConfigError(f"{cfg.path}: runs[{run_names.index(name)}]: column name(s) {', '.join(dup)} used twice")
        runs.append(
            RecordedRun(
                name=name,
                file=Path(run_cfg.file).name,
                role=run_cfg.role,
                closed_loop=spec.closed_loop,
                description=spec.description,
                t=t,
                u=U,
                y=Ym,
                y_true=Y,
                x=X,
                reference=reference,
                feedforward=feedforward,
                reference_names=ref_names,
                columns=tuple(columns),
                table=np.column_stack(table),
            )
        )
    truth = _truth_document(cfg, rec, model, p, method, runs, controller)
    return Recording(model=model, p=p, config=rec, method=method, runs=tuple(runs), truth=truth)


def _controller(cfg, model: PlantModel, dt: float):
    """The config's controller, designed on the nominal model, and its step function on the true one."""
    from pendid.commands.simulate import config_parameters
    from pendid.config import config_model
    from pendid.controllers import build_controller

    nominal_model = config_model(cfg)
    p_nominal = config_parameters(cfg, nominal_model)
    controller = build_controller(cfg.controller, nominal_model, p_nominal)
    return controller, controller.step_function(model, dt)


# ---------------------------------------------------------------- output
def _plain(value: Any) -> Any:
    """numpy and tuples to plain YAML types (floats stay exact: YAML writes repr)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    return value


def _truth_document(cfg, rec: RecordConfig, model: PlantModel, p: np.ndarray, method: str, runs, controller) -> dict:
    sensors = {}
    for name in model.output_names:
        s = rec.sensors.get(name)
        sensors[name] = {
            "counts_per_rev": None if s is None else s.counts_per_rev,
            "quantisation_step": None if s is None else s.step,
            "noise_std": 0.0 if s is None else s.noise_std,
            "unit": model.outputs[model.output_index(name)].unit,
        }
    effects = []
    for spec in rec.truth.effects:
        effects.append({"name": spec, "values": {}} if isinstance(spec, str) else dict(spec))
    doc = {
        "pendid_version": __version__,
        "config": _config_name(cfg),
        "config_sha256": cfg.sha256,
        "model": model.name,
        "preset": rec.truth.preset or cfg.preset or model.default_preset,
        "effects": effects,
        "parameter_overrides": dict(rec.truth.parameters),
        "parameters": {name: float(v) for name, v in zip(model.parameter_names, p)},
        "parameter_units": {q.name: q.unit for q in model.parameters},
        "states": model.state_names,
        "seed": rec.seed,
        "dt": rec.dt,
        "time_jitter": rec.time_jitter,
        "integration": {"method": method, "substeps": rec.integration.substeps},
        "sensors": sensors,
        "controller": controller.describe() if controller is not None else None,
        "runs": {
            r.name: {
                "file": r.file,
                "role": r.role,
                "samples": int(r.t.size),
                "duration": float(r.t[-1]),
                "closed_loop": r.closed_loop,
                "initial_state": {s: float(v) for s, v in zip(model.state_names, r.x[0])},
                "columns": list(r.columns),
            }
            for r in runs
        },
    }
    from pendid.config import config_model_source

    source = config_model_source(cfg)
    if source["kind"] != "built-in":  # (the built-in rigs' datasets stay byte for byte as they were)
        doc["model_source"] = source
    return _plain(doc)


def format_csv(columns, table: np.ndarray) -> str:
    """CSV text: a ``t, a, b`` header line and one line per sample, numbers by :func:`repr`."""
    lines = [", ".join(columns)]
    for row in np.asarray(table, dtype=float).tolist():
        lines.append(", ".join(repr(v + 0.0) for v in row))
    return "\n".join(lines) + "\n"


def _describe_programmes(programmes: list) -> str:
    parts = []
    for prog in programmes:
        d = prog.model_dump(exclude_none=True)
        kind = d.pop("type")
        parts.append(kind + " (" + ", ".join(f"{k} {v}" for k, v in d.items()) + ")")
    return " + ".join(parts)


def _config_name(cfg) -> str:
    """``configs/x.yaml``: the config's folder and name (no absolute path, so files stay reproducible)."""
    if cfg.path is None:
        return "CONFIG"
    return f"{cfg.path.parent.name}/{cfg.path.name}" if cfg.path.parent.name else cfg.path.name


def _readme(cfg, rec: RecordConfig, recording: Recording) -> str:
    model = recording.model
    title = cfg.name or f"{model.name} virtual-lab recording"
    lines = [f"# {title}", ""]
    if cfg.description:
        lines += [cfg.description.strip(), ""]
    lines += [
        f"Recorded by `pendid record {_config_name(cfg)} --out DIR` "
        f"(pendid {__version__}, seed {rec.seed}); running it again gives these files byte for byte.",
        "",
        f"- rig model: `{model.name}` ({model.description})",
        f"- sampling: {1.0 / rec.dt:g} Hz (dt = {rec.dt:g} s)"
        + (f", time-stamp jitter {rec.time_jitter:g} s (std)" if rec.time_jitter else ", no time-stamp jitter"),
        f"- true plant integrated with {recording.method}, {rec.integration.substeps} sub-steps per sample",
    ]
    for name in model.output_names:
        s = rec.sensors.get(name)
        unit = model.outputs[model.output_index(name)].unit
        if s is None:
            lines.append(f"- `{name}` [{unit}]: exact (no quantisation, no noise)")
            continue
        q = (
            f"encoder {s.counts_per_rev} counts/rev (steps of 2 pi/{s.counts_per_rev} rad)"
            if s.counts_per_rev
            else (f"steps of {s.resolution:g} {unit}" if s.resolution else "not quantised")
        )
        noise = f"additive noise std {s.noise_std:g} {unit}" if s.noise_std else "no noise"
        lines.append(f"- `{name}` [{unit}]: {q}, {noise}")
    lines += ["", "| file | role | samples | duration (s) | experiment |", "|---|---|---|---|---|"]
    for r in recording.runs:
        spec = rec.runs[r.name]
        what = spec.description or ""
        if not what:
            if spec.closed_loop:
                what = "closed loop with the config's controller"
            elif spec.inputs:
                what = "; ".join(f"{k}: {_describe_programmes(v)}" for k, v in spec.inputs.items())
            else:
                what = "zero input"
            if spec.initial_state:
                what += "; from " + ", ".join(f"{k} = {v:g}" for k, v in spec.initial_state.items())
        lines.append(f"| `{r.file}` | {r.role} | {r.t.size} | {r.t[-1]:g} | {what} |")
    headers = {r.columns for r in recording.runs}
    if len(headers) == 1:
        columns = "Columns of every file: " + ", ".join(f"`{c}`" for c in recording.runs[0].columns)
    else:
        columns = "Columns: " + "; ".join(f"`{r.file}`: " + ", ".join(r.columns) for r in recording.runs)
    units = {"t": "s"}
    for sig in (*model.inputs, *model.outputs):
        units[sig.name] = sig.unit
    lines += [
        "",
        columns + " (time in s, signals in the model's units: "
        + ", ".join(f"{k} {v}" for k, v in units.items() if k != "t") + ", unless a column mapping scales them).",
        "",
        "`truth.yaml` holds the true plant: preset, every parameter value (effect parameters included), "
        "the effects, the sensor quantisation and noise, the seed, the integrator and the pendid version. "
        "Identification never reads it; tests and benchmarks do.",
        "",
    ]
    if rec.notes:
        lines += [rec.notes.strip(), ""]
    return "\n".join(lines)


def write_recording(cfg, recording: Recording, directory: Path) -> list[Path]:
    """Write the runs' CSV files, ``truth.yaml`` and ``README.md`` into ``directory``."""
    from pendid.io import write_text

    directory = Path(directory)
    written = []
    for r in recording.runs:
        path = directory / r.file
        write_text(path, format_csv(r.columns, r.table))
        written.append(path)
    truth_text = "# pendid record: the true plant of these runs (identification never reads this file)\n"
    truth_text += yaml.safe_dump(recording.truth, sort_keys=False, default_flow_style=False, width=100)
    write_text(directory / "truth.yaml", truth_text)
    write_text(directory / "README.md", _readme(cfg, recording.config, recording))
    return written + [directory / "truth.yaml", directory / "README.md"]
