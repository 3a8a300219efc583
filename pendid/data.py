"""Recorded runs: CSV files mapped onto a model's inputs and outputs.

CSV conventions (those of the real recordings in ``shared/data``): one header
line of column names, comma separated, lines starting with ``#`` skipped
(the cart-pole files start with ``# Saving: 0.02 s``), a time column in s,
one column per signal.  The config maps each model input and output to a
column with ``value = sign * scale * column + offset``.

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
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Mapping

import numpy as np
import pandas as pd

from pendid.errors import ConfigError, DataError, did_you_mean, have, shown
from pendid.limits import check_integrator_steps, check_samples
from pendid.models.base import PlantModel

log = logging.getLogger(__name__)  # phases for `pendid -v`

if TYPE_CHECKING:  # pragma: no cover
    from pendid.config import Column, ExperimentConfig, RunConfig

__all__ = ["Run", "load_run", "load_runs", "read_csv"]

#: relative jitter of the time step above which a run is resampled
JITTER_TOLERANCE = 0.01


@dataclass(frozen=True)
class Run:
    """One run on a fixed time grid, in the model's signal order and units.

    Attributes
    ----------
    name : str
    role : {"train", "validation"}
    file : Path
    sha256 : str
        Hash of the CSV file's bytes.
    dt : float
        Sampling period in s.
    t : ndarray, shape (N,)
        Time in s (from the file, windowed).
    u : ndarray, shape (N, nu)
        Inputs, zero-order hold.
    y : ndarray, shape (N, ny)
        Outputs; columns of outputs the run does not measure are NaN.
    measured : tuple of str
        Names of the outputs this run measures.
    x0 : ndarray, shape (nx,)
        Initial state: config values, else the measured output that is the
        state, else a velocity from a local fit of the measured position,
        else 0.
    reference : ndarray, shape (N, nr) or None
        Columns in the order of ``reference_names`` (the config's mapping);
        use :meth:`reference_for` to get them in a controller's order.
    feedforward : ndarray, shape (N, nu) or None
    resampled : bool
        Whether the file's time stamps were resampled onto the grid.
    irregular : bool
        Whether the run is kept on irregular recorded time stamps (jitter
        above :data:`JITTER_TOLERANCE` of ``dt``, the median step).
    series : str
        Name of the recorded run this one is a piece of (the config's
        ``split``); its own name otherwise.  Fits are reported per series.
    """

    name: str
    role: str
    file: Path
    sha256: str
    dt: float
    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    measured: tuple[str, ...]
    x0: np.ndarray
    reference: np.ndarray | None = None
    feedforward: np.ndarray | None = None
    reference_names: tuple[str, ...] = ()
    resampled: bool = False
    notes: tuple[str, ...] = field(default_factory=tuple)
    series: str = ""
    irregular: bool = False

    def __post_init__(self):
        if not self.series:
            object.__setattr__(self, "series", self.name)

    @property
    def n_samples(self) -> int:
        return self.t.size

    @property
    def intervals(self) -> np.ndarray:
        """Interval from each sample to the next, shape (N,), s: ``dt`` on a regular run, else the
        recorded ``t[k+1] - t[k]`` (the last one repeats the one before)."""
        if not self.irregular:
            return np.full(self.n_samples, self.dt)
        h = np.diff(self.t)
        return np.append(h, h[-1])

    @property
    def timing(self) -> float | np.ndarray:
        """``dt`` on a regular run, else the recorded instants ``t`` (for :mod:`pendid.delay`)."""
        return self.t - self.t[0] if self.irregular else self.dt

    def reference_for(self, names: list[str]) -> np.ndarray:
        """Reference columns in the order ``names`` (a controller's), zero where not mapped."""
        out = np.zeros((self.n_samples, len(names)))
        for j, name in enumerate(names):
            if name in self.reference_names:
                out[:, j] = self.reference[:, self.reference_names.index(name)]
        return out

    def output_mask(self, model: PlantModel) -> np.ndarray:
        return np.array([name in self.measured for name in model.output_names])

    # ----------------------------------------------------------- from Python
    @classmethod
    def from_arrays(
        cls,
        t,
        *,
        u,
        y,
        model: PlantModel,
        name: str = "run",
        role: str = "train",
        initial_state: Mapping[str, float] | None = None,
    ) -> "Run":
        """A run from arrays, as a config's run would be loaded (no file).

        Parameters
        ----------
        t : array, shape (N,)
            Strictly increasing time in s; jitter above :data:`JITTER_TOLERANCE`
            of the median step keeps the run on its time stamps (``irregular``).
        u : array, shape (N, nu) or (N,), or mapping input name -> array (N,)
            Inputs in the model's units, model input order; a mapping must name every input.
        y : array, shape (N, ny) or (N,), or mapping output name -> array (N,)
            Measured outputs in the model's units; a mapping may leave outputs out (not measured).
        model : PlantModel
        name : str
        role : {"train", "validation"}
        initial_state : mapping state name -> value, optional
            Known initial states; the others as in a config run (:func:`_init_state`).
        """
        where = f"run {name!r}"
        if role not in ("train", "validation"):
            raise ConfigError(f"{where}: role: expected 'train' or 'validation', found {role!r}")
        t = np.asarray(t, dtype=float).reshape(-1)
        if t.size < 2:
            raise DataError(f"{where}: t: expected at least 2 samples, found {t.size}")
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise DataError(f"{where}: t: expected strictly increasing finite time in s")
        u = _signal_block(u, model.input_names, t.size, f"{where}: u", partial=False)
        y = _signal_block(y, model.output_names, t.size, f"{where}: y", partial=True)
        measured = tuple(n for i, n in enumerate(model.output_names) if np.any(np.isfinite(y[:, i])))
        if not measured:
            raise DataError(f"{where}: y: expected at least one measured output")
        bad = [n for i, n in enumerate(model.input_names) if not np.all(np.isfinite(u[:, i]))]
        if bad:
            raise DataError(f"{where}: u: input {bad[0]!r} has NaN or inf")
        given = dict(initial_state or {})
        for key in given:
            if key not in model.state_names:
                raise ConfigError(f"{where}: initial_state.{key}: model {model.name} has no state {key!r} "
                                  f"(have: {', '.join(model.state_names)})")
        steps = np.diff(t)
        dt = float(np.median(steps))
        irregular = float(np.max(np.abs(steps - dt))) > JITTER_TOLERANCE * dt
        return cls(
            name=str(name), role=role, file=Path("-"), sha256="", dt=dt, t=t, u=u, y=y, measured=measured,
            x0=_init_state(model, measured, given, y, dt), irregular=irregular,
        )

    @classmethod
    def from_dataframe(
        cls,
        frame: pd.DataFrame,
        model: PlantModel,
        *,
        inputs: Mapping[str, str],
        outputs: Mapping[str, str],
        time: str | None = None,
        name: str = "run",
        role: str = "train",
        initial_state: Mapping[str, float] | None = None,
    ) -> "Run":
        """A run from a DataFrame's columns: ``inputs``/``outputs`` map model signal names to column names.

        ``time``: the time column in s (default: ``t`` if there is one, else the index).
        """
        where = f"run {name!r}"
        if time is None:
            t = frame["t"].to_numpy(dtype=float) if "t" in frame.columns else frame.index.to_numpy(dtype=float)
        else:
            if time not in frame.columns:
                raise DataError(f"{where}: time: no column {time!r} {have(time, map(str, frame.columns))}")
            t = frame[time].to_numpy(dtype=float)

        def columns(mapping: Mapping[str, str], key: str) -> dict:
            out = {}
            for signal, column in mapping.items():
                if column not in frame.columns:
                    raise DataError(f"{where}: {key}.{signal}: no column {column!r} "
                                    f"{have(column, map(str, frame.columns))}")
                out[signal] = pd.to_numeric(frame[column], errors="coerce").to_numpy(dtype=float)
            return out

        return cls.from_arrays(t, u=columns(inputs, "inputs"), y=columns(outputs, "outputs"), model=model,
                               name=name, role=role, initial_state=initial_state)


def _signal_block(values, names: list[str], n: int, where: str, *, partial: bool) -> np.ndarray:
    """``values`` (array (N, k) or (N,), or mapping name -> array (N,)) as shape (N, len(names)), NaN where not given."""
    if isinstance(values, Mapping):
        unknown = [k for k in values if k not in names]
        if unknown:
            raise ConfigError(f"{where}: no signal {unknown[0]!r} {have(unknown[0], names)}")
        missing = [k for k in names if k not in values]
        if missing and not partial:
            raise ConfigError(f"{where}: missing {', '.join(missing)}")
        out = np.full((n, len(names)), np.nan)
        for k, v in values.items():
            v = np.asarray(v, dtype=float).reshape(-1)
            if v.size != n:
                raise DataError(f"{where}: {k}: expected {n} samples (as t), found {v.size}")
            out[:, names.index(k)] = v
        return out
    arr = np.asarray(values, dtype=float)
    arr = arr.reshape(-1, 1) if arr.ndim == 1 else arr
    if arr.shape != (n, len(names)):
        raise DataError(f"{where}: expected shape ({n}, {len(names)}) for {', '.join(names)}, found {arr.shape}")
    return arr.copy()


def read_csv(path: Path, where: str) -> pd.DataFrame:
    """Read a CSV with a header line, skipping ``#`` comment lines."""
    if not path.is_file():
        raise DataError(f"{where}: file not found: {path}")
    try:
        frame = pd.read_csv(path, comment="#", skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: not a readable CSV file: {str(exc).splitlines()[0]}") from None
    _refuse_duplicate_columns(path)
    frame.columns = [str(c).strip() for c in frame.columns]
    if frame.empty:
        raise DataError(f"{path}: no data rows")
    return frame


def _refuse_duplicate_columns(path: Path) -> None:
    """Refuse a header naming one column twice (pandas would silently rename the second ``V.1``)."""
    header = pd.read_csv(path, comment="#", skipinitialspace=True, header=None, nrows=1, dtype=str)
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


def _column(frame: pd.DataFrame, spec: "Column", path: Path, key: str) -> np.ndarray:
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
    if spec.unwrap:
        values = np.unwrap(values * spec.scale) / spec.scale
    return spec.sign * spec.scale * values + spec.offset


def _zoh(t_src: np.ndarray, values: np.ndarray, t_new: np.ndarray) -> np.ndarray:
    idx = np.searchsorted(t_src, t_new + 1e-12 * max(1.0, abs(t_new[-1])), side="right") - 1
    return values[np.clip(idx, 0, t_src.size - 1)]


def _lin(t_src: np.ndarray, values: np.ndarray, t_new: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t_new, t_src, values[:, j]) for j in range(values.shape[1])])


def _initial_state(model: PlantModel, run_cfg: "RunConfig", y: np.ndarray, dt: float) -> np.ndarray:
    """Initial state from config values, measured outputs and local velocity fits."""
    return _init_state(model, run_cfg.outputs, run_cfg.initial_state, y, dt)


def _init_state(model: PlantModel, measured, given, y: np.ndarray, dt: float) -> np.ndarray:
    """Initial state: ``given`` values (state name -> value), else the first sample of a measured
    output that is the state, else a joint velocity from a local fit of its measured position, else 0.

    ``measured``: names of the outputs the run measures; ``y``: shape (N, ny), model output order; ``dt`` in s.
    """
    import casadi as ca

    x0 = np.zeros(model.nx)
    known = np.zeros(model.nx, dtype=bool)
    # outputs that are a state (y_i = x_j): take the measured first sample
    jac = ca.Function("jh", [model.x, model.p], [ca.jacobian(model.y, model.x), model.y])
    rng = np.random.default_rng(0)
    xr = rng.normal(size=model.nx)
    J, yr = (np.array(v) for v in jac(xr, model.nominal))
    position_of: dict[int, int] = {}
    for i, name in enumerate(model.output_names):
        if name not in measured:
            continue
        row = J[i]
        nz = np.flatnonzero(np.abs(row) > 1e-12)
        if nz.size == 1 and abs(row[nz[0]] - 1.0) < 1e-12 and abs(yr[i, 0] - xr[nz[0]]) < 1e-9:
            x0[nz[0]] = y[0, i]
            known[nz[0]] = True
            position_of[nz[0]] = i
    # joint velocities: slope of a quadratic fit over the first samples of the position
    names = model.state_names
    for joint in model.joints:
        if joint.velocity not in names or joint.position not in names:
            continue
        jp, jv = names.index(joint.position), names.index(joint.velocity)
        if jp in position_of and not known[jv]:
            # about 50 ms of samples (at least 11): short enough for curvature, long enough for noise
            n = min(max(11, int(round(0.05 / dt)) + 1), y.shape[0])
            if n >= 5:
                tt = np.arange(n) * dt
                coef = np.polyfit(tt, y[:n, position_of[jp]], 2)
                x0[jv] = coef[1]
                known[jv] = True
    for name, value in given.items():
        x0[model.state_index(name)] = value
    return x0


def load_run(run_cfg: "RunConfig", model: PlantModel, config_path: Path | None, index: int = 0) -> Run:
    """Load one run of a config onto the model's signals (see module docstring)."""
    from pendid.config import file_sha256

    base = config_path.parent if config_path is not None else Path.cwd()
    path = (base / run_cfg.file).resolve()
    where = f"{config_path or '<config>'}: runs[{index}].file"
    frame = read_csv(path, where)
    t = _time_column(frame, run_cfg, path, index)
    u, y, reference, ref_names, feedforward = _signal_columns(frame, run_cfg, model, t, path, index)
    if run_cfg.window is not None:
        t, u, y, reference, feedforward = _window(run_cfg, t, u, y, reference, feedforward, path, index)
    t, u, y, reference, feedforward, dt, resampled, irregular, notes = _regular_grid(
        run_cfg, t, u, y, reference, feedforward, config_path, index)
    if t.size < 2:
        raise DataError(f"{path}: runs[{index}]: expected at least 2 samples after resampling, found {t.size}")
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


def _time_column(frame: pd.DataFrame, run_cfg: "RunConfig", path: Path, index: int) -> np.ndarray:
    """The run's time stamps in s (``time_scale`` applied), checked finite and increasing."""
    tspec_col = run_cfg.time
    if tspec_col not in frame.columns:
        raise missing_column_error(frame, tspec_col, path, f"runs[{index}].time")
    t = pd.to_numeric(frame[tspec_col], errors="coerce").to_numpy(dtype=float) * run_cfg.time_scale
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
                cols.append(_column(frame, mapping[name], path, f"runs[{index}].{key}.{name}"))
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
        np.column_stack([_column(frame, run_cfg.reference[n], path, f"runs[{index}].reference.{n}") for n in ref_names])
        if ref_names
        else None
    )
    feedforward = block(run_cfg.feedforward, model.input_names, "feedforward", False)
    return u, y, reference, ref_names, feedforward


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
