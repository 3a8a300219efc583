"""Reading a ``result.json`` back: UTF-8 JSON shaped like the one ``pendid identify`` writes.

``pendid report DIR`` renders a report from a ``result.json`` it did not
just write; the file may be truncated, edited by hand, or not pendid's at
all.  :func:`read_result` refuses, in one :class:`~pendid.errors.ConfigError`
line naming the file and the key, anything the report could not render:
bytes that are not UTF-8, text that is not JSON, a document nested too deep
or holding NaN/inf (:func:`pendid.config.check_document`), and every key
the report reads with a value of the wrong type (a string where a number
belongs, ``parameters: 5``, a list at the top).  Keys the report does not
read are not checked.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError

from pendid.errors import ConfigError

__all__ = ["ResultFile", "read_result"]


def _file_name(text: str) -> str:
    if any(ord(c) < 32 or ord(c) == 127 for c in text):
        raise ValueError("expected the plain name of a figure file in the result directory")
    if not text or "/" in text or "\\" in text or text in (".", ".."):
        raise ValueError("expected the plain name of a figure file in the result directory")
    return text


def _plain_name(text: str) -> str:
    if any(ord(c) < 32 or ord(c) == 127 for c in text) or not text or "/" in text or "\\" in text or text in (".", ".."):
        raise ValueError("expected the plain name of a file in the result directory")
    return text


#: a number or null (``pendid identify`` writes NaN and inf as null)
Number = float | None
#: any text: a config's names may hold anything, and the reports show them escaped, as text
Text = str


class _Entry(BaseModel):
    # strict: a string where a number belongs is refused, not converted; keys the report does not read pass
    model_config = ConfigDict(strict=True, extra="allow", frozen=True)


class PerRunEntry(_Entry):
    """``parameters.<name>.per_run.<run>``: a per-run parameter's value for one run."""

    role: Text | None = None
    value: Number = None
    std: Number = None
    ci95: list[Number] | None = Field(None, min_length=2, max_length=2)
    ci95_gn: list[Number] | None = Field(None, min_length=2, max_length=2)
    ci95_robust: list[Number] | None = Field(None, min_length=2, max_length=2)
    at_bound: bool | None = None


class ParameterEntry(_Entry):
    """``parameters.<name>``: one model parameter."""

    value: Number = None
    std: Number = None
    ci95: list[Number] | None = Field(None, min_length=2, max_length=2)
    lower: Number = None
    upper: Number = None
    nominal: Number = None
    free: bool = False
    at_bound: bool | None = None
    unit: Text = ""
    per_run: dict[Text, PerRunEntry] = Field(default_factory=dict)


class RunEntry(_Entry):
    """``runs.<name>``: a run's role, file, length and sampling (older results: the role only)."""

    role: Text | None = None
    file: Text | None = None
    samples: int | None = None
    dt: Number = None
    duration_s: Number = None
    irregular: bool | None = None
    series: Text | None = None
    notes: list[Text] = Field(default_factory=list)


class Correlation(_Entry):
    """``correlation``: the estimated entries' names and their correlation matrix."""

    parameters: list[Text] = Field(default_factory=list)
    matrix: list[list[Number]] = Field(default_factory=list)


class ResidualTest(_Entry):
    """``residual_tests.<run>.<output>``: shares of lags outside the 99 % band."""

    # always a finite share when pendid writes it (pendid.metrics ... fraction_outside); the report scales it
    auto_outside: float = float("nan")
    cross_outside: float = float("nan")
    white: bool | None = None


class ResultFile(_Entry):
    """The keys of ``result.json`` that ``pendid report`` reads, with their types."""

    name: Text | None = None
    model: Text | None = None
    preset: Text | None = None
    effects: list[Text] = Field(default_factory=list)
    solver: Text | None = None
    shooting: Text | None = None
    closed_loop: bool | None = None
    status: Text | None = None
    iterations: int | None = None
    cost: Number = None
    initial_cost: Number = None
    pendid_version: Text | None = None
    config: Text | None = None
    config_sha256: Text | None = None
    config_copy: Annotated[str, AfterValidator(_plain_name)] | None = None
    description: Text | None = None
    correlation: Correlation = Field(default_factory=Correlation)
    warnings: list[Text] = Field(default_factory=list)
    parameters: dict[Text, ParameterEntry] = Field(default_factory=dict)
    runs: dict[Text, RunEntry] = Field(default_factory=dict)
    fit: dict[Text, dict[Text, dict[Text, Number]]] = Field(default_factory=dict)
    initial_fit: dict[Text, dict[Text, dict[Text, Number]]] | None = None
    residual_tests: dict[Text, dict[Text, ResidualTest]] = Field(default_factory=dict)
    figures: list[Annotated[str, AfterValidator(_file_name)]] = Field(default_factory=list)


def check_result(data: Any, where: str) -> None:
    """Refuse a parsed result document the report cannot render (one ConfigError line naming the key)."""
    from pendid.config import format_validation_error

    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a JSON object of keys at the top, found {type(data).__name__}")
    try:
        ResultFile.model_validate(data)
    except ValidationError as err:
        raise ConfigError(format_validation_error(where, err)) from None


def read_result(path: str | Path) -> dict:
    """Read and check a ``result.json`` (see the module docstring); returns the parsed document.

    Raises
    ------
    ConfigError
        One line: ``DIR/result.json: parameters.Jp.value: Input should be a valid number (found 'abc')``.
    """
    from pendid.config import check_document, read_text

    path = Path(path)
    text = read_text(path, "JSON file")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: not valid JSON: {exc.msg} at line {exc.lineno}") from None
    except RecursionError:
        raise ConfigError(f"{path}: not valid JSON: nested too deeply") from None
    check_document(data, str(path))
    check_result(data, str(path))
    return data
