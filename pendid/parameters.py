"""Config -> parameter vector: the one place a config's parameter values are resolved.

Every command turns a config into a model's full parameter vector the same
way, in this order (later wins):

1. the preset (``preset:``, else the model's default preset);
2. the values of the effects added to the model (``extensions:`` entries
   ``{name, values}``, or a true plant's ``effects:``);
3. explicit values (``parameters.<name>.value``, or a true plant's
   ``parameters: {name: value}``);
4. ties: a parameter ``tie``-d to another takes that one's value;
5. a result file (``parameters_from``: the ``result.json`` of ``pendid
   identify``), whose values replace those of the same names;
6. for a command that simulates recorded runs (``simulate``), a parameter
   the result fitted per run (``per_run: true``) takes, in a run whose data
   file has the SHA-256 of one the result was fitted or validated on, that
   run's own value; any other run keeps step 5's value, the mean over the
   training runs (:func:`run_parameter_values`).  Commands without recorded
   runs (``linearize``, ``swingup``, ``record``) use the mean.

:func:`parameter_values` is the rule; :func:`config_parameter_values` applies
it to an experiment config's top-level sections; :func:`result_values` reads
a result file.  :class:`pendid.identify.parameters.ParameterSet` starts from
the same values.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from pendid.errors import ConfigError, have
from pendid.models.base import PlantModel

__all__ = [
    "parameter_values",
    "config_parameter_values",
    "config_overrides",
    "result_values",
    "config_result",
    "run_parameter_values",
]


def _spec_value(spec: Any) -> float | None:
    """``value`` of a ``parameters.<name>`` entry (a ParameterConfig, a mapping or a number)."""
    if spec is None or isinstance(spec, bool):
        return None
    if isinstance(spec, (int, float)):
        return float(spec)
    if isinstance(spec, Mapping):
        return spec.get("value")
    return getattr(spec, "value", None)


def _spec_tie(spec: Any) -> str | None:
    if isinstance(spec, Mapping):
        return spec.get("tie")
    return getattr(spec, "tie", None)


def config_overrides(effects: Sequence = (), parameters: Mapping[str, Any] | None = None) -> dict[str, float]:
    """Values over the preset: the effects' values, then the explicit ones (steps 2-3 of the module docstring).

    ``parameters`` maps a name to a number or to a ``parameters.<name>``
    entry (its ``value``; entries without one are skipped).
    """
    overrides: dict[str, float] = {}
    if effects:
        from pendid.effects import effect_values

        overrides.update(effect_values(list(effects)))
    for name, spec in (parameters or {}).items():
        value = _spec_value(spec)
        if value is not None:
            overrides[name] = float(value)
    return overrides


def parameter_values(
    model: PlantModel,
    *,
    preset: str | None = None,
    effects: Sequence = (),
    parameters: Mapping[str, Any] | None = None,
    result: Mapping[str, float] | None = None,
) -> np.ndarray:
    """The full parameter vector, physical units, model order (module docstring, steps 1-5).

    Parameters
    ----------
    model : PlantModel
        The model with its effects applied (so effect parameters exist).
    preset : str, optional
        Preset name (default: the model's default preset).
    effects : sequence
        Effect specs whose ``values`` override the preset (``extensions:``).
    parameters : mapping, optional
        Name -> number or ``parameters.<name>`` entry (``value``, ``tie``).
    result : mapping, optional
        Name -> value read from a result file (:func:`result_values`).
    """
    p = model.parameter_vector(preset, config_overrides(effects, parameters))
    for name, spec in (parameters or {}).items():
        target = _spec_tie(spec)
        if target is not None and target in model.parameter_names and name in model.parameter_names:
            p[model.parameter_index(name)] = p[model.parameter_index(target)]
    for name, value in (result or {}).items():
        p[model.parameter_index(name)] = float(value)
    return p


def config_parameter_values(cfg, model: PlantModel, *, result: Mapping[str, float] | None = None) -> np.ndarray:
    """An experiment config's parameter vector: ``preset``, ``extensions`` values, ``parameters``, ties, then
    the values of ``parameters_from`` (``--params``) and last those of ``result`` (e.g. a controller model's)."""
    values = {**config_result(cfg, model), **(result or {})}
    return parameter_values(model, preset=cfg.preset, effects=cfg.extensions, parameters=cfg.parameters,
                            result=values)


def result_values(path: Path, model: PlantModel, *, key: str, where: str | None = None,
                  unknown: str = "error") -> dict[str, float]:
    """``{name: value}`` from a result file: ``{"parameters": {name: {"value": v}}}`` or ``{name: v}``.

    The one reader of identified values: ``parameters_from`` (the CLI's
    ``--params``), ``estimate.parameters_from`` and
    ``swingup.controller_model.result``.

    Parameters
    ----------
    path : Path
        The resolved file.
    key : str
        Config key (or option) naming the file, for messages (``parameters_from``).
    where : str, optional
        The config file, for messages (none for a command-line option).
    unknown : {"error", "ignore"}
        What a parameter the model lacks does: a ConfigError, or it is left out.

    Raises
    ------
    ConfigError
        One line naming the config, the key and the file: missing file,
        invalid JSON or UTF-8, no ``parameters`` mapping, a non-finite value,
        a value outside the parameter's hard limits.
    """
    label = key if where is None else f"{where}: {key}"
    path = Path(path)
    params = _result_parameters(path, label)
    out: dict[str, float] = {}
    for name, entry in params.items():
        value = entry.get("value") if isinstance(entry, dict) else entry
        if name not in model.parameter_names:
            if unknown == "ignore":
                continue
            raise ConfigError(f"{label}: {path}: parameters.{name}: model {model.name} has no such parameter "
                              f"{have(name, model.parameter_names)}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{label}: {path}: parameters.{name}.value: expected a finite number, found {value!r}")
        model.parameter(name).check_limits(float(value), key=f"{label}: {path}: parameters.{name}.value")
        out[name] = float(value)
    return out


def _result_parameters(path: Path, label: str) -> dict:
    """The ``parameters`` mapping of a result file; a missing file, bad JSON or no mapping is one ConfigError."""
    from pendid.config import read_text

    if not path.is_file():
        raise ConfigError(f"{label}: file not found: {path}")
    text = read_text(path, "JSON file")
    try:
        doc = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ConfigError(f"{label}: {path} is not valid JSON: {getattr(exc, 'msg', exc)}") from None
    params = doc.get("parameters") if isinstance(doc, dict) else None
    if not isinstance(params, dict):
        raise ConfigError(f"{label}: {path}: expected a 'parameters' mapping of name -> {{value: ...}}")
    return params


def run_parameter_values(cfg, model: PlantModel, run, p: np.ndarray) -> tuple[np.ndarray, dict[str, dict]]:
    """``p`` for one recorded run: the run's own values of the parameters ``parameters_from`` fitted per run.

    A result entry ``parameters.<name>.per_run.<series>`` (written by
    ``pendid identify`` for ``per_run: true``) carries the SHA-256 of the
    series' data file.  The run takes the value of the entry whose data file
    has the same SHA-256 as its own (the same recording, whatever its name
    or window now); when several entries share it (one file fitted as
    several runs), the one of the same name.  No such entry: the run keeps
    ``p``'s value, the mean over the training runs (step 6 of the module
    docstring).

    Parameters
    ----------
    cfg : ExperimentConfig
    model : PlantModel
    run : Run
    p : ndarray, shape (np,)
        The config's vector (:func:`config_parameter_values`).

    Returns
    -------
    p_run : ndarray, shape (np,)
    used : dict
        Per-run parameter -> ``{"value": v, "from": text}`` (which run's value, or the mean).
    """
    p_run = np.array(p, dtype=float)
    used: dict[str, dict] = {}
    if getattr(cfg, "parameters_from", None) is None:
        return p_run, used
    path = cfg.resolve(cfg.parameters_from)
    label = f"{cfg.path or '<config>'}: parameters_from"
    for name, entry in _result_parameters(path, label).items():
        per = entry.get("per_run") if isinstance(entry, dict) else None
        if not isinstance(per, dict) or not per or name not in model.parameter_names:
            continue
        same_file = [s for s, e in per.items() if isinstance(e, dict) and e.get("sha256") == run.sha256]
        if len(same_file) > 1:
            same_file = [s for s in same_file if s in (run.series, run.name)]
        i = model.parameter_index(name)
        if len(same_file) != 1:
            used[name] = {"value": float(p_run[i]), "from": "mean over the training runs ("
                          f"{path.name} has no run recorded in {Path(str(run.file)).name})"}
            continue
        value = per[same_file[0]].get("value")
        where = f"{label}: {path}: parameters.{name}.per_run.{same_file[0]}.value"
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{where}: expected a finite number, found {value!r}")
        model.parameter(name).check_limits(float(value), key=where)
        p_run[i] = float(value)
        used[name] = {"value": float(value), "from": f"run {same_file[0]} of {path.name} (same data file)"}
    return p_run, used


def config_result(cfg, model: PlantModel, *, unknown: str = "error") -> dict[str, float]:
    """The values of the config's ``parameters_from`` (the CLI's ``--params``), ``{}`` without one."""
    if getattr(cfg, "parameters_from", None) is None:
        return {}
    return result_values(cfg.resolve(cfg.parameters_from), model, key="parameters_from",
                         where=str(cfg.path or "<config>"), unknown=unknown)
