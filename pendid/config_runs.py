"""The runs of a config: a CSV column's mapping, an output's mask, a run's file, window and split.

Split from :mod:`pendid.config` (which re-exports every name here): the
``runs:`` entries of an experiment config (:class:`RunConfig`), the mapping of
one CSV column onto a model signal (:class:`Column`: scale, unit, sign,
offset, unwrap, and for an output the :class:`OutputMask` of samples its
sensor did not measure), and the expansion of a ``files:`` glob into one run
per file (:func:`expand_run_files`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, field_validator, model_validator

from pendid.config_io import StrictModel
from pendid.errors import ConfigError

__all__ = ["COLUMN_UNITS", "TIME_UNITS", "OutputMask", "Column", "ColumnSpec", "RunConfig", "check_column_unit",
           "expand_run_files", "matching_files"]


#: a CSV column's ``unit`` -> (the model unit it converts to, the factor onto it)
COLUMN_UNITS: dict[str, tuple[str, float]] = {
    "rad": ("rad", 1.0), "deg": ("rad", math.pi / 180), "rev": ("rad", 2 * math.pi),
    "rad/s": ("rad/s", 1.0), "deg/s": ("rad/s", math.pi / 180), "rpm": ("rad/s", 2 * math.pi / 60),
    "m": ("m", 1.0), "cm": ("m", 1e-2), "mm": ("m", 1e-3),
    "m/s": ("m/s", 1.0), "cm/s": ("m/s", 1e-2), "mm/s": ("m/s", 1e-3),
}
#: a run's ``time_unit`` -> seconds per unit
TIME_UNITS: dict[str, float] = {"s": 1.0, "ms": 1e-3, "us": 1e-6}


class OutputMask(StrictModel):
    """Samples of a measured output that its sensor did not measure (:mod:`pendid.masks`).

    A masked sample is NaN in the run (weight 0 in every residual, left out
    of fit %).  The ranges and repeats are read on the column as recorded in
    the file, before ``scale``, ``unit``, ``sign``, ``offset`` and ``unwrap``:
    they describe the sensor's readings.
    """

    exclude: list[tuple[float, float]] = Field(
        default_factory=list,
        description="ranges [low, high] of the recorded column whose readings are not measurements "
        "(a sensor's dead zone: [[1.10, 1.20]])",
    )
    stale: int | None = Field(
        None, description="a reading repeated on this many consecutive samples or more (at least 2; true: 2) is "
        "measured once: its repeats are masked",
    )
    measured: str | None = Field(
        None, description="a column of 1 (measured) and 0 (not measured), or true/false, per sample",
    )

    @field_validator("exclude")
    @classmethod
    def _ranges_ordered(cls, v):
        for k, (low, high) in enumerate(v):
            if not low < high:
                raise ValueError(f"range {k}: expected low < high, found [{low:g}, {high:g}]")
        return v

    @field_validator("stale", mode="before")
    @classmethod
    def _stale_count(cls, v):
        if v is True:
            return 2
        if v is False or v is None:
            return None
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        if not isinstance(v, int) or v < 2:
            raise ValueError("expected true or a whole number of samples >= 2")  # the caller adds what was found
        return v

    @model_validator(mode="after")
    def _something(self):
        if not self.exclude and self.stale is None and self.measured is None:
            raise ValueError("expected at least one of exclude, stale, measured")
        return self


class Column(StrictModel):
    """How one CSV column maps to a model signal: ``value = sign * scale * factor(unit) * column + offset``."""

    column: str = Field(description="CSV column name (spaces and brackets allowed: theta [deg])")
    unit: Literal[tuple(COLUMN_UNITS)] | None = Field(  # type: ignore[valid-type]
        None, description="the column's unit, converted to the model signal's (deg -> rad, mm -> m, rpm -> rad/s, "
        "...); default: already in the model's unit",
    )
    scale: float = Field(1.0, description="multiplier (e.g. 2*pi/counts for encoder counts)")
    offset: float = Field(0.0, description="added after scaling, in the model's unit")
    sign: Literal[1, -1] = Field(1, description="+1 or -1, e.g. a flipped motor polarity")
    unwrap: bool = Field(False, description="remove 2*pi jumps of an angle wrapped into (-pi, pi]")
    mask: OutputMask | None = Field(None, description="outputs only: samples the sensor did not measure "
                                    "(excluded from residuals and fit %)")

    @property
    def factor(self) -> float:
        """``scale`` times the unit's conversion factor: model value = sign * factor * column + offset."""
        return self.scale * (COLUMN_UNITS[self.unit][1] if self.unit is not None else 1.0)


def _column(value: Any) -> Any:
    return {"column": value} if isinstance(value, str) else value


ColumnSpec = Annotated[Column, Field(description="column name or full mapping")]


class RunConfig(StrictModel):
    """One recorded run: a CSV file and how its columns map to the model."""

    name: str | None = Field(None, description="name in reports (default: file stem)")
    file: str | None = Field(None, description="CSV path, relative to the config file")
    files: str | None = Field(
        None, description="instead of file: a glob pattern (relative to the config file, e.g. episodes/*.csv); "
        "one run per matching file, named by its stem, in name order with numbers compared as numbers "
        "(Experiment-2 before Experiment-10), every other key shared",
    )
    role: Literal["train", "validation"] = Field("train", description="used for fitting or only for validation")
    time: str = Field("t", description="name of the time column")
    time_unit: Literal[tuple(TIME_UNITS)] | None = Field(  # type: ignore[valid-type]
        None, description="unit of the time column: s (default), ms or us"
    )
    time_scale: float = Field(1.0, gt=0, description="multiplier turning the time column into seconds "
                              "(for a unit time_unit does not name)")
    delimiter: str = Field(",", min_length=1, max_length=1,
                           description="the CSV file's column separator, e.g. ';' or a tab")
    dt: float | None = Field(None, gt=0, description="resample to this fixed step (s); default: the median step")
    window: tuple[float, float] | None = Field(None, description="[start, end] time window in s")
    split: float | None = Field(
        None, gt=0,
        description="cut the (windowed) run into consecutive pieces of this length in s, each simulated from its "
        "own initial state (open-loop fits of an unstable plant); fits are reported over the whole run",
    )
    inputs: dict[str, ColumnSpec] = Field(description="model input name -> column")
    outputs: dict[str, ColumnSpec] = Field(description="model output name -> column")
    initial_state: dict[str, float] = Field(
        default_factory=dict, description="state name -> value at the first sample (others: measured output or 0)"
    )
    reference: dict[str, ColumnSpec] = Field(
        default_factory=dict, description="closed loop: controller reference name -> column"
    )
    feedforward: dict[str, ColumnSpec] = Field(
        default_factory=dict, description="closed loop: model input name -> feedforward column"
    )

    _wrap = field_validator("inputs", "outputs", "reference", "feedforward", mode="before")(
        lambda cls, v: {k: _column(c) for k, c in v.items()} if isinstance(v, dict) else v
    )

    @field_validator("window")
    @classmethod
    def _window_ordered(cls, v):
        if v is not None and not v[0] < v[1]:
            raise ValueError(f"expected start < end, found [{v[0]}, {v[1]}]")
        return v

    @model_validator(mode="after")
    def _masks_on_outputs(self):
        for key in ("inputs", "reference", "feedforward"):
            for name, spec in getattr(self, key).items():
                if spec.mask is not None:
                    raise ValueError(f"{key}.{name}.mask: a mask applies to outputs only (samples a sensor did "
                                     f"not measure); found one on {key}")
        return self

    @model_validator(mode="after")
    def _one_file(self):
        if (self.file is None) == (self.files is None):
            raise ValueError("expected file (one CSV) or files (a glob pattern), "
                             + ("found both" if self.file is not None else "found neither"))
        if self.files is not None and self.name is not None:
            raise ValueError(f"the runs of files: are named by their file stems; name {self.name!r} would name "
                             "them all (drop name)")
        return self

    @model_validator(mode="after")
    def _one_time_unit(self):
        if self.time_unit is not None and self.time_scale != 1.0:
            raise ValueError(f"give time_unit or time_scale, not both (found time_unit {self.time_unit!r} and "
                             f"time_scale {self.time_scale:g})")
        return self

    @property
    def display_name(self) -> str:
        return self.name or Path(self.file or self.files).stem

    @property
    def seconds_per_unit(self) -> float:
        """What one unit of the time column is in s (``time_unit`` or ``time_scale``)."""
        return TIME_UNITS[self.time_unit] if self.time_unit is not None else self.time_scale


def _natural_key(path: Path) -> list:
    """Sort key of a file name with its numbers compared as numbers (``run-2`` before ``run-10``)."""
    import re

    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)] + [str(path)]


def matching_files(pattern: str, base: Path) -> list[Path]:
    """The files a ``files:`` glob matches, relative patterns taken from ``base``, in natural name order."""
    import glob
    import os

    full = os.path.join(base, os.path.expanduser(pattern))  # an absolute pattern stays itself
    return sorted((Path(p) for p in glob.glob(full) if Path(p).is_file()), key=_natural_key)


def expand_run_files(runs: list[RunConfig], base: Path, where: Path | str) -> list[RunConfig]:
    """The runs with every ``files:`` glob replaced by one run per matching file (``file`` relative to ``base``).

    Raises
    ------
    ConfigError
        A pattern that matches no file: ``<config>: runs[1].files: 'x/*.csv' matches no file in <dir>``.
    """
    import os

    out: list[RunConfig] = []
    for i, rc in enumerate(runs):
        if rc.files is None:
            out.append(rc)
            continue
        matches = matching_files(rc.files, base)
        if not matches:
            raise ConfigError(f"{where}: runs[{i}].files: {rc.files!r} matches no file in {base}")
        out.extend(rc.model_copy(update={"file": os.path.relpath(p, base), "files": None}) for p in matches)
    return out


def check_column_unit(spec: Column, model_unit: str, where: str) -> None:
    """A column's ``unit`` must convert to the model signal's unit (deg onto rad, not onto m)."""
    if spec.unit is not None and COLUMN_UNITS[spec.unit][0] != model_unit:
        raise ConfigError(f"{where}: {spec.unit!r} converts to {COLUMN_UNITS[spec.unit][0]}, expected a unit of "
                          f"{model_unit} (the model signal's unit): "
                          + (", ".join(u for u, (to, _) in COLUMN_UNITS.items() if to == model_unit)
                             or "none is known, leave unit out and use scale"))
