"""Bootstrap intervals: the fit repeated on resampled data, its spread beside the covariance intervals.

``identify.bootstrap: B`` in a config refits the model ``B`` times after the
identification, each time on a resample of the training data drawn with
replacement (``numpy.random.default_rng(identify.seed)``):

- over the training runs, when there are two or more (a run drawn twice is
  fitted twice, as ``<name>#<k>``);
- over :data:`PIECES` consecutive pieces of the training run when there is
  one (:func:`pendid.data.split_run`, which may join a short last piece to
  the one before; each piece simulated from its own initial state, as a
  config's ``split`` does).  Those pieces are a problem other than the whole
  run's, so their fit on every piece once is reported too (``pieces_fit``):
  the value the bootstrap spreads around.

Each refit starts from the estimate and is a fit of
:meth:`pendid.identify.Identifier.fit_values`, a job of
:class:`pendid.executor.Executor` (the job names the runs or pieces drawn;
a worker rebuilds them from the config), so the intervals are the same on
every backend.  Reported (``bootstrap`` in result.json and the report): per
free parameter, the standard deviation of the refits and the 2.5 and 97.5
percentiles, beside the covariance interval of the fit.
"""

from __future__ import annotations

import dataclasses
import math
import numpy as np

from pendid.errors import ConfigError, PendidError

__all__ = ["PIECES", "resamples", "fit_resample", "bootstrap", "bootstrap_lines"]

#: pieces a single training run is cut into for resampling
PIECES = 8


def resamples(m: int, n: int, seed: int) -> list[list[int]]:
    """``n`` draws of ``m`` indices out of ``m``, with replacement (each draw sorted)."""
    rng = np.random.default_rng(seed)
    return [sorted(int(i) for i in rng.integers(0, m, size=m)) for _ in range(n)]


def _pieces(cfg, model, run) -> list:
    """The one training run cut into :data:`PIECES` pieces (its config entry says how its initial state is found)."""
    from pendid.data import split_run

    for i, rc in enumerate(cfg.runs):
        if rc.display_name == (run.series or run.name):
            length = run.n_samples * run.dt / PIECES
            return split_run(run, rc, model, length, f"{cfg.path}: identify.bootstrap (runs[{i}] in {PIECES} pieces)")
    raise ConfigError(f"identify.bootstrap: one training run ({run.name!r}) is resampled in pieces, which needs "
                      "its config entry (runs:); give two or more training runs, or load it from a config")


def _drawn(context: tuple, job: dict) -> list:
    """The training runs (or pieces) a job draws, duplicates renamed ``<name>#<k>``."""
    cfg, model, runs, _ = context
    train = [r for r in runs if r.role == "train"]
    pool = train if job["over"] == "runs" else _pieces(cfg, model, train[0])
    return [dataclasses.replace(pool[i], name=f"{pool[i].name}#{k}", role="train") for k, i in enumerate(job["draw"])]


def fit_resample(job: dict) -> dict:
    """One bootstrap refit (an :class:`~pendid.executor.Executor` job): ``index``, ``values`` (None if it failed)."""
    from pendid.identify.multistart import _context, _estimator

    context = _context(job)
    est = _estimator(context, job["start"], jit=job["jit"])
    try:
        values, _ = est.fit_values(_drawn(context, job))
    except PendidError as exc:
        return {"index": job["index"], "values": None, "error": str(exc)}
    ev = est.outcome_.evaluation
    if ev is None or not math.isfinite(ev.cost):
        return {"index": job["index"], "values": None, "error": est.outcome_.status}
    return {"index": job["index"], "values": np.asarray(values, dtype=float), "error": None}


def bootstrap(context: tuple, result, jobs_key: tuple, executor, *, jit, log=None) -> dict:
    """The ``bootstrap`` entry of result.json: ``identify.bootstrap`` refits from ``result``'s estimate.

    ``context`` is (cfg, model, runs, controller) and ``jobs_key`` its key in
    :mod:`pendid.identify.multistart`'s worker contexts (registered there by the caller).
    """
    cfg, model, runs, _ = context
    options = cfg.identify
    train = [r for r in runs if r.role == "train"]
    over = "runs" if len(train) > 1 else "segments"
    pieces = len(train) if over == "runs" else len(_pieces(cfg, model, train[0]))
    draws = resamples(pieces, options.bootstrap, options.seed)
    names = list(result.free_names)
    idx = [result.parameter_names.index(n) for n in names]
    start = {n: float(result.values[i]) for n, i in zip(names, idx)}
    if over == "segments":  # the pieces fitted once each: the problem the refits resample (not the run's fit)
        draws = [list(range(pieces))] + draws
    jobs = [{"config": jobs_key[0], "sha256": jobs_key[1], "index": k, "over": over, "draw": d, "start": start,
             "jit": jit} for k, d in enumerate(draws)]
    if log:
        log(f"bootstrap: {len(jobs)} refits over {over}, fitted {executor.describe()}")
    fits = executor.map(fit_resample, jobs)
    reference = None
    if over == "segments":
        reference, fits = fits[0], fits[1:]
        for f in fits:
            f["index"] -= 1
    good = np.array([f["values"][idx] for f in fits if f["values"] is not None]).reshape(-1, len(idx))
    entry = {
        "resamples": len(fits), "over": over if over == "runs" else f"{pieces} pieces of run {train[0].name}",
        "seed": int(options.seed), "executor": executor.describe(), "fitted": int(good.shape[0]),
        "failed": [{"resample": f["index"], "error": f["error"]} for f in fits if f["values"] is None],
        "parameters": {},
    }
    if reference is not None:
        entry["pieces_fit"] = (None if reference["values"] is None else
                               {n: float(reference["values"][i]) for n, i in zip(names, idx)})
    if good.shape[0] >= 2:
        lo, hi = np.percentile(good, [2.5, 97.5], axis=0)
        std = good.std(axis=0, ddof=1)
        entry["parameters"] = {n: {"std": float(std[k]), "ci95": [float(lo[k]), float(hi[k])]}
                               for k, n in enumerate(names)}
    else:
        result.warnings.append(f"bootstrap: {good.shape[0]} of {len(fits)} refits succeeded; no intervals")
    return entry


def bootstrap_lines(result: dict) -> list[str]:
    """The report's bootstrap table (Markdown lines) from result.json's ``bootstrap``; empty without one."""
    from pendid.report.markdown import md_text, number

    bs = result.get("bootstrap")
    if not isinstance(bs, dict) or not isinstance(bs.get("parameters"), dict):
        return []
    params = result.get("parameters") if isinstance(result.get("parameters"), dict) else {}
    lines = ["", "## Bootstrap intervals", "",
             f"{bs.get('fitted')} of {bs.get('resamples')} refits on resamples over {md_text(bs.get('over'))} "
             f"(seed {bs.get('seed')}), fitted {md_text(bs.get('executor'))}, each from the estimate."]
    pieces = bs.get("pieces_fit") if isinstance(bs.get("pieces_fit"), dict) else None
    if "pieces_fit" in bs:
        lines[-1] += (" Each piece is simulated from its own initial state, a problem other than the whole run's: "
                      "the column *pieces fit* is its fit on every piece once, the value the bootstrap spreads around.")
    lines += ["",
             "| parameter | value | 95 % (covariance) | 95 % (bootstrap) | std (bootstrap) |"
             + (" pieces fit |" if pieces is not None else ""),
             "|---|---:|---|---|---:|" + ("---:|" if pieces is not None else "")]
    for name, b in bs["parameters"].items():
        p = params.get(name) if isinstance(params.get(name), dict) else {}
        ci = p.get("ci95") if isinstance(p.get("ci95"), list) and len(p.get("ci95")) == 2 else [None, None]
        bci = b.get("ci95") if isinstance(b, dict) and isinstance(b.get("ci95"), list) else [None, None]
        lines.append(f"| {md_text(name)} | {number(p.get('value'))} | [{number(ci[0])}, {number(ci[1])}] | "
                     f"[{number(bci[0])}, {number(bci[1])}] | {number(b.get('std') if isinstance(b, dict) else None)} |"
                     + (f" {number(pieces.get(name))} |" if pieces is not None else ""))
    return lines + [""]
