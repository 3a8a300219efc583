"""Figures; the only module that imports matplotlib (non-interactive Agg backend).

Computation modules never import this one: they hand arrays to these
functions, which return the figure and write PNG files.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pendid import progress  # noqa: E402

__all__ = ["plot_measured_vs_simulated", "save", "plt"]

log = logging.getLogger(__name__)  # phases for `pendid -v`


def save(fig, path: Path) -> Path:
    """Save a figure as PNG through a temporary file, then close it."""
    path = Path(path)
    log.info("figure %s", path.name)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    tmp.replace(path)
    progress.update(info=path.name, unit="figures")  # one more figure of an open figures phase (pendid.progress)
    return path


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


# ------------------------------------------------------------ state estimation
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


# ------------------------------------------------------------------ swing-up
def plot_swingup_states(
    t: np.ndarray,
    trajectories: Mapping[str, np.ndarray],
    names: Sequence[str],
    units: Sequence[str],
    *,
    title: str,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    switch_times: Mapping[str, Sequence[float]] | None = None,
):
    """Closed-loop states, one panel per state, one line per controller.

    Parameters
    ----------
    t : ndarray, shape (N,)
    trajectories : dict label -> ndarray, shape (N, nx)
    bounds : dict state name -> (lower, upper), drawn dashed
    switch_times : dict label -> hand-over times to the LQR catch, drawn as dotted lines
    """
    nx = len(names)
    fig, axes = plt.subplots(nx, 1, figsize=(9, 1.9 * nx + 0.7), sharex=True, squeeze=False)
    for i, name in enumerate(names):
        ax = axes[i, 0]
        for k, (label, x) in enumerate(trajectories.items()):
            line = ax.plot(t, x[:, i], lw=1.1, label=label)[0]
            for ts in (switch_times or {}).get(label, ()):
                ax.axvline(ts, color=line.get_color(), ls=":", lw=1.0)
        if bounds and name in bounds:
            for b in bounds[name]:
                ax.axhline(b, color="tab:red", ls="--", lw=0.9)
        ax.set_ylabel(f"{name} [{units[i]}]")
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_swingup_input(
    t: np.ndarray,
    inputs: Mapping[str, np.ndarray],
    names: Sequence[str],
    units: Sequence[str],
    limits: Sequence[float],
    *,
    title: str,
):
    """Inputs held over each sample (steps), one panel per input, limits dashed."""
    nu = len(names)
    fig, axes = plt.subplots(nu, 1, figsize=(9, 2.3 * nu + 0.7), sharex=True, squeeze=False)
    for j, name in enumerate(names):
        ax = axes[j, 0]
        for label, u in inputs.items():
            ax.step(t, u[:, j], where="post", lw=1.0, label=label)
        for b in (-limits[j], limits[j]):
            ax.axhline(b, color="tab:red", ls="--", lw=0.9)
        ax.set_ylabel(f"{name} [{units[j]}]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_solve_times(solves: Mapping[str, tuple[np.ndarray, np.ndarray]], period: float, *, title: str):
    """Solver wall time per step against the sampling period (log scale).

    Parameters
    ----------
    solves : dict label -> (t, solve_time), both shape (n,), s
    period : float
        Sampling period of the controller, s.
    """
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.4), gridspec_kw={"width_ratios": [3, 1]})
    ax = axes[0]
    all_times = []
    for label, (ts, times) in solves.items():
        ax.semilogy(ts, 1e3 * np.asarray(times), ".", ms=3, label=label)
        all_times.append(1e3 * np.asarray(times))
    ax.axhline(1e3 * period, color="tab:red", ls="--", lw=1.0, label=f"period {1e3 * period:g} ms")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("solve time [ms]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax = axes[1]
    if all_times:
        ax.hist(all_times, bins=30, label=list(solves), histtype="step")
    ax.axvline(1e3 * period, color="tab:red", ls="--", lw=1.0)
    ax.set_xlabel("solve time [ms]")
    ax.set_ylabel("solves")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def animate_rig(
    path: Path,
    t: np.ndarray,
    lines: Sequence[np.ndarray],
    fixed: Sequence[np.ndarray],
    xlim: tuple[float, float],
    ylim: tuple[float, float],
    *,
    title: str,
    fps: int = 25,
    labels: Sequence[str] = (),
) -> Path:
    """Write a GIF animation of a rig: the still parts drawn once, the moving ones once per frame.

    matplotlib's ``FuncAnimation.save`` renders every frame twice (its ``draw_idle`` draws at once
    on Agg, then the writer's ``savefig`` draws again) and redraws axes, grid and title each time;
    here the background is rendered once and each frame only draws the moving polylines and the
    time stamp over it (Agg blitting), and Pillow writes the GIF.

    Parameters
    ----------
    path : Path
        Output ``.gif`` file (written through a temporary file).
    t : ndarray, shape (N,)
        Time of each frame of ``lines``, s; frames are subsampled to ``fps``.
    lines : list of ndarray, each shape (N, k, 2)
        Moving polylines (m).
    fixed : list of ndarray, each shape (k, 2)
        Static polylines.
    """
    from PIL import Image

    path = Path(path)
    t = np.asarray(t, dtype=float)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    stride = max(1, int(round(1.0 / (fps * dt))))
    frames = np.arange(0, t.size, stride)
    fig, ax = plt.subplots(figsize=(4.8, 4.2), dpi=70)
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    for f in fixed:
        ax.plot(f[:, 0], f[:, 1], color="0.4", lw=1.5)
    artists = [ax.plot([], [], "o-", lw=3, ms=4, label=(labels[i] if i < len(labels) else None), animated=True)[0]
               for i in range(len(lines))]
    stamp = ax.text(0.02, 0.95, "", transform=ax.transAxes, fontsize=9, va="top", animated=True)
    ax.set_title(title, fontsize=10)
    canvas = fig.canvas
    canvas.draw()  # everything but the animated artists, once
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for k in frames:
        canvas.restore_region(background)
        for art, poly in zip(artists, lines):
            art.set_data(poly[k, :, 0], poly[k, :, 1])
            ax.draw_artist(art)
        stamp.set_text(f"t = {t[k]:.2f} s")
        ax.draw_artist(stamp)
        images.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy()))
        progress.update(unit="frames")  # one more frame of an open phase counting frames
    plt.close(fig)
    tmp = path.with_name(f".{path.stem}.tmp.gif")
    images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    tmp.replace(path)
    return path


# ------------------------------------------------------------------ diagnosis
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
