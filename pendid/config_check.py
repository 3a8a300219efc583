"""Checking a config and its data without running anything (``pendid check``), and the configs' JSON schemas.

:func:`check_config` loads a config as every command does
(:func:`pendid.config.load_config`: keys, types, names against the model),
validates each command section it holds (``identify``, ``checks``,
``record``, ``diagnose``, ``estimate``, ``swingup``) with that command's own
parser, and reads every run's CSV file as the commands would
(:func:`pendid.data.load_run`: columns, numbers, NaN, increasing time,
window, resampling caps).  A config that does not load is one problem; past
that every section and every run is checked, so one call lists each problem
once.  A run file that does not exist yet is not a problem when the config
has a ``record:`` or ``swingup:`` section (that command writes it).

:func:`config_schemas` gives the JSON schema (pydantic ``model_json_schema``)
of a whole config file, every command section typed, and of each section.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from pendid.errors import PendidError

__all__ = ["ConfigCheck", "check_config", "config_schemas", "SECTIONS"]


def _sections() -> dict[str, tuple[Callable[[], type], Callable[[Any], Any]]]:
    """Section name -> (its pydantic model, its parser taking a loaded config); imported on use."""
    from pendid.checks import ChecksConfig, parse_checks_config
    from pendid.config import IdentifyConfig
    from pendid.diagnose.config import DiagnoseConfig, parse_diagnose_config
    from pendid.estimate.config import EstimateConfig, parse_estimate_config
    from pendid.lab.schema import RecordConfig, parse_record_config
    from pendid.nmpc.config import SwingupConfig, parse_swingup_config

    def checks(cfg):
        from pendid.config import config_model

        return parse_checks_config(cfg, config_model(cfg))

    return {
        "identify": (IdentifyConfig, None),
        "checks": (ChecksConfig, checks),
        "record": (RecordConfig, parse_record_config),
        "diagnose": (DiagnoseConfig, parse_diagnose_config),
        "estimate": (EstimateConfig, parse_estimate_config),
        "swingup": (SwingupConfig, parse_swingup_config),
    }


#: the command sections of a config, each with its own schema (``pendid schema SECTION``)
SECTIONS = ("identify", "checks", "record", "diagnose", "estimate", "swingup")


@dataclass
class ConfigCheck:
    """What :func:`check_config` found: one line per problem, and what the config holds."""

    path: Path
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    summary: str = ""

    @property
    def ok(self) -> bool:
        return not self.problems


def check_config(path: str | Path) -> ConfigCheck:
    """Every problem of a config and its run files, each as one line (see the module docstring)."""
    from pendid.config import config_model, load_config
    from pendid.data import load_run, load_runs

    report = ConfigCheck(Path(path))
    try:
        cfg = load_config(path)
        model = config_model(cfg)
    except PendidError as exc:
        report.problems.append(str(exc))
        return report
    present = [name for name in SECTIONS if name in cfg.model_fields_set]
    for name in present:
        parse = _sections()[name][1]
        if parse is None:
            continue
        try:
            parse(cfg)
        except PendidError as exc:
            report.problems.append(str(exc))
    samples, loaded = 0, 0
    for i, rc in enumerate(cfg.runs):
        writer = "record" if cfg.record is not None else "swingup" if cfg.swingup is not None else None
        if writer is not None and not cfg.resolve(rc.file).exists():
            report.notes.append(f"runs[{i}].file: {rc.file} not recorded yet (pendid {writer} writes it)")
            continue
        try:
            run = load_run(rc, model, cfg.path, i)
        except PendidError as exc:
            report.problems.append(str(exc))
            continue
        samples += run.n_samples
        loaded += 1
    if not report.problems and loaded == len(cfg.runs):
        try:  # what only the runs together can break: duplicate names, split pieces, the integrator-step cap
            load_runs(cfg, config_model(cfg))
        except PendidError as exc:
            report.problems.append(str(exc))
    roles = [rc.role for rc in cfg.runs]
    free = [n for n, pc in cfg.parameters.items() if pc.free]
    report.summary = (
        f"model {model.name} (preset {cfg.preset or model.default_preset}"
        + (f", effects {', '.join(model.effects)}" if model.effects else "") + "), "
        f"{len(cfg.runs)} run(s) ({roles.count('train')} train, {roles.count('validation')} validation; "
        f"{loaded} read, {samples} samples), {len(free)} free parameter(s), sections: {', '.join(present) or 'none'}"
    )
    return report


def config_schemas() -> dict[str, dict]:
    """JSON schema of a whole config (key ``config``: every section typed) and of each command section."""
    from pydantic import create_model

    from pendid.config import ExperimentConfig

    sections = _sections()
    typed = {name: (model | None, None) for name, (model, _) in sections.items() if name != "identify"}
    whole = create_model("PendidConfig", __base__=ExperimentConfig, **typed)
    out = {"config": _schema(whole)}
    for name, (model, _) in sections.items():
        out[name] = _schema(model)
    return out


def _schema(model) -> dict:
    schema = model.model_json_schema(mode="validation")
    for key in ("path", "sha256"):  # filled by load_config, refused in a file
        schema.get("properties", {}).pop(key, None)
    return schema
