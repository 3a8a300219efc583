"""The Python face of the commands: the same work on objects instead of a config file.

A notebook builds or loads a model, makes runs from arrays, a DataFrame or a
config, identifies, compares and writes a report::

    model = pendid.resolve_model("cartpole")              # or ModelBuilder(...).build(), or "rig.py"
    run = pendid.Run.from_arrays(t, u=u, y=y, model=model, name="step")
    result = pendid.identify(model, [run], free=["Jp", "Bp"])
    result.compare()                                      # measured against simulated, fit % in the legend
    pendid.write_report(result, "out/")                   # result.json, report.md, report.html, figures

Everything here calls what the commands call (:class:`pendid.identify.Identifier`,
:func:`pendid.identify.writer.write_identification`); nothing is fitted or
written a second way.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from pendid.config import ExperimentConfig, IdentifyConfig, SimulationConfig
from pendid.data import Run
from pendid._callable import callable_package  # noqa: F401  (re-exported: was defined here)
from pendid.errors import ConfigError
from pendid.models.base import PlantModel

__all__ = ["Experiment", "load_experiment", "identify", "diagnose", "estimate", "swingup", "write_report",
           "callable_package"]


@dataclass(frozen=True)
class Experiment:
    """A config file loaded: the config, its model (extensions applied, effect bounds at the data's scale) and its runs."""

    config: ExperimentConfig
    model: PlantModel
    runs: list[Run]


def load_experiment(path: str | Path) -> Experiment:
    """Load a config file as every command does: its model and its runs (``runs:``)."""
    from pendid.config import config_model, load_config
    from pendid.data import load_runs

    cfg = load_config(path)
    runs = load_runs(cfg, config_model(cfg))
    model = config_model(cfg, runs)
    return Experiment(cfg, model, runs)


def identify(
    model: PlantModel,
    runs: Sequence[Run],
    *,
    free: Sequence[str] = (),
    parameters: Mapping[str, Any] | None = None,
    preset: str | None = None,
    controller=None,
    simulation: SimulationConfig | Mapping[str, Any] | None = None,
    log: Callable[[str], None] | None = None,
    **options: Any,
):
    """Fit the ``free`` parameters of ``model`` to the ``train`` runs; validate on the others.

    Parameters
    ----------
    model : PlantModel
    runs : sequence of Run
        :meth:`Run.from_arrays`, :meth:`Run.from_dataframe` or :func:`load_experiment`'s.
    free : sequence of str
        Parameters to estimate.
    parameters : mapping name -> dict, optional
        Per-parameter ``value``, ``lower``, ``upper``, ``free``, ``tie`` (a config's ``parameters:``).
    preset : str, optional
        Start values (default: the model's default preset).
    controller : Controller, optional
        The controller the runs were recorded under (closed-loop identification).
    simulation : SimulationConfig or dict, optional
        ``integrator``, ``substeps``.
    log : callable, optional
        Called with one line per solver step.
    **options
        A config's ``identify:`` keys: ``solver``, ``shooting``, ``segment_length``, ``weights``,
        ``estimate_initial_state``, ``max_iterations``, ``tolerance``, ``starts``, ``bootstrap``,
        ``seed``, ``fleet`` (several fits run in this process).

    Returns
    -------
    IdentificationResult
        With ``.compare()``, ``.to_dataframe()``, ``.value(name)``; :func:`write_report` writes it.
    """
    from pendid.identify.estimator import Identifier

    opts, sim = _options(IdentifyConfig, options, "identify"), _simulation(simulation)
    if opts.fleet is not None:  # every run refitted alone after the joint fit: pendid.identify.fleet, here
        from pendid.identify.fleet import identify_fleet

        cfg = _session_config(model, free=free, parameters=parameters, preset=preset, simulation=sim,
                              identify_options=opts)
        result = identify_fleet(cfg, model, runs, controller=controller, log=log)
    elif opts.starts > 1 or opts.bootstrap > 0:  # several fits: pendid.identify.multistart, in this process
        from pendid.identify.multistart import identify_parallel

        cfg = _session_config(model, free=free, parameters=parameters, preset=preset, simulation=sim,
                              identify_options=opts)
        result = identify_parallel(cfg, model, runs, controller=controller, log=log)
    else:
        est = Identifier(model, free=list(free), parameters=parameters, preset=preset, options=opts,
                         controller=controller, simulation=sim, log=log)
        result = est.fit(runs).result_
    result.plant = model
    result.fitted_runs = list(runs)
    return result


def _options(schema, values, section: str):
    """``values`` validated by the pydantic ``schema``; a problem is one ConfigError line naming ``section``."""
    from pydantic import ValidationError

    from pendid.config import format_validation_error

    if isinstance(values, schema):
        return values
    try:
        return schema.model_validate(dict(values or {}))
    except ValidationError as err:
        raise ConfigError(format_validation_error(section, err)) from None


def _simulation(simulation) -> SimulationConfig:
    return _options(SimulationConfig, simulation, "simulation")


def _session_config(model: PlantModel, *, free=(), parameters=None, preset=None, simulation=None,
                    identify_options=None, runs=(), swingup=None) -> ExperimentConfig:
    """An in-memory config carrying ``model`` itself (no file; runs are given as objects, or
    ``runs``: RunConfigs of the trajectories a swing-up writes)."""
    from pendid.config import ParameterConfig

    entries: dict[str, ParameterConfig] = {}
    for name, entry in dict(parameters or {}).items():
        model.parameter_index(name)  # refuses an unknown name in one line
        entries[name] = _options(ParameterConfig, entry, f"parameters.{name}")
    for name in free:
        model.parameter_index(name)
        old = entries.get(name, ParameterConfig())
        entries[name] = old.model_copy(update={"free": True})
    if preset is not None and preset not in model.presets:
        raise ConfigError(f"preset: model {model.name} has no preset {preset!r} (have: {', '.join(model.presets)})")
    cfg = ExperimentConfig.model_construct(
        name=None, description=None, model=model.name, preset=preset, extensions=[], parameters=entries,
        parameters_from=None, runs=list(runs), controller=None, simulation=_simulation(simulation),
        identify=_options(IdentifyConfig, identify_options, "identify"), record=None, diagnose=None,
        estimate=None, swingup=swingup, path=None, sha256=None,
    )
    cfg._plant = model
    return cfg


def diagnose(
    model: PlantModel,
    runs: Sequence[Run],
    *,
    free: Sequence[str] = (),
    parameters: Mapping[str, Any] | None = None,
    preset: str | None = None,
    simulation: SimulationConfig | Mapping[str, Any] | None = None,
    options: Mapping[str, Any] | None = None,
    log: Callable[[str], None] | None = None,
    **identify_options: Any,
):
    """Identify ``model``'s ``free`` parameters, then name the effects that explain what it gets wrong.

    As ``pendid diagnose`` (:func:`pendid.diagnose.diagnosis.diagnose`), open loop.

    Parameters
    ----------
    model, runs, free, parameters, preset, simulation, log
        As :func:`identify`; ``runs`` need validation runs (a kept effect must improve them).
    options : mapping, optional
        A config's ``diagnose:`` keys (``candidates``, ``exclude``, ``starts``, ...).
    **identify_options
        A config's ``identify:`` keys, for the base fit and every refit.

    Returns
    -------
    Diagnosis
        ``.verdict`` (one sentence), ``.cause`` (the effects kept), ``.to_dict()``.
    """
    from pendid.diagnose.config import DiagnoseConfig
    from pendid.diagnose.diagnosis import diagnose as run_diagnosis
    from pendid.effects import effect_info

    cfg = _session_config(model, free=free, parameters=parameters, preset=preset, simulation=simulation,
                          identify_options=identify_options)
    opts = _options(DiagnoseConfig, options, "diagnose")
    for key in ("candidates", "exclude"):
        for i, name in enumerate(getattr(opts, key) or []):
            try:
                effect_info(name, model)
            except ConfigError as exc:
                raise ConfigError(f"diagnose.{key}[{i}]: {str(exc).removeprefix('extensions: ')}") from None
    return run_diagnosis(cfg, model, list(runs), opts, log=log)


def estimate(model: PlantModel, run: Run, p: Sequence[float] | None = None, **options: Any):
    """Extended Kalman filter over one run, as ``pendid estimate`` does for each of a config's runs.

    Parameters
    ----------
    model : PlantModel
    run : Run
    p : array, shape (np,), optional
        Parameter values (default ``model.nominal``; an identification's ``result.values``).
    **options
        A config's ``estimate:`` keys; ``measurement_noise`` is required
        (e.g. ``measurement_noise={"q": {"std": 1e-3}}``).

    Returns
    -------
    FilterResult
        Filtered states, covariances, innovations and NIS (:class:`pendid.estimate.ekf.FilterResult`).
    """
    import numpy as np

    from pendid.estimate.config import filter_run
    from pendid.estimate.config import EstimateConfig, build_filter

    est = _options(EstimateConfig, options, "estimate")
    missing = [n for n in run.measured if n not in est.measurement_noise]
    if missing:
        raise ConfigError(f"estimate.measurement_noise: missing output(s) {', '.join(missing)} that run {run.name!r} measures")
    p = model.nominal if p is None else np.asarray(p, dtype=float)
    if p.shape != (model.np_,):
        raise ConfigError(f"estimate: p: expected {model.np_} parameter values, found shape {p.shape}")
    kf = build_filter(_session_config(model), est, model, p, run.dt, run.measured)
    return filter_run(kf, run, est)


def swingup(model: PlantModel, *, extensions: Sequence[Any] = (), parameters: Mapping[str, float] | None = None,
            preset: str | None = None, **options: Any) -> dict:
    """Swing the model up in closed loop on its virtual lab, as ``pendid swingup`` does.

    Parameters
    ----------
    model : PlantModel
        The rig (without effects). The controller's model is ``model`` with ``extensions``; the true
        plant is ``model`` with ``plant:``'s preset, parameters and effects.
    extensions : sequence
        Effects of the controller's model (a config's ``extensions:``).
    parameters : mapping name -> value, optional
        The controller model's values (an identification's: ``dict(zip(result.parameter_names, result.values))``).
    preset : str, optional
    **options
        A config's ``swingup:`` keys (``duration``, ``dt``, ``start``, ``target``, ``angles``,
        ``input_limit``, ``plant``, ``observer``, ``controllers``, ...).

    Returns
    -------
    dict
        Controller name (``nmpc``, ``energy``) -> ``(ClosedLoopResult, metrics)``;
        metrics as in ``swingup.json`` (swung up, time to target, peak input, ...).
    """
    from pendid.config import RunConfig
    from pendid.nmpc.config import parse_swingup_config
    from pendid.nmpc.experiment import run_controller, setup_swingup

    names = [n for n in ("nmpc", "energy") if (options.get("controllers") or {}).get(n) is not None]
    runs = [RunConfig.model_construct(name=n, file=f"{n}.csv", inputs={}, outputs={}) for n in names]
    values = {k: {"value": v} for k, v in dict(parameters or {}).items()}
    cfg = _session_config(model, parameters=values, preset=preset, runs=runs, swingup=dict(options))
    cfg = cfg.model_copy(update={"extensions": list(extensions)})
    sw = parse_swingup_config(cfg)
    setup = setup_swingup(cfg, sw)
    return {name: run_controller(setup, name) for name in names}


def write_report(result, directory: str | Path, *, model: PlantModel | None = None,
                 runs: Sequence[Run] | None = None, overwrite: bool = False) -> Path:
    """Write ``result.json``, ``report.md``, ``report.html`` and the figures of ``result`` into ``directory``.

    The same files as ``pendid identify`` writes, without a config.  ``directory``
    is written atomically and an existing one is refused unless ``overwrite``.
    ``model`` and ``runs`` default to those :func:`identify` was given.
    """
    from pendid.identify.writer import write_identification
    from pendid.io import output_dir

    model = model if model is not None else getattr(result, "plant", None)
    runs = runs if runs is not None else (getattr(result, "fitted_runs", None) or None)
    if model is None or runs is None:
        raise ConfigError("write_report: give model= and runs= (the result was not made by pendid.identify)")
    with output_dir(directory, overwrite=overwrite) as tmp:
        write_identification(tmp, None, model, list(runs), result)
    return Path(directory)
