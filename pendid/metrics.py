"""Validation metrics of a simulated model against measured runs.

- :func:`fit_percent`: seed 002 eq. A2, ``100 (1 - ||y - yhat|| / ||y - mean(y)||)``.
- :func:`nrmse`: ``||y - yhat|| / ||y - mean(y)||`` (MATLAB ``goodnessOfFit`` 'NRMSE',
  the normalisation seed 002 eq. A2 uses, so ``fit = 100 (1 - nrmse)``).
- :func:`residual_autocorrelation` and :func:`residual_input_crosscorrelation`:
  the residual tests of seed 002 §2.1.4, with 99 % confidence bands.
- :func:`frequency_response` and :func:`chirp_check`: magnitude of ``Y/U`` from
  measured and simulated outputs (seed 002 §2.1.3, eq. 2.3 ``|G| = |Y| / |U|``),
  estimated as ``|P_uy / P_uu|`` from Welch spectra.
- :func:`noise_variance`: noise level of a measured signal from its high-frequency
  part, used by ``weights: auto``.

Signals are arrays with one row per sample; 2-D arrays are handled column by
column.  No function here imports matplotlib.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import special as _special  # not scipy.stats: its import alone takes 0.4 s

from pendid.errors import DataError

__all__ = [
    "fit_percent",
    "nrmse",
    "noise_variance",
    "measured_residual",
    "quantization_step",
    "CorrelationTest",
    "residual_autocorrelation",
    "residual_input_crosscorrelation",
    "FrequencyCheck",
    "frequency_response",
    "chirp_check",
    "looks_like_chirp",
]

#: two-sided 99 % quantile of the standard normal distribution
Z99 = float(_special.ndtri(0.995))


def _columns(a: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        return a[:, None]
    if a.ndim != 2:
        raise DataError(f"{name}: expected a 1-D or 2-D array (samples x signals), found shape {a.shape}")
    return a


def _pair(y, y_hat):
    Y = _columns(y, "y")
    Yh = _columns(y_hat, "y_hat")
    if Y.shape != Yh.shape:
        raise DataError(f"y_hat: expected the shape of y {Y.shape}, found {Yh.shape}")
    return Y, Yh


def nrmse(y: np.ndarray, y_hat: np.ndarray) -> np.ndarray | float:
    """``||y - yhat|| / ||y - mean(y)||`` per column (NaN for a constant or all-NaN column).

    Samples where ``y`` is NaN are ignored; a non-finite ``y_hat`` (a diverged
    simulation) gives NaN.
    """
    Y, Yh = _pair(y, y_hat)
    out = np.full(Y.shape[1], np.nan)
    for j in range(Y.shape[1]):
        keep = np.isfinite(Y[:, j])
        if keep.sum() < 2 or not np.all(np.isfinite(Yh[keep, j])):
            continue
        yj = Y[keep, j]
        den = np.linalg.norm(yj - yj.mean())
        if den > 0:
            out[j] = np.linalg.norm(yj - Yh[keep, j]) / den
    return float(out[0]) if np.ndim(y) == 1 else out


def fit_percent(y: np.ndarray, y_hat: np.ndarray) -> np.ndarray | float:
    """Goodness of fit in percent, seed 002 eq. A2: ``100 (1 - ||y - yhat|| / ||y - mean(y)||)``.

    100 is a perfect fit, 0 is no better than the mean of ``y``, negative is
    worse.  Per column for 2-D input; NaN where undefined (see :func:`nrmse`).
    """
    return 100.0 * (1.0 - nrmse(y, y_hat))


def quantization_step(y: np.ndarray) -> float:
    """Step of the grid a quantised signal lies on (e.g. 2 pi / counts for an encoder), or 0.

    The smallest non-zero sample-to-sample change, accepted when at least 99 %
    of the samples lie on multiples of it (relative to the first sample).
    """
    y = np.asarray(y, dtype=float).ravel()
    y = y[np.isfinite(y)]
    if y.size < 3:
        return 0.0
    d = np.abs(np.diff(y))
    scale = max(float(np.max(np.abs(y))), 1e-300)
    d = d[d > 1e-9 * scale]
    if d.size == 0:
        return 0.0
    q = float(np.min(d))
    k = (y - y[0]) / q
    on_grid = np.abs(k - np.round(k)) < 1e-3
    return q if on_grid.mean() >= 0.99 else 0.0


def noise_variance(y: np.ndarray) -> np.ndarray | float:
    """Variance of the measurement noise of a signal, from its high-frequency part.

    Third differences ``d = diff(y, 3)`` remove a smooth signal up to its
    third derivative times ``dt^3`` and multiply white noise variance by
    ``C(6, 3) = 20``.  The mean of ``d^2`` over the 95 % smallest values (the
    rest are transients of the signal, e.g. input steps), divided by
    ``20 E[x^2 | x^2 <= c^2]`` with ``c`` the 95 % normal quantile, estimates the
    noise variance.  It is floored at the quantisation noise ``q^2 / 12`` of a
    signal on a grid of step ``q`` (:func:`quantization_step`), and at
    ``1e-12`` times the signal's variance.  NaN samples (not measured) are
    skipped: only differences of four consecutive measured samples count.
    """
    Y = _columns(y, "y")
    c = float(_special.ndtri(0.975))  # scipy.stats.norm.ppf is ndtri, to the last bit
    # E[x^2 | |x| < c] for a standard normal x (the normal density at c: scipy.stats.norm.pdf's formula)
    trunc = (0.95 - 2 * c * (np.exp(-c**2 / 2.0) / np.sqrt(2 * np.pi))) / 0.95
    out = np.full(Y.shape[1], np.nan)
    for j in range(Y.shape[1]):
        col = Y[np.isfinite(Y[:, j]), j]
        # third differences of consecutive samples only: one across a NaN (a masked sample) would join
        # samples apart in time and count the signal's change as noise
        d3 = np.diff(Y[:, j], 3)
        d3 = d3[np.isfinite(d3)]
        if col.size < 8 or d3.size < 1:
            continue
        d2 = np.sort(d3**2)
        keep = d2[: max(1, int(0.95 * d2.size))]
        est = float(np.mean(keep)) / (20.0 * trunc)
        q = quantization_step(col)
        floor = max(q * q / 12.0, 1e-12 * float(np.var(col)), 1e-300)
        out[j] = max(est, floor)
    return float(out[0]) if np.ndim(y) == 1 else out


# ------------------------------------------------------------------ correlations
@dataclass(frozen=True)
class CorrelationTest:
    """A normalised correlation sequence with its confidence band.

    Attributes
    ----------
    lags : ndarray of int
        Lags in samples.
    values : ndarray
        Normalised correlation at each lag (``values[lags == 0] == 1`` for an
        autocorrelation).
    band : float
        Half-width of the confidence band (``z / sqrt(N)``, white residual).
    confidence : float
        Level of the band (0.99).
    dt : float or None
        Sampling period in s, for plotting lags in s.
    """

    lags: np.ndarray
    values: np.ndarray
    band: float
    confidence: float
    dt: float | None = None

    @property
    def outside(self) -> np.ndarray:
        """Lags (excluding lag 0 of an autocorrelation) whose value lies outside the band."""
        test = np.abs(self.values) > self.band
        if self.lags.min() == 0:  # autocorrelation: lag 0 is 1 by construction
            test[self.lags == 0] = False
        return self.lags[test]

    @property
    def fraction_outside(self) -> float:
        n = self.lags.size - (1 if self.lags.min() == 0 else 0)
        return float(self.outside.size) / max(n, 1)

    @property
    def white(self) -> bool:
        """True when at most ``1 - confidence`` of the lags (plus one) leave the band."""
        n = self.lags.size - (1 if self.lags.min() == 0 else 0)
        return self.outside.size <= (1 - self.confidence) * n + 1


def _xcorr(a: np.ndarray, b: np.ndarray, max_lag: int) -> np.ndarray:
    """``sum_t a[t + k] b[t]`` for ``k = -max_lag .. max_lag``, by FFT."""
    n = a.size
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    full = np.fft.irfft(np.fft.rfft(a, nfft) * np.conj(np.fft.rfft(b, nfft)), nfft)
    pos = full[: max_lag + 1]
    neg = full[nfft - max_lag :] if max_lag > 0 else full[:0]
    return np.concatenate([neg, pos])


def measured_residual(y: np.ndarray, y_hat: np.ndarray) -> np.ndarray:
    """``y - y_hat`` where ``y`` is measured, 0 where it is NaN (not measured: a masked sample).

    For the residual correlations: a sample that was not measured adds
    nothing to a sum of lagged products and keeps the lags in time (the
    diagnosis' residual tests do the same).  A NaN ``y_hat`` at a measured
    sample (a diverged simulation) stays NaN.
    """
    y = np.asarray(y, dtype=float)
    return np.where(np.isfinite(y), y - np.asarray(y_hat, dtype=float), 0.0)


def _clean(e, name):
    e = np.asarray(e, dtype=float).ravel()
    if e.size < 4:
        raise DataError(f"{name}: expected at least 4 samples, found {e.size}")
    if not np.all(np.isfinite(e)):
        raise DataError(f"{name}: contains NaN or inf (a diverged simulation?)")
    return e - e.mean()


def _max_lag(n: int, max_lag: int | None) -> int:
    if max_lag is None:
        max_lag = min(50, n // 4)
    if not 0 <= max_lag < n:
        raise DataError(f"max_lag: expected 0 <= max_lag < {n} samples, found {max_lag}")
    return int(max_lag)


def residual_autocorrelation(
    e: np.ndarray, max_lag: int | None = None, *, confidence: float = 0.99, dt: float | None = None
) -> CorrelationTest:
    """Normalised autocorrelation of a residual at lags ``0 .. max_lag`` with its band.

    For white residuals the values at lags ``k > 0`` are approximately
    normal with variance ``1/N``, so the band is ``z_{(1+c)/2} / sqrt(N)``
    (2.58 / sqrt(N) at 99 %), as in seed 002 §2.1.4 (MATLAB ``resid``).
    Default ``max_lag``: ``min(50, N // 4)`` samples.
    """
    e = _clean(e, "residual")
    m = _max_lag(e.size, max_lag)
    r = _xcorr(e, e, m)[m:]
    r0 = r[0] if r[0] > 0 else 1.0
    z = float(_special.ndtri(0.5 + confidence / 2))
    return CorrelationTest(np.arange(m + 1), r / r0, z / np.sqrt(e.size), confidence, dt)


def residual_input_crosscorrelation(
    e: np.ndarray, u: np.ndarray, max_lag: int | None = None, *, confidence: float = 0.99, dt: float | None = None
) -> CorrelationTest:
    """Normalised cross-correlation ``R_eu(k) = sum_t e[t + k] u[t] / sqrt(sum e^2 sum u^2)``.

    Lags ``k = -max_lag .. max_lag``: at positive lags the residual follows
    the input (unmodelled input-to-output dynamics), at negative lags it leads
    it (feedback in the data).  Band ``z / sqrt(N)``, valid for a white
    residual (seed 002 §2.1.4).
    """
    e = _clean(e, "residual")
    u = _clean(u, "input")
    if u.size != e.size:
        raise DataError(f"input: expected {e.size} samples like the residual, found {u.size}")
    m = _max_lag(e.size, max_lag)
    den = np.sqrt(float(e @ e) * float(u @ u))
    r = _xcorr(e, u, m) / (den if den > 0 else 1.0)
    z = float(_special.ndtri(0.5 + confidence / 2))
    return CorrelationTest(np.arange(-m, m + 1), r, z / np.sqrt(e.size), confidence, dt)


# ------------------------------------------------------------------ frequency domain
@dataclass(frozen=True)
class FrequencyCheck:
    """Magnitude of measured and simulated ``Y/U`` per output (seed 002 §2.1.3).

    Attributes
    ----------
    frequency : ndarray, shape (nf,)
        Frequency in Hz.
    measured, simulated : ndarray, shape (nf, ny)
        ``|G(j 2 pi f)|`` from the measured and from the simulated outputs
        (output unit per input unit).
    coherence : ndarray, shape (nf, ny)
        Magnitude-squared coherence between input and measured output.
    band : ndarray of bool, shape (nf,)
        Frequencies where the input carries power (at least 1e-3 of its peak
        spectral density) and below ``f_max``.
    mismatch_db : ndarray, shape (ny,)
        RMS over ``band`` of ``20 log10(|G_sim| / |G_meas|)`` in dB.
    response_measured, response_simulated : ndarray of complex, shape (nf, ny), or None
        ``G(j 2 pi f)`` itself (magnitude and phase), measured and simulated.
    """

    frequency: np.ndarray
    measured: np.ndarray
    simulated: np.ndarray
    coherence: np.ndarray
    band: np.ndarray
    mismatch_db: np.ndarray
    response_measured: np.ndarray | None = None
    response_simulated: np.ndarray | None = None


def frequency_response(
    u: np.ndarray, y: np.ndarray, dt: float, *, nperseg: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Empirical frequency response ``P_uy / P_uu`` (H1 estimator, Welch, Hann window).

    Returns ``(f, G, coherence)`` with ``f`` in Hz, complex ``G`` of shape
    ``(nf, ny)`` and the coherence of each output with the input.
    Default ``nperseg``: ``min(N, 4096)`` rounded down to a power of two, at least 8.
    """
    u = np.asarray(u, dtype=float).ravel()
    Y = _columns(y, "y")
    if Y.shape[0] != u.size:
        raise DataError(f"y: expected {u.size} samples like the input, found {Y.shape[0]}")
    if not dt > 0:
        raise DataError(f"dt: expected a positive sampling period, found {dt!r}")
    if nperseg is None:
        nperseg = max(8, 1 << int(np.floor(np.log2(max(8, min(u.size, 4096))))))
    nperseg = min(nperseg, u.size)
    from scipy import signal as _signal  # here, not at import: scipy.signal alone takes about a second

    fs = 1.0 / dt
    f, Puu = _signal.welch(u - u.mean(), fs=fs, nperseg=nperseg)
    G = np.zeros((f.size, Y.shape[1]), dtype=complex)
    coh = np.zeros((f.size, Y.shape[1]))
    for j in range(Y.shape[1]):
        yj = Y[:, j] - Y[:, j].mean()
        _, Puy = _signal.csd(u - u.mean(), yj, fs=fs, nperseg=nperseg)
        G[:, j] = Puy / np.where(Puu > 0, Puu, np.inf)
        _, coh[:, j] = _signal.coherence(u, yj, fs=fs, nperseg=nperseg)
    return f, G, coh


def chirp_check(
    u: np.ndarray,
    y: np.ndarray,
    y_hat: np.ndarray,
    dt: float,
    *,
    f_max: float | None = None,
    nperseg: int | None = None,
) -> FrequencyCheck:
    """Compare ``|Y/U|`` of measured and simulated outputs over the band a chirp excites.

    Parameters
    ----------
    u : ndarray, shape (N,)
        The chirp input (e.g. motor voltage, V).
    y, y_hat : ndarray, shape (N, ny)
        Measured and simulated outputs.
    dt : float
        Sampling period in s.
    f_max : float, optional
        Upper end of the compared band in Hz (seed 002 §2.1.3: 12 Hz).
    """
    f, Gm, coh = frequency_response(u, y, dt, nperseg=nperseg)
    _, Gs, _ = frequency_response(u, y_hat, dt, nperseg=nperseg)
    from scipy import signal as _signal  # here, not at import (see frequency_response)

    uu = np.asarray(u, dtype=float).ravel()
    _, Puu = _signal.welch(uu - uu.mean(), fs=1.0 / dt, nperseg=min(len(f) * 2 - 2, uu.size))
    band = (Puu >= 1e-3 * Puu.max()) & (f > 0)
    if f_max is not None:
        band &= f <= f_max
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio_db = 20 * np.log10(np.abs(Gs) / np.abs(Gm))
    mismatch = np.array(
        [
            float(np.sqrt(np.mean(ratio_db[band, j] ** 2))) if band.any() and np.all(np.isfinite(ratio_db[band, j])) else np.nan
            for j in range(Gm.shape[1])
        ]
    )
    return FrequencyCheck(f, np.abs(Gm), np.abs(Gs), coh, band, mismatch, Gm, Gs)


def looks_like_chirp(u: np.ndarray, dt: float) -> bool:
    """Heuristic: the input sweeps frequency monotonically (rising or falling).

    The intervals between zero crossings of the de-meaned input shrink (or
    grow) steadily: at least 20 crossings, and the Spearman rank correlation
    of interval length against time is below -0.8 (above 0.8).
    """
    u = np.asarray(u, dtype=float).ravel()
    if u.size < 40:
        return False
    s = np.signbit(u - np.median(u))
    crossings = np.flatnonzero(s[1:] != s[:-1])
    if crossings.size < 20:
        return False
    intervals = np.diff(crossings) * dt
    from scipy.stats import spearmanr  # here, not at import (see the scipy.special import)

    rho = spearmanr(np.arange(intervals.size), intervals).statistic
    return bool(abs(rho) > 0.8)
