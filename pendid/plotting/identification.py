"""Figures of an identification: measured against simulated, residuals, residual correlations,
the parameter correlation matrix and the frequency-domain check."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
from matplotlib.ticker import MaxNLocator

from pendid.plotting.base import DPI, envelope, fixed_layout, plt


#: :func:`envelope` columns per pixel column of the PNG.  Measured on a 120 000-sample chirp (input,
#: two outputs, one simulation; 9 in at 110 dpi): 1 per pixel changes 30 000 of the 784 000 pixels by
#: more than 0.1 (antialiased strokes of a dense trace cover a pixel differently), 4 per pixel 12 000
#: by more than 0.1 and 271 by more than 0.3 (no visible change), drawn 3.7x faster than in full
COLUMNS_PER_PIXEL = 4


def _columns(fig) -> int:
    """:func:`envelope` columns for ``fig``: :data:`COLUMNS_PER_PIXEL` per pixel column of its whole PNG."""
    return int(np.ceil(fig.get_figwidth() * DPI)) * COLUMNS_PER_PIXEL


def _axis_limits(measured: np.ndarray | None, sims: Sequence[np.ndarray]) -> tuple[tuple[float, float] | None, list[bool]]:
    """y-limits of one output panel, and which simulations leave them (drawn clipped).

    The limits span the measured signal and the first simulation; a later
    simulation within one such span of them widens them, one further out
    (a starting model that runs away) is clipped.
    """
    def span(v):
        v = v[np.isfinite(v)] if v is not None else np.empty(0)
        return (float(v.min()), float(v.max())) if v.size else None

    ranges = [r for r in (span(measured), span(sims[0]) if sims else None) if r is not None]
    if not ranges:
        return None, [False] * len(sims)
    lo, hi = min(r[0] for r in ranges), max(r[1] for r in ranges)
    width = hi - lo if hi > lo else max(abs(hi), 1.0)
    leaves = [False]
    for sim in sims[1:]:
        r = span(sim)
        inside = r is None or (r[0] >= lo - width and r[1] <= hi + width)
        if inside and r is not None:
            lo, hi = min(lo, r[0]), max(hi, r[1])
        leaves.append(not inside)
    pad = 0.08 * (hi - lo) if hi > lo else 0.1 * width
    return (lo - pad, hi + pad), leaves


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
    styles: Mapping[str, Mapping] | None = None,
):
    """One panel per output (measured and one or more simulations) and one for the inputs.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Time, s.
    measured : ndarray, shape (N, ny)
        NaN columns (outputs the run does not measure) are skipped.
    simulated : dict label -> ndarray, shape (N, ny)
        The first is drawn solid and sets the axes with the measurement; a
        later one that leaves them is clipped, and its label says so.
    fits : dict label -> (output name -> fit %), optional
        Shown in the legend after each simulation's label.
    styles : dict label -> matplotlib line keywords, optional
        Overrides (colour, line style, width) per simulation.
    """
    ny = len(names)
    rows = ny + (1 if u is not None else 0)
    fig, axes = plt.subplots(rows, 1, figsize=(9, 2.2 * rows + 0.6), sharex=True, squeeze=False)
    axes = axes[:, 0]
    columns = _columns(fig)  # traces thinned to what the PNG shows (envelope)
    sims = list(simulated.items())
    for i in range(ny):
        ax = axes[i]
        has_measured = bool(np.any(np.isfinite(measured[:, i])))
        if has_measured:
            ax.plot(*envelope(t, measured[:, i], columns), color="0.2", lw=1.0, label="measured")
        limits, leaves = _axis_limits(measured[:, i] if has_measured else None, [sim[:, i] for _, sim in sims])
        for k, (label, sim) in enumerate(sims):
            pct = (fits or {}).get(label, {}).get(names[i])
            shown = label if pct is None or not np.isfinite(pct) else f"{label}, fit {pct:.1f} %"
            shown += " (leaves the axes)" if leaves[k] else ""
            style = {"lw": 1.2, "ls": "-" if k == 0 else "--", **dict((styles or {}).get(label, {}))}
            ax.plot(*envelope(t, sim[:, i], columns), label=shown, **style)
        if limits is not None:
            ax.set_ylim(*limits)
        ax.set_ylabel(f"{names[i]} [{units[i]}]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    if u is not None:
        ax = axes[-1]
        for j in range(u.shape[1]):
            ax.step(*envelope(t, u[:, j], columns), where="post", lw=1.0, label=f"{input_names[j]} [{input_units[j]}]")
        ax.set_ylabel("input")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title + (f" ({role})" if role else ""))
    fixed_layout(fig, left=1.0, hspace=0.2)  # the margins tight_layout finds here, without measuring
    return fig


def plot_residuals(t: np.ndarray, residuals: np.ndarray, names: Sequence[str], units: Sequence[str], *, title: str):
    """Residual (measured - simulated) over time, one panel per output."""
    ny = len(names)
    fig, axes = plt.subplots(ny, 1, figsize=(9, 1.9 * ny + 0.6), sharex=True, squeeze=False)
    columns = _columns(fig)
    for i in range(ny):
        ax = axes[i, 0]
        ax.plot(*envelope(t, residuals[:, i], columns), lw=0.8, color="tab:red")
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_ylabel(f"e {names[i]} [{units[i]}]")
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title)
    fixed_layout(fig, left=1.0, hspace=0.2)
    return fig


def plot_correlations(
    lags: np.ndarray,
    auto: Mapping[str, np.ndarray],
    cross: Mapping[str, np.ndarray],
    band: float,
    *,
    title: str,
    band_label: str = "99 % band",
    dt: float | None = None,
):
    """Residual autocorrelation (lags >= 0) and residual-input cross-correlation (all lags) with bands.

    ``auto`` maps output name -> correlation at ``lags >= 0``; ``cross`` maps
    ``"output x input"`` -> correlation at ``lags`` (negative and positive).
    ``lags`` are in samples; with ``dt`` (the sampling period, s) the axes
    show them in s.
    """
    n = max(len(auto), len(cross))
    fig, axes = plt.subplots(n, 2, figsize=(10, 2.0 * n + 0.6), squeeze=False)
    pos = lags >= 0
    x = lags * dt if dt else lags
    for i, (name, r) in enumerate(auto.items()):
        ax = axes[i, 0]
        ax.vlines(x[pos], 0, r, color="tab:blue", lw=1.0)
        ax.axhspan(-band, band, color="tab:orange", alpha=0.2, label=band_label)
        ax.set_ylabel(f"R_ee {name}")
        ax.grid(True, alpha=0.3)
        if i == 0:
            ax.legend(fontsize=8)
    for i, (name, r) in enumerate(cross.items()):
        ax = axes[i, 1]
        ax.vlines(x, 0, r, color="tab:green", lw=1.0)
        ax.axhspan(-band, band, color="tab:orange", alpha=0.2)
        ax.set_ylabel(f"R_eu {name}")
        ax.grid(True, alpha=0.3)
    for j in range(2):
        for i in range(n):
            axes[i, j].xaxis.set_major_locator(MaxNLocator(6))
            if not axes[i, j].has_data():
                axes[i, j].axis("off")
        axes[-1, j].set_xlabel("lag [s]" if dt else "lag [samples]")
    axes[0, 0].set_title("residual autocorrelation")
    axes[0, 1].set_title("residual-input cross-correlation")
    fig.suptitle(title)
    fixed_layout(fig, left=0.85, top=0.7, hspace=0.45, wspace=0.95)
    return fig


def plot_correlation_matrix(
    corr: np.ndarray,
    names: Sequence[str],
    *,
    title: str = "parameter correlation",
    undetermined: Sequence[bool] | None = None,
    notes: Sequence[str] | None = None,
):
    """Correlation matrix of the estimated parameters, annotated.

    Parameters
    ----------
    corr : ndarray, shape (k, k)
    names : sequence of str, length k
    undetermined : sequence of bool, length k, optional
        Entries the runs do not determine (no interval): their rows and
        columns are drawn grey with a dash, not as a correlation of 0.
    notes : sequence of str, length k, optional
        A short note per entry added to its tick label (``at bound``).
    """
    k = len(names)
    grey = np.zeros(k, dtype=bool) if undetermined is None else np.asarray(undetermined, dtype=bool)
    mask = grey[:, None] | grey[None, :] | ~np.isfinite(corr)
    labels = [n + (f" ({notes[i]})" if notes and notes[i] else "") for i, n in enumerate(names)]
    fig, ax = plt.subplots(figsize=(1.6 + 0.8 * k, 1.0 + 0.7 * k))
    cmap = plt.get_cmap("RdBu_r").with_extremes(bad="0.8")
    im = ax.imshow(np.ma.masked_array(corr, mask=mask), vmin=-1, vmax=1, cmap=cmap)
    ax.set_xticks(range(k), labels, rotation=45, ha="right")
    ax.set_yticks(range(k), labels)
    for i in range(k):
        for j in range(k):
            text = "–" if mask[i, j] else f"{corr[i, j]:.2f}"
            ax.text(j, i, text, ha="center", va="center", fontsize=8,
                    color="white" if not mask[i, j] and abs(corr[i, j]) > 0.6 else "black")
    fig.colorbar(im, ax=ax, shrink=0.8)
    ax.set_title(title + ("\ngrey: not identifiable from these runs (no interval, no correlation)" if grey.any() else ""),
                 fontsize=10)
    fig.tight_layout()
    return fig


def _phases_deg(measured: np.ndarray, simulated: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Phases in degrees: the measured one unwrapped, the simulated one on the 360 deg branch nearest it.

    Unwrapped on its own, a simulated response can pass a lightly damped zero
    pair the other way round and end 360 deg away; drawn as the measured phase
    plus ``angle(G_sim / G_meas)`` the gap between the lines is the phase error.
    """
    phase = np.degrees(np.unwrap(np.angle(measured)))
    with np.errstate(divide="ignore", invalid="ignore"):
        error = np.degrees(np.angle(simulated / measured))
    return phase, phase + error


def plot_frequency_response(
    freq: np.ndarray,
    measured: Mapping[str, np.ndarray],
    simulated: Mapping[str, np.ndarray],
    *,
    title: str,
    units: Mapping[str, str] | None = None,
    input_name: str = "u",
    input_unit: str = "",
):
    """Bode plot of ``Y/U``, measured and simulated, per output: magnitude (log-log) and phase.

    Parameters
    ----------
    freq : ndarray, shape (nf,)
        Frequency, Hz.
    measured, simulated : dict output name -> ndarray, shape (nf,)
        The response: complex (magnitude and phase drawn; the simulated phase
        on the 360 deg branch nearest the measured, so the gap is the phase
        error) or real (its magnitude only, no phase panel).
    units : dict output name -> unit, optional
        The magnitude's unit is output unit per input unit (``rad/V``).
    """
    n = len(measured)
    complex_ = all(np.iscomplexobj(v) for v in (*measured.values(), *simulated.values()))
    cols = 2 if complex_ else 1
    fig, axes = plt.subplots(n, cols, figsize=(6 * cols, 2.5 * n + 0.6), sharex=True, squeeze=False)
    for i, name in enumerate(measured):
        unit = (units or {}).get(name, "")
        per = f"{unit}/{input_unit}" if unit and input_unit else (unit or "")
        ax = axes[i, 0]
        ax.loglog(freq, np.abs(measured[name]), color="0.2", lw=1.0, label="measured")
        ax.loglog(freq, np.abs(simulated[name]), color="tab:blue", lw=1.2, label="simulated")
        ax.set_ylabel(f"|{name}/{input_name}|" + (f" [{per}]" if per else ""))
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        if complex_:
            bx = axes[i, 1]
            phase_measured, phase_simulated = _phases_deg(measured[name], simulated[name])
            bx.semilogx(freq, phase_measured, color="0.2", lw=1.0, label="measured")
            bx.semilogx(freq, phase_simulated, color="tab:blue", lw=1.2, label="simulated")
            bx.set_ylabel(f"phase {name}/{input_name} [deg]")
            bx.grid(True, which="both", alpha=0.3)
    for j in range(cols):
        axes[-1, j].set_xlabel("f [Hz]")
    if complex_:
        axes[0, 0].set_title("magnitude", fontsize=10)
        axes[0, 1].set_title("phase (simulated: the 360° branch nearest the measured)", fontsize=10)
    fig.suptitle(title)
    fixed_layout(fig, left=0.85, bottom=0.6, top=0.7 if complex_ else 0.5, hspace=0.2, wspace=0.95)
    return fig
