"""The one place matplotlib is imported (non-interactive Agg backend), and :func:`save`.

Every figure module of :mod:`pendid.plotting` takes ``plt`` from here.
"""

from __future__ import annotations

import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from pendid import progress  # noqa: E402

__all__ = ["plt", "save"]

log = logging.getLogger("pendid.plotting")  # phases for `pendid -v`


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
