"""Figures of the force a model lacks (:mod:`pendid.discover`): against the discovered term, and over the state.

Part of :mod:`pendid.plotting` (its :func:`~pendid.plotting.save` and Agg
backend); computation modules never import this one, they hand it arrays
(:meth:`pendid.discover.Discovery.term_forces`, :meth:`~pendid.discover.Discovery.force_map`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from pendid.plotting.base import plt, save

if TYPE_CHECKING:  # pragma: no cover
    from pendid.discover import Discovery, Location

__all__ = ["plot_force_against_term", "plot_force_map", "write_discovery_figures"]


def plot_force_against_term(
    runs: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]],
    joint: str,
    unit: str,
    *,
    term_label: str = "",
    title: str | None = None,
):
    """One panel per run: the smoothed missing force with its ±2σ band, and the discovered term's force.

    Parameters
    ----------
    runs : sequence of (name, t, force, std, term)
        ``t`` in s, ``force`` and ``std`` the smoothed force and its standard
        deviation, ``term`` the discovered effect's force along the run
        (None: not drawn), all shape (N,).
    joint, unit : str
        Joint name and force unit.
    term_label : str
        Legend label of the term (``-0.1 v |v|``).
    """
    fig, axes = plt.subplots(len(runs), 1, figsize=(8, 2.6 * len(runs)), squeeze=False)
    for ax, (name, t, force, std, term) in zip(axes[:, 0], runs):
        ax.fill_between(t, force - 2 * std, force + 2 * std, color="C0", alpha=0.25, label="±2σ")
        ax.plot(t, force, color="C0", lw=1.0, label="estimated (smoothed)")
        if term is not None:
            ax.plot(t, term, color="C3", lw=1.0, ls="--", label=term_label or "discovered term")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(f"force on {joint} [{unit}]")
        ax.set_title(name, fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title or f"missing force on joint {joint}")
    fig.tight_layout()
    return fig


def plot_force_map(q: np.ndarray, v: np.ndarray, force: np.ndarray, location: "Location", *, title: str | None = None):
    """The missing force over the joint's position and velocity, with the grid and the located cell outlined."""
    qu, vu, fu = location.units
    fig, ax = plt.subplots(figsize=(6.5, 5))
    lim = float(np.nanmax(np.abs(force))) or 1.0
    sc = ax.scatter(q, v, c=force, cmap="coolwarm", vmin=-lim, vmax=lim, s=4)
    fig.colorbar(sc, ax=ax, label=f"missing force [{fu}]")
    for e in location.q_edges:
        ax.axvline(e, color="0.6", lw=0.5)
    for e in location.v_edges:
        ax.axhline(e, color="0.6", lw=0.5)
    (q0, q1), (v0, v1) = location.q_range, location.v_range
    ax.add_patch(plt.Rectangle((q0, v0), q1 - q0, v1 - v0, fill=False, ec="k", lw=2))
    ax.set_xlabel(f"q [{qu}]")
    ax.set_ylabel(f"v [{vu}]")
    ax.set_title(title or f"joint {location.joint}: mean {location.force:.3g} {fu} in the outlined cell "
                 f"(z = {location.z:.1f})", fontsize=9)
    fig.tight_layout()
    return fig


def write_discovery_figures(discovery: "Discovery", directory: str | Path) -> list[Path]:
    """``force_<joint>.png`` for the chosen term's joint (force against the term) and
    ``force_map_<joint>.png`` for each located joint; returns the files written."""
    directory = Path(directory)
    out = []
    if discovery.chosen is not None:
        joint = discovery.chosen.name.split(":")[1]
        runs, unit, label = discovery.term_forces()
        out.append(save(plot_force_against_term(runs, joint, unit, term_label=label), directory / f"force_{joint}.png"))
    for loc in discovery.located:
        q, v, f = discovery.force_map(loc.joint)
        out.append(save(plot_force_map(q, v, f, loc), directory / f"force_map_{loc.joint}.png"))
    return out
