"""One recorded run in a model's signal order and units: :class:`Run`.

A run holds time stamps (s), inputs held over each interval (zero-order
hold), the measured outputs (NaN where an output is not measured) and the
initial state, in the model's units.  It stays on its recorded time stamps:
with jitter above :data:`JITTER_TOLERANCE` of the median step it is
*irregular*, and every simulator steps it over its recorded intervals
(:attr:`Run.intervals`).  A run comes from a config's CSV file
(:func:`pendid.data.load_run`) or from arrays or a DataFrame
(:meth:`Run.from_arrays`, :meth:`Run.from_dataframe`); its initial state is
found the same way for both (:func:`infer_initial_state`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np
import pandas as pd

from pendid.errors import ConfigError, DataError, have
from pendid.models.base import PlantModel

__all__ = ["Run", "JITTER_TOLERANCE", "infer_initial_state"]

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
        Outputs; NaN where not measured: the columns of outputs the run does
        not measure, and the samples a mask excludes (:mod:`pendid.masks`).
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
            Measured outputs in the model's units; a mapping may leave outputs out (not measured), and a
            NaN sample is one the sensor did not measure (as a config's ``mask`` makes it, :mod:`pendid.masks`).
        model : PlantModel
        name : str
        role : {"train", "validation"}
        initial_state : mapping state name -> value, optional
            Known initial states; the others as in a config run (:func:`infer_initial_state`).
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
            x0=infer_initial_state(model, measured, given, y, dt), irregular=irregular,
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


def infer_initial_state(model: PlantModel, measured, given, y: np.ndarray, dt: float) -> np.ndarray:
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
            if np.isfinite(y[0, i]):
                x0[nz[0]] = y[0, i]
            else:  # the first sample is masked (not measured): the local fit's value at the first instant
                value = _local_fit(y[:, i], dt, _velocity_window(dt, y.shape[0]))[0]
                finite = y[np.isfinite(y[:, i]), i]
                x0[nz[0]] = value if np.isfinite(value) else (finite[0] if finite.size else 0.0)
            known[nz[0]] = True
            position_of[nz[0]] = i
    # joint velocities: slope of a quadratic fit over the first samples of the position
    names = model.state_names
    for joint in model.joints:
        if joint.velocity not in names or joint.position not in names:
            continue
        jp, jv = names.index(joint.position), names.index(joint.velocity)
        if jp in position_of and not known[jv]:
            n = _velocity_window(dt, y.shape[0])
            if n >= 5:
                slope = _local_fit(y[:, position_of[jp]], dt, n)[1]
                if np.isfinite(slope):
                    x0[jv] = slope
                    known[jv] = True
    for name, value in given.items():
        x0[model.state_index(name)] = value
    return x0


def _velocity_window(dt: float, n_samples: int) -> int:
    """Samples of the local fit at a run's start: about 50 ms (at least 11), short enough for curvature,
    long enough for noise; at most the run."""
    return min(max(11, int(round(0.05 / dt)) + 1), n_samples)


def _local_fit(column: np.ndarray, dt: float, n: int) -> tuple[float, float]:
    """Value and slope (per s) at the first instant of a quadratic fit over the first ``n`` measured samples.

    Samples that are NaN (masked: not measured, :mod:`pendid.masks`) are
    skipped; with all of the first ``n`` measured this is the fit over
    ``column[:n]``.  NaN when fewer than 3 samples are measured.
    """
    idx = np.flatnonzero(np.isfinite(column))[:n]
    if idx.size < 3:
        return float("nan"), float("nan")
    coef = np.polyfit(idx * dt, column[idx], 2)
    return float(coef[2]), float(coef[1])
