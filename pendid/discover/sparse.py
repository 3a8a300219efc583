"""Sparse regression of an estimated force on candidate terms: STLSQ, its threshold chosen over runs.

Sequentially thresholded least squares (Brunton, Proctor and Kutz 2016, the
``STLSQ`` optimiser of pysindy): solve the least-squares problem, set the
coefficients below a threshold to zero, solve again on the terms left,
until nothing changes.  Here

* each sample is weighed by ``1 / std^2``, the smoother's variance of the
  force there (:mod:`pendid.discover.forces`);
* the columns and the force are normalised to unit weighted RMS, so the
  threshold is a share of the force: a term is kept when its contribution
  is at least ``threshold`` times the force's RMS;
* *nuisance* columns (the forces a refit of the model's free parameters
  makes, :func:`pendid.discover.forces.parameter_forces`) are always in the
  fit and never thresholded: a term they explain is not missing;
* a ridge (:data:`RIDGE`, relative) keeps collinear columns solvable while
  terms are dropped; the coefficients on the final support are plain least
  squares (pysindy's ``unbias``);
* one term is dropped per iteration, the smallest below the threshold
  (pysindy drops all of them at once): two collinear terms share a force
  between them, and dropping both would leave neither where the survivor
  alone explains it.

The threshold is chosen by cross-validation over runs, leaving one run out
(:func:`cross_validate`): for each threshold of a grid the terms and
coefficients are fitted on the other runs and the weighted squared error is
measured on the one left out.  Of the thresholds whose error is within
:data:`CV_TOLERANCE` (a share of the force's weighted sum of squares) of the
best, the largest (the sparsest model) is taken.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

__all__ = ["RIDGE", "CV_TOLERANCE", "THRESHOLDS", "SparseFit", "stlsq", "cross_validate"]

#: ridge, relative to the normalised Gram matrix's diagonal (1)
RIDGE = 1e-2
#: a sparser model is preferred while its cross-validated error exceeds the best by at most this share
CV_TOLERANCE = 0.02
#: thresholds tried (share of the force's RMS)
THRESHOLDS = tuple(np.geomspace(0.01, 1.0, 21))


@dataclass
class SparseFit:
    """One STLSQ fit.

    Attributes
    ----------
    coefficients : ndarray, shape (n_terms,)
        In the force's unit per term unit (0: not kept).
    nuisance : ndarray, shape (n_nuisance,)
        Coefficients of the nuisance columns.
    active : ndarray of bool, shape (n_terms,)
    threshold : float
    """

    coefficients: np.ndarray
    nuisance: np.ndarray
    active: np.ndarray
    threshold: float

    def predict(self, theta: np.ndarray, nuisance: np.ndarray | None = None) -> np.ndarray:
        out = theta @ self.coefficients
        if nuisance is not None and nuisance.shape[1]:
            out = out + nuisance @ self.nuisance
        return out


def _normalised(a: np.ndarray, sw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    aw = a * sw[:, None]
    scale = np.sqrt(np.mean(aw**2, axis=0)) if a.shape[0] else np.ones(a.shape[1])
    scale = np.where(scale > 0, scale, 1.0)
    return aw / scale, scale


def stlsq(theta: np.ndarray, f: np.ndarray, w: np.ndarray, threshold: float, *,
          nuisance: np.ndarray | None = None, max_iterations: int | None = None) -> SparseFit:
    """Weighted STLSQ of ``f`` on the columns of ``theta`` (module docstring).

    Parameters
    ----------
    theta : ndarray, shape (N, n_terms)
        Candidate terms along the samples.
    f : ndarray, shape (N,)
        The estimated force.
    w : ndarray, shape (N,)
        Sample weights (``1 / std^2``).
    threshold : float
        Smallest kept contribution, as a share of the weighted RMS of ``f``.
    nuisance : ndarray, shape (N, n_nuisance), optional
        Columns always fitted, never thresholded.
    """
    n, k = theta.shape
    nuis = np.zeros((n, 0)) if nuisance is None else nuisance
    sw = np.sqrt(np.asarray(w, dtype=float))
    a, a_scale = _normalised(np.hstack([theta, nuis]), sw)
    b = f * sw
    b_scale = float(np.sqrt(np.mean(b**2))) or 1.0
    b = b / b_scale
    active = np.ones(k, dtype=bool)
    # columns that are zero along these runs cannot be fitted
    active &= np.sqrt(np.mean((theta * sw[:, None]) ** 2, axis=0)) > 0
    xi = np.zeros(k + nuis.shape[1])
    for _ in range(max_iterations or k + 1):
        cols = np.concatenate([active, np.ones(nuis.shape[1], dtype=bool)])
        A = a[:, cols]
        gram = A.T @ A / n
        sol = np.linalg.solve(gram + RIDGE * np.eye(gram.shape[0]), A.T @ b / n) if A.shape[1] else np.zeros(0)
        xi = np.zeros(k + nuis.shape[1])
        xi[cols] = sol
        small = active & (np.abs(xi[:k]) < threshold)
        if not small.any():
            break
        # the smallest one only: two collinear terms (q and sin q over a small swing) share a force between
        # them, and dropping both at once would leave neither, where the survivor alone explains it
        active[np.flatnonzero(small)[np.argmin(np.abs(xi[:k][small]))]] = False
    # unbiased on the support, as pysindy's ``unbias``: the ridge only steers the selection
    cols = np.concatenate([active, np.ones(nuis.shape[1], dtype=bool)])
    xi = np.zeros(k + nuis.shape[1])
    if cols.any():
        xi[cols] = np.linalg.lstsq(a[:, cols], b, rcond=None)[0]
    coef = xi / a_scale * b_scale
    return SparseFit(coefficients=np.where(active, coef[:k], 0.0), nuisance=coef[k:], active=active,
                     threshold=float(threshold))


@dataclass
class CrossValidation:
    """The threshold chosen by leave-one-run-out cross-validation, and the fit on every run with it.

    Attributes
    ----------
    thresholds : ndarray
    errors : ndarray
        Cross-validated weighted squared error per threshold, as a share of
        the weighted sum of squares of the force left after the nuisance
        columns (1: the terms explain nothing on runs they were not fitted
        to).
    threshold : float
        The chosen one.
    fit : SparseFit
        On all runs with the chosen threshold.
    explained : float
        ``1 - error`` at the chosen threshold: the share of the force (beyond
        what the nuisance columns make) that the terms predict on left-out runs.
    folds : int
        Runs left out in turn (1: no cross-validation was possible; ``errors``
        are then in-sample).
    """

    thresholds: np.ndarray
    errors: np.ndarray
    threshold: float
    fit: SparseFit
    explained: float
    folds: int
    notes: list[str] = field(default_factory=list)


def cross_validate(blocks: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
                   thresholds: Sequence[float] = THRESHOLDS) -> CrossValidation:
    """Leave-one-block-out choice of the STLSQ threshold.

    Parameters
    ----------
    blocks : sequence of (theta, f, w, nuisance)
        One per run: its term matrix (N_r, n_terms), force (N_r,), weights
        (N_r,) and nuisance columns (N_r, n_nuisance).
    thresholds : sequence of float

    Returns
    -------
    CrossValidation
    """
    thresholds = np.asarray(sorted(thresholds), dtype=float)
    stack = [np.concatenate([b[i] for b in blocks]) for i in range(4)]
    # the reference: what is left of the force after the nuisance columns alone, on each left-out block
    errors = np.zeros(thresholds.size)
    ref = 0.0
    folds = len(blocks)
    notes = []
    for r, held in enumerate(blocks):
        train = [b for i, b in enumerate(blocks) if i != r] if folds > 1 else blocks
        tr = [np.concatenate([b[i] for b in train]) for i in range(4)]
        base = stlsq(np.zeros((tr[1].size, 0)), tr[1], tr[2], 0.0, nuisance=tr[3])
        ref += float(np.sum(held[2] * (held[1] - base.predict(np.zeros((held[1].size, 0)), held[3])) ** 2))
        for j, thr in enumerate(thresholds):
            fit = stlsq(tr[0], tr[1], tr[2], thr, nuisance=tr[3])
            errors[j] += float(np.sum(held[2] * (held[1] - fit.predict(held[0], held[3])) ** 2))
    if folds == 1:
        notes.append("one run only: the threshold is chosen on the data it is fitted to")
    errors = errors / ref if ref > 0 else np.full(thresholds.size, np.nan)
    best = float(np.nanmin(errors)) if np.any(np.isfinite(errors)) else np.nan
    ok = np.flatnonzero(errors <= best + CV_TOLERANCE) if np.isfinite(best) else np.array([0])
    j = int(ok.max()) if ok.size else 0
    fit = stlsq(stack[0], stack[1], stack[2], thresholds[j], nuisance=stack[3])
    return CrossValidation(thresholds=thresholds, errors=errors, threshold=float(thresholds[j]), fit=fit,
                           explained=float(1.0 - errors[j]) if np.isfinite(errors[j]) else float("nan"),
                           folds=folds, notes=notes)
