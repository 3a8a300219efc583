"""Parameters fitted per run: each series' value with its intervals, the mean, and the validation runs' own values.

A free parameter marked ``per_run: true`` (an input offset, a gain, anything
that differs between experiments) has one entry of the decision vector per
training series (:class:`pendid.identify.problem.Problem`).  What comes out:

- per training series: its value with both 95 % intervals, from the
  covariance of all entries (:func:`training_entries`);
- the parameter's one value, ``values`` in the result and ``value`` in
  ``result.json``: the mean over the training series, with the interval of
  that mean (:func:`mean_weights`, :func:`pendid.identify.uncertainty.combination_intervals`);
  it is what a run with no value of its own uses;
- per validation series: its own value, re-estimated on that series with
  every shared parameter fixed at its identified value (and the initial
  states estimated as asked), through the same fitter and with the same
  intervals (:func:`validation_refits`).  That is what MATLAB's
  ``findstates`` does for initial states: a validation run then tests the
  shared parameters, the part of the model that carries over, as an
  estimated initial state does; its fit is not a pure prediction of the
  per-run value.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from pendid.identify.parameters import ParameterSet
from pendid.identify.problem import Problem
from pendid.identify.solvers import gauss_newton
from pendid.identify.uncertainty import Uncertainty, problem_uncertainty

if TYPE_CHECKING:  # pragma: no cover
    from pendid.identify.estimator import Identifier

__all__ = ["mean_weights", "training_entries", "validation_refits", "series_groups"]

#: solver statuses after which a validation refit is used
USABLE = ("converged", "iteration limit", "step too small")

_KEYS = ("std", "ci95", "std_gn", "ci95_gn", "std_robust", "ci95_robust")


def mean_weights(problem: Problem) -> np.ndarray:
    """``(n_free, n_q)`` weights: a shared parameter's entry, or the mean of a per-run parameter's copies."""
    A = np.zeros((problem.params.n_free, problem.n_q))
    A[problem.q_free, np.arange(problem.n_q)] = 1.0
    return A / A.sum(axis=1, keepdims=True)


def _entry(role: str, value: float, unc: Uncertainty | None, k: int) -> dict:
    """One series' value of a per-run parameter with its intervals (entry ``k`` of ``unc``; NaN without)."""
    out: dict = {"role": role, "value": float(value)}
    for key in _KEYS:
        arr = None if unc is None else getattr(unc, key)
        if arr is None:
            out[key] = np.full(2, np.nan) if key.startswith("ci95") else float("nan")
        else:
            out[key] = np.array(arr[k], dtype=float) if key.startswith("ci95") else float(arr[k])
    out["at_bound"] = bool(unc.at_bound[k]) if unc is not None else False
    return out


def training_entries(problem: Problem, q: np.ndarray, unc: Uncertainty | None) -> dict[str, dict[str, dict]]:
    """Per-run parameter -> training series -> value and intervals (``q``: the problem's entries, physical)."""
    out: dict[str, dict[str, dict]] = {}
    params = problem.params
    for name in params.per_run:
        copies = np.flatnonzero(problem.q_free == params.free.index(name))
        out[name] = {series: _entry("train", q[k], unc, k) for series, k in zip(problem.series, copies)}
    return out


def series_groups(runs, by_series: bool) -> list[list]:
    """The runs grouped by series (a ``split`` run's pieces together), or one run per group."""
    if not by_series:
        return [[run] for run in runs]
    groups: dict[str, list] = {}
    for run in runs:
        groups.setdefault(run.series or run.name, []).append(run)
    return list(groups.values())


def validation_refits(est: "Identifier", params: ParameterSet, p: np.ndarray, runs, weights,
                      warnings: list[str]) -> tuple[dict, dict, dict]:
    """Initial states and per-run parameters of the validation ``runs``, the identified parameters ``p`` fixed.

    Each validation series is fitted alone by the identifier's fitter
    (Gauss-Newton, single shooting), its per-run parameters started at the
    training mean (in ``p``).  Without per-run parameters only the initial
    states of each run are estimated; without either nothing is.

    Returns
    -------
    loop0 : dict
        Run name -> estimated initial loop state (plant, then controller state).
    run_p : dict
        Run name -> the full parameter vector it is simulated with.
    entries : dict
        Per-run parameter -> validation series -> value and intervals.
    """
    opts = est.options
    loop0: dict = {}
    run_p: dict = {}
    entries: dict = {name: {} for name in params.per_run}
    if not (params.per_run or opts.estimate_initial_state) or not runs:
        return loop0, run_p, entries
    fixed = params.refit(p, params.per_run)
    units = [par.unit for par in est.model.parameters]
    what = "initial state" + (" and per-run parameters" if params.per_run else "")
    for group in series_groups(runs, bool(params.per_run)):
        prob = Problem.build(
            est.model, fixed, group, weights=weights, estimate_initial_state=opts.estimate_initial_state,
            shooting="single", controller=est.controller, method=est.simulation.integrator,
            substeps=est.simulation.substeps, jit=est.jit,
        )
        # the linearisation at the estimate serves the per-run parameters' intervals only
        res = gauss_newton(prob, prob.initial_z(), max_iterations=opts.max_iterations, tolerance=opts.tolerance,
                           final_jacobian=bool(params.per_run))
        series = group[0].series or group[0].name
        if res.status not in USABLE:
            kept = "the data's" + (" and the training runs' mean" if params.per_run else "")
            warnings.append(f"run {series}: {what} not estimated ({res.status}); using {kept}")
            continue
        q, x0s, _ = prob.unpack(res.z)
        for k, s in enumerate(prob.runs):
            loop0[s.run.name] = x0s[k]
        run_p.update(prob.run_parameters(q))
        if not params.per_run:
            continue
        unc = None
        ev = res.evaluation
        if ev is not None and ev.lin is not None and np.all(np.isfinite(ev.r)):
            try:
                unc = problem_uncertainty(prob, ev, q, units)
            except (RuntimeError, np.linalg.LinAlgError) as exc:
                warnings.append(f"run {series}: intervals of its per-run parameters not computed: {exc}")
        for k, j in enumerate(prob.q_free):
            entries[fixed.free[j]][series] = _entry("validation", q[k], unc, k)
    return loop0, run_p, entries
