"""Intervals and fits of a prediction-error estimate: the inverse Fisher information, the noise, the one-step fit.

The covariance of a maximum-likelihood estimate is the inverse of the Fisher
information of the innovations at the optimum
(:meth:`pendid.identify.prediction_error.LikelihoodProblem.fisher_information`);
beside it the robust (sandwich) covariance ``H^-1 J H^-1``, ``J`` the sum of
the outer products of every sample's gradient of the NLL
(:meth:`~pendid.identify.prediction_error.LikelihoodProblem.score_parts`; the
innovations are a martingale difference sequence under the model, so no lag
terms: White 1982), which holds when the model or its noise is misspecified.
Both are restricted to the entries not at a bound; a direction with no
information (a noise far below the others) is left out by the pseudo-inverse,
and a parameter in such a direction is reported undetermined.  The entries are
mapped to the identifier's per-parameter arrays (:func:`likelihood_intervals`)
with the same flags as the simulation error method's
(:mod:`pendid.identify.uncertainty`).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy import stats

from pendid.data import Run
from pendid.identify.parameters import ParameterSet
from pendid.identify.prediction_error import NOISE_AT_BOUND, NOISE_DECADES, LikelihoodProblem
from pendid.identify.uncertainty import Uncertainty, _bound_and_correlation_warnings
from pendid.metrics import fit_percent
from pendid.models.base import PlantModel

__all__ = ["likelihood_uncertainty", "likelihood_intervals", "prediction_fits"]


def likelihood_uncertainty(problem: LikelihoodProblem, z: np.ndarray, values: np.ndarray,
                           units: list[str]) -> tuple[Uncertainty, dict]:
    """Intervals from the inverse Fisher information of the innovations at the optimum ``z``.

    Entries at a bound are held fixed (their rows and columns left out of the
    inversion): a noise variance pushed to its floor says the data see no
    such noise, and its curvature there is zero.

    Parameters
    ----------
    problem : LikelihoodProblem
    z : ndarray, shape (n_z,)
        The estimate, scaled.
    values : ndarray, shape (n_q,)
        The parameter entries at ``z``, physical units.
    units : list of str
        Unit of every model parameter (model order).

    Returns
    -------
    unc : Uncertainty
        Of the parameter entries (``lead``: ``likelihood``, the inverse Fisher
        information; ``std_robust`` / ``ci95_robust``: the sandwich
        ``H^-1 J H^-1`` with ``J = sum_k g_k g_k'`` over the per-sample
        gradients of the NLL, :meth:`LikelihoodProblem.score_parts`, which
        holds when the noise model is wrong as well).
    noise : dict
        ``name -> {value, ci95, unit, free, at_bound}`` of every noise standard deviation.
    """
    nq, n = problem.n_q, problem.n_z
    lb, ub = problem.bounds()
    # a parameter within 1e-6 of its range, a log-variance within NOISE_AT_BOUND of its bound
    tol = np.concatenate([1e-6 * (ub - lb)[:nq], np.full(n - nq, NOISE_AT_BOUND)])
    at_bound = (np.abs(z - lb) <= tol) | (np.abs(ub - z) <= tol)
    cov, cov_r, blind, warnings = _information_covariances(problem, z, at_bound)
    dof = max(problem.n_residuals - n, 1)
    tq = float(stats.t.ppf(0.975, dof))
    sd_scaled = np.where(blind, np.inf, np.sqrt(np.clip(np.nan_to_num(np.diag(cov)), 0.0, None)))
    scale = problem.q_scale
    Cq = cov[:nq, :nq] * np.outer(scale, scale)
    std = sd_scaled[:nq] * scale
    values = np.asarray(values, dtype=float)
    ci = np.column_stack([values - tq * std, values + tq * std])
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = Cq / np.outer(std, std)
    corr[~np.isfinite(corr)] = np.nan
    np.fill_diagonal(corr, 1.0)
    free_idx = problem.params.free_index
    q_units = [units[free_idx[j]] for j in problem.q_free]
    flags, more = _bound_and_correlation_warnings(values, problem.q_lower, problem.q_upper, corr,
                                                  list(problem.q_names), q_units)
    std_r = np.where(blind[:nq], np.inf, np.sqrt(np.clip(np.nan_to_num(np.diag(cov_r)[:nq]), 0.0, None))) * scale
    unc = Uncertainty(covariance=Cq, std=std, ci95=ci, correlation=corr, at_bound=flags,
                      residual_variance=float("nan"), group_variance={}, dof=dof, t_quantile=tq,
                      warnings=warnings + more, lead="likelihood", std_robust=std_r,
                      ci95_robust=np.column_stack([values - tq * std_r, values + tq * std_r]),
                      covariance_robust=cov_r[:nq, :nq] * np.outer(scale, scale))
    return unc, _noise_entries(problem, z, sd_scaled, tq, at_bound, blind)


def _information_covariances(problem: LikelihoodProblem, z: np.ndarray,
                             at_bound: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """The inverse Fisher information and the sandwich covariance of the entries at ``z``, scaled.

    Parameters
    ----------
    problem : LikelihoodProblem
    z : ndarray, shape (n_z,)
        The estimate, scaled.
    at_bound : ndarray of bool, shape (n_z,)
        Entries at a bound: held fixed, their rows and columns 0.

    Returns
    -------
    cov : ndarray, shape (n_z, n_z)
        The pseudo-inverse of the Fisher information ``H`` over the entries not at a bound (scaled ``z`` units).
    cov_robust : ndarray, shape (n_z, n_z)
        The sandwich ``H^-1 J H^-1``, ``J`` the outer products of the per-sample scores.
    blind : ndarray of bool, shape (n_z,)
        Entries in a direction the innovations do not determine: their rows and columns NaN.
    warnings : list of str
    """
    n = problem.n_z
    grads, H = problem.score_parts(z)
    keep = np.flatnonzero(~at_bound)
    cov = np.full((n, n), np.nan)
    cov_r = np.full((n, n), np.nan)  # the sandwich H^-1 J H^-1, J the outer products of the per-sample scores
    warnings: list[str] = []
    blind = np.zeros(n, dtype=bool)
    if keep.size and np.all(np.isfinite(H[np.ix_(keep, keep)])) and np.all(np.isfinite(grads[:, keep])):
        # the pseudo-inverse: a direction with no information (a noise far below the others) is left out
        lam, V = np.linalg.eigh(H[np.ix_(keep, keep)])
        ok = lam > 1e-10 * max(float(lam.max()), 1e-300)
        Hinv = (V[:, ok] / lam[ok]) @ V[:, ok].T
        cov[np.ix_(keep, keep)] = Hinv
        G = grads[:, keep]
        cov_r[np.ix_(keep, keep)] = Hinv @ (G.T @ G) @ Hinv
        for vec in V[:, ~ok].T:  # what the innovations do not determine
            blind[keep[np.abs(vec) > 0.1 * np.max(np.abs(vec))]] = True
    elif keep.size:
        warnings.append("the Fisher information of the innovations is not finite at the estimate: no intervals")
        blind[keep] = True
    for c in (cov, cov_r):
        c[at_bound, :] = 0.0
        c[:, at_bound] = 0.0
        c[blind, :] = np.nan
        c[:, blind] = np.nan
    for j in np.flatnonzero(blind[:problem.n_q]):
        warnings.append(f"{problem.q_names[j]} is not determined by the innovations of these runs (no information "
                        f"in its direction): its interval is unbounded")
    return cov, cov_r, blind, warnings


def _noise_entries(problem: LikelihoodProblem, z: np.ndarray, sd_scaled: np.ndarray, tq: float,
                   at_bound: np.ndarray, blind: np.ndarray) -> dict:
    """Every noise standard deviation at ``z`` with its 95 % interval: ``name -> {value, ci95, unit, free, at_bound}``.

    ``sd_scaled`` is the standard deviation of every entry of ``z`` (a noise's: of its
    log-variance), ``tq`` the t quantile of the intervals; a free noise also says
    whether it is ``determined`` (not ``blind``).
    """
    noise = {}
    log_noise = problem.noise(z)
    k = problem.n_q
    for j, name in enumerate(problem.noise_names):
        entry = {"value": float(np.exp(0.5 * log_noise[j])), "unit": problem.noise_units[j],
                 "free": bool(problem.noise_free[j]), "at_bound": False, "ci95": None}
        if problem.noise_free[j]:
            half = tq * sd_scaled[k]  # the interval of the log-variance, mapped to the standard deviation
            if np.isfinite(half):
                entry["ci95"] = [float(np.exp(0.5 * (z[k] - half))), float(np.exp(0.5 * (z[k] + half)))]
            entry["at_bound"] = bool(at_bound[k])
            entry["determined"] = not bool(blind[k])
            k += 1
        noise[name] = entry
    return noise


def prediction_fits(problem: LikelihoodProblem, z: np.ndarray, runs: Sequence[Run]) -> dict[str, dict[str, float]]:
    """Run name -> output -> fit percent of the filter's one-step predictions ``h(x[k|k-1])`` with the estimate."""
    out = {}
    for run in runs:
        kf = problem.filters(z, [run]).get(run.name)
        if kf is None:
            continue
        try:
            res = kf.filter(run.y, run.u, x0=run.x0, t=run.t)
        except RuntimeError:
            continue
        out[run.name] = {name: float(fit_percent(res.y[:, j], res.y_pred[:, j]))
                         for j, name in enumerate(res.output_names)}
    return out


def likelihood_intervals(model: PlantModel, problem: LikelihoodProblem, params: ParameterSet, z: np.ndarray,
                         q: np.ndarray, units: list[str], warnings: list[str], *, finite: bool) -> dict:
    """The identifier's uncertainty entries (per model parameter) from :func:`likelihood_uncertainty`.

    The same keys as the simulation error method's (``std``, ``ci95``,
    ``at_bound``, ``cov``, ``corr``, ``s2``, ``dof``, ``group_var``,
    ``intervals``, ``per_run``) and ``noise``; NaN intervals when the
    likelihood at the estimate is not finite.  Problems go to ``warnings``.
    """
    free_idx = params.free_index
    nq = problem.n_q
    out = {
        "std": np.full(model.np_, np.nan), "ci95": np.full((model.np_, 2), np.nan),
        "at_bound": np.zeros(model.np_, dtype=bool), "cov": np.full((nq, nq), np.nan),
        "corr": np.full((nq, nq), np.nan), "s2": float("nan"), "dof": 0, "group_var": {},
        "intervals": {"interval_lead": "likelihood"}, "per_run": {}, "noise": None,
    }
    if finite and problem.n_z:
        unc, noise = likelihood_uncertainty(problem, z, q, units)
        out["std"][free_idx], out["ci95"][free_idx], out["at_bound"][free_idx] = unc.std, unc.ci95, unc.at_bound
        out["cov"], out["corr"], out["dof"], out["noise"] = unc.covariance, unc.correlation, unc.dof, noise
        for key in ("std_robust", "ci95_robust"):  # the sandwich beside the Fisher interval, which leads
            full = np.full((model.np_, 2) if key.startswith("ci95") else model.np_, np.nan)
            full[free_idx] = getattr(unc, key)
            out["intervals"][key] = full
        warnings.extend(unc.warnings)
        for name, e in noise.items():
            if e["at_bound"]:
                floor = z_floor(problem, z, name)
                warnings.append(
                    f"noise {name} is at its {'floor' if floor else 'ceiling'} {e['value']:.3g} {e['unit']} "
                    f"({NOISE_DECADES:g} decades from its start): "
                    + ("the innovations show no such noise; " if floor else "")
                    + "held there for the intervals")
    for name, target in params.tied.items():
        out["at_bound"][model.parameter_index(name)] = out["at_bound"][model.parameter_index(target)]
    return out


def z_floor(problem: LikelihoodProblem, z: np.ndarray, name: str) -> bool:
    """Whether the free noise entry ``name`` sits nearer its lower bound than its upper one at ``z``."""
    lb, ub = problem.bounds()
    k = problem.n_q + [n for j, n in enumerate(problem.noise_names) if problem.noise_free[j]].index(name)
    return bool(z[k] - lb[k] <= ub[k] - z[k])
