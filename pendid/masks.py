"""Masks: the samples of a measured output that its sensor did not measure.

A run's output may hold samples that are not measurements: an angle sensor
that reads a constant inside a dead zone (the physical cart-pole's angle
sticks near 1.15 rad while the pole passes), a reading the logger repeated
because the sensor gave no new one (stale samples), or samples a recording
flags itself.  An output's ``mask`` in a run config names them::

    outputs:
      theta: {column: angle, unwrap: true, mask: {exclude: [[1.10, 1.20]], stale: 3}}
      x: {column: position, mask: {measured: position_valid}}

- ``exclude``: ranges ``[low, high]`` of the recorded column (inclusive);
- ``stale: N`` (``true``: 2): a reading held on ``N`` or more consecutive
  samples was measured once, at the first of them; its repeats are masked;
- ``measured``: a column of 1 (measured) and 0 (not), or true/false.

Ranges and repeats are read on the column as recorded in the file (before
``scale``, ``unit``, ``sign``, ``offset`` and ``unwrap``), on the file's own
samples (before ``window`` and ``dt``): they describe the sensor's readings.

A masked sample becomes NaN in :attr:`pendid.run.Run.y`, the one meaning of
"not measured" in pendid (an output a run does not record is NaN
throughout): the residuals give it weight 0
(:func:`pendid.identify.runs.setup_run`), fit % and NRMSE leave it out
(:func:`pendid.metrics.nrmse`), the diagnosis' residual tests skip it, the
state reconstructions for initial and segment states do not use it
(:func:`pendid.run.infer_initial_state`,
:func:`pendid.identify.runs.state_guess`), and resampling onto ``dt`` leaves
a grid sample NaN when it is interpolated from a masked one.  Unwrapping is
done before masking, on every sample.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from pendid.errors import DataError, shown

if TYPE_CHECKING:  # pragma: no cover
    from pendid.config_runs import OutputMask

__all__ = ["unmeasured_samples", "held_repeats", "mask_note"]


def held_repeats(values: np.ndarray, count: int) -> np.ndarray:
    """Repeats of readings held on at least ``count`` consecutive samples, shape (N,) bool.

    The first sample of each such hold is kept (the sensor measured it); the
    ones after it are flagged.  Holds shorter than ``count`` are kept whole.
    """
    values = np.asarray(values, dtype=float)
    out = np.zeros(values.size, dtype=bool)
    if values.size == 0:
        return out
    start = 0
    for k in range(1, values.size + 1):
        if k == values.size or values[k] != values[start]:
            if k - start >= count:
                out[start + 1 : k] = True
            start = k
    return out


def _flag_column(frame: pd.DataFrame, column: str, path: Path, key: str) -> np.ndarray:
    """A ``measured`` column as bool (True: measured); anything but 0/1 or true/false is a DataError."""
    from pendid.data import missing_column_error

    if column not in frame.columns:
        raise missing_column_error(frame, column, path, key)
    raw = frame[column]
    if raw.dtype == bool:
        return raw.to_numpy(dtype=bool)
    text = raw.astype(str).str.strip().str.lower()
    words = {"true": 1.0, "false": 0.0}
    values = pd.to_numeric(text.map(lambda v: words.get(v, v)), errors="coerce").to_numpy(dtype=float)
    bad = np.flatnonzero(~np.isin(values, (0.0, 1.0)))
    if bad.size:
        raise DataError(f"{path}: {key}: column {column!r} must hold 1 (measured) or 0 (not measured) per "
                        f"sample, found {shown(raw.iloc[bad[0]])} at data row {bad[0] + 1}")
    return values == 1.0


def unmeasured_samples(frame: pd.DataFrame, column: str, mask: "OutputMask", path: Path,
                       key: str) -> tuple[np.ndarray, dict[str, int]]:
    """The file rows of ``column`` that ``mask`` says were not measured.

    Parameters
    ----------
    frame : DataFrame
        The run's CSV file.
    column : str
        The output's column; its values were checked numeric and finite.
    mask : OutputMask
    path : Path
        The file, for errors.
    key : str
        Where the mask is in the config (``runs[0].outputs.theta.mask``), for errors.

    Returns
    -------
    masked : ndarray of bool, shape (N,)
        True where the sample is not a measurement.
    counts : dict
        Samples flagged by each rule (``exclude``, ``stale``, ``measured``; a
        sample may be flagged by several).
    """
    values = pd.to_numeric(frame[column], errors="coerce").to_numpy(dtype=float)
    masked = np.zeros(values.size, dtype=bool)
    counts: dict[str, int] = {}
    if mask.exclude:
        inside = np.zeros(values.size, dtype=bool)
        for low, high in mask.exclude:
            inside |= (values >= low) & (values <= high)
        counts["exclude"] = int(inside.sum())
        masked |= inside
    if mask.stale is not None:
        repeats = held_repeats(values, mask.stale)
        counts["stale"] = int(repeats.sum())
        masked |= repeats
    if mask.measured is not None:
        unflagged = ~_flag_column(frame, mask.measured, path, f"{key}.measured")
        counts["measured"] = int(unflagged.sum())
        masked |= unflagged
    if masked.all():
        raise DataError(f"{path}: {key}: every one of the {values.size} samples of column {column!r} is masked "
                        f"({mask_note(counts)}); expected some measured samples")
    return masked, counts


def mask_note(counts: dict[str, int]) -> str:
    """``"exclude 20, stale 3"``: the samples each rule flagged."""
    return ", ".join(f"{rule} {n}" for rule, n in counts.items())
