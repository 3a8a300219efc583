"""Corrections of the score test for correlated residuals: long-run covariance (HAC) and AR prewhitening.

See :mod:`pendid.diagnose.score` for where each enters the statistic.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from scipy import signal as _signal

from pendid.identify.uncertainty import bartlett_bandwidth

if TYPE_CHECKING:  # pragma: no cover
    from pendid.diagnose.linearization import BaseLinearization

__all__ = ["long_run_covariance", "ar_fit", "lm_prewhitened", "bartlett_bandwidth"]


# ------------------------------------------------------------ long-run variance
def _cross_cov(a: np.ndarray, b: np.ndarray, L: int) -> np.ndarray:
    """``gamma(l) = sum_k a[k + l] b[k] / N`` for ``l = -L .. L``."""
    n = a.size
    full = _signal.fftconvolve(a, b[::-1], mode="full")  # index n - 1 is lag 0
    return full[n - 1 - L : n + L] / n


def long_run_covariance(E: np.ndarray, G: np.ndarray, L: int | None = None) -> tuple[np.ndarray, int]:
    """Variance of ``s = sum_{k,o} G[k, o, :] E[k, o]`` under residuals with ``E``'s autocovariance.

    Parameters
    ----------
    E : ndarray, shape (N, m)
        Residuals of one run (one column per output; 0 where missing).
    G : ndarray, shape (N, m, q)
        Score directions of one run (0 where missing).
    L : int, optional
        Bandwidth in samples (default: :func:`bartlett_bandwidth`).

    Returns
    -------
    V : ndarray, shape (q, q)
    L : int
    """
    n, m = E.shape
    q = G.shape[2]
    if L is None:
        L = bartlett_bandwidth(E)
    L = int(min(L, n - 1))
    w = 1.0 - np.abs(np.arange(-L, L + 1)) / (L + 1.0)
    V = np.zeros((q, q))
    for o in range(m):
        H = np.zeros((n, q))
        for o2 in range(m):
            kernel = w * _cross_cov(E[:, o], E[:, o2], L)  # gamma_{o o2}(l), l = -L..L
            if not np.any(kernel):
                continue
            for b in range(q):
                # H[k] = sum_l kernel(l) G[k - l, o2, b]
                full = _signal.fftconvolve(G[:, o2, b], kernel, mode="full")
                H[:, b] += full[L : L + n]
        V += G[:, o, :].T @ H
    V = 0.5 * (V + V.T)
    return V, L


def ar_fit(e: np.ndarray, max_order: int = 20) -> np.ndarray:
    """AR coefficients ``a`` (``e[k] ~ sum_i a_i e[k - i]``) by Yule-Walker, order by BIC up to ``max_order``."""
    from scipy.linalg import solve_toeplitz

    n = e.size
    x = e - 0.0
    v0 = float(x @ x) / n
    if v0 <= 0 or n < 4 * max_order:
        return np.zeros(0)
    g = _cross_cov(x, x, max_order)[max_order:]  # lags 0..max_order
    best = (math.log(v0), np.zeros(0))
    for p in range(1, max_order + 1):
        try:
            a = solve_toeplitz(g[:p], g[1 : p + 1])
        except np.linalg.LinAlgError:
            break
        s2 = float(g[0] - a @ g[1 : p + 1])
        if s2 <= 0:
            break
        bic = math.log(s2) + p * math.log(n) / n
        if bic < best[0]:
            best = (bic, a)
    return best[1]


def _whiten(x: np.ndarray, a: np.ndarray) -> np.ndarray:
    """``x[k] - sum_i a_i x[k - i]`` along axis 0 (first ``len(a)`` samples dropped)."""
    p = a.size
    if p == 0:
        return x
    out = x[p:].copy()
    for i in range(1, p + 1):
        out -= a[i - 1] * x[p - i : x.shape[0] - i]
    return out


def lm_prewhitened(base: BaseLinearization, Jt: np.ndarray):
    """Test of the columns ``Jt`` by feasible GLS with an AR model of the residuals.

    For each run and output, an AR model (Yule-Walker, order by BIC, at most
    20) is fitted to the residual that *remains* after the candidate's
    linearised step, ``r - Jt c_ols`` (the Cochrane-Orcutt way: under the
    null it is the residual itself; under the alternative the candidate's
    own signature is not mistaken for correlated noise, which would whiten it
    away -- a constant offset, for instance).  Residual and columns are
    filtered with it and scaled by the filtered remaining residual's standard
    deviation, and the iid statistic ``s^T (G^T G)^-1 s`` of the filtered data
    is returned (a Wald statistic: chi-square with ``q`` degrees of freedom
    under the null).
    """
    ny = base.model.ny
    r = base.r_all
    coef_ols = np.linalg.lstsq(Jt, r, rcond=None)[0] if Jt.size else np.zeros(0)
    r_alt = r - Jt @ coef_ols
    rows_e, rows_g = [], []
    row = 0
    order = 0
    for run, idx, rr in zip(base.runs, base.index, base.r):
        n = run.n_samples
        m = rr.size
        alt = r_alt[row : row + m]
        for o in range(ny):
            sel = idx[:, 1] == o
            if not sel.any():
                continue
            e = np.zeros(n)
            ea = np.zeros(n)
            G = np.zeros((n, Jt.shape[1]))
            e[idx[sel, 0]] = rr[sel]
            ea[idx[sel, 0]] = alt[sel]
            G[idx[sel, 0]] = Jt[row : row + m][sel]
            a = ar_fit(ea)
            order = max(order, a.size)
            ew = _whiten(e, a)
            eaw = _whiten(ea, a)
            Gw = _whiten(G, a)
            s2 = float(eaw @ eaw) / max(eaw.size, 1)
            sd = math.sqrt(s2) if s2 > 0 else 1.0
            rows_e.append(ew / sd)
            rows_g.append(Gw / sd)
        row += m
    ew = np.concatenate(rows_e)
    Gw = np.vstack(rows_g)
    s = Gw.T @ ew
    H = Gw.T @ Gw
    coef = np.linalg.lstsq(H, s, rcond=None)[0]
    return float(s @ coef), coef, order
