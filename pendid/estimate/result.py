"""The estimates of one filtered run (:class:`FilterResult`): states, bands, innovations, NIS."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pendid.errors import ConfigError
from pendid.estimate.noise import nis_band

__all__ = ["FilterResult"]


@dataclass(frozen=True)
class FilterResult:
    """Estimates of one run.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Time in s.
    names, units : tuple of str
        Filtered state names (model states, then ``d_<input>`` disturbances,
        then augmented parameters) and their units.
    x : ndarray, shape (N, nz)
        Filtered estimates ``z[k|k]``.
    std : ndarray, shape (N, nz)
        Their standard deviations ``sqrt(diag P[k|k])``.
    output_names, output_units : tuple of str
        Measured outputs used by the filter.
    y : ndarray, shape (N, m)
        Measured outputs.
    y_pred : ndarray, shape (N, m)
        Predicted outputs ``h(z[k|k-1])``.
    y_est : ndarray, shape (N, m)
        Filtered outputs ``h(z[k|k])``.
    innovation : ndarray, shape (N, m)
        ``y - y_pred``.
    innovation_std : ndarray, shape (N, m)
        ``sqrt(diag S)``.
    nis : ndarray, shape (N,)
        Normalised innovation squared ``e' S^-1 e``.
    P_final : ndarray, shape (nz, nz)
        Covariance of the prediction after the last sample.
    kind : str
        ``"ekf"`` or ``"linear_kf"``.
    """

    t: np.ndarray
    names: tuple[str, ...]
    units: tuple[str, ...]
    x: np.ndarray
    std: np.ndarray
    output_names: tuple[str, ...]
    output_units: tuple[str, ...]
    y: np.ndarray
    y_pred: np.ndarray
    y_est: np.ndarray
    innovation: np.ndarray
    innovation_std: np.ndarray
    nis: np.ndarray
    P_final: np.ndarray
    kind: str = "ekf"

    @property
    def dof(self) -> int:
        """Degrees of freedom of the NIS: the number of measured outputs."""
        return len(self.output_names)

    @property
    def diverged(self) -> bool:
        return not (np.all(np.isfinite(self.x)) and np.all(np.isfinite(self.std)))

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise ConfigError(f"filter result: no state named {name!r} (have: {', '.join(self.names)})") from None

    def estimate(self, name: str) -> np.ndarray:
        """Filtered estimate of one state, shape (N,)."""
        return self.x[:, self.index(name)]

    def std_of(self, name: str) -> np.ndarray:
        """Standard deviation of one state's estimate, shape (N,)."""
        return self.std[:, self.index(name)]

    def nis_band(self, confidence: float = 0.95) -> tuple[float, float]:
        return nis_band(self.dof, confidence)

    def nis_fraction(self, confidence: float = 0.95, *, start: float = 0.0) -> float:
        """Fraction of samples (from time ``start`` on) whose NIS lies inside the two-sided band."""
        lo, hi = self.nis_band(confidence)
        keep = self.t >= self.t[0] + start
        nis = self.nis[keep]
        nis = nis[np.isfinite(nis)]  # a sample with an output not measured has no NIS
        return float(np.mean((nis >= lo) & (nis <= hi))) if nis.size else float("nan")

    def nis_outside(self, confidence: float = 0.95, *, start: float = 0.0) -> tuple[float, float]:
        """Fractions of samples below and above the band (each ``(1 - confidence) / 2`` when consistent).

        Many samples below the band and few above say the filter is
        pessimistic (or, with a coarse encoder on a still rig, that the
        quantisation error is not white); many above, that it is overconfident.
        """
        lo, hi = self.nis_band(confidence)
        nis = self.nis[self.t >= self.t[0] + start]
        nis = nis[np.isfinite(nis)]  # a sample with an output not measured has no NIS
        if not nis.size:
            return float("nan"), float("nan")
        return float(np.mean(nis < lo)), float(np.mean(nis > hi))

    def plot(self, which: str = "states", *, confidence: float = 0.95, title: str | None = None):
        """Figure of the estimates with ±2σ bands (``"states"``) or of the NIS (``"nis"``).

        Calls :mod:`pendid.plotting` (matplotlib is imported only then).
        """
        from pendid import plotting

        if which == "states":
            return plotting.plot_estimates_with_bands(
                self.t, self.x, self.std, self.names, self.units, title=title or f"{self.kind}: estimates, ±2σ",
                label=self.kind,
            )
        if which == "nis":
            return plotting.plot_nis(
                self.t, {self.kind: self.nis}, self.nis_band(confidence), title=title or f"{self.kind}: NIS",
                confidence=confidence, fractions={self.kind: self.nis_fraction(confidence)},
            )
        raise ConfigError(f"plot: expected 'states' or 'nis', found {which!r}")

    def mean_nis(self, *, start: float = 0.0) -> float:
        """Average NIS from time ``start`` on (``dof`` for a consistent filter)."""
        keep = self.t >= self.t[0] + start
        nis = self.nis[keep]
        nis = nis[np.isfinite(nis)]  # a sample with an output not measured has no NIS
        return float(np.mean(nis)) if nis.size else float("nan")
