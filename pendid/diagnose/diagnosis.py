"""Entry points: :func:`diagnose` from a config, and the :class:`Diagnosis` it returns."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from pendid.data import Run
from pendid.diagnose.config import DiagnoseConfig, parse_diagnose_config
from pendid.diagnose.engine import Step, search
from pendid.diagnose.refit import Context, Fit, fit_from_result, simulate_fit, assemble_fit
from pendid.diagnose.plausibility import fit_warnings, unfollowed
from pendid.diagnose.verdict import (caution_sentences, choice_sentences, confounded_sentence, effect_sentence,
                                     no_cause_sentence, unseen_items, unseen_sentence)
from pendid.effects import effect_info
from pendid.errors import ConfigError
from pendid.identify import Identifier, output_weights
from pendid.identify.estimator import config_controller
from pendid.identify.parameters import ParameterSet
from pendid.models.base import PlantModel
from pendid.io import json_number as _num

if TYPE_CHECKING:  # pragma: no cover
    from pendid.config import ExperimentConfig
    from pendid.executor import Executor

__all__ = ["Diagnosis", "diagnose", "make_context", "base_fit_from_json"]


@dataclass
class Diagnosis:
    """What :func:`diagnose` found.

    Attributes
    ----------
    model : PlantModel
        The base model (the config's, with its ``extensions``).
    steps : list of Step
        One per search step (:mod:`pendid.diagnose.engine`).
    options : DiagnoseConfig
    seconds : float
        Wall time of the whole diagnosis, s.
    base_seconds : float
        Of which the base identification.
    """

    model: PlantModel
    context: Context
    steps: list[Step]
    options: DiagnoseConfig
    seconds: float = 0.0
    base_seconds: float = 0.0
    base_source: str = "identified"

    @property
    def ladder(self) -> list[Fit]:
        """Base, base + first effect, ..."""
        rungs = [self.steps[0].start]
        for step in self.steps:
            if step.chosen is not None:
                rungs.append(step.rung)
        return rungs

    @property
    def cause(self) -> list[str]:
        """The kept effects, in the order found (empty: nothing explains the misfit)."""
        return [s.chosen.name for s in self.steps if s.chosen is not None]

    @property
    def final(self) -> Fit:
        return self.ladder[-1]

    @property
    def verdict(self) -> str:
        """The plain sentence(s), one per kept effect."""
        rungs = self.ladder
        lead = [self.restart_sentence()] if self.steps[0].restart is not None else []
        if len(rungs) == 1:
            first = (confounded_sentence(self.steps[0], self.model) if self.steps[0].confounded is not None
                     else no_cause_sentence(self.steps, self.options.alpha, missing=self._beyond_the_library()))
            return " ".join(lead + [first] + self._honesty_sentences())
        chosen = [s for s in self.steps if s.chosen is not None]
        parts = list(lead)
        for k, step in enumerate(chosen):
            text = effect_sentence(rungs[k], rungs[k + 1], step.chosen.name, rungs[-1])
            if k:
                text = "Then: " + text[0].lower() + text[1:]
            parts.append(text)
            parts += choice_sentences(step)
            parts += caution_sentences(step, self.model)
        last = self.steps[-1]
        if last.confounded is not None:
            parts.append("Then: " + confounded_sentence(last, self.model))
        elif last.chosen is None and last.stop_reason:
            if last.analysis.white:
                parts.append("The residuals that remain are white.")
            elif "significant" in last.stop_reason:
                parts.append(f"No further effect is needed: {last.stop_reason}.")
            else:
                parts.append(f"Nothing further explains what remains: {last.stop_reason}.")
        return " ".join(parts + self._honesty_sentences())

    def restart_sentence(self) -> str:
        """What the restart of the base fit did (:class:`pendid.diagnose.engine.Restart`; '' when there was none)."""
        r = self.steps[0].restart
        if r is None:
            return ""
        fits = ", ".join(f"{k} {v:.0f} %" for k, v in self.steps[0].start.mean_fit("validation").items())
        return (f"The base fit from the config's start did not follow these runs ({'; '.join(unfollowed(r.original))}). "
                f"The {r.donor.name} refit found, from another start, a model that follows them; refitted from its "
                f"base parameters, the base model follows them too (validation fit {fits}): the base fit was stuck, "
                f"not the model wrong, and the diagnosis below starts from that fit.")

    @property
    def discovery(self):
        """The search beyond the library (:class:`pendid.discover.Discovery`), when ``discover`` asked for it and it ran."""
        return self.steps[-1].discovery if self.steps else None

    @property
    def base_warnings(self) -> list[str]:
        """What makes the base fit's numbers unusable as they stand (:func:`pendid.diagnose.plausibility.fit_warnings`)."""
        return fit_warnings(self.context, self.ladder[0])

    @property
    def unseen(self) -> list[dict]:
        """The base model's candidates these runs cannot show, with why (:func:`pendid.diagnose.verdict.unseen_items`)."""
        return unseen_items(self.steps[0], self.model) if self.steps else []

    def _beyond_the_library(self) -> bool:
        """Whether the search beyond the library, or a prediction-error noise alarm, says a force is missing."""
        from pendid.diagnose.likelihood import noise_alarms

        d = self.discovery
        return bool(noise_alarms(self.context, self.final)) or (d is not None and (d.chosen is not None or bool(d.located)))

    def _honesty_sentences(self) -> list[str]:
        from pendid.diagnose.likelihood import noise_alarms

        parts = []
        alarms = noise_alarms(self.context, self.final)
        if alarms:  # prediction error: white innovations, and the noise that made them so
            parts.append("The innovations are white with the process noise the filter estimated, in which a force "
                         f"the model lacks can hide: {'; '.join(alarms)}.")
        if self.discovery is not None:
            parts.append(self.discovery.verdict())
        if self.base_warnings:
            parts.append(f"The base fit is not final: {'; '.join(self.base_warnings)}.")
        chosen = {s.chosen.name for s in self.steps if s.chosen is not None}
        chosen |= {s.confounded.name for s in self.steps if s.confounded is not None}  # said already
        text = unseen_sentence([i for i in self.unseen if i["name"] not in chosen], self.options.alpha)
        return parts + ([text] if text else [])

    def parameter_estimate(self, effect: str) -> dict:
        """Parameters of a kept effect in the final fit: name -> {value, std, ci95, unit}."""
        fit = self.final
        info = effect_info(effect, fit.model)
        return {q.name: fit.parameter(q.name) for q in info.parameters}

    # ------------------------------------------------------------ JSON
    def _fit_entry(self, fit: Fit, effect: str | None = None) -> dict:
        out = {
            "label": fit.label,
            "effects": list(fit.effects),
            "train_fit": {run: {k: _num(v) for k, v in per.items()} for run, per in fit.fit["train"].items()},
            "validation_fit": {run: {k: _num(v) for k, v in per.items()} for run, per in fit.fit["validation"].items()},
            "mean_train_fit": {k: _num(v) for k, v in fit.mean_fit("train").items()},
            "mean_validation_fit": {k: _num(v) for k, v in fit.mean_fit("validation").items()},
            "train_sse": _num(fit.train_sse),
            "validation_sse": _num(fit.validation_sse),
            "aic": _num(fit.aic),
            "bic": _num(fit.bic),
            "n_estimated": fit.n_estimated,
            "status": fit.status,
            "solver": fit.solver,
            "seconds": _num(fit.seconds),
        }
        if fit.objective == "prediction_error":  # -2 log L of the training innovations, the noise it filtered with
            out["neg2loglik"] = _num(fit.neg2loglik)
            out["noise"] = {k: {kk: (_num(vv) if isinstance(vv, float) else vv) for kk, vv in e.items()}
                            for k, e in (fit.noise or {}).items()}
        names = list(fit.free)
        if effect is not None:
            names = [q.name for q in effect_info(effect, fit.model).parameters]
        out["parameters"] = {n: {k: (_num(v) if isinstance(v, float) else v) for k, v in self._parameter(fit, n).items()}
                             for n in names}
        return out

    def _parameter(self, fit: Fit, name: str) -> dict:
        """``fit.parameter(name)`` with ``nominal``, ``lower``, ``upper`` the config's: its preset and bounds.

        The fits' ``at_bound`` is judged against these (the config's
        ``parameters.<name>.lower/upper`` over the model's), so the entry shows
        the same; ``start`` is the value the search started from (the preset
        with ``parameters.<name>.value``).
        """
        entry = fit.parameter(name)
        ps = _config_parameters(self.context, fit.model)
        i = fit.model.parameter_index(name)
        entry.update(nominal=float(ps.nominal[i]), start=float(ps.values[i]), lower=float(ps.lower[i]),
                     upper=float(ps.upper[i]))
        return entry

    def to_dict(self) -> dict:
        """The diagnosis.json fields: cause, candidates, ladder, verdict, steps, residuals, timing."""
        candidates = []
        for step in self.steps:
            for c in step.candidates:
                entry = {"step": step.index, **c.score.to_dict()}
                entry["statistic"] = _num(c.score.statistic)
                entry["p_value"] = _num(c.score.p_value)
                entry["p_adjusted"] = _num(c.score.p_adjusted)
                entry["refitted"] = c.fit is not None
                if c.fit is not None:
                    fe = self._fit_entry(c.fit, c.name)
                    entry.update({
                        "parameters": fe["parameters"],
                        "train_fit": fe["train_fit"],
                        "validation_fit": fe["validation_fit"],
                        "mean_validation_fit": fe["mean_validation_fit"],
                        "aic": fe["aic"],
                        "bic": fe["bic"],
                        "validation_gain": _num(c.validation_gain),
                        "effect_contribution": _num(c.contribution),
                        "delta_criterion": _num(c.delta_criterion),
                        "kept": c.kept,
                        "chosen": c.chosen,
                        "seconds": fe["seconds"],
                    })
                if c.reason:
                    entry["decision"] = c.reason
                entry["warnings"] = list(c.warnings)
                candidates.append(entry)
        ladder = [self._fit_entry(f) for f in self.ladder]
        effects_found = {name: self._fit_entry(self.final, name)["parameters"] for name in self.cause}
        return {
            "model": self.model.name,
            "objective": self.context.identify.objective,
            "cause": self.cause,
            "verdict": self.verdict,
            "candidates": candidates,
            "ladder": ladder,
            "effects_found": effects_found,
            "unseen": self.unseen,
            "discovery": self.discovery.to_dict() if self.discovery is not None else None,
            "base_warnings": self.base_warnings,
            "base_restart": ({"original": self._fit_entry(self.steps[0].restart.original),
                              "from": self.steps[0].restart.donor.name, "why": self.restart_sentence()}
                             if self.steps and self.steps[0].restart is not None else None),
            "base_unfollowed": list(self.steps[0].unfollowed) if self.steps else [],
            "steps": [
                {"step": s.index, "start": s.start.label, "chosen": s.chosen.name if s.chosen else None,
                 "confounded": ({"name": s.confounded.name, "with": list(s.confounded.score.confounded_with)}
                                if s.confounded is not None else None),
                 "choice": s.choice.to_dict() if s.choice is not None else None,
                 "width_refit": _width_dict(self, s),
                 "stop_reason": s.stop_reason, "seconds": _num(s.seconds), "residuals": s.analysis.to_dict()}
                for s in self.steps
            ],
            "options": self.options.model_dump(),
            "base": self.base_source,
            "timing": {"total_s": _num(self.seconds), "base_s": _num(self.base_seconds)},
        }


def _width_dict(dg: "Diagnosis", step: Step) -> dict | None:
    """A step's width refit for diagnosis.json, its parameters shown with the config's bounds."""
    if step.width is None:
        return None
    out = step.width.to_dict()
    if step.width.fit is not None:
        out["values"] = {n: {k: (_num(v) if isinstance(v, float) else v) for k, v in dg._parameter(step.width.fit, n).items()}
                         for n in step.width.names}
    return out


def _config_parameters(ctx: Context, model: PlantModel) -> ParameterSet:
    """The config's values and bounds on ``model`` (effect parameters beyond the config at their own)."""
    params = {k: v for k, v in ctx.parameters.items() if k in model.parameter_names}
    return ParameterSet.build(model, parameters=params, preset=ctx.preset)


def make_context(cfg: "ExperimentConfig", model: PlantModel, runs: Sequence[Run], options: DiagnoseConfig) -> Context:
    """The shared context: output weights from the training runs, the controller in closed loop."""
    train = [r for r in runs if r.role == "train"]
    controller = config_controller(cfg, model)
    weights = output_weights(model, train, cfg.identify.weights)
    p_start = ParameterSet.build(model, parameters=cfg.parameters, preset=cfg.preset).values
    return Context(
        runs=list(runs), weights=weights, parameters=dict(cfg.parameters), preset=cfg.preset, identify=cfg.identify,
        simulation=cfg.simulation, controller=controller, jit=options.jit, p_start=p_start, base_model=model,
        config=cfg, refit_iterations=options.refit_iterations,
    )


def base_fit_from_json(ctx: Context, model: PlantModel, path: Path) -> Fit:
    """The base rung from an earlier ``pendid identify`` result.json (parameters and initial states)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: not a readable result.json: {exc}") from None
    if data.get("model") != model.name:
        raise ConfigError(f"{path}: model: the result is for {data.get('model')!r}, the config for {model.name!r}")
    if list(data.get("effects", [])) != list(model.effects):
        raise ConfigError(f"{path}: effects: the result has {data.get('effects')}, the config {list(model.effects)}")
    params = data.get("parameters", {})
    values = model.parameter_vector(ctx.preset)
    std = np.full(model.np_, np.nan)
    ci95 = np.full((model.np_, 2), np.nan)
    at_bound = np.zeros(model.np_, dtype=bool)
    free = []
    for i, name in enumerate(model.parameter_names):
        if name not in params:
            raise ConfigError(f"{path}: parameters.{name}: missing from the result")
        entry = params[name]
        values[i] = float(entry["value"])
        if entry.get("free"):
            free.append(name)
            std[i] = entry.get("std") if entry.get("std") is not None else np.nan
            if entry.get("ci95"):
                ci95[i] = [v if v is not None else np.nan for v in entry["ci95"]]
            at_bound[i] = bool(entry.get("at_bound"))
    x0 = {}
    states = data.get("initial_states", {})
    for run in ctx.runs:
        if run.name in states and states[run.name].get("x0") is not None:
            x0[run.name] = np.array([v if v is not None else np.nan for v in states[run.name]["x0"]], dtype=float)
        else:
            x0[run.name] = run.x0
    if ctx.identify.objective == "prediction_error":  # the rung is its filter's: noise and likelihood from the result
        from pendid.diagnose.likelihood import fit_from_json

        return fit_from_json(ctx, model, data, path, values, free, std, ci95, at_bound, x0)
    y_sim = simulate_fit(ctx, model, values, x0)
    n_est = len(free) + len(ctx.train) * len(ctx.identify.estimate_initial_state)
    return assemble_fit(ctx, model, (), values, free, std, ci95, at_bound, x0, y_sim, n_est,
                     data.get("status", "converged"), list(data.get("warnings", [])), 0.0, data.get("solver", ""))


def diagnose(
    cfg: "ExperimentConfig",
    model: PlantModel,
    runs: Sequence[Run],
    options: DiagnoseConfig | None = None,
    *,
    log: Callable[[str], None] | None = None,
    executor: "Executor | None" = None,
) -> Diagnosis:
    """Identify the base model (or read ``base_result``), then search for the effects that explain the misfit.

    Parameters
    ----------
    cfg : ExperimentConfig
        Its ``parameters``, ``preset``, ``identify``, ``controller`` and
        ``simulation`` sections define the base identification and every refit.
    model : PlantModel
        The config's model (:func:`pendid.config.config_model`).
    runs : sequence of Run
        Training runs (role ``train``) and validation runs.
    options : DiagnoseConfig, optional
        Default: the config's ``diagnose:`` section.
    log : callable, optional
        Called with one line per score test and refit.
    executor : Executor, optional
        Where each round's candidate refits run (:mod:`pendid.diagnose.jobs`;
        ``pendid diagnose --workers N`` / ``--scheduler``); default: in this
        process.  The diagnosis is the same on any executor.

    Returns
    -------
    Diagnosis
    """
    t0 = time.perf_counter()
    opts = options if options is not None else parse_diagnose_config(cfg)
    runs = list(runs)
    if not any(r.role == "train" for r in runs):
        raise ConfigError("diagnose: no training runs")
    if not any(r.role != "train" for r in runs):
        raise ConfigError("diagnose: no validation runs (a kept effect must improve them)")
    ctx = make_context(cfg, model, runs, opts)
    if ctx.controller is not None:  # a recorded loop the controller cannot have produced: refused
        from pendid.diagnose.loop_check import check_recorded_loop

        check_recorded_loop(model, ctx.controller, runs, ctx.p_start)
    tb = time.perf_counter()
    # the top-level parameters_from (--params) wins over diagnose.base_result, its older alias
    base_result = cfg.parameters_from if cfg.parameters_from is not None else opts.base_result
    if base_result is not None:
        base = base_fit_from_json(ctx, model, cfg.resolve(base_result))
        source = f"read from {base_result}"
    else:
        if not any(pc.free for pc in cfg.parameters.values()):
            raise ConfigError("parameters: no parameter is free; mark at least one with free: true")
        est = Identifier(
            model, parameters=cfg.parameters, preset=cfg.preset, options=cfg.identify, controller=ctx.controller,
            simulation=cfg.simulation, jit=opts.jit,
        )
        result = est.fit(runs).result_
        base = fit_from_result(ctx, model, result, (), time.perf_counter() - tb)
        source = "identified"
    base_seconds = time.perf_counter() - tb
    steps = search(ctx, base, opts, log=log, executor=executor)
    return Diagnosis(model=model, context=ctx, steps=steps, options=opts, seconds=time.perf_counter() - t0,
                     base_seconds=base_seconds, base_source=source)
