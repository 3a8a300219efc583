"""Figures of a diagnosis: an effect's signature in the residual, the score-test ranking, residual spectra."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from pendid.plotting.base import plt


def plot_signature(
    t: np.ndarray,
    before: np.ndarray,
    after: np.ndarray,
    signal: np.ndarray,
    *,
    residual_label: str,
    signal_label: str,
    title: str,
    bins: int = 24,
):
    """Residual against the signature signal of an effect, before and after adding it.

    Left: residual over time before (base) and after (extended model), with
    the signature signal on a second axis.  Right: the residual's mean in
    ``bins`` equally populated bins of the signature signal (the shape the
    effect leaves), before and after.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Time in s.
    before, after : ndarray, shape (N,)
        Residuals (measured - simulated) of one output.
    signal : ndarray, shape (N,)
        The signature signal (e.g. the sign of a joint velocity).
    """
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 3.6), gridspec_kw={"width_ratios": [2.2, 1]})
    ax.plot(t, before, lw=0.8, color="tab:red", label="before (base)")
    ax.plot(t, after, lw=0.8, color="tab:blue", label="after (extended)")
    ax.axhline(0.0, color="0.5", lw=0.6)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(residual_label)
    ax.grid(True, alpha=0.3)
    tw = ax.twinx()
    tw.plot(t, signal, lw=0.6, color="0.4", alpha=0.5)
    tw.set_ylabel(signal_label, color="0.4")
    ax.legend(loc="upper right", fontsize=8)
    finite = np.isfinite(signal) & np.isfinite(before) & np.isfinite(after)
    s = signal[finite]
    if s.size >= bins and np.ptp(s) > 0:
        edges = np.unique(np.quantile(s, np.linspace(0, 1, bins + 1)))
        idx = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, edges.size - 2)
        centre = np.array([s[idx == k].mean() if np.any(idx == k) else np.nan for k in range(edges.size - 1)])
        for values, color, label in ((before[finite], "tab:red", "before"), (after[finite], "tab:blue", "after")):
            means = np.array([values[idx == k].mean() if np.any(idx == k) else np.nan for k in range(edges.size - 1)])
            bx.plot(centre, means, "o-", ms=3, lw=1.0, color=color, label=label)
    bx.axhline(0.0, color="0.5", lw=0.6)
    bx.set_xlabel(signal_label)
    bx.set_ylabel(f"mean {residual_label}")
    bx.grid(True, alpha=0.3)
    bx.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_score_ranking(
    names: Sequence[str],
    minus_log10_p: Sequence[float],
    *,
    threshold: float,
    refitted: Sequence[bool],
    kept: Sequence[bool],
    title: str,
):
    """Evidence of every candidate effect: ``-log10 p`` of its score test, with the refit threshold.

    Bars of refitted candidates are drawn blue; ``kept`` (the chosen one) green.
    """
    n = len(names)
    fig, ax = plt.subplots(figsize=(8, 0.32 * n + 1.2))
    values = np.clip(np.nan_to_num(np.asarray(minus_log10_p, dtype=float), nan=0.0), 0.0, None)
    colors = ["tab:green" if k else ("tab:blue" if r else "0.7") for r, k in zip(refitted, kept)]
    y = np.arange(n)
    ax.barh(y, np.maximum(values, 1e-3), color=colors)
    ax.set_yticks(y, names, fontsize=8)
    ax.invert_yaxis()
    ax.axvline(threshold, color="k", ls="--", lw=1.0, label="refit threshold")
    ax.set_xscale("symlog", linthresh=1.0)
    ax.set_xlabel("-log10 p (score test, corrected for correlated residuals)")
    ax.grid(True, axis="x", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(title)
    fig.tight_layout()
    return fig


def plot_residual_spectrum(
    spectra: Mapping[str, tuple[np.ndarray, np.ndarray]],
    floors: Mapping[str, float],
    *,
    title: str,
):
    """Power spectral density of residuals against their measurement-noise floors (log scale).

    ``spectra`` maps a label (``"theta, before"``) to ``(frequency in Hz, PSD)``;
    ``floors`` a label to the noise floor ``2 sigma^2 dt`` drawn dashed.
    """
    fig, ax = plt.subplots(figsize=(8, 3.4))
    for k, (label, (f, psd)) in enumerate(spectra.items()):
        keep = f > 0
        ax.semilogy(f[keep], np.maximum(psd[keep], 1e-300), lw=1.0, color=f"C{k}", label=label)
    for k, (label, level) in enumerate(floors.items()):
        if np.isfinite(level) and level > 0:
            ax.axhline(level, color=f"C{k}", ls="--", lw=0.8, alpha=0.7, label=f"noise floor {label}")
    ax.set_xlabel("f [Hz]")
    ax.set_ylabel("residual PSD")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(title)
    fig.tight_layout()
    return fig
