"""The ``diagnose:`` section of an experiment config: typed, frozen, unknown keys refused.

Every key has a default, so a config without a ``diagnose:`` section
diagnoses with the defaults::

    diagnose:
      base_result: null            # an earlier `pendid identify` result.json (default: identify first)
      candidates: null             # effect names to consider (default: every applicable effect)
      exclude: []                  # effect names never considered
      correction: prewhiten        # score-test correction for correlated residuals: prewhiten | hac
      alpha: 0.01                  # score-test level below which a candidate is worth refitting
      refit: 4                     # candidates refitted per round (best p-values first)
      max_refits: 12               # refits per step at most (further rounds when a round keeps none)
      refit_iterations: 30         # iteration limit of a candidate's refit (identify.max_iterations if lower)
      evidence_ratio: 0.5          # after a kept refit, refit the rest of the round only with comparable evidence
      max_effects: 3               # effects added at most
      criterion: bic               # information criterion that must agree: bic | aic
      min_criterion_drop: 10.0     # ... and fall by at least this ("very strong" evidence for BIC)
      min_validation_gain: 0.005   # validation weighted SSE must fall by this fraction
      validation_margin: 0.01      # the validation runs choose among the kept when they separate them by this (relative)
      tie_margin: 10.0             # kept candidates whose criterion is within this of the chosen one's are a near tie
      friction_width: auto         # a friction's tanh width: auto (freed once kept, if the data determine it) | fixed | free
      stop_when_white: true        # after an effect is added, stop when the training residuals are white
      starts: {}                   # effect name -> {parameter: start value} for its refit
      max_lag: null                # residual tests: lags in samples (default min(50, N/4))
      jit: auto                    # JIT-compile identification functions: auto | true | false
      discover: auto               # beyond the library (pendid.discover): auto | true | false
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, ValidationError, field_validator

from pendid.config import StrictModel
from pendid.errors import ConfigError

__all__ = ["DiagnoseConfig", "parse_diagnose_config"]


class DiagnoseConfig(StrictModel):
    """Options of ``pendid diagnose`` (the config's ``diagnose:`` section)."""

    base_result: str | None = Field(
        None, description="path (relative to the config) of an earlier result.json to start from instead of identifying; "
        "alias of the top-level parameters_from (--params), which wins when both are given"
    )
    candidates: list[str] | None = Field(None, description="effects to consider (default: every applicable effect)")
    exclude: list[str] = Field(default_factory=list, description="effects never considered")
    correction: Literal["prewhiten", "hac"] = Field(
        "prewhiten", description="score-test correction for correlated residuals"
    )
    alpha: float = Field(0.01, gt=0, lt=1, description="score-test p-value below which a candidate is refitted")
    refit: int = Field(4, ge=1, description="candidates refitted per round")
    max_refits: int = Field(12, ge=1, description="refits per step at most")
    refit_iterations: int = Field(
        30, ge=1,
        description="iteration limit of a candidate's refit (identify.max_iterations when that is lower; a reversed "
        "sign refitted from the config's start values keeps identify's): a refit starts at the rung's fit with the "
        "score test's step; in the test suite's diagnoses every kept candidate converged within 24 iterations, and "
        "the refits that ran to 31-100 were all rejected (stretched, a sign that is a gain)",
    )
    evidence_ratio: float = Field(
        0.5, ge=0, le=1,
        description="after a kept refit, refit the rest of the round only if log10 p >= this times the kept one's",
    )
    max_effects: int = Field(3, ge=1, description="effects added at most")
    criterion: Literal["bic", "aic"] = Field("bic", description="information criterion that must agree")
    min_criterion_drop: float = Field(
        10.0, ge=0,
        description="the criterion must fall by at least this: 10 is 'very strong' evidence for BIC (Kass and "
        "Raftery 1995); on the benchmark every right effect gains more than 100, the one wrong one 5",
    )
    min_validation_gain: float = Field(
        0.005, ge=0, lt=1, description="relative decrease of the validation weighted SSE a kept effect must give"
    )
    validation_margin: float = Field(
        0.01, ge=0, lt=1,
        description="the validation runs choose among the kept candidates when the criterion's choice validates "
        "worse than the best by more than this (relative SSE); within it the training criterion chooses",
    )
    tie_margin: float = Field(
        10.0, ge=0,
        description="a kept candidate whose criterion is within this of the chosen one's explains the runs nearly "
        "as well: the verdict names both and the experiment that would separate them",
    )
    friction_width: Literal["auto", "fixed", "free"] = Field(
        "auto",
        description="the width v_eps of a friction's tanh(v / v_eps): auto refits a chosen friction with it free and "
        "keeps that when the data determine it (pendid.diagnose.choice), fixed never frees it, free frees it in "
        "every friction refit",
    )
    stop_when_white: bool = Field(True, description="after an effect is added, stop when the training residuals are white")
    starts: dict[str, dict[str, float]] = Field(
        default_factory=dict, description="effect name -> parameter -> start value of its refit"
    )
    max_lag: int | None = Field(None, ge=1, description="residual tests: largest lag in samples")
    jit: Literal["auto"] | bool = Field("auto", description="JIT-compile the identification functions")
    discover: Literal["auto"] | bool = Field(
        "auto", description="beyond the library: estimate the force each joint lacks (EKF with a random-walk "
        "force, RTS smoother) and look for a sparse physical term in it (pendid.discover); auto: only when the "
        "last rung's training residuals alarm (not white; by prediction error also a process noise two decades "
        "above its floor) and no library effect was kept (a clean run pays nothing); true: whenever the last step "
        "kept no library effect; false: never"
    )

    @field_validator("refit")
    @classmethod
    def _refit(cls, v):
        return int(v)


def parse_diagnose_config(cfg) -> DiagnoseConfig:
    """Validate a loaded config's ``diagnose:`` section (absent: all defaults) against the schema and model.

    Raises
    ------
    ConfigError
        One line naming the config file and the key: unknown keys, wrong
        types, effect names the model does not have.
    """
    from pendid.config import config_model, format_validation_error
    from pendid.effects import effect_info

    where = str(cfg.path) if cfg.path is not None else "<config>"
    try:
        dc = DiagnoseConfig.model_validate(cfg.diagnose or {})
    except ValidationError as err:
        raise ConfigError(format_validation_error(where, err, section="diagnose")) from None
    model = config_model(cfg)
    for key in ("candidates", "exclude"):
        for i, name in enumerate(getattr(dc, key) or []):
            try:
                effect_info(name, model)
            except ConfigError as exc:
                raise ConfigError(f"{where}: diagnose.{key}[{i}]: {str(exc).removeprefix('extensions: ')}") from None
            if name in model.effects:
                raise ConfigError(f"{where}: diagnose.{key}[{i}]: {name} is already in the model (extensions)")
    for name, values in dc.starts.items():
        try:
            info = effect_info(name, model)
        except ConfigError as exc:
            raise ConfigError(f"{where}: diagnose.starts.{name}: {str(exc).removeprefix('extensions: ')}") from None
        for pname, value in values.items():
            q = next((q for q in info.parameters if q.name == pname), None)
            if q is None:
                raise ConfigError(
                    f"{where}: diagnose.starts.{name}.{pname}: effect {name} has no parameter {pname!r} "
                    f"(have: {', '.join(info.parameter_names)})"
                )
            if not q.lower <= value <= q.upper:
                raise ConfigError(
                    f"{where}: diagnose.starts.{name}.{pname}: expected within [{q.lower:g}, {q.upper:g}] {q.unit}, "
                    f"found {value:g}"
                )
    if dc.base_result is not None and not cfg.resolve(dc.base_result).is_file():
        raise ConfigError(f"{where}: diagnose.base_result: file not found: {cfg.resolve(dc.base_result)}")
    if not any(r.role == "validation" for r in cfg.runs):
        raise ConfigError(
            f"{where}: runs: diagnose needs at least one run with role: validation (a kept effect must improve it)"
        )
    if not any(r.role == "train" for r in cfg.runs):
        raise ConfigError(f"{where}: runs: expected at least one run with role: train")
    return dc
