"""Figures of state estimation: estimates with their bands, the normalised innovation squared."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from pendid.plotting.base import plt


def plot_estimates_with_bands(
    t: np.ndarray,
    estimate: np.ndarray,
    std: np.ndarray,
    names: Sequence[str],
    units: Sequence[str],
    *,
    title: str,
    others: Mapping[str, np.ndarray] | None = None,
    label: str = "EKF",
    sigmas: float = 2.0,
):
    """Estimated signals with ``±sigmas`` standard-deviation bands, one panel each.

    Parameters
    ----------
    t : ndarray, shape (N,)
    estimate, std : ndarray, shape (N, k)
        Estimates and their standard deviations.
    others : dict label -> ndarray, shape (N, k), optional
        Signals drawn for comparison (a reference measurement, another
        estimator); NaN columns are skipped.
    """
    k = len(names)
    fig, axes = plt.subplots(k, 1, figsize=(9, 2.3 * k + 0.6), sharex=True, squeeze=False)
    for i in range(k):
        ax = axes[i, 0]
        for j, (other_label, values) in enumerate((others or {}).items()):
            if np.any(np.isfinite(values[:, i])):
                ax.plot(t, values[:, i], lw=0.8, color=f"C{j + 1}", alpha=0.8, label=other_label)
        ax.fill_between(
            t, estimate[:, i] - sigmas * std[:, i], estimate[:, i] + sigmas * std[:, i],
            color="C0", alpha=0.25, lw=0, label=f"±{sigmas:g}σ",
        )
        ax.plot(t, estimate[:, i], color="C0", lw=1.0, label=label)
        ax.set_ylabel(f"{names[i]} [{units[i]}]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_nis(
    t: np.ndarray,
    nis: Mapping[str, np.ndarray],
    band: tuple[float, float],
    *,
    title: str,
    confidence: float = 0.95,
    fractions: Mapping[str, float] | None = None,
):
    """Normalised innovation squared over time against its chi-square band (log scale).

    ``nis`` maps a filter label to its NIS, shape (N,); ``fractions`` to the
    share of samples inside the band, shown in the legend.
    """
    fig, ax = plt.subplots(figsize=(9, 3.2))
    for j, (label, values) in enumerate(nis.items()):
        text = label if fractions is None or label not in fractions else f"{label} ({100 * fractions[label]:.1f} % inside)"
        ax.semilogy(t, np.maximum(values, 1e-6), lw=0.6, color=f"C{j}", alpha=0.8, label=text, zorder=len(nis) - j)
    ax.axhline(band[0], color="k", ls="--", lw=1.0, label=f"{100 * confidence:g} % chi-square band")
    ax.axhline(band[1], color="k", ls="--", lw=1.0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("NIS")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    return fig
