"""Candidate refits as jobs of :class:`pendid.executor.Executor`: in this process, on worker processes or on Dask.

A step of the search (:func:`pendid.diagnose.engine.search`) refits its
candidates in rounds; every refit of a round extends the same rung with one
candidate, so the refits are independent.  In this process (``workers: 1``,
the default) they run one after the other, each only when the round still
needs it (a candidate with far less evidence than one already kept is not
refitted).  On worker processes (``pendid diagnose --workers N``) or a Dask
cluster (``--scheduler``) every candidate of the round is refitted at once,
and the round's decisions are then taken in the same order from the same
fits; a refit the round turns out not to need is computed and dropped.  The
diagnosis is the same, to the last bit, on 1 or N workers
(``tests/diagnose/test_jobs.py``).

A job is plain data, no CasADi object crosses a process boundary: the
config, the runs, whether the base model carries the runs' effect scale
(:func:`pendid.config.config_model` with the runs, as ``pendid diagnose``
builds it), the diagnosis' ``jit`` option, the rung being extended (a
:class:`~pendid.diagnose.refit.Fit` without its model) and the candidate
with its start values.  A worker rebuilds the model, the controller and the
context once per process (:data:`_CONTEXTS`), the rung's model by applying
its effects in the order the search added them, and returns the refit
without its model; this process puts the candidate's model back (the same
object its own refit would have built: effects are applied once per model,
:func:`pendid.effects.apply_effects`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import pickle
from typing import TYPE_CHECKING

import numpy as np

from pendid.errors import PendidError

if TYPE_CHECKING:  # pragma: no cover
    from pendid.diagnose.config import DiagnoseConfig
    from pendid.diagnose.engine import Candidate
    from pendid.diagnose.refit import Context, Fit
    from pendid.executor import Executor

__all__ = ["REFIT_ERRORS", "job_source", "refit_start", "refit_candidate", "refit_job", "refit_round"]

#: the errors a candidate's refit may end with: the candidate is reported as failed, the search goes on
REFIT_ERRORS = (PendidError, RuntimeError, np.linalg.LinAlgError, ValueError)

#: a worker process's (key -> Context), built once per diagnosis it serves
_CONTEXTS: dict[str, "Context"] = {}


def _best_start(ctx: "Context", current: "Fit", cand: "Candidate") -> dict:
    """The refit start of ``cand``: of its variants' linearised starts, the one that simulates best (training SSE)."""
    from pendid.diagnose.refit import residual_groups, reconcile_x0, simulate_fit
    from pendid.effects import apply_effects, effect_info

    options = [s for s in cand.score.starts if s] or [dict(cand.score.start)]
    if len(options) == 1:
        return dict(options[0])
    model = apply_effects(current.model, [cand.name])
    info = effect_info(cand.name, current.model)
    best, best_sse = dict(options[0]), np.inf
    for start in options:
        values = np.concatenate([current.values, [start.get(q.name, q.nominal) for q in info.parameters]])
        try:
            y_sim = simulate_fit(ctx, model, values, reconcile_x0(ctx, model, values, current.x0), ctx.train)
        except (RuntimeError, ValueError):
            continue
        sse = float(sum(g[3] for g in residual_groups(model, ctx.train, y_sim, ctx.weights)))
        if np.isfinite(sse) and sse < best_sse:
            best, best_sse = dict(start), sse
    return best


def refit_start(ctx: "Context", current: "Fit", cand: "Candidate", opts: "DiagnoseConfig") -> tuple[dict, bool]:
    """Start values of ``cand``'s refit and whether to refit from the config's start values."""
    from pendid.diagnose.keep import SIGN_KINDS
    from pendid.effects import effect_info

    info = effect_info(cand.name, current.model)
    if info.kind in SIGN_KINDS:
        starts = {info.parameter_names[0]: -1.0}  # the discrete alternative: reversed
    else:
        starts = _best_start(ctx, current, cand)
    starts.update(opts.starts.get(cand.name, {}))
    for q in info.parameters:
        starts.setdefault(q.name, q.nominal)
    if opts.friction_width != "free":
        asked = opts.starts.get(cand.name, {})
        for name in info.smoothing:  # a friction's width: fixed unless asked for (every name in starts is freed)
            if name not in asked:
                starts.pop(name, None)
    # a base fitted to reversed data is far off (a fit below 50 %): a reversed sign is then refitted
    # from the config's start values rather than from the current estimates
    from_start = info.kind in SIGN_KINDS and min(current.mean_fit("train").values(), default=0.0) < 50.0
    return starts, from_start


def refit_candidate(ctx: "Context", current: "Fit", name: str, starts: dict, from_start: bool) -> tuple:
    """``(fit, error)`` of one candidate's refit in this process: the :class:`Fit`, or None and the error's first line."""
    from pendid.diagnose.refit import refit

    try:
        return refit(ctx, current, name, starts, from_start=from_start), ""
    except REFIT_ERRORS as exc:
        return None, str(exc).splitlines()[0][:200]


def job_source(ctx: "Context") -> dict | None:
    """What a worker needs to rebuild ``ctx`` (config, runs, scale, jit, a key), or None when it cannot.

    None when the context has no config or its base model is neither the
    config's model nor the config's model scaled by the runs (a model built
    in Python some other way): the refits then stay in this process.
    """
    from pendid.config import config_model

    cfg = ctx.config
    if cfg is None or ctx.base_model is None:
        return None
    scaled = None
    for flag in (False, True):
        if _same_model(ctx.base_model, config_model(cfg, ctx.runs if flag else None)):
            scaled = flag
            break
    if scaled is None:
        return None
    source = {"cfg": cfg, "runs": ctx.runs, "scaled": scaled, "jit": ctx.jit, "refit_iterations": ctx.refit_iterations}
    source["key"] = hashlib.sha256(pickle.dumps(source)).hexdigest()
    return source


def _same_model(a, b) -> bool:
    """Same rig, effects and parameter table (names, nominal values, bounds)."""
    if a is b:
        return True
    if a.name != b.name or list(a.effects) != list(b.effects) or a.parameter_names != b.parameter_names:
        return False
    table = lambda m: np.array([[q.nominal, q.lower, q.upper] for q in m.parameters], dtype=float)  # noqa: E731
    return bool(np.array_equal(table(a), table(b)))


def _worker_context(source: dict) -> "Context":
    """The job's context, rebuilt as :func:`pendid.diagnose.diagnosis.make_context` built it (once per process)."""
    key = source["key"]
    if key not in _CONTEXTS:
        from pendid.config import config_model
        from pendid.diagnose.config import DiagnoseConfig
        from pendid.diagnose.diagnosis import make_context

        cfg, runs = source["cfg"], source["runs"]
        model = config_model(cfg, runs if source["scaled"] else None)
        _CONTEXTS.clear()  # one diagnosis at a time per worker: keep one context
        options = DiagnoseConfig(jit=source["jit"], refit_iterations=source["refit_iterations"] or 1)
        ctx = make_context(cfg, model, runs, options)
        _CONTEXTS[key] = dataclasses.replace(ctx, refit_iterations=source["refit_iterations"])
    return _CONTEXTS[key]


def refit_job(job: dict) -> dict:
    """One candidate's refit (a job of :class:`~pendid.executor.Executor`): ``{"fit": Fit without model, "error": str}``."""
    from pendid.effects import apply_effects

    ctx = _worker_context(job["source"])
    model = ctx.base_model
    for effect in job["current"].effects:  # the rung's model, built as the search built it: one effect at a time
        model = apply_effects(model, [effect])
    current = dataclasses.replace(job["current"], model=model)
    fit, error = refit_candidate(ctx, current, job["name"], job["starts"], job["from_start"])
    return {"fit": None if fit is None else dataclasses.replace(fit, model=None), "error": error}


def refit_round(ctx: "Context", current: "Fit", opts: "DiagnoseConfig", batch: list["Candidate"],
                executor: "Executor | None", source: dict | None) -> dict[str, tuple]:
    """Every candidate of ``batch`` refitted at once on the executor's workers: name -> ``(fit, error)``.

    Empty when the refits run in this process (no executor, one worker, or no
    ``source`` to rebuild the context from): the round then refits each
    candidate when it needs it.
    """
    from pendid.effects import apply_effects

    if executor is None or executor.kind == "serial" or source is None or not batch:
        return {}
    shipped = dataclasses.replace(current, model=None)
    jobs = []
    for cand in batch:
        starts, from_start = refit_start(ctx, current, cand, opts)
        jobs.append({"source": source, "current": shipped, "name": cand.name, "starts": starts,
                     "from_start": from_start})
    out = {}
    for cand, res in zip(batch, executor.map(refit_job, jobs)):
        fit = res["fit"]
        if fit is not None:
            fit = dataclasses.replace(fit, model=apply_effects(current.model, [cand.name]))
        out[cand.name] = (fit, res["error"])
    return out
