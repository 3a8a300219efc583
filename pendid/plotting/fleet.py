"""The fleet figure: each run's own value of a parameter with its 95 % interval, over run order."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from pendid.plotting.base import plt

__all__ = ["plot_fleet"]


def plot_fleet(
    order: Sequence[int],
    runs: Sequence[str],
    values: Mapping[str, Sequence[float]],
    intervals: Mapping[str, Sequence[Sequence[float]]],
    *,
    units: Mapping[str, str],
    used: Sequence[bool],
    outlying: Mapping[str, Sequence[bool]],
    median: Mapping[str, float | None],
    spread: Mapping[str, float | None],
    outlier_z: float,
    drift: Mapping[str, tuple[float, float, float, bool] | None],
    title: str,
):
    """One panel per parameter: the runs' values with 95 % intervals over run order, the population around them.

    Parameters
    ----------
    order : sequence of int, shape (n,)
        Each run's position in the fleet (x axis).
    runs : sequence of str, shape (n,)
        Run names (tick labels when there are at most 30 runs).
    values, intervals : mapping parameter -> shape (n,) and (n, 2)
        Each run's value and 95 % interval (NaN where not computed), model units.
    units : mapping parameter -> str
    used : sequence of bool, shape (n,)
        Runs whose refit converged (the others are drawn hollow, grey).
    outlying : mapping parameter -> shape (n,) of bool
        Outlying runs (drawn in red).
    median, spread : mapping parameter -> float or None
        The population's median and robust spread (1.4826 MAD): a line and the
        band ``median +- outlier_z * spread``.
    outlier_z : float
    drift : mapping parameter -> (slope per run, mean position, mean value, significant) or None
        The drift line through the runs' mean, drawn when given.
    title : str
    """
    names = list(values)
    x = np.asarray(order, dtype=float)
    used = np.asarray(used, dtype=bool)
    fig, axes = plt.subplots(len(names), 1, figsize=(max(7.0, min(14.0, 0.22 * x.size + 4)), 2.8 * len(names)),
                             sharex=True, squeeze=False)
    for ax, name in zip(axes[:, 0], names):
        v = np.asarray(values[name], dtype=float)
        ci = np.asarray(intervals[name], dtype=float).reshape(-1, 2)
        bad = np.asarray(outlying[name], dtype=bool)
        err = np.abs(np.vstack([v - ci[:, 0], ci[:, 1] - v]))
        err[~np.isfinite(err)] = 0.0
        for mask, style in ((used & ~bad, {"color": "C0", "fmt": "o", "label": "run (95 % interval)"}),
                            (used & bad, {"color": "C3", "fmt": "o", "label": "outlying run"}),
                            (~used, {"color": "0.6", "fmt": "o", "mfc": "none", "label": "not converged"})):
            if mask.any():
                ax.errorbar(x[mask], v[mask], yerr=err[:, mask], ms=4, capsize=2, lw=1.0, **style)
        if median.get(name) is not None:
            ax.axhline(median[name], color="k", lw=1.0, label="median")
            if spread.get(name):
                band = outlier_z * spread[name]
                ax.axhspan(median[name] - band, median[name] + band, color="k", alpha=0.07,
                           label=f"median ± {outlier_z:g} × 1.4826 MAD")
        if drift.get(name) is not None:
            slope, x0, y0, significant = drift[name]
            ax.plot(x[[0, -1]], y0 + slope * (x[[0, -1]] - x0), "k--", lw=1.0,
                    label=f"drift {slope:.3g} per run ({'' if significant else 'not '}significant)")
        ax.set_ylabel(f"{name} [{units.get(name, '')}]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7)  # beside: no run hidden
    ax = axes[-1, 0]
    ax.set_xlabel("run (fleet order)")
    if x.size <= 30:
        ax.set_xticks(x)
        ax.set_xticklabels(runs, rotation=60, ha="right", fontsize=7)
    axes[0, 0].set_title(title)
    fig.tight_layout()
    return fig
