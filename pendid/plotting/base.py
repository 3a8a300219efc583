"""The one place matplotlib is imported (non-interactive Agg backend), :func:`save` and :func:`envelope`.

Every figure module of :mod:`pendid.plotting` takes ``plt`` from here.
:func:`envelope` thins a long trace to what a PNG of :data:`DPI` can show
(the first, lowest, highest and last sample of each of a few columns per
pixel), so a 120 000-sample run is drawn from some 16 000 points without a
visible change; a run shorter than that is drawn as it is.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from pendid import progress  # noqa: E402

__all__ = ["plt", "save", "envelope", "fixed_layout", "DPI"]

#: dots per inch of every PNG pendid writes
DPI = 110
#: zlib level of the PNGs: 3 encodes about twice as fast as PIL's default 6 for a file a few % larger
PNG_COMPRESS_LEVEL = 3

log = logging.getLogger("pendid.plotting")  # phases for `pendid -v`


def save(fig, path: Path, *, crop: bool = True) -> Path:
    """Save a figure as PNG (:data:`DPI`) through a temporary file, then close it.

    ``crop`` True: the image is cropped to what is drawn (``bbox_inches="tight"``,
    which draws the figure once more to find it), for a figure with something
    outside its axes grid (a legend beside it); False: the figure as laid out
    (every figure module lays its figure out to fit: ``tight_layout`` or :func:`fixed_layout`).
    """
    path = Path(path)
    log.info("figure %s", path.name)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=DPI, bbox_inches="tight" if crop else None,
                pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    plt.close(fig)
    tmp.replace(path)
    progress.update(info=path.name, unit="figures")  # one more figure of an open figures phase (pendid.progress)
    return path


def envelope(x: np.ndarray, y: np.ndarray, columns: int) -> tuple[np.ndarray, np.ndarray]:
    """``(x, y)`` thinned to at most four samples per column of ``columns`` equal spans of ``x``'s range.

    Each column keeps its first and last sample (so the line between two
    columns is the one of the full trace) and its lowest and highest one (so
    the vertical extent drawn in the column is the full trace's), in their
    order in time.  A non-finite sample (a gap: NaN in ``x`` or ``y``) is kept
    where the first of a stretch of them stands, so gaps stay gaps.  With
    ``columns`` at least the axes' width in pixels each pixel column keeps
    its extent; a few columns per pixel keep the antialiasing too.

    Parameters
    ----------
    x : ndarray, shape (N,)
        Non-decreasing where finite (time, s).
    y : ndarray, shape (N,)
    columns : int
        Spans of ``x``'s finite range (pixel columns of the drawing).

    Returns
    -------
    x, y : ndarray, shape (M,), M <= N
        The kept samples, in their order; the inputs themselves when ``N <= 4 columns``.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    n = x.size
    if n <= 4 * columns or columns < 1:
        return x, y
    finite = np.isfinite(x) & np.isfinite(y)
    if not finite.any():
        return x, y
    lo, hi = np.min(x[finite]), np.max(x[finite])
    width = (hi - lo) or 1.0
    column = np.zeros(n, dtype=np.int64)
    column[finite] = np.minimum(((x[finite] - lo) / width * columns).astype(np.int64), columns - 1)
    # a stretch of finite samples between gaps is its own series of columns: the key never repeats across a gap
    key = np.where(finite, np.cumsum(~finite) * columns + column, -1)
    starts = np.flatnonzero(finite & np.r_[True, key[1:] != key[:-1]])
    ends = np.flatnonzero(finite & np.r_[key[1:] != key[:-1], True])
    index = np.flatnonzero(finite)
    order = index[np.lexsort((y[index], key[index]))]  # by column, then by value
    first_sorted = np.flatnonzero(np.r_[True, key[order][1:] != key[order][:-1]])
    last_sorted = np.r_[first_sorted[1:] - 1, order.size - 1]
    gaps = np.flatnonzero(~finite & np.r_[True, finite[:-1]])  # the first sample of each stretch of gaps
    keep = np.unique(np.concatenate([starts, ends, order[first_sorted], order[last_sorted], gaps]))
    return x[keep], y[keep]


def fixed_layout(fig, *, left: float = 0.9, right: float = 0.2, bottom: float = 0.55, top: float = 0.5,
                 hspace: float = 0.3, wspace: float = 0.9) -> None:
    """Lay out ``fig``'s grid of axes with fixed margins and gaps, in inches (no ``tight_layout``).

    ``tight_layout`` measures every tick label of every axes before the
    figure is drawn, which costs about as much as drawing it; for a figure
    whose labels are known in advance (short tick labels, one suptitle) fixed
    margins give the same picture for free.

    Parameters
    ----------
    fig : matplotlib Figure
        Axes made by ``plt.subplots`` (one grid).
    left, right, bottom, top : float
        Margins, in: tick labels and axis label on the left, the x label at
        the bottom, the suptitle (and axes titles) at the top.
    hspace, wspace : float
        Gaps between rows and between columns, in.
    """
    width, height = fig.get_size_inches()
    grid = fig.axes[0].get_subplotspec().get_gridspec()
    rows, cols = grid.get_geometry()
    h = (height - top - bottom - (rows - 1) * hspace) / rows
    w = (width - left - right - (cols - 1) * wspace) / cols
    fig.subplots_adjust(left=left / width, right=1 - right / width, bottom=bottom / height, top=1 - top / height,
                        hspace=hspace / h if rows > 1 else 0.0, wspace=wspace / w if cols > 1 else 0.0)
