"""Parameter uncertainty from the Gauss-Newton approximation, and identifiability flags.

With ``J`` the Jacobian of the weighted residuals ``r`` with respect to the
scaled decision variables, the covariance of the estimate is

    cov = H^+ (J^T Sigma J) H^+,   H = J^T J                 (single shooting)
    cov = K_ww (J^T Sigma J) K_ww, K = [[H, G^T], [G, 0]]^-1  (multiple shooting)

(``K_ww``: the upper-left block of the inverse KKT matrix with the continuity
constraint Jacobian ``G``: the covariance of an equality-constrained least
squares estimate, equal to the single-shooting one but computed without
propagating sensitivities through an unstable plant).  Both are written
``cov = B^T Sigma B`` with ``B = J H^+`` or ``B = J K_ww``,

where ``Sigma`` is diagonal with the residual variance ``s_g^2`` of each
(run, output) group, estimated from the residuals with ``n - n_estimated``
degrees of freedom shared in proportion.  When the weights match the noise
(all ``s_g^2`` equal to ``s^2``) this is the textbook ``s^2 (J^T W J)^-1``;
the group-wise form stays right when the ``auto`` weights are off by a
factor between outputs.  It is mapped to physical units and restricted to
the free parameters.  95 % intervals are ``value +- t_{0.975, dof} std``.

That interval assumes white residuals and a right model.  Simulation-error
residuals are neither when the model is slightly wrong (an effect of another
smooth shape than the true one, an unmodelled lag): the residual is then a
slow, deterministic misfit, and the Gauss-Newton interval is too narrow.
Beside it, :func:`robust_covariance` gives the sandwich covariance with a
Newey-West (HAC) middle, from the same ``B``::

    cov_robust = n / dof  sum_runs  sum_{|l| <= L} w_l  sum_t h_{t+l} h_t^T,
    h_t = sum_{rows i at sample t} B_i^T r_i,     w_l = 1 - |l| / (L + 1)

Runs are independent blocks; within a run the score contributions of all
outputs at one sample are summed (so correlation between outputs is kept),
and the Bartlett taper keeps the estimate positive semi-definite.  The
bandwidth ``L`` of each run is Andrews' (1991) AR(1) plug-in rule for the
Bartlett kernel on the components of ``h`` (:func:`bartlett_bandwidth`),
capped at a quarter of the run.  It holds under misspecification and
autocorrelated, heteroscedastic residuals (the estimate's variance about the
best fit the model can reach, not a bias of the model); for white residuals
it comes back to the Gauss-Newton one.  The robust interval *leads*
(``std``, ``ci95``); the Gauss-Newton one is kept beside it (``std_gn``,
``ci95_gn``), and the identifiability flags and correlations are the
Gauss-Newton ones (they ask what the data can determine, not how far the
residuals are from white).

Parameters fitted per run (``per_run: true``) have one entry per training
series in ``q`` (:class:`pendid.identify.problem.Problem`); each copy gets its
own interval from the covariance above, and the parameter's one value (the
mean of its copies, what a run without its own value uses) the interval of
that mean, ``var(a^T q) = a^T cov a`` with ``a`` the averaging weights, for
both covariances (:func:`combination_intervals`).

Flags, in words: parameters at a bound (their interval is not meaningful:
the data push them past it), pairs with ``|correlation| > 0.95`` (the runs
cannot tell them apart), and directions in which the outputs do not depend on
the parameters at all (singular ``J``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import math

import numpy as np
from scipy import special  # not scipy.stats: its import alone takes 0.4 s

__all__ = [
    "Uncertainty",
    "parameter_uncertainty",
    "covariance_factor",
    "robust_covariance",
    "bartlett_bandwidth",
    "problem_uncertainty",
    "combination_intervals",
    "CORRELATION_LIMIT",
    "LEAD_INTERVAL",
]

#: which interval ``std`` and ``ci95`` hold: the HAC sandwich (``robust``) when it could be computed
LEAD_INTERVAL = "robust"

#: pairs of parameters with |correlation| above this are flagged
CORRELATION_LIMIT = 0.95


@dataclass
class Uncertainty:
    """Covariance, standard deviations, intervals and flags of the free parameters.

    Attributes
    ----------
    covariance : ndarray, shape (n_free, n_free)
        Physical units.
    std : ndarray, shape (n_free,)
        Standard deviations of the lead interval (:attr:`lead`; inf for a
        parameter the outputs do not depend on).
    ci95 : ndarray, shape (n_free, 2)
        95 % intervals of the lead interval.
    correlation : ndarray, shape (n_free, n_free)
        Of the Gauss-Newton covariance.
    at_bound : ndarray of bool, shape (n_free,)
    residual_variance : float
        Pooled ``||r||^2 / dof`` of the weighted residuals (about 1 when the
        weights are one over the noise variance).
    group_variance : dict
        ``(run, output) -> s_g^2``.
    dof : int
    warnings : list of str
    std_gn, ci95_gn : ndarray
        The Gauss-Newton standard deviations and intervals (white residuals, right model).
    std_robust, ci95_robust : ndarray
        The HAC sandwich ones (NaN when the residual rows' positions are not known).
    covariance_robust : ndarray, shape (n_free, n_free)
    bandwidth : list of int
        Bartlett bandwidth of each run, samples.
    lead : str
        ``robust`` or ``gauss_newton``: the interval in ``std`` and ``ci95``.
    """

    covariance: np.ndarray
    std: np.ndarray
    ci95: np.ndarray
    correlation: np.ndarray
    at_bound: np.ndarray
    residual_variance: float
    group_variance: dict
    dof: int
    t_quantile: float
    warnings: list[str] = field(default_factory=list)
    std_gn: np.ndarray | None = None
    ci95_gn: np.ndarray | None = None
    std_robust: np.ndarray | None = None
    ci95_robust: np.ndarray | None = None
    covariance_robust: np.ndarray | None = None
    bandwidth: list[int] = field(default_factory=list)
    lead: str = "gauss_newton"


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def covariance_factor(problem, ev) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """``B`` with ``cov(reduced variables) = B^T Sigma B``, and what the outputs do not determine.

    Returns ``B`` of shape ``(n_res, n_reduced)`` (scaled reduced variables:
    free parameters, then estimated initial states), a boolean mask of the
    reduced variables the outputs do not determine (singular Gauss-Newton
    matrix), and the null directions (unit vectors over the reduced
    variables; in multiple shooting one per undetermined variable).
    """
    nred = problem.n_reduced
    if problem.shooting == "single":
        from pendid.identify.solvers import _tall_qr_r

        dense = getattr(ev, "dense", None)  # the Jacobian and the first level of the QR of [J r], as the steps had them
        if dense is not None:
            J = dense[0]
            R = _tall_qr_r(np.empty((0, J.shape[1] + 1)), first=dense[1]) if dense[1] is not None else \
                _tall_qr_r(np.column_stack([J, ev.r]))
            R = R[: J.shape[1], : J.shape[1]]  # the R of [J r] starts with the R of J
        else:
            J = problem.dense_jacobian(ev)
            R = _tall_qr_r(J)
        # J = Q R, so J^T J = R^T R: the SVD of the small R gives H's pseudo-inverse
        _, sv, Vt = np.linalg.svd(R)
        tol = (sv[0] if sv.size else 0.0) * max(J.shape) * np.finfo(float).eps * 1e3
        keep = sv > tol
        Hpinv = (Vt[keep].T / sv[keep] ** 2) @ Vt[keep]
        B = np.einsum("ij,jk->ik", J, Hpinv)  # = J H^+
        blind = np.zeros(J.shape[1], dtype=bool)
        null = [vec[:nred] for vec in Vt[~keep]]
        for vec in null:
            blind |= np.abs(vec) > 0.1 * np.max(np.abs(vec))
        return B[:, :nred], blind[:nred], null
    from scipy import sparse
    from scipy.sparse.linalg import splu

    J, G = problem.sparse_system(ev)
    H = (J.T @ J).tocsc()
    n, m = H.shape[0], G.shape[0]
    d2 = np.abs(H.diagonal())
    eps = 1e-13 * (float(d2.max()) if d2.size and d2.max() > 0 else 1.0)
    K = sparse.bmat([[H + sparse.diags(np.full(n, eps)), G.T], [G, None]], format="csc")
    rhs = np.zeros((n + m, nred))
    rhs[np.arange(nred), np.arange(nred)] = 1.0
    X = splu(K).solve(rhs)[:n]
    B = np.asarray(J @ X)
    var_unit = np.einsum("ij,ij->j", B, B)
    blind = ~np.isfinite(var_unit) | (var_unit > 1e12)
    B[:, blind] = 0.0
    null = [np.eye(nred)[i] for i in np.flatnonzero(blind)]
    return B, blind, null


def bartlett_bandwidth(e: np.ndarray) -> int:
    """Andrews' (1991) AR(1) plug-in bandwidth for the Bartlett kernel, samples.

    ``e`` is (N, m): one column per series (zeros where missing).  The
    lag-one autocorrelation ``rho`` of each column is pooled with weights
    ``sigma^4 / (1 - rho)^4`` as in Andrews' eq. 6.4::

        L = floor(1.1447 (a N)^(1/3)),  a = sum 4 rho^2 s4 / ((1 - rho)^6 (1 + rho)^2) / sum s4 / (1 - rho)^4

    with ``s4`` the squared innovation variance; capped at ``N / 4``.
    """
    n = e.shape[0]
    num = den = 0.0
    for j in range(e.shape[1]):
        x = e[:, j]
        v = float(x @ x)
        if v <= 0 or n < 3:
            continue
        rho = float(x[1:] @ x[:-1]) / v
        rho = min(max(rho, -0.999), 0.999)
        s4 = (v / n) ** 2 * (1 - rho**2) ** 2  # innovation variance squared
        num += 4 * rho**2 * s4 / ((1 - rho) ** 6 * (1 + rho) ** 2)
        den += s4 / (1 - rho) ** 4
    if den <= 0:
        return 0
    a = num / den
    L = 1.1447 * (a * n) ** (1.0 / 3.0)
    return int(min(max(math.floor(L), 0), n // 4))


def robust_covariance(
    B: np.ndarray, r: np.ndarray, row_runs: np.ndarray, row_samples: np.ndarray, *, dof: int | None = None
) -> tuple[np.ndarray, list[int]]:
    """HAC (Newey-West) sandwich covariance ``B^T Omega B`` of the variables of ``B`` (see the module docstring).

    Parameters
    ----------
    B : ndarray, shape (n_res, n)
        Covariance factor (:func:`covariance_factor`), scaled variables.
    r : ndarray, shape (n_res,)
        Weighted residuals at the optimum.
    row_runs, row_samples : ndarray of int, shape (n_res,)
        Run and sample of each residual row (``Problem.row_samples``).
    dof : int, optional
        Residual degrees of freedom; the estimate is scaled by ``n_res / dof``
        (as the Gauss-Newton variance divides by ``dof``).

    Returns
    -------
    cov : ndarray, shape (n, n)
        Scaled variables.
    bandwidth : list of int
        Bartlett bandwidth of each run (samples).
    """
    n_res, n = B.shape
    cov = np.zeros((n, n))
    bandwidth: list[int] = []
    contrib = B * r[:, None]  # score contribution of each row
    ordered = bool(np.all(row_runs[1:] >= row_runs[:-1]))  # run by run (Problem.row_samples): slices, no copies
    for k in np.unique(row_runs):
        rows = slice(*np.searchsorted(row_runs, [k, k + 1])) if ordered else row_runs == k
        samples = row_samples[rows]
        h = np.zeros((int(samples.max()) + 1, n))
        m = samples.size // h.shape[0]
        if m * h.shape[0] == samples.size and np.array_equal(samples, np.repeat(np.arange(h.shape[0]), m)):
            h[:] = contrib[rows].reshape(-1, m, n).sum(axis=1)  # every output of every sample: the sums in order
        else:
            np.add.at(h, samples, contrib[rows])  # outputs of one sample summed
        L = bartlett_bandwidth(h)
        bandwidth.append(L)
        if L > 0:
            from scipy import signal  # here, not at import: scipy.signal alone takes about a second

            w = 1.0 - np.abs(np.arange(-L, L + 1)) / (L + 1.0)
            hw = signal.fftconvolve(h, w[:, None], mode="same", axes=0)  # sum_l w_l h[t + l]
        else:
            hw = h
        cov += h.T @ hw
    cov = 0.5 * (cov + cov.T)
    if dof:
        cov *= n_res / dof
    return cov, bandwidth


def _group_variances(r: np.ndarray, row_groups: np.ndarray, group_names: list, dof: int):
    """Pooled ``s^2``, ``(run, output) -> s_g^2`` and the variance of each row (dof shared in proportion)."""
    n_res = r.size
    s2 = float(r @ r) / dof
    group_var: dict = {}
    row_var = np.full(n_res, s2)
    for g, name in enumerate(group_names):
        rows = row_groups == g
        n_g = int(rows.sum())
        if n_g == 0:
            continue
        v = float(r[rows] @ r[rows]) / max(n_g * dof / n_res, 1e-300)
        group_var[name] = v
        row_var[rows] = v
    return s2, group_var, row_var


def _null_warnings(null: list[np.ndarray], n_free: int, names: list[str]) -> list[str]:
    """Warnings for the directions the fitted outputs do not determine."""
    warnings: list[str] = []
    directions = []
    for vec in null:
        v = vec[:n_free]
        if not v.size or np.linalg.norm(v) < 0.5 * np.linalg.norm(vec):
            continue  # mostly a direction of the initial states
        who = [int(i) for i in np.argsort(-np.abs(v)) if abs(v[i]) >= 0.1 * np.max(np.abs(v))]
        directions.append((who, v))
    if len(directions) > 2:
        names_all = sorted({names[i] for who, _ in directions for i in who}, key=names.index)
        return [
            f"the fitted outputs do not determine {len(directions)} combinations of "
            f"{', '.join(names_all)}: these runs cannot identify them (fix some, or add experiments)"
        ]
    for who, v in directions:
        if len(who) == 1:
            warnings.append(
                f"{names[who[0]]} is not identifiable from these runs: the fitted outputs do not depend on it; "
                f"its interval is unbounded (fix it)"
            )
        else:
            combo = " ".join(f"{v[i]:+.2f} {names[i]}" for i in who)
            warnings.append(
                f"{', '.join(names[i] for i in who)} cannot be determined separately from these runs: the "
                f"fitted outputs depend only on a combination of them (undetermined direction, scaled: "
                f"{combo}); fix all but one"
            )
    return warnings


def _bound_and_correlation_warnings(values, lower, upper, corr, names, units):
    """``at_bound`` and the warnings for parameters at a bound and strongly correlated pairs."""
    warnings: list[str] = []
    width = upper - lower
    at_bound = (np.abs(values - lower) <= 1e-6 * width) | (np.abs(upper - values) <= 1e-6 * width)
    for i in np.flatnonzero(at_bound):
        side = "lower" if abs(values[i] - lower[i]) <= abs(upper[i] - values[i]) else "upper"
        bound = lower[i] if side == "lower" else upper[i]
        warnings.append(
            f"{names[i]} is at its {side} bound {_fmt(bound)} {units[i]}: the data push it past the bound, "
            f"so its interval is not meaningful (check the bound or the model)"
        )
    n_free = len(names)
    for i in range(n_free):
        for j in range(i + 1, n_free):
            cij = corr[i, j]
            if np.isfinite(cij) and abs(cij) > CORRELATION_LIMIT:
                warnings.append(
                    f"{names[i]} and {names[j]} are strongly correlated (correlation {cij:+.3f}): "
                    f"these runs cannot tell them apart; fix one or add an experiment that separates them"
                )
    return at_bound, warnings


def parameter_uncertainty(
    B: np.ndarray,
    blind: np.ndarray,
    null: list[np.ndarray],
    r: np.ndarray,
    row_groups: np.ndarray,
    group_names: list,
    *,
    n_free: int,
    scale: np.ndarray,
    values: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    names: list[str],
    units: list[str],
    row_samples: tuple[np.ndarray, np.ndarray] | None = None,
) -> Uncertainty:
    """Uncertainty of the free parameters at the optimum: Gauss-Newton and robust (HAC sandwich).

    Parameters
    ----------
    B : ndarray, shape (n_res, n_reduced)
        Covariance factor from :func:`covariance_factor` (scaled variables;
        the first ``n_free`` are the scaled free parameters).
    blind : ndarray of bool, shape (n_reduced,)
        Variables the outputs do not determine.
    null : list of ndarray, shape (n_reduced,)
        Null directions of the Gauss-Newton matrix (for the warnings).
    r : ndarray, shape (n_res,)
        Weighted residuals.
    row_groups : ndarray of int, shape (n_res,)
        Group (run, output) of each residual.
    scale : ndarray, shape (n_free,)
        Physical value = scale * scaled value.
    values, lower, upper : ndarray, shape (n_free,)
        Estimates and bounds, physical units.
    row_samples : (ndarray, ndarray), optional
        Run and sample of each residual row (``Problem.row_samples()``): with
        them the robust interval is computed and leads; without, the
        Gauss-Newton one leads.
    """
    n_res, n_red = B.shape
    dof = max(n_res - n_red, 1)
    s2, group_var, row_var = _group_variances(r, row_groups, group_names, dof)
    Bq = B[:, :n_free]
    C = (Bq.T * row_var) @ Bq
    Cq = C * np.outer(scale, scale)
    tq = float(special.stdtrit(dof, 0.975))  # scipy.stats.t.ppf(0.975, dof), to the last bit
    blind_q = np.flatnonzero(blind[:n_free])

    def interval(cov):
        sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        sd[blind_q] = np.inf
        return sd, np.column_stack([values - tq * sd, values + tq * sd])

    std_gn, ci_gn = interval(Cq)
    std_rb = np.full(n_free, np.nan)
    ci_rb = np.full((n_free, 2), np.nan)
    cov_rb, bandwidth = None, []
    if row_samples is not None and n_res:
        Cr, bandwidth = robust_covariance(Bq, r, row_samples[0], row_samples[1], dof=dof)
        cov_rb = Cr * np.outer(scale, scale)
        std_rb, ci_rb = interval(cov_rb)
    lead = LEAD_INTERVAL if cov_rb is not None else "gauss_newton"
    std, ci = (std_rb, ci_rb) if lead == "robust" else (std_gn, ci_gn)
    warnings = _null_warnings(null, n_free, names)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = Cq / np.outer(std_gn, std_gn)
    corr[~np.isfinite(corr)] = np.nan
    np.fill_diagonal(corr, 1.0)
    at_bound, more = _bound_and_correlation_warnings(values, lower, upper, corr, names, units)
    return Uncertainty(
        covariance=Cq, std=std.copy(), ci95=ci.copy(), correlation=corr, at_bound=at_bound,
        residual_variance=s2, group_variance=group_var, dof=dof, t_quantile=tq, warnings=warnings + more,
        std_gn=std_gn, ci95_gn=ci_gn, std_robust=std_rb, ci95_robust=ci_rb, covariance_robust=cov_rb,
        bandwidth=bandwidth, lead=lead,
    )


def problem_uncertainty(problem, ev, values: np.ndarray, units: list[str]) -> Uncertainty | None:
    """:func:`parameter_uncertainty` of a problem's parameter entries (shared and per-run copies) at ``ev``.

    Parameters
    ----------
    problem : Problem
    ev : Evaluation
        At the estimate, with its linearisation.
    values : ndarray, shape (n_q,)
        The parameter entries, physical units (``Problem.unpack``).
    units : list of str
        Unit of every model parameter (model order).

    Returns
    -------
    Uncertainty or None
        None when the covariance factor is not finite.

    Raises
    ------
    RuntimeError, numpy.linalg.LinAlgError
        A singular KKT matrix (multiple shooting).
    """
    B, blind, null = covariance_factor(problem, ev)
    if not np.all(np.isfinite(B)):
        return None
    free_idx = problem.params.free_index
    return parameter_uncertainty(
        B, blind, null, ev.r, problem.row_groups, problem.group_names,
        n_free=problem.n_q, scale=problem.q_scale, values=np.asarray(values, dtype=float),
        lower=problem.q_lower, upper=problem.q_upper, names=list(problem.q_names),
        units=[units[free_idx[j]] for j in problem.q_free], row_samples=problem.row_samples(),
    )


def combination_intervals(unc: Uncertainty, A: np.ndarray, values: np.ndarray) -> dict[str, np.ndarray]:
    """Standard deviations and 95 % intervals of the linear combinations ``A q`` of the entries of ``unc``.

    Parameters
    ----------
    unc : Uncertainty
        Of the entries ``q`` (physical units).
    A : ndarray, shape (m, n)
        Weights: a unit row picks an entry, a row of ``1/k`` over ``k`` copies their mean.
    values : ndarray, shape (m,)
        ``A q``.

    Returns
    -------
    dict
        ``std``, ``ci95`` (the lead interval), ``std_gn``, ``ci95_gn``, ``std_robust``,
        ``ci95_robust``: arrays of shape (m,) and (m, 2); inf where a weighted entry is
        undetermined, NaN where the robust covariance was not computed.
    """
    values = np.asarray(values, dtype=float)
    undetermined = (np.abs(A) > 0) @ ~np.isfinite(unc.std_gn) > 0

    def interval(cov):
        if cov is None:
            sd = np.full(A.shape[0], np.nan)
        else:
            C = np.where(np.isfinite(cov), cov, 0.0)
            sd = np.sqrt(np.clip(np.einsum("ij,jk,ik->i", A, C, A), 0.0, None))
            sd[undetermined] = np.inf
        return sd, np.column_stack([values - unc.t_quantile * sd, values + unc.t_quantile * sd])

    out = {}
    out["std_gn"], out["ci95_gn"] = interval(unc.covariance)
    out["std_robust"], out["ci95_robust"] = interval(unc.covariance_robust)
    kind = "robust" if unc.lead == "robust" else "gn"
    out["std"], out["ci95"] = out[f"std_{kind}"].copy(), out[f"ci95_{kind}"].copy()
    return out
