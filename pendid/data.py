"""Recorded runs: CSV files mapped onto a model's inputs and outputs.

CSV conventions (those of the real recordings in ``shared/data``): one header
line of column names, comma separated (a run's ``delimiter`` names another
separator, e.g. ``;``), lines starting with ``#`` skipped (the cart-pole
files start with ``# Saving: 0.02 s``), a time column in s (``time_unit``:
ms, us), one column per signal.  Column names may hold spaces and brackets
(``theta [deg]``).  The config maps each model input and output to a column
with ``value = sign * scale * factor(unit) * column + offset``, where a
column's ``unit`` (deg, rev, mm, rpm, ...) converts onto the model signal's
unit (:data:`pendid.config.COLUMN_UNITS`).

A run must have strictly increasing time and no NaN in the columns it uses.
A run stays on its recorded time stamps: with jitter above 1 % of the
median step it is *irregular*, and every simulator steps it over its
recorded intervals (the input held over each, :attr:`Run.intervals`); with
less it is taken as sampled every median step.  Only an explicit ``dt``
resamples a run onto a fixed grid: inputs and feedforward by zero-order hold
(the value last applied), outputs and references by linear interpolation.
(Resampling a jittered run is not unbiased: the zero-order-hold input moves
its switching instants to the grid and interpolation smooths the outputs,
which biased inertias and the motor resistance beyond their intervals at
5 % jitter; ``tests/identify/test_jitter.py``.)

This module reads and checks the files; the run itself is
:class:`pendid.run.Run` (re-exported here), which also makes runs from arrays.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from pendid.errors import ConfigError, DataError, did_you_mean, shown
from pendid.limits import check_integrator_steps, check_samples
from pendid.models.base import PlantModel
from pendid.run import JITTER_TOLERANCE, Run, infer_initial_state

if TYPE_CHECKING:  # pragma: no cover
    from pendid.config import Column, ExperimentConfig, RunConfig

log = logging.getLogger(__name__)  # phases for `pendid -v`

__all__ = ["Run", "load_run", "load_runs", "read_csv", "column_values", "time_values", "missing_column_error",
           "split_run"]


def read_csv(path: Path, where: str, delimiter: str = ",") -> pd.DataFrame:
    """Read a CSV with a header line, skipping ``#`` comment lines; ``delimiter`` separates the columns."""
    if not path.is_file():
        raise DataError(f"{where}: file not found: {path}")
    try:
        frame = pd.read_csv(path, comment="#", skipinitialspace=True, sep=delimiter)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: not a readable CSV file: {str(exc).splitlines()[0]}") from None
    _refuse_duplicate_columns(path, delimiter)
    if frame.shape[1] == 1 and delimiter != ";" and ";" in str(frame.columns[0]):
        raise DataError(f"{path}: one column {str(frame.columns[0])[:40]!r} split by {delimiter!r}; the header "
                        "looks separated by ';' (give the run delimiter: ';')")
    frame.columns = [str(c).strip() for c in frame.columns]
    if frame.empty:
        raise DataError(f"{path}: no data rows")
    return frame


def _refuse_duplicate_columns(path: Path, delimiter: str = ",") -> None:
    """Refuse a header naming one column twice (pandas would silently rename the second ``V.1``)."""
    header = pd.read_csv(path, comment="#", skipinitialspace=True, header=None, nrows=1, dtype=str, sep=delimiter)
    names = [str(c).strip() for c in header.iloc[0].tolist()] if not header.empty else []
    for k, name in enumerate(names):
        if name in names[:k]:
            raise DataError(
                f"{path}: column {name!r} appears twice in the header (columns {names.index(name) + 1} and {k + 1}); "
                "expected unique column names"
            )


#: at most this many column names (each at most ``_NAME_CHARS`` characters) in a "not in file" error
_LISTED_COLUMNS, _NAME_CHARS = 12, 40


def missing_column_error(frame: pd.DataFrame, column: str, path: Path, key: str) -> DataError:
    """"column not in file": the file's column names only when it parsed as pendid's CSV format.

    That is a header line over at least two columns of numbers (empty cells
    allowed); otherwise the header line may be anything (a key, a password),
    and the error does not repeat it.  Long lists are cut.
    """
    numeric = frame.shape[1] >= 2 and all(
        not (pd.to_numeric(frame[c], errors="coerce").isna() & frame[c].notna()).any() for c in frame.columns
    )
    if not numeric:
        return DataError(f"{path}: {key}: column {column!r} not in file (the file is not a CSV of numeric "
                         "columns under a header line, so its first line is not shown)")
    names = ["".join(ch if ch.isprintable() else "?" for ch in str(c)) for c in frame.columns]
    names = [c if len(c) <= _NAME_CHARS else c[: _NAME_CHARS - 3] + "..." for c in names]
    more = len(names) - _LISTED_COLUMNS
    listed = ", ".join(names[:_LISTED_COLUMNS]) + (f", ... ({more} more)" if more > 0 else "")
    hint = did_you_mean(column, map(str, frame.columns))
    return DataError(f"{path}: {key}: column {column!r} not in file ({hint + ' ' if hint else ''}have: {listed})")


def column_values(frame: pd.DataFrame, spec: "Column", path: Path, key: str) -> np.ndarray:
    """One mapped column in the model's unit: ``sign * scale * factor(unit) * column + offset``.

    Unwrapping (``unwrap``) is done in the model's unit (rad).  A missing
    column or a non-numeric or NaN value is a DataError naming ``key``.
    """
    if spec.column not in frame.columns:
        raise missing_column_error(frame, spec.column, path, key)
    values = pd.to_numeric(frame[spec.column], errors="coerce").to_numpy(dtype=float)
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raw = frame[spec.column].iloc[bad[0]]
        raise DataError(
            f"{path}: {key}: column {spec.column!r} has {bad.size} non-numeric or NaN value(s), "
            f"first at data row {bad[0] + 1} (found {shown(raw)})"
        )
    values = values * spec.factor
    if spec.unwrap:
        values = np.unwrap(values)
    return spec.sign * values + spec.offset


def _zoh(t_src: np.ndarray, values: np.ndarray, t_new: np.ndarray) -> np.ndarray:
    idx = np.searchsorted(t_src, t_new + 1e-12 * max(1.0, abs(t_new[-1])), side="right") - 1
    return values[np.clip(idx, 0, t_src.size - 1)]


def _lin(t_src: np.ndarray, values: np.ndarray, t_new: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t_new, t_src, values[:, j]) for j in range(values.shape[1])])


def _initial_state(model: PlantModel, run_cfg: "RunConfig", y: np.ndarray, dt: float) -> np.ndarray:
    """Initial state from config values, measured outputs and local velocity fits."""
    return infer_initial_state(model, run_cfg.outputs, run_cfg.initial_state, y, dt)


def load_run(run_cfg: "RunConfig", model: PlantModel, config_path: Path | None, index: int = 0) -> Run:
    """Load one run of a config onto the model's signals (see module docstring)."""
    from pendid.config import file_sha256

    base = config_path.parent if config_path is not None else Path.cwd()
    path = (base / run_cfg.file).resolve()
    where = f"{config_path or '<config>'}: runs[{index}].file"
    frame = read_csv(path, where, run_cfg.delimiter)
    t = time_values(frame, run_cfg, path, index)
    u, y, reference, ref_names, feedforward = _signal_columns(frame, run_cfg, model, t, path, index)
    mask_notes = _mask_outputs(frame, run_cfg, model, y, path, index)
    if run_cfg.window is not None:
        t, u, y, reference, feedforward = _window(run_cfg, t, u, y, reference, feedforward, path, index)
    t, u, y, reference, feedforward, dt, resampled, irregular, notes = _regular_grid(
        run_cfg, t, u, y, reference, feedforward, config_path, index)
    if t.size < 2:
        raise DataError(f"{path}: runs[{index}]: expected at least 2 samples after resampling, found {t.size}")
    for name in run_cfg.outputs:
        if not np.any(np.isfinite(y[:, model.output_index(name)])):
            raise DataError(f"{path}: runs[{index}].outputs.{name}: no measured sample left after the mask, "
                            "window and resampling; expected at least one")
    notes = mask_notes + notes
    x0 = _initial_state(model, run_cfg, y, dt)
    return Run(
        name=run_cfg.display_name,
        role=run_cfg.role,
        file=path,
        sha256=file_sha256(path),
        dt=dt,
        t=t,
        u=u,
        y=y,
        measured=tuple(n for n in model.output_names if n in run_cfg.outputs),
        x0=x0,
        reference=reference,
        feedforward=feedforward,
        reference_names=tuple(ref_names),
        resampled=resampled,
        notes=tuple(notes),
        irregular=irregular,
    )


def time_values(frame: pd.DataFrame, run_cfg: "RunConfig", path: Path, index: int) -> np.ndarray:
    """The run's time stamps in s (``time_unit`` or ``time_scale`` applied), checked finite and increasing."""
    tspec_col = run_cfg.time
    if tspec_col not in frame.columns:
        raise missing_column_error(frame, tspec_col, path, f"runs[{index}].time")
    t = pd.to_numeric(frame[tspec_col], errors="coerce").to_numpy(dtype=float) * run_cfg.seconds_per_unit
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise DataError(f"{path}: runs[{index}].time: column {tspec_col!r} has NaN or non-numeric time at data row {bad[0] + 1}")
    steps = np.diff(t)
    if steps.size == 0:
        raise DataError(f"{path}: runs[{index}]: expected at least 2 samples, found 1")
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0])
        raise DataError(
            f"{path}: runs[{index}].time: column {tspec_col!r} is not increasing at data row {k + 2} "
            f"({t[k]:.6g} s then {t[k + 1]:.6g} s)"
        )
    return t


def _signal_columns(frame: pd.DataFrame, run_cfg: "RunConfig", model: PlantModel, t: np.ndarray, path: Path, index: int):
    """Inputs, outputs (NaN where not measured), reference (with its names) and feed-forward of the run, per sample."""
    def block(mapping: dict, names: list[str], key: str, fill_missing: bool) -> np.ndarray | None:
        if not mapping:
            return None
        cols = []
        for name in names:
            if name in mapping:
                cols.append(column_values(frame, mapping[name], path, f"runs[{index}].{key}.{name}"))
            elif fill_missing:
                cols.append(np.full(t.size, np.nan))
            else:
                cols.append(np.zeros(t.size))
        return np.column_stack(cols)

    u = block(run_cfg.inputs, model.input_names, "inputs", False)
    if u is None:
        u = np.zeros((t.size, model.nu))
    y = block(run_cfg.outputs, model.output_names, "outputs", True)
    ref_names = list(run_cfg.reference)
    reference = (
        np.column_stack([column_values(frame, run_cfg.reference[n], path, f"runs[{index}].reference.{n}") for n in ref_names])
        if ref_names
        else None
    )
    feedforward = block(run_cfg.feedforward, model.input_names, "feedforward", False)
    return u, y, reference, ref_names, feedforward


def _mask_outputs(frame: pd.DataFrame, run_cfg: "RunConfig", model: PlantModel, y: np.ndarray, path: Path,
                  index: int) -> list[str]:
    """Set the samples each output's ``mask`` names to NaN (not measured), in place; notes for the report."""
    from pendid.masks import mask_note, unmeasured_samples

    notes = []
    for name, spec in run_cfg.outputs.items():
        if spec.mask is None:
            continue
        masked, counts = unmeasured_samples(frame, spec.column, spec.mask, path,
                                            f"runs[{index}].outputs.{name}.mask")
        y[masked, model.output_index(name)] = np.nan
        notes.append(f"{name}: {int(masked.sum())} of {masked.size} samples masked as not measured "
                     f"({mask_note(counts)})")
    return notes


def _window(run_cfg: "RunConfig", t, u, y, reference, feedforward, path: Path, index: int):
    """The samples inside ``run_cfg.window`` (s)."""
    keep = (t >= run_cfg.window[0] - 1e-12) & (t <= run_cfg.window[1] + 1e-12)
    if keep.sum() < 2:
        raise DataError(
            f"{path}: runs[{index}].window: [{run_cfg.window[0]}, {run_cfg.window[1]}] s keeps "
            f"{int(keep.sum())} samples; the file spans {t[0]:.6g} to {t[-1]:.6g} s"
        )
    t, u, y = t[keep], u[keep], y[keep]
    reference = None if reference is None else reference[keep]
    feedforward = None if feedforward is None else feedforward[keep]
    return t, u, y, reference, feedforward


def _regular_grid(run_cfg: "RunConfig", t, u, y, reference, feedforward, config_path: Path | None, index: int):
    """Sample period and, when ``run_cfg.dt`` asks for a grid the stamps do not follow, the run resampled onto it.

    Inputs and feed-forward are held (zero-order hold), outputs and reference
    interpolated linearly.  Returns the signals, ``dt`` (s), whether the run
    was resampled, whether its stamps stay irregular, and notes for the report.
    """
    steps = np.diff(t)
    median = float(np.median(steps))
    dt = float(run_cfg.dt) if run_cfg.dt is not None else median
    irregular = float(np.max(np.abs(steps - median))) > JITTER_TOLERANCE * median
    resampled = False
    notes: list[str] = []
    if run_cfg.dt is not None and (irregular or abs(dt - median) > 1e-9 * median):
        check_samples((t[-1] - t[0]) / dt + 1, where=f"{config_path or '<config>'}: runs[{index}].dt",
                      what=f"{t[-1] - t[0]:.6g} s at dt = {dt:.6g} s")
        n_new = int(np.floor((t[-1] - t[0]) / dt + 1e-9)) + 1
        t_new = t[0] + np.arange(n_new) * dt
        u = _zoh(t, u, t_new)
        y = _lin(t, y, t_new)
        reference = None if reference is None else _lin(t, reference, t_new)
        feedforward = None if feedforward is None else _zoh(t, feedforward, t_new)
        notes.append(
            f"resampled from {t.size} irregular samples (median step {median:.6g} s) to {n_new} at {dt:.6g} s"
        )
        t = t_new
        resampled = True
        irregular = False
    elif irregular:
        notes.append(
            f"irregular time stamps (steps {float(np.min(steps)):.6g} to {float(np.max(steps)):.6g} s, median "
            f"{median:.6g} s): simulated over the recorded intervals"
        )
    return t, u, y, reference, feedforward, dt, resampled, irregular, notes


def split_run(run: Run, run_cfg: "RunConfig", model: PlantModel, length: float, where: str) -> list[Run]:
    """``run`` cut into consecutive pieces of ``length`` s (the last, if shorter than half, joins the one before).

    Each piece is a :class:`Run` named ``<name>@<start time>`` with ``series``
    the run's name and its own initial state from its first samples (the
    config's ``initial_state`` holds for the first piece only).
    """
    n = int(round(length / run.dt))
    if n < 5:
        raise ConfigError(f"{where}: expected pieces of at least 5 samples ({5 * run.dt:.6g} s), found {length} s")
    starts = list(range(0, run.n_samples, n))
    if len(starts) > 1 and run.n_samples - starts[-1] < n / 2:
        starts.pop()
    ends = starts[1:] + [run.n_samples]
    pieces = []
    for k, (a, b) in enumerate(zip(starts, ends)):
        y = run.y[a:b]
        cfg_k = run_cfg if k == 0 else run_cfg.model_copy(update={"initial_state": {}})
        pieces.append(Run(
            name=f"{run.name}@{run.t[a]:.6g}", role=run.role, file=run.file, sha256=run.sha256, dt=run.dt,
            t=run.t[a:b], u=run.u[a:b], y=y, measured=run.measured, x0=_initial_state(model, cfg_k, y, run.dt),
            reference=None if run.reference is None else run.reference[a:b],
            feedforward=None if run.feedforward is None else run.feedforward[a:b],
            reference_names=run.reference_names, resampled=run.resampled,
            notes=run.notes + (f"piece {k + 1} of {len(starts)} of run {run.name}",), series=run.name,
            irregular=run.irregular,
        ))
    return pieces


def load_runs(cfg: "ExperimentConfig", model: PlantModel) -> list[Run]:
    """All runs of a config, in config order (split runs as their pieces); names must be unique."""
    runs: list[Run] = []
    seen: set[str] = set()
    for i, rc in enumerate(cfg.runs):
        run = load_run(rc, model, cfg.path, i)
        if run.name in seen:
            raise ConfigError(f"{cfg.path}: runs[{i}].name: duplicate run name {run.name!r}")
        seen.add(run.name)
        if rc.split is None:
            runs.append(run)
        else:
            runs.extend(split_run(run, rc, model, rc.split, f"{cfg.path}: runs[{i}].split"))
    samples = sum(r.n_samples for r in runs)
    check_integrator_steps(samples * cfg.simulation.substeps, where=f"{cfg.path}: simulation.substeps",
                           what=f"{len(runs)} run(s), {samples} samples x {cfg.simulation.substeps} substeps")
    log.info("read %d run(s), %d samples", len(runs), samples)
    return runs
