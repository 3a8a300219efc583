"""The same Kalman filter as a plain Python loop, for tests and benchmarks.

:func:`filter_loop` runs exactly the equations of
:attr:`pendid.estimate.KalmanFilter.step_function` one sample at a time:
one numeric evaluation of the filter's CasADi step and output functions
(with their AD Jacobians) per sample, the Kalman algebra in numpy.  It is
what the whole-run CasADi filter replaces; it is not used by any command.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from pendid.estimate.ekf import FilterResult, KalmanFilter

__all__ = ["filter_loop"]


def filter_loop(
    kf: KalmanFilter,
    y: np.ndarray,
    u: np.ndarray,
    *,
    x0: Sequence[float],
    P0: np.ndarray | None = None,
) -> FilterResult:
    """Filter one run sample by sample in Python (see the module docstring).

    Parameters and result as :meth:`KalmanFilter.filter` (``y`` holds the
    measured outputs only, in the order of ``kf.measured``).
    """
    y = np.asarray(y, dtype=float).reshape(len(y), -1)
    u = np.asarray(u, dtype=float).reshape(len(u), -1)
    n, m, nz = y.shape[0], len(kf.measured), kf.nz
    F, h = kf._aug["F"], kf._aug["h"]
    p = kf.p
    R, Q = kf.R, kf.Q
    Su = np.diag(kf.input_variance)
    z = kf.initial_state(x0)
    P = kf.initial_covariance() if P0 is None else np.array(P0, dtype=float)
    out = np.zeros((n, 2 * nz + 4 * m + 1))
    eye = np.eye(nz)
    for k in range(n):
        y_pred, H = (np.array(v, dtype=float) for v in h(z, p))
        y_pred = y_pred[:, 0]
        w = np.isfinite(y[k])  # a NaN output was not measured: the update uses the others only
        e = np.where(w, y[k] - y_pred, 0.0)
        H = H * w[:, None]
        R = kf.R * np.outer(w, w) + np.diag((~w).astype(float))
        S = H @ P @ H.T + R
        S = 0.5 * (S + S.T)
        K = np.linalg.solve(S, H @ P).T
        z = z + K @ e
        IKH = eye - K @ H
        P = IKH @ P @ IKH.T + K @ R @ K.T
        P = 0.5 * (P + P.T)
        nis = float(e @ np.linalg.solve(S, e))
        y_post = np.array(h(z, p)[0], dtype=float)[:, 0]
        out[k] = np.concatenate([z, np.sqrt(np.maximum(np.diag(P), 0)), y_pred, y_post, e, np.sqrt(np.diag(S)), [nis]])
        z_next, A, G = (np.array(v, dtype=float) for v in F(z, u[k], p))
        P = A @ P @ A.T + Q + G @ Su @ G.T
        P = 0.5 * (P + P.T)
        z = z_next[:, 0]
    acc = np.concatenate([z, P.reshape(-1, order="F")])
    return kf._result(out, acc, y, np.arange(n) * kf.dt)
