"""Multi-start identification (and the entry to bootstrap refits): several fits from space-filling starts inside the bounds, the best kept.

``identify.starts: N`` in a config fits the model ``N`` times with the
fitter of :class:`pendid.identify.Identifier`: start 0 is the config's own
start, starts 1 to N-1 a Latin hypercube (:class:`scipy.stats.qmc.LatinHypercube`,
seeded with ``identify.seed``) over the free parameters' bounds in their
scaled space (``q / scale``, :mod:`pendid.identify.parameters`).  The fit of
lowest training cost is kept (ties: the lowest start index) and fitted
again in this process for its intervals and validation runs; what the
other starts found is reported beside it (``multistart`` in result.json):
how many reached the best cost (within :data:`COST_RTOL`), and the distinct
local optima (starts whose costs agree within :data:`COST_RTOL` and whose
scaled parameters agree within :data:`PARAMETER_TOL` are one optimum), each
with its cost, its parameter values and the starts that found it.

The fits are jobs of :class:`pendid.executor.Executor`: a job is a dict
(config path and hash, start index, start values, JIT option) and a worker
rebuilds the config's model and runs from it (once per worker process), so
the result is the same, to the last bit, with 1 worker, N workers or a Dask
cluster.  A config without a file (built in Python) runs its starts in
this process.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np

from pendid.errors import ConfigError, PendidError
from pendid.io import json_number as _num

__all__ = ["COST_RTOL", "PARAMETER_TOL", "start_points", "fit_start", "identify_parallel", "optima", "multistart_lines"]

#: relative cost difference under which two fits reached the same cost
COST_RTOL = 1e-6
#: largest difference of scaled parameters (``q / scale``) of two fits at one optimum
PARAMETER_TOL = 1e-3

#: worker processes' (config, model, runs, controller), by (config path, config hash): built once per process
_CONTEXTS: dict[tuple, tuple] = {}


def start_points(params, n: int, seed: int) -> np.ndarray:
    """``n`` starts of the free parameters (physical units): the config's start, then a Latin hypercube.

    Parameters
    ----------
    params : ParameterSet
    n : int
        Number of starts (>= 1).
    seed : int
        Seed of the hypercube (``identify.seed``).

    Returns
    -------
    ndarray, shape (n, n_free)
        Row 0 is ``params``'s start; rows 1.. lie strictly inside the bounds,
        one point per stratum of each scaled parameter.
    """
    from scipy.stats import qmc

    idx = params.free_index
    start = params.values[idx]
    lower, upper, scale = params.lower[idx], params.upper[idx], params.scale
    for k in np.flatnonzero(~(np.isfinite(lower) & np.isfinite(upper))):
        raise ConfigError(
            f"identify.starts: parameters.{params.free[k]}: multi-start needs finite lower and upper bounds, "
            f"found [{lower[k]}, {upper[k]}]"
        )
    out = np.empty((n, idx.size))
    out[0] = start
    if n > 1:
        u = qmc.LatinHypercube(d=idx.size, seed=seed).random(n - 1)
        lo, hi = lower / scale, upper / scale  # the scaled space the solver works in
        out[1:] = (lo + u * (hi - lo)) * scale
    return out


def _context(job: dict) -> tuple:
    """(cfg, model, runs, controller) of a job's config: from this process's cache, else loaded as ``pendid identify`` does."""
    key = (job["config"], job["sha256"])
    if key not in _CONTEXTS:
        from pendid.config import config_model, load_config
        from pendid.data import load_runs
        from pendid.identify.estimator import config_controller

        cfg = load_config(job["config"])
        if cfg.sha256 != job["sha256"]:
            raise ConfigError(f"{job['config']}: changed while its starts were being fitted")
        model = config_model(cfg)
        runs = load_runs(cfg, model)
        model = config_model(cfg, runs)
        _CONTEXTS[key] = (cfg, model, runs, config_controller(cfg, model))
    return _CONTEXTS[key]


def _estimator(context: tuple, start: dict[str, float], **kwargs):
    """The :class:`Identifier` of a context (:func:`_context`) with the free parameters starting at ``start``."""
    from pendid.identify.estimator import Identifier

    cfg, model, _, controller = context

    parameters = dict(cfg.parameters)
    for name, value in start.items():
        parameters[name] = parameters[name].model_copy(update={"value": float(value)})
    return Identifier(model, parameters=parameters, preset=cfg.preset, effects=cfg.extensions, options=cfg.identify,
                      controller=controller, simulation=cfg.simulation, **kwargs)


def fit_start(job: dict) -> dict:
    """One start's fit (a job of :class:`pendid.executor.Executor`): the estimate, its cost and why it stopped.

    Returns
    -------
    dict
        ``start`` (index), ``values`` (full parameter vector, model units),
        ``cost`` (training cost, NaN when the fit failed), ``status``,
        ``iterations``, ``error`` (the one-line error of a failed fit, else None).
    """
    context = _context(job)
    est = _estimator(context, job["start"], jit=job["jit"])
    try:
        values, _ = est.fit_values(context[2])
    except PendidError as exc:  # this start fails; the others may not
        return {"start": job["index"], "values": None, "cost": math.nan, "status": "failed", "iterations": 0,
                "error": str(exc)}
    outcome = est.outcome_
    ev = outcome.evaluation
    return {"start": job["index"], "values": np.asarray(values, dtype=float),
            "cost": float(ev.cost) if ev is not None else math.nan, "status": outcome.status,
            "iterations": int(outcome.iterations), "error": None}


def optima(fits: Sequence[dict], free_index: np.ndarray, scale: np.ndarray) -> list[dict]:
    """The distinct local optima among ``fits``, best first: ``cost``, ``values`` and ``starts`` of each."""
    done = sorted((f for f in fits if np.isfinite(f["cost"])), key=lambda f: (f["cost"], f["start"]))
    groups: list[dict] = []
    for f in done:
        q = f["values"][free_index] / scale
        for g in groups:
            same_cost = abs(f["cost"] - g["cost"]) <= COST_RTOL * max(abs(g["cost"]), 1e-300)
            if same_cost and float(np.max(np.abs(q - g["q"]), initial=0.0)) <= PARAMETER_TOL:
                g["starts"].append(f["start"])
                break
        else:
            groups.append({"cost": f["cost"], "values": f["values"], "q": q, "starts": [f["start"]]})
    return groups


def _summary(fits: list[dict], params, starts: np.ndarray, seed: int, best: int, executor) -> dict:
    """The ``multistart`` entry of result.json."""
    idx = params.free_index
    groups = optima(fits, idx, params.scale)
    best_cost = fits[best]["cost"]
    reached = [f["start"] for f in fits if abs(f["cost"] - best_cost) <= COST_RTOL * max(abs(best_cost), 1e-300)]
    free = list(params.free)
    return {
        "starts": len(fits),
        "design": "start 0: the config's; then a Latin hypercube in the scaled bounds",
        "seed": int(seed),
        "executor": executor.describe(),
        "best_start": int(best),
        "best_cost": float(best_cost),
        "cost_rtol": COST_RTOL,
        "parameter_tol": PARAMETER_TOL,
        "reached_best": len(reached),
        "optima": [{"cost": float(g["cost"]), "starts": [int(s) for s in g["starts"]],
                    "parameters": dict(zip(free, (float(v) for v in g["values"][idx])))} for g in groups],
        "fits": [{"start": int(f["start"]), "cost": _num(f["cost"]), "status": f["status"],
                  "iterations": int(f["iterations"]), "initial": dict(zip(free, (float(v) for v in starts[k]))),
                  **({"error": f["error"]} if f["error"] else {})} for k, f in enumerate(fits)],
    }


def identify_parallel(cfg, model, runs, *, executor=None, controller=None, jit: bool | str = "auto",
                      log: Callable[[str], None] | None = None):
    """Identify with ``identify.starts`` starts and ``identify.bootstrap`` refits: the best fit's result.

    Parameters
    ----------
    cfg : ExperimentConfig
    model : PlantModel
        ``config_model(cfg, runs)``.
    runs : sequence of Run
        ``load_runs(cfg, ...)``.
    executor : Executor, optional
        Where the fits run (default: ``identify.executor``).  A config
        without a file (built in Python) runs them in this process.
    controller : Controller, optional
        A config without a file: the controller in the loop (default: the
        config's, :func:`pendid.identify.estimator.config_controller`).
    jit, log
        As for :class:`Identifier`; ``log`` also gets one line per start.

    Returns
    -------
    IdentificationResult
        With ``multistart`` (starts > 1) and ``bootstrap`` (bootstrap > 0) set.
    """
    from pendid.executor import Executor
    from pendid.identify.estimator import config_controller

    executor = executor or Executor.from_options(cfg.identify.executor)
    notes = []
    if cfg.path is None:  # built in Python: no file a worker could load it from
        key = ("<memory>", str(id(cfg)))
        if executor.kind != "serial":
            notes.append(f"identify.executor: a config built in Python has no file for workers to load; its fits "
                         f"ran in this process, not {executor.describe()}")
        executor = Executor()
    else:
        key = (str(cfg.path), cfg.sha256)
    if controller is None or cfg.path is not None:  # a worker builds the config's controller
        controller = config_controller(cfg, model)
    context = _CONTEXTS[key] = (cfg, model, list(runs), controller)  # this process fits with the objects it has
    try:
        if cfg.identify.starts > 1:
            result = _multistart(context, key, executor, jit, log)
        else:
            result = _estimator(context, {}, jit=jit, log=log).fit(runs).result_
        if cfg.identify.bootstrap > 0:
            from pendid.identify.bootstrap import bootstrap

            result.bootstrap = bootstrap(context, result, key, executor, jit=jit, log=log)
    finally:
        _CONTEXTS.pop(key, None)
    result.warnings.extend(notes)
    return result


def _multistart(context: tuple, key: tuple, executor, jit, log):
    """The starts fitted on ``executor``, the best fitted again here: its result with ``multistart`` set."""
    from pendid.identify.parameters import ParameterSet

    cfg, model, runs, _ = context
    options = cfg.identify
    params = ParameterSet.build(model, parameters=cfg.parameters, preset=cfg.preset, effects=cfg.extensions)
    starts = start_points(params, options.starts, options.seed)
    free = list(params.free)
    jobs = [{"config": key[0], "sha256": key[1], "index": k, "start": dict(zip(free, map(float, s))), "jit": jit}
            for k, s in enumerate(starts)]
    if log:
        log(f"multi-start: {len(jobs)} starts fitted {executor.describe()}")
    fits = executor.map(fit_start, jobs)
    for f in fits:
        if log:
            log(f"  start {f['start']}: cost {f['cost']:.9g}, {f['status']} after {f['iterations']} iterations")
    finite = [f for f in fits if np.isfinite(f["cost"])]
    if not finite:
        from pendid.errors import IdentificationError

        raise IdentificationError(f"{cfg.path or 'identify'}: identify.starts: every one of the {len(fits)} fits "
                                  f"failed (first: {fits[0]['error'] or fits[0]['status']})")
    best = min(finite, key=lambda f: (f["cost"], f["start"]))["start"]
    result = _estimator(context, jobs[best]["start"], jit=jit, log=log).fit(runs).result_
    result.multistart = _summary(fits, params, starts, options.seed, best, executor)
    if result.cost != fits[best]["cost"]:
        result.warnings.append(f"multi-start: the best start refitted here reached cost {result.cost!r}, "
                               f"its worker {fits[best]['cost']!r}")
    return result


def multistart_lines(result: dict) -> list[str]:
    """The report's multi-start section (Markdown lines) from result.json's ``multistart``; empty without one."""
    from pendid.report.markdown import md_text, number

    ms = result.get("multistart")
    if not isinstance(ms, dict) or not isinstance(ms.get("optima"), list):
        return []
    lines = ["", "## Multi-start", "",
             f"{ms.get('starts')} starts ({md_text(ms.get('design'))}, seed {ms.get('seed')}), fitted "
             f"{md_text(ms.get('executor'))}: start {ms.get('best_start')} kept, cost {number(ms.get('best_cost'), 9)}; "
             f"{ms.get('reached_best')} of {ms.get('starts')} reached it (relative tolerance "
             f"{number(ms.get('cost_rtol'))}); {len(ms['optima'])} distinct optima.", ""]
    optima_list = [o for o in ms["optima"] if isinstance(o, dict)]
    names = list(optima_list[0].get("parameters", {})) if optima_list else []
    lines.append("| optimum | cost | starts | " + " | ".join(md_text(n) for n in names) + " |")
    lines.append("|---|---:|---|" + "---:|" * len(names))
    for k, o in enumerate(optima_list):
        values = o.get("parameters", {})
        lines.append(f"| {k + 1} | {number(o.get('cost'), 9)} | {', '.join(str(s) for s in o.get('starts', []))} | "
                     + " | ".join(number(values.get(n)) for n in names) + " |")
    return lines + [""]

