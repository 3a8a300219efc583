"""One Kalman filter step as CasADi expressions: update with ``y[k]``, predict with ``u[k]``.

The one predict/update of pendid's filters (:class:`pendid.estimate.ekf.KalmanFilter`
and everything built on it).  The noise covariances ``R`` and ``Q`` are
arguments, constants (``casadi.DM``) for a filter run or symbols for the
prediction-error likelihood, whose noise is estimated with the parameters
(:mod:`pendid.identify.prediction_error`): the same expressions serve both.

With ``z``, ``P`` the prediction ``z[k|k-1]``, ``P[k|k-1]``:

1. update: ``e = y - h(z)``, ``S = H P H' + R``, ``K = P H' S^-1``,
   ``z[k|k] = z + K e``, ``P[k|k] = (I - K H) P (I - K H)' + K R K'``
   (Joseph form), ``NIS = e' S^-1 e``;
2. predict: ``z[k+1|k] = F_aug(z[k|k], u)``,
   ``P[k+1|k] = A P[k|k] A' + Q + G Sigma_u G'``.

``H``, ``A = dF_aug/dz`` and ``G = dF_aug/du`` come from CasADi's AD of the
model's step and output map (:func:`pendid.estimate.augmentation.augmented_model`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["StepExpressions", "kalman_step", "gaussian_nll", "likelihood_step", "rts_backward", "measured_rows"]


def measured_rows(y: np.ndarray) -> np.ndarray:
    """``(2m, N)`` input of a filter step from outputs ``(N, m)``: the values (0 where NaN) over the mask.

    A NaN output is one its sensor did not measure (a masked sample,
    :mod:`pendid.masks`): its mask row is 0 and the filter's update skips it
    (:func:`kalman_step`'s ``w``).
    """
    y = np.asarray(y, dtype=float)
    w = np.isfinite(y)
    return np.ascontiguousarray(np.vstack([np.where(w, y, 0.0).T, w.T.astype(float)]))


@dataclass(frozen=True)
class StepExpressions:
    """The expressions of one filter step (see the module docstring), all column vectors or matrices."""

    z_post: object
    P_post: object
    y_pred: object
    y_post: object
    innovation: object
    S: object
    nis: object
    z_next: object
    P_next: object
    A: object


def kalman_step(aug: dict, z, P, y, u, p, R, Q, input_variance: np.ndarray, w=None) -> StepExpressions:
    """The update with ``y`` and the prediction with ``u`` as CasADi expressions.

    Parameters
    ----------
    aug : dict
        ``F`` and ``h`` of :func:`pendid.estimate.augmentation.augmented_model`.
    z, P : SX or MX, shapes (nz, 1), (nz, nz)
        Predicted state and covariance at this sample.
    y, u, p : SX or MX
        Measured outputs (m,), input (nu,), model parameters (np,).
    R, Q : DM, SX or MX, shapes (m, m), (nz, nz)
        Measurement covariance, output unit^2, and per-sample process covariance.
    input_variance : ndarray, shape (nu,)
        Per-sample variance of white zero-order-hold input noise (input unit^2).
    w : SX or MX, shape (m,), optional
        1 for an output measured at this sample, 0 for one its sensor did not
        measure (a masked sample, NaN in the run; ``y`` holds any finite value
        there).  The update uses the measured outputs only: with
        ``W = diag(w)`` it runs on ``W e``, ``W H`` and ``W R W + I - W``, so an
        unmeasured output gets no gain, adds nothing to the NIS and a factor 1
        to ``det S`` (exactly the filter without that output at that sample).
    """
    nz = z.numel()
    eye = ca.DM.eye(nz)
    y_pred, H = aug["h"](z, p)
    e = y - y_pred
    if w is not None:
        W = ca.diag(w)
        e, H, R = W @ e, W @ H, W @ R @ W + ca.diag(1 - w)
    S = H @ P @ H.T + R
    S = 0.5 * (S + S.T)
    K = ca.solve(S, (P @ H.T).T).T
    z_post = z + K @ e
    IKH = eye - K @ H
    P_post = IKH @ P @ IKH.T + K @ R @ K.T
    P_post = 0.5 * (P_post + P_post.T)
    nis = e.T @ ca.solve(S, e)
    y_post, _ = aug["h"](z_post, p)
    z_next, A, G = aug["F"](z_post, u, p)
    P_next = A @ P_post @ A.T + Q
    if np.any(input_variance > 0):
        P_next = P_next + G @ ca.DM(np.diag(input_variance)) @ G.T
    P_next = 0.5 * (P_next + P_next.T)
    return StepExpressions(z_post, P_post, y_pred, y_post, e, S, nis, z_next, P_next, A)


def gaussian_nll(nis, S, measured=None):
    """One sample's negative log-likelihood ``(e' S^-1 e + log det S + m log 2 pi) / 2`` of a Gaussian innovation.

    ``nis`` is ``e' S^-1 e``; ``S`` the innovation covariance (m x m, small:
    its determinant is expanded symbolically); ``measured``: how many of the
    ``m`` outputs were measured at this sample (default all; see
    :func:`kalman_step`'s ``w``).
    """
    m = S.shape[0] if measured is None else measured
    return 0.5 * (nis + ca.log(ca.det(S)) + m * math.log(2.0 * math.pi))


def likelihood_step(kf, noise_states: tuple[int, ...]) -> ca.Function:
    """The filter ``kf``'s step with its noise as inputs: ``(acc, y, u, p, log_q, log_r) -> (acc_next, out)``.

    ``acc = [z[k|k-1]; vec(P[k|k-1]); nll]``: the filter's accumulator and the
    negative log-likelihood of the innovations so far (:func:`gaussian_nll`).
    The process covariance is ``kf.Q`` plus ``exp(log_q[i]) dt`` on the
    filtered state ``noise_states[i]`` (``exp(log_q)``: a diffusion variance,
    unit^2/s); the measurement covariance is ``diag(exp(log_r))`` (output
    unit^2, ``kf.measured`` order): both log-scaled, so any value is a valid
    covariance.  ``y`` stacks the measured outputs and their mask
    (:func:`measured_rows`).  ``out = [e; vec(S)]``: the innovation and its covariance, for
    the Fisher information.  An SX function of everything, for CasADi's AD of
    a whole run (:mod:`pendid.identify.prediction_error`).

    Parameters
    ----------
    kf : pendid.estimate.ekf.KalmanFilter
    noise_states : tuple of int
        Filtered states with an estimated diffusion.
    """
    aug = kf._aug
    sym = aug["sym"]
    nz, m = kf.nz, len(kf.measured)
    acc = sym.sym("acc", nz + nz * nz + 1)
    yw, u, p = sym.sym("y", 2 * m), sym.sym("u", kf.model.nu), sym.sym("p", kf.model.np_)
    y, w = yw[:m], yw[m:]
    log_q, log_r = sym.sym("log_q", len(noise_states)), sym.sym("log_r", m)
    Q = sym(ca.DM(kf.Q))
    for j, i in enumerate(noise_states):
        Q[i, i] = Q[i, i] + ca.exp(log_q[j]) * kf.dt
    P = ca.reshape(acc[nz : nz + nz * nz], nz, nz)
    st = kalman_step(aug, acc[:nz], P, y, u, p, ca.diag(ca.exp(log_r)), Q, kf.input_variance, w)
    nll = acc[-1] + gaussian_nll(st.nis, st.S, ca.sum1(w))
    acc_next = ca.densify(ca.vertcat(st.z_next, ca.reshape(st.P_next, nz * nz, 1), nll))
    out = ca.densify(ca.vertcat(st.innovation, ca.reshape(st.S, m * m, 1)))
    return ca.Function("kf_likelihood_step", [acc, yw, u, p, log_q, log_r], [acc_next, out],
                       ["acc", "y", "u", "p", "log_q", "log_r"], ["acc_next", "out"])


def rts_backward(
    x_post: np.ndarray, P_post: np.ndarray, x_next: np.ndarray, P_next: np.ndarray, A: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The Rauch-Tung-Striebel backward pass over a filtered run.

    Rauch, Tung and Striebel (1965); Saerkkae, *Bayesian Filtering and
    Smoothing*, 2013, section 9.2 for the extended form.  With the filtered
    ``z[k|k]``, ``P[k|k]``, the predictions ``z[k+1|k]``, ``P[k+1|k]`` and the
    step's Jacobian ``A_k`` (all from the same CasADi step, its covariances
    kept whole),

        C_k = P[k|k] A_k' P[k+1|k]^-1
        z[k|N] = z[k|k] + C_k (z[k+1|N] - z[k+1|k])
        P[k|N] = P[k|k] + C_k (P[k+1|N] - P[k+1|k]) C_k'

    from ``z[N-1|N] = z[N-1|N-1]`` back to the first sample
    (:meth:`pendid.estimate.ekf.KalmanFilter.smooth`).

    Parameters
    ----------
    x_post, P_post : ndarray, shapes (N, nz), (N, nz, nz)
        Filtered estimates ``z[k|k]`` and covariances ``P[k|k]``.
    x_next, P_next : ndarray, shapes (N, nz), (N, nz, nz)
        Predictions ``z[k+1|k]``, ``P[k+1|k]`` made at sample ``k``.
    A : ndarray, shape (N, nz, nz)
        Jacobian of the step at ``z[k|k]``.

    Returns
    -------
    xs, Ps : ndarray, shapes (N, nz), (N, nz, nz)
        Smoothed ``z[k|N]`` and ``P[k|N]``.
    """
    n = x_post.shape[0]
    xs = np.array(x_post, dtype=float, copy=True)
    Ps = np.array(P_post, dtype=float, copy=True)
    for k in range(n - 2, -1, -1):
        # C = P[k|k] A' P[k+1|k]^-1, from the symmetric solve P[k+1|k] C' = A P[k|k]
        C = np.linalg.solve(P_next[k], A[k] @ P_post[k]).T
        xs[k] = x_post[k] + C @ (xs[k + 1] - x_next[k])
        Pk = P_post[k] + C @ (Ps[k + 1] - P_next[k]) @ C.T
        Ps[k] = 0.5 * (Pk + Pk.T)
    return xs, Ps
