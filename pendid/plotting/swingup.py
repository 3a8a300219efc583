"""Figures of a swing-up: closed-loop states and inputs, solver times, and the rig animated (GIF)."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from pendid import progress
from pendid.plotting.base import plt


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
