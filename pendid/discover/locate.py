"""Where a model is wrong when no sparse term explains the force it lacks: joint, region of the state, size.

The smoothed force on the joint, less what a refit of the model's free
parameters would make (:mod:`pendid.discover.sparse`'s nuisance columns), is
averaged over a grid of the joint's position and velocity (quantile bins
of the recorded motion, so each cell holds about the same number of
samples).  Whether the grid shows a force at all is asked as of the sparse
terms: an additive piecewise-constant map ``g(q) + h(v)`` over the grid's
bins (one indicator column per bin, with the nuisance columns) must predict a share of the force on runs left out
(:func:`pendid.discover.sparse.cross_validate` without a threshold).  The
cell whose mean force is largest against its standard deviation is the
region; the force there is compared with the joint's force
scale (the largest force the inputs, gravity or the weight exert on it,
:mod:`pendid.effects.scale`) and with the RMS of the modelled net force
``m_j a_j`` along the runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Location", "locate", "grid_edges", "cell_indicators"]


@dataclass
class Location:
    """The region of a joint's state where the model lacks most force.

    Attributes
    ----------
    joint : str
    q_range, v_range : tuple of float
        The cell: position (rad or m) and velocity (rad/s or m/s) intervals.
    force : float
        Mean missing force in the cell, N m or N (positive: the plant pushes
        harder in the joint's positive direction than the model).
    z : float
        ``force`` over its standard deviation (the cell's mean smoother std
        over the square root of its decorrelated sample count).
    share_of_scale : float
        ``|force|`` over the joint's force scale.
    share_of_modelled : float
        RMS of the missing force over the RMS of the modelled net force ``m_j a_j``.
    q_edges, v_edges : ndarray
        The grid's edges.
    grid : ndarray, shape (bins, bins)
        Mean missing force per cell (NaN: empty), rows over ``q``, columns over ``v``.
    units : tuple of str
        Position, velocity and force units.
    explained : float
        Share of the force the grid predicts on runs left out (NaN: not asked).
    """

    joint: str
    q_range: tuple[float, float]
    v_range: tuple[float, float]
    force: float
    z: float
    share_of_scale: float
    share_of_modelled: float
    q_edges: np.ndarray
    v_edges: np.ndarray
    grid: np.ndarray
    units: tuple[str, str, str]
    explained: float = float("nan")

    def sentence(self) -> str:
        qu, vu, fu = self.units
        direction = "positive" if self.force > 0 else "negative"
        return (
            f"the model lacks a force on joint {self.joint}: largest where {self.q_range[0]:.3g} <= q <= "
            f"{self.q_range[1]:.3g} {qu} and {self.v_range[0]:.3g} <= v <= {self.v_range[1]:.3g} {vu}, "
            f"{abs(self.force):.3g} {fu} in the {direction} direction (z = {self.z:.1f} against its band; "
            f"{100 * self.share_of_scale:.1f} % of the "
            f"joint's force scale); over the runs it is {100 * self.share_of_modelled:.1f} % of the modelled net "
            "force (RMS)"
        )

    def to_dict(self) -> dict:
        return {
            "joint": self.joint, "q_range": list(self.q_range), "v_range": list(self.v_range),
            "force": self.force, "z": self.z, "share_of_scale": self.share_of_scale,
            "share_of_modelled": self.share_of_modelled, "units": list(self.units), "explained_cv": self.explained,
        }


def grid_edges(q: np.ndarray, v: np.ndarray, bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Quantile edges of the position and velocity grid, ``bins`` cells per axis (fewer where values repeat)."""
    return (np.unique(np.quantile(q, np.linspace(0, 1, bins + 1))),
            np.unique(np.quantile(v, np.linspace(0, 1, bins + 1))))


def _cells(q, v, q_edges, v_edges):
    iq = np.clip(np.searchsorted(q_edges, q, side="right") - 1, 0, q_edges.size - 2)
    iv = np.clip(np.searchsorted(v_edges, v, side="right") - 1, 0, v_edges.size - 2)
    return iq, iv


def cell_indicators(q: np.ndarray, v: np.ndarray, q_edges: np.ndarray, v_edges: np.ndarray) -> np.ndarray:
    """One 0/1 column per position bin and one per velocity bin, shape (N, bins_q + bins_v).

    The regressors of an additive piecewise-constant map ``g(q) + h(v)``:
    fewer cells than the full grid (8 against 16), so it carries over to a
    run that visits other parts of it.
    """
    iq, iv = _cells(q, v, q_edges, v_edges)
    nq = q_edges.size - 1
    out = np.zeros((q.size, nq + v_edges.size - 1))
    out[np.arange(q.size), iq] = 1.0
    out[np.arange(q.size), nq + iv] = 1.0
    return out


def locate(joint: str, q: np.ndarray, v: np.ndarray, residual: np.ndarray, std: np.ndarray,
           modelled: np.ndarray, scale: float, units: tuple[str, str, str], *, bins: int = 4,
           correlation: int = 1) -> Location:
    """The cell of the ``(q, v)`` grid where the missing force stands out most (module docstring).

    Parameters
    ----------
    q, v : ndarray, shape (N,)
        Smoothed joint position and velocity over all runs.
    residual : ndarray, shape (N,)
        Missing force beyond what the free parameters make, N m or N.
    std : ndarray, shape (N,)
        Its smoother standard deviation.
    modelled : ndarray, shape (N,)
        Modelled net force ``m_j a_j`` along the same samples.
    scale : float
        The joint's force scale.
    bins : int
        Cells per axis.
    correlation : int
        Samples over which the smoothed force is correlated (the count of a
        cell is divided by it for the mean's standard deviation).
    """
    q_edges, v_edges = grid_edges(q, v, bins)
    iq, iv = _cells(q, v, q_edges, v_edges)
    grid = np.full((q_edges.size - 1, v_edges.size - 1), np.nan)
    zs = np.full_like(grid, np.nan)
    for a in range(grid.shape[0]):
        for b in range(grid.shape[1]):
            sel = (iq == a) & (iv == b)
            if sel.sum() < 2:
                continue
            grid[a, b] = float(np.mean(residual[sel]))
            sem = float(np.mean(std[sel])) / np.sqrt(max(sel.sum() / max(correlation, 1), 1.0))
            zs[a, b] = grid[a, b] / sem if sem > 0 else np.inf
    a, b = np.unravel_index(np.nanargmax(np.abs(zs)), zs.shape)
    rms_mod = float(np.sqrt(np.mean(modelled**2)))
    return Location(
        joint=joint, q_range=(float(q_edges[a]), float(q_edges[a + 1])),
        v_range=(float(v_edges[b]), float(v_edges[b + 1])), force=float(grid[a, b]), z=float(zs[a, b]),
        share_of_scale=float(abs(grid[a, b]) / scale) if scale > 0 else float("nan"),
        share_of_modelled=float(np.sqrt(np.mean(residual**2)) / rms_mod) if rms_mod > 0 else float("nan"),
        q_edges=q_edges, v_edges=v_edges, grid=grid, units=units,
    )
