"""Fleets: every run identified alone for its own parameters, and the population those values form.

``identify.fleet: {parameters: [u_max]}`` in a config (:class:`pendid.config.FleetConfig`)
makes ``pendid identify`` a two-stage fit:

1. **Shared parameters.**  The config's identification on its training runs
   (:func:`pendid.identify.identify`, with its multi-start and bootstrap if
   asked): every free parameter, a fleet parameter marked ``per_run: true``
   with one value per training run (:mod:`pendid.identify.per_run`), else one
   value shared by them, validated on the config's other runs as any
   identification is.  That is the result's ``parameters``, fits and verdict.
2. **Each run alone.**  Every run of the config, training and validation (a
   ``split`` run's pieces together), is refitted for the fleet parameters
   only, every other parameter fixed at its stage-1 value, started at the
   stage-1 value (the training runs' mean), weighted as stage 1
   (:meth:`pendid.identify.Identifier.fit`, the one fitter, with the config's
   solver and shooting).  One job of :class:`pendid.executor.Executor` per
   run (:func:`fit_member`): the same bits on 1 worker, N workers or a Dask
   cluster.  Its 95 % intervals are conditional on the fixed shared values.

Then the population (:func:`population`), over the runs whose refit
converged (a run that did not is listed with its status and left out):

- mean with its 95 % interval (Student t), standard deviation, median and
  the robust spread ``1.4826 MAD`` (the standard deviation for normal data;
  ``1.2533`` times the mean absolute deviation when the MAD is 0);
- heterogeneity: Cochran's ``Q = sum w_i (x_i - xbar_w)^2`` with
  ``w_i = 1 / s_i^2``, ``s_i`` the run's 95 % half-width / 1.96, against
  chi-square with ``n - 1`` degrees of freedom: a small p says the runs differ
  by more than their own intervals allow;
- outlying runs: robust z-score ``(x - median) / (1.4826 MAD)`` beyond
  ``identify.fleet.outlier_z`` (3.5: Iglewicz and Hoaglin's modified z-score);
- drift over run order (the config's order, a ``files:`` glob in name order):
  the least-squares slope per run over the converged runs that are not
  outlying, with its 95 % Student-t interval (``n - 2`` degrees of freedom);
  significant when that interval excludes 0.

All of it is ``fleet`` in result.json, a section of the report
(:func:`fleet_lines`) and one figure (:func:`fleet_figure`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Sequence

import numpy as np

from pendid.errors import PendidError
from pendid.io import json_number as _num

__all__ = ["USED", "MAD_SCALE", "MEAN_AD_SCALE", "member_parameters", "fit_member", "population",
           "identify_fleet", "fleet_lines", "fleet_summary_lines", "fleet_figure"]

#: statuses of a run's refit whose values enter the population
USED = ("converged",)
#: 1 / Phi^-1(3/4): the MAD times this estimates a normal population's standard deviation
MAD_SCALE = 1.482602218505602
#: sqrt(pi / 2): the mean absolute deviation times this, when the MAD is 0
MEAN_AD_SCALE = 1.2533141373155001
#: the normal 97.5 % quantile: a symmetric 95 % interval's half-width over its standard deviation
Z95 = 1.959963984540054


def member_parameters(cfg, model, fixed: Sequence[float], start: dict[str, float]) -> dict:
    """The parameters of one run's refit: the fleet ones free from ``start``, every other fixed at ``fixed``.

    Parameters
    ----------
    cfg : ExperimentConfig
    model : PlantModel
    fixed : array, shape (np,)
        The stage-1 parameter vector, model order and units.
    start : dict
        Fleet parameter -> start value (model units).

    Returns
    -------
    dict
        Name -> :class:`pendid.config.ParameterConfig` for :class:`pendid.identify.Identifier`
        (a parameter tied to a fleet parameter stays tied).
    """
    from pendid.config import ParameterConfig

    names = cfg.identify.fleet.parameters
    out = {}
    for i, name in enumerate(model.parameter_names):
        pc = cfg.parameters.get(name)
        if name in names:
            out[name] = pc.model_copy(update={"per_run": False, "value": float(start[name])})
        elif pc is not None and pc.tie in names:
            out[name] = pc
        else:
            out[name] = (pc or ParameterConfig()).model_copy(
                update={"value": float(fixed[i]), "free": False, "tie": None, "per_run": False})
    return out


def fit_member(job: dict) -> dict:
    """One run refitted alone for the fleet parameters (a job of :class:`pendid.executor.Executor`).

    ``job``: ``config`` and ``sha256`` (the worker loads the config,
    :func:`pendid.identify.multistart._context`), ``index``, ``run`` (series
    name), ``fixed`` (stage-1 parameter vector), ``start`` (fleet parameter ->
    value), ``weights`` (output -> weight), ``jit``.

    Returns
    -------
    dict
        ``index``, ``run``, ``status``, ``iterations``, ``cost``, per fleet
        parameter ``values``, ``std``, ``ci95`` (model units; None when not
        computed) and ``at_bound``, ``fit`` (output -> %, the run simulated
        whole), ``fit_segments`` (multiple shooting), ``warnings``, ``error``
        (the one-line error of a refit that failed, else None).
    """
    from pendid.identify.estimator import Identifier
    from pendid.identify.multistart import _context

    cfg, model, runs, controller = _context(job)
    names = cfg.identify.fleet.parameters
    pieces = [dataclasses.replace(r, role="train") for r in runs if (r.series or r.name) == job["run"]]
    options = cfg.identify.model_copy(update={"weights": dict(job["weights"]), "fleet": None})
    est = Identifier(model, parameters=member_parameters(cfg, model, job["fixed"], job["start"]),
                     preset=cfg.preset, effects=cfg.extensions, options=options, controller=controller,
                     simulation=cfg.simulation, jit=job["jit"])
    out = {"index": job["index"], "run": job["run"], "samples": int(sum(r.n_samples for r in pieces))}
    try:
        result = est.fit(pieces).result_
    except PendidError as exc:  # this run fails; the fleet goes on
        return {**out, "status": "failed", "iterations": 0, "cost": None, "values": {}, "std": {}, "ci95": {},
                "at_bound": {}, "fit": {}, "fit_segments": None, "warnings": [], "error": str(exc)}
    idx = {n: result.parameter_names.index(n) for n in names}
    segments = result.runs[0].fit_segments if len(result.runs) == 1 else None
    return {**out, "status": result.status, "iterations": int(result.iterations), "cost": _num(result.cost),
            "values": {n: float(result.values[i]) for n, i in idx.items()},
            "std": {n: _num(result.std[i]) for n, i in idx.items()},
            "ci95": {n: [_num(result.ci95[i][0]), _num(result.ci95[i][1])] for n, i in idx.items()},
            "at_bound": {n: bool(result.at_bound[i]) for n, i in idx.items()},
            "fit": {k: _num(v) for k, v in result.fit.get("train", {}).get(job["run"], {}).items()},
            "fit_segments": None if segments is None else {k: _num(v) for k, v in segments.items()},
            "warnings": list(result.warnings), "error": None}


def _robust_spread(x: np.ndarray, median: float) -> float:
    """``1.4826 MAD`` of ``x`` about ``median``; ``1.2533`` times the mean absolute deviation when the MAD is 0."""
    dev = np.abs(x - median)
    mad = MAD_SCALE * float(np.median(dev))
    return mad if mad > 0 else MEAN_AD_SCALE * float(np.mean(dev))


def _drift(order: np.ndarray, x: np.ndarray) -> dict:
    """Least-squares slope of ``x`` over ``order`` (per run) with its 95 % Student-t interval; needs 3 runs."""
    from scipy import stats

    m = x.size
    if m < 3 or np.ptp(order) == 0:
        return {"runs": int(m), "slope": None, "ci95": None, "significant": None,
                "note": "fewer than 3 runs (or all at one position): no drift estimated"}
    k = order - order.mean()
    slope = float(k @ (x - x.mean()) / (k @ k))
    resid = x - x.mean() - slope * k
    se = math.sqrt(float(resid @ resid) / (m - 2) / float(k @ k))
    half = float(stats.t.ppf(0.975, m - 2)) * se
    lo, hi = slope - half, slope + half
    return {"runs": int(m), "slope": slope, "std": se, "ci95": [lo, hi], "significant": bool(lo > 0 or hi < 0),
            "p_value": float(2 * stats.t.sf(abs(slope) / se, m - 2)) if se > 0 else 0.0,
            "change_over_fleet": slope * float(np.ptp(order)), "through": [float(order.mean()), float(x.mean())]}


def population(order: Sequence[float], values: Sequence[float], half_widths: Sequence[float | None],
               outlier_z: float) -> dict:
    """The population of one fleet parameter over the runs whose refit converged.

    Parameters
    ----------
    order : sequence of float
        Each run's position in the fleet (0, 1, ...; the config's run order).
    values : sequence of float
        Each run's value (model units).
    half_widths : sequence of float or None
        Each run's 95 % interval half-width (model units); None or NaN when not computed.
    outlier_z : float
        The robust z-score beyond which a run is outlying.

    Returns
    -------
    dict
        ``runs``, ``mean``, ``mean_ci95``, ``std``, ``median``, ``robust_spread``,
        ``robust_z`` (per run, in the order given), ``outlying`` (their
        positions in the lists given), ``heterogeneity`` (Cochran's Q, dof, p)
        and ``drift`` (slope per run position over the runs not outlying).
    """
    from scipy import stats

    x = np.asarray(values, dtype=float)
    pos = np.asarray(order, dtype=float)
    n = x.size
    out: dict = {"runs": int(n)}
    if n == 0:
        return {**out, "mean": None, "mean_ci95": None, "std": None, "median": None, "robust_spread": None,
                "robust_z": [], "outlying": [], "heterogeneity": None, "drift": _drift(pos, x)}
    mean, median = float(x.mean()), float(np.median(x))
    std = float(x.std(ddof=1)) if n > 1 else None
    half = float(stats.t.ppf(0.975, n - 1)) * std / math.sqrt(n) if n > 1 else None
    spread = _robust_spread(x, median)
    z = (x - median) / spread if spread > 0 else np.zeros(n)
    outlying = np.abs(z) > outlier_z
    s = np.array([np.nan if h is None else h for h in half_widths], dtype=float) / Z95
    heterogeneity = None
    if n > 1 and np.all(np.isfinite(s) & (s > 0)):
        w = 1.0 / s ** 2
        q = float(w @ (x - (w @ x) / w.sum()) ** 2)
        heterogeneity = {"q": q, "dof": int(n - 1), "p_value": float(stats.chi2.sf(q, n - 1))}
    return {**out, "mean": mean, "mean_ci95": None if half is None else [mean - half, mean + half], "std": std,
            "median": median, "robust_spread": spread, "robust_z": [float(v) for v in z],
            "outlying": [int(k) for k in np.flatnonzero(outlying)], "heterogeneity": heterogeneity,
            "drift": _drift(pos[~outlying], x[~outlying])}


def _series(runs) -> list:
    """The fleet's members: the first run of each series (a split run's pieces are one), in config order."""
    first: dict = {}
    for r in runs:
        first.setdefault(r.series or r.name, r)
    return list(first.values())


def _summary(cfg, model, result, members: list[dict], firsts: list, executor) -> dict:
    """The ``fleet`` entry of result.json from the stage-1 result and the refits."""
    fleet = cfg.identify.fleet
    names = list(fleet.parameters)
    train = [r.series or r.name for r in firsts if r.role == "train"]
    shared = [n for n in result.free_names if n not in names]
    for m, r in zip(members, firsts):
        m.update(role=r.role, order=m["index"], file=str(r.file), sha256=r.sha256,
                 used=m["status"] in USED and all(m["values"].get(n) is not None for n in names),
                 robust_z={}, outlying=[])
    used = [m for m in members if m["used"]]
    pops = {}
    for name in names:
        half = [None if None in m["ci95"][name] else (m["ci95"][name][1] - m["ci95"][name][0]) / 2 for m in used]
        pop = population([m["order"] for m in used], [m["values"][name] for m in used], half, fleet.outlier_z)
        for m, z in zip(used, pop.pop("robust_z")):
            m["robust_z"][name] = z
        pop["outlying"] = [used[k]["run"] for k in pop["outlying"]]
        for run in pop["outlying"]:
            next(m for m in used if m["run"] == run)["outlying"].append(name)
        pops[name] = pop
    units = dict(zip(model.parameter_names, (p.unit for p in model.parameters)))
    return {
        "parameters": names, "units": {n: units[n] for n in names},
        "stage1": {"runs": train, "status": result.status,
                   "shared": {n: float(result.value(n)) for n in shared},
                   "start": {n: float(result.value(n)) for n in names},
                   "per_run": [n for n in names if n in result.per_run]},
        "executor": executor.describe(),
        "used_statuses": list(USED),
        "outlier_z": float(fleet.outlier_z),
        "outlier_rule": f"|robust z| > {fleet.outlier_z:g}, robust z = (value - median) / (1.4826 MAD)",
        "drift_rule": "least-squares slope per run over run order, the converged runs that are not outlying; "
                      "significant when its 95 % Student-t interval excludes 0",
        "members": members,
        "not_converged": [m["run"] for m in members if not m["used"]],
        "population": pops,
    }


def identify_fleet(cfg, model, runs, *, executor=None, controller=None, jit: bool | str = "auto",
                   log: Callable[[str], None] | None = None):
    """Identify a fleet: stage 1 (fitted on the training runs), then every run refitted alone (see the module docstring).

    Parameters
    ----------
    cfg : ExperimentConfig
        With ``identify.fleet``.
    model : PlantModel
        ``config_model(cfg, runs)``.
    runs : sequence of Run
        ``load_runs(cfg, ...)``: every run is a member of the fleet.
    executor : Executor, optional
        Where the refits (and stage 1's starts and bootstrap refits) run;
        default ``identify.executor``.  A config without a file runs them in
        this process.
    controller : Controller, optional
        A config without a file: the controller in the loop (default: the
        config's, :func:`pendid.identify.estimator.config_controller`).
    jit, log
        As for :class:`pendid.identify.Identifier`.

    Returns
    -------
    IdentificationResult
        Stage 1's result (fitted on the training runs, validated on the others) with ``fleet`` set.
    """
    from pendid import progress
    from pendid.config import check_fleet
    from pendid.executor import Executor
    from pendid.identify.estimator import config_controller
    from pendid.identify.multistart import _CONTEXTS, identify_parallel

    check_fleet(cfg, model.parameter_names)  # a config built in Python was not checked on loading
    executor = executor or Executor.from_options(cfg.identify.executor)
    stage1 = cfg.model_copy(update={"identify": cfg.identify.model_copy(update={"fleet": None})})
    # stage 1 is the config's own identification, validation runs included, so its report and verdict judge the
    # shared values on them as any identification would
    result = identify_parallel(stage1, model, list(runs), executor=executor, controller=controller, jit=jit, log=log)
    if not np.isfinite(result.cost):  # nothing was fitted: no shared values to refit the runs from
        return result
    if controller is None or cfg.path is not None:  # a worker builds the config's controller
        controller = config_controller(cfg, model)
    if cfg.path is None:  # built in Python: no file a worker could load it from
        key = ("<memory>", str(id(cfg)))
        if executor.kind != "serial":
            result.warnings.append(f"identify.fleet: a config built in Python has no file for workers to load; its "
                                   f"refits ran in this process, not {executor.describe()}")
        executor = Executor()
    else:
        key = (str(cfg.path), cfg.sha256)
    firsts = _series(runs)
    names = cfg.identify.fleet.parameters
    start = {n: float(result.value(n)) for n in names}
    jobs = [{"config": key[0], "sha256": key[1], "index": k, "run": r.series or r.name,
             "fixed": [float(v) for v in result.values], "start": start, "weights": dict(result.weights), "jit": jit}
            for k, r in enumerate(firsts)]
    if log:
        log(f"fleet: {len(jobs)} runs refitted for {', '.join(names)} {executor.describe()}")
    _CONTEXTS[key] = (cfg, model, list(runs), controller)
    try:
        with progress.phase("fleet refits", total=len(jobs), unit="runs") as ph:
            members = executor.map(fit_member, jobs)
            ph.done = len(members)
    finally:
        _CONTEXTS.pop(key, None)
    result.fleet = _summary(cfg, model, result, members, firsts, executor)
    for m in members:
        if not m["used"]:
            result.warnings.append(f"fleet: run {m['run']}: its refit did not converge ({m['status']}"
                                   + (f": {m['error']}" if m["error"] else "") + "); left out of the population")
    return result


def fleet_figure(fleet: dict, path, title: str) -> str:
    """Draw result.json's ``fleet`` (:func:`pendid.plotting.plot_fleet`) into ``path``; the file name."""
    from pendid import plotting

    members = fleet["members"]
    names = fleet["parameters"]
    nan = float("nan")

    def value(m, name):
        v = m["values"].get(name)
        return nan if v is None else v

    pops = fleet["population"]
    fig = plotting.plot_fleet(
        [m["order"] for m in members], [m["run"] for m in members],
        {n: [value(m, n) for m in members] for n in names},
        {n: [[nan if c is None else c for c in m["ci95"].get(n, [None, None])] for m in members] for n in names},
        units=fleet["units"], used=[m["used"] for m in members],
        outlying={n: [n in m["outlying"] for m in members] for n in names},
        median={n: pops[n]["median"] for n in names}, spread={n: pops[n]["robust_spread"] for n in names},
        outlier_z=float(fleet["outlier_z"]),
        drift={n: (pops[n]["drift"]["slope"], *pops[n]["drift"]["through"], pops[n]["drift"]["significant"])
               if pops[n]["drift"]["slope"] is not None else None for n in names},
        title=title,
    )
    return plotting.save(fig, path).name


def fleet_summary_lines(result: dict) -> list[str]:
    """The terminal summary's fleet lines (``pendid identify``) from result.json's ``fleet``; empty without one."""
    fleet = result.get("fleet")
    if not isinstance(fleet, dict) or not isinstance(fleet.get("members"), list):
        return []
    n, left = len(fleet["members"]), fleet["not_converged"]
    lines = [f"fleet: {n} runs refitted alone, {n - len(left)} converged"
             + (f" (left out: {', '.join(left)})" if left else "")]
    for name, pop in fleet["population"].items():
        if not pop["runs"]:
            lines.append(f"  {name}: no converged run")
            continue
        drift = pop["drift"]
        trend = ("no drift estimated" if drift["slope"] is None else
                 f"drift {drift['slope']:.4g} per run [{drift['ci95'][0]:.4g}, {drift['ci95'][1]:.4g}] "
                 f"({'' if drift['significant'] else 'not '}significant)")
        lines.append(f"  {name}: median {pop['median']:.6g}, 1.4826 MAD {pop['robust_spread']:.4g} "
                     f"{fleet['units'].get(name, '')}; outlying: {', '.join(pop['outlying']) or 'none'}; {trend}")
    return lines


def _interval(ci) -> str:
    from pendid.report.markdown import number

    return f"[{number(ci[0])}, {number(ci[1])}]" if isinstance(ci, list) and len(ci) == 2 else "–"


def _population_lines(fleet: dict) -> list[str]:
    """The population table: one row per fleet parameter."""
    from pendid.report.markdown import md_text, number

    lines = ["| parameter | runs | mean [95 %] | std | median | 1.4826 MAD | heterogeneity Q (dof, p) | "
             "drift per run [95 %] | drift | outlying runs |", "|---|---:|---|---:|---:|---:|---|---|---|---|"]
    for name, pop in fleet["population"].items():
        het, drift = pop.get("heterogeneity"), pop.get("drift") or {}
        q = f"{number(het['q'])} ({het['dof']}, p = {number(het['p_value'], 2)})" if het else "–"
        verdict = ("significant" if drift.get("significant") else "not significant") \
            if drift.get("significant") is not None else "–"
        lines.append(f"| {md_text(name)} [{md_text(fleet['units'].get(name, ''))}] | {pop['runs']} | "
                     f"{number(pop['mean'])} {_interval(pop['mean_ci95'])} | {number(pop['std'])} | "
                     f"{number(pop['median'])} | {number(pop['robust_spread'])} | {q} | "
                     f"{number(drift.get('slope'))} {_interval(drift.get('ci95'))} | {verdict} | "
                     f"{', '.join(md_text(r) for r in pop['outlying']) or 'none'} |")
    return lines


def _member_lines(fleet: dict) -> list[str]:
    """The runs' table: status, each value with its interval and robust z, the fit."""
    from pendid.report.markdown import md_text, number, percent

    names = fleet["parameters"]
    lines = ["| # | run | role | status | " + " | ".join(f"{md_text(n)} ± 95 % | z" for n in names)
             + " | fit % | outlying |", "|---:|---|---|---|" + "---|---:|" * len(names) + "---|---|"]
    for m in fleet["members"]:
        cells = []
        for n in names:
            ci = m["ci95"].get(n) or [None, None]
            half = None if None in ci else (ci[1] - ci[0]) / 2
            cells.append(f"{number(m['values'].get(n), 5)} ± {number(half, 2)}")
            cells.append(number(m["robust_z"].get(n), 3))
        fits = m.get("fit_segments") or m.get("fit") or {}
        fit = ", ".join(f"{md_text(k)} {percent(v)}" for k, v in fits.items()) or "–"
        if m.get("fit_segments"):
            fit += " (segments)"
        status = md_text(m["status"]) + ("" if m["used"] else " (left out)")
        lines.append(f"| {m['order']} | {md_text(m['run'])} | {md_text(m['role'])} | {status} | "
                     + " | ".join(cells) + f" | {fit} | {', '.join(md_text(n) for n in m['outlying']) or ''} |")
    return lines


def fleet_lines(result: dict) -> list[str]:
    """The report's fleet section (Markdown lines) from result.json's ``fleet``; empty without one."""
    from pendid.report.markdown import md_text, number

    fleet = result.get("fleet")
    if not isinstance(fleet, dict) or not isinstance(fleet.get("members"), list):
        return []
    s1 = fleet["stage1"]
    members = fleet["members"]
    shared = ", ".join(f"{md_text(n)} = {number(v)}" for n, v in s1["shared"].items()) or "none free"
    left = fleet["not_converged"]
    lines = ["", "## Fleet", "",
             f"{len(members)} runs, each refitted alone for {', '.join(md_text(n) for n in fleet['parameters'])} "
             f"{md_text(fleet['executor'])}, every other parameter fixed at the joint fit on the "
             f"{len(s1['runs'])} training runs (shared: {shared}; status {md_text(s1['status'])}); each refit "
             "started at the training runs' value. A run's interval is conditional on the shared values. "
             f"{len(members) - len(left)} of {len(members)} refits converged; the population is theirs"
             + (f"; left out: {', '.join(md_text(r) for r in left)}." if left else "."), "",
             f"Outlying: {md_text(fleet['outlier_rule'])}. Drift: {md_text(fleet['drift_rule'])}. Heterogeneity: "
             "Cochran's Q of the values weighted by their intervals against chi-square (a small p: the runs differ "
             "by more than their intervals allow).", ""]
    lines += _population_lines(fleet) + [""] + _member_lines(fleet)
    return lines + [""]
