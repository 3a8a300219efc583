"""Noise of a Kalman filter: encoder variance, NIS consistency band, continuous gain, variance checks.

Seed 004 section 2 takes the variance of an encoder angle from half a count
(:func:`encoder_variance`); a consistent filter's normalised innovation
squared is chi-square with as many degrees of freedom as measured outputs
(:func:`nis_band`); seed 002 section 4.3.2 designs a continuous-time filter
(:func:`continuous_kalman_gain`).
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np
import scipy.linalg
import scipy.stats

from pendid.errors import ConfigError

__all__ = ["encoder_variance", "nis_band", "continuous_kalman_gain", "nonnegative_variance", "positive_variances"]


def encoder_variance(counts_per_rev: int) -> float:
    """Measurement variance of an encoder angle, rad^2 (seed 004 section 2).

    Half a count ``0.5 * 2 pi / counts`` is the largest quantisation error;
    seed 004 takes its square as the variance (eq. 27: ``9.4124e-6 rad^2`` for
    1024 counts per revolution).
    """
    if int(counts_per_rev) != counts_per_rev or counts_per_rev < 1:
        raise ConfigError(f"counts_per_rev: expected a positive integer, found {counts_per_rev!r}")
    return (0.5 * 2.0 * math.pi / counts_per_rev) ** 2


def nis_band(dof: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided ``confidence`` interval of a chi-square variable with ``dof`` degrees of freedom.

    A consistent filter's per-sample NIS falls inside it a fraction
    ``confidence`` of the time.
    """
    if not 0.0 < confidence < 1.0:
        raise ConfigError(f"nis confidence: expected a number in (0, 1), found {confidence!r}")
    tail = (1.0 - confidence) / 2.0
    return float(scipy.stats.chi2.ppf(tail, dof)), float(scipy.stats.chi2.ppf(1.0 - tail, dof))


def continuous_kalman_gain(A: np.ndarray, C: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Steady-state gain ``L = P C' R^-1`` of the continuous-time Kalman filter.

    ``P`` solves ``A P + P A' - P C' R^-1 C P + Q = 0``; seed 002 section 4.3.2
    designs its filter so (eqs. 4.8-4.10).
    """
    A, C = np.atleast_2d(A), np.atleast_2d(C)
    Q, R = np.atleast_2d(Q), np.atleast_2d(R)
    P = scipy.linalg.solve_continuous_are(A.T, C.T, Q, R)
    return P @ C.T @ np.linalg.inv(R)


def nonnegative_variance(value: float, key: str) -> float:
    """``value`` as a finite variance >= 0 (unit^2); ``key`` names it in the error."""
    value = float(value)
    if not (math.isfinite(value) and value >= 0):
        raise ConfigError(f"{key}: expected a finite variance >= 0, found {value!r}")
    return value


def positive_variances(values: Mapping[str, float], key: str, *, allow_zero: bool) -> np.ndarray:
    """The variances of ``values`` (name -> unit^2) as an array, each finite, >= 0, and > 0 unless ``allow_zero``."""
    out = []
    for name, value in values.items():
        value = nonnegative_variance(value, f"{key}.{name}")
        if not allow_zero and value == 0:
            raise ConfigError(f"{key}.{name}: expected a variance > 0, found 0")
        out.append(value)
    return np.array(out)
