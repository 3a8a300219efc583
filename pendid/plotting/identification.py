"""Figures of an identification: measured against simulated, residuals, residual correlations,
the parameter correlation matrix and the frequency-domain check."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from pendid.plotting.base import plt


def plot_measured_vs_simulated(
    t: np.ndarray,
    measured: np.ndarray,
    simulated: Mapping[str, np.ndarray],
    names: Sequence[str],
    units: Sequence[str],
    *,
    title: str,
    u: np.ndarray | None = None,
    input_names: Sequence[str] = (),
    input_units: Sequence[str] = (),
    role: str | None = None,
    fits: Mapping[str, Mapping[str, float]] | None = None,
):
    """One panel per output (measured and one or more simulations) and one for the inputs.

    Parameters
    ----------
    t : ndarray, shape (N,)
    measured : ndarray, shape (N, ny)
        NaN columns (outputs the run does not measure) are skipped.
    simulated : dict label -> ndarray, shape (N, ny)
    fits : dict label -> (output name -> fit %), optional
        Shown in the legend after each simulation's label.
    """
    ny = len(names)
    rows = ny + (1 if u is not None else 0)
    fig, axes = plt.subplots(rows, 1, figsize=(9, 2.2 * rows + 0.6), sharex=True, squeeze=False)
    axes = axes[:, 0]
    for i in range(ny):
        ax = axes[i]
        if np.any(np.isfinite(measured[:, i])):
            ax.plot(t, measured[:, i], color="0.2", lw=1.0, label="measured")
        for k, (label, sim) in enumerate(simulated.items()):
            pct = (fits or {}).get(label, {}).get(names[i])
            shown = label if pct is None or not np.isfinite(pct) else f"{label}, fit {pct:.1f} %"
            ax.plot(t, sim[:, i], lw=1.2, ls="-" if k == 0 else "--", label=shown)
        ax.set_ylabel(f"{names[i]} [{units[i]}]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    if u is not None:
        ax = axes[-1]
        for j in range(u.shape[1]):
            ax.step(t, u[:, j], where="post", lw=1.0, label=f"{input_names[j]} [{input_units[j]}]")
        ax.set_ylabel("input")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title + (f" ({role})" if role else ""))
    fig.tight_layout()
    return fig


def plot_residuals(t: np.ndarray, residuals: np.ndarray, names: Sequence[str], units: Sequence[str], *, title: str):
    """Residual (measured - simulated) over time, one panel per output."""
    ny = len(names)
    fig, axes = plt.subplots(ny, 1, figsize=(9, 1.9 * ny + 0.6), sharex=True, squeeze=False)
    for i in range(ny):
        ax = axes[i, 0]
        ax.plot(t, residuals[:, i], lw=0.8, color="tab:red")
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_ylabel(f"e {names[i]} [{units[i]}]")
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_correlations(
    lags: np.ndarray,
    auto: Mapping[str, np.ndarray],
    cross: Mapping[str, np.ndarray],
    band: float,
    *,
    title: str,
    band_label: str = "99 % band",
):
    """Residual autocorrelation (lags >= 0) and residual-input cross-correlation (all lags) with bands.

    ``auto`` maps output name -> correlation at ``lags >= 0``; ``cross`` maps
    ``"output x input"`` -> correlation at ``lags`` (negative and positive).
    """
    n = max(len(auto), len(cross))
    fig, axes = plt.subplots(n, 2, figsize=(10, 2.0 * n + 0.6), squeeze=False)
    pos = lags >= 0
    for i, (name, r) in enumerate(auto.items()):
        ax = axes[i, 0]
        ax.vlines(lags[pos], 0, r, color="tab:blue", lw=1.0)
        ax.axhspan(-band, band, color="tab:orange", alpha=0.2, label=band_label)
        ax.set_ylabel(f"R_ee {name}")
        ax.grid(True, alpha=0.3)
        if i == 0:
            ax.legend(fontsize=8)
    for i, (name, r) in enumerate(cross.items()):
        ax = axes[i, 1]
        ax.vlines(lags, 0, r, color="tab:green", lw=1.0)
        ax.axhspan(-band, band, color="tab:orange", alpha=0.2)
        ax.set_ylabel(f"R_eu {name}")
        ax.grid(True, alpha=0.3)
    for j in range(2):
        for i in range(n):
            if not axes[i, j].has_data():
                axes[i, j].axis("off")
        axes[-1, j].set_xlabel("lag [samples]")
    axes[0, 0].set_title("residual autocorrelation")
    axes[0, 1].set_title("residual-input cross-correlation")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_correlation_matrix(corr: np.ndarray, names: Sequence[str], *, title: str = "parameter correlation"):
    """Correlation matrix of the free parameters, annotated."""
    k = len(names)
    fig, ax = plt.subplots(figsize=(1.0 + 0.75 * k, 0.8 + 0.7 * k))
    im = ax.imshow(corr, vmin=-1, vmax=1, cmap="RdBu_r")
    ax.set_xticks(range(k), names, rotation=45, ha="right")
    ax.set_yticks(range(k), names)
    for i in range(k):
        for j in range(k):
            ax.text(j, i, f"{corr[i, j]:.2f}", ha="center", va="center", fontsize=8,
                    color="white" if abs(corr[i, j]) > 0.6 else "black")
    fig.colorbar(im, ax=ax, shrink=0.8)
    ax.set_title(title)
    fig.tight_layout()
    return fig


def plot_frequency_response(
    freq: np.ndarray, measured: Mapping[str, np.ndarray], simulated: Mapping[str, np.ndarray], *, title: str
):
    """Magnitude of Y/U, measured and simulated, per output (log-log)."""
    n = len(measured)
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.4 * n + 0.6), sharex=True, squeeze=False)
    for i, name in enumerate(measured):
        ax = axes[i, 0]
        ax.loglog(freq, measured[name], color="0.2", lw=1.0, label="measured")
        ax.loglog(freq, simulated[name], color="tab:blue", lw=1.2, label="simulated")
        ax.set_ylabel(f"|{name}/u|")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1, 0].set_xlabel("f [Hz]")
    fig.suptitle(title)
    fig.tight_layout()
    return fig
