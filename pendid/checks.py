"""Checks on an identification result: pendid as a test in CI.

A config's ``checks:`` section (or ``pendid identify --fail-under PERCENT``)
states what a good result is:

- ``min_fit``: the least fit (%, :func:`pendid.metrics` NRMSE fit, as in
  ``result.json``'s ``fit``) of every output on every validation run (on the
  training runs when the config has no validation run), one number for every
  output or one per output;
- ``reference`` with ``max_drift``: an earlier ``result.json`` and the most a
  parameter may move from it, in units of the two 95 % intervals
  (:func:`drift`);
- ``max_lags_outside``: residual whiteness, the largest share of the residual
  auto- and input cross-correlation lags outside their 99 % band
  (``result.json``'s ``residual_tests``) on the same runs as ``min_fit``.

:func:`evaluate` turns a result and the checks into a :class:`CheckReport`:
one :class:`Check` per run and output (fit, whiteness) or parameter (drift),
each passed or failed with a line saying why.  The report goes into
``result.json`` (key ``checks``), a Markdown summary for CI pages
(:func:`markdown`) and a JUnit XML file for test dashboards
(:func:`junit_xml`, one testcase per check).  ``pendid compare`` uses the
same :func:`drift` and report.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Any
from xml.etree import ElementTree as ET

from pydantic import Field, ValidationError

from pendid.config import StrictModel, format_validation_error
from pendid.errors import ConfigError, OutputError, have

__all__ = [
    "ChecksConfig", "Check", "CheckReport", "CheckOutputs", "parse_checks_config", "evaluate", "drift",
    "half_width", "read_reference", "markdown", "junit_xml",
]

#: a fit in %: at most 100, far below 0 when the model is poor
Percent = Annotated[float, Field(le=100)]


class ChecksConfig(StrictModel):
    """The ``checks:`` section of an experiment config (``pendid identify`` exits 1 when one fails)."""

    min_fit: Percent | dict[str, Percent] | None = Field(
        None,
        description="least fit (%) of each output on every validation run (training runs when there is no "
        "validation run): one number for every output, or output name -> number; --fail-under replaces it",
    )
    reference: str | None = Field(
        None, description="result.json (or its directory) of an earlier pendid identify, relative to the config"
    )
    max_drift: float | None = Field(
        None, gt=0,
        description="most a parameter may move from the reference, in units of the two 95 % intervals: "
        "|value - reference| / sqrt(h^2 + h_ref^2), h the interval's half-width; 1 is the edge of what "
        "the two intervals allow",
    )
    parameters: list[str] | None = Field(
        None, description="parameters the drift check covers (default: the free parameters with a finite "
        "interval in both results)",
    )
    max_lags_outside: float | None = Field(
        None, ge=0, le=1,
        description="residual whiteness: largest share of residual auto- and input cross-correlation lags "
        "outside their 99 % band, per run and output (the runs of min_fit)",
    )


class _Section(StrictModel):
    checks: ChecksConfig


def parse_checks_config(cfg, model, *, fail_under: float | None = None) -> ChecksConfig | None:
    """The config's ``checks:`` section, ``--fail-under`` in it, checked against the model; None when empty.

    Raises
    ------
    ConfigError
        ``<config>: checks.<key>: <problem>``: unknown keys, an output or a
        parameter the model lacks, a ``max_drift`` without ``reference``, a
        reference result that cannot be read.
    """
    where = str(cfg.path) if cfg.path is not None else "<config>"
    try:
        checks = _Section.model_validate({"checks": cfg.checks or {}}).checks
    except ValidationError as err:
        raise ConfigError(format_validation_error(where, err)) from None
    if fail_under is not None:
        if not math.isfinite(fail_under) or fail_under > 100:
            raise ConfigError(f"--fail-under: expected a fit in % of at most 100, found {fail_under:g}")
        checks = checks.model_copy(update={"min_fit": float(fail_under)})
    if isinstance(checks.min_fit, dict):
        for name in checks.min_fit:
            if name not in model.output_names:
                raise ConfigError(f"{where}: checks.min_fit.{name}: model {model.name} has no output {name!r} "
                                  f"{have(name, model.output_names)}")
    if (checks.max_drift is None) != (checks.reference is None):
        given, needed = ("max_drift", "reference") if checks.reference is None else ("reference", "max_drift")
        raise ConfigError(f"{where}: checks.{given}: the drift check needs both reference and max_drift, "
                          f"{needed} is missing")
    for name in checks.parameters or ():
        if name not in model.parameter_names:
            raise ConfigError(f"{where}: checks.parameters: model {model.name} has no parameter {name!r} "
                              f"{have(name, model.parameter_names)}")
    if checks.reference is not None:
        reference = read_reference(cfg.resolve(checks.reference), f"{where}: checks.reference")
        if reference.get("model") != model.name:
            raise ConfigError(f"{where}: checks.reference: expected a result of model {model.name}, found one of "
                              f"{reference.get('model')}")
    empty = checks.min_fit is None and checks.max_drift is None and checks.max_lags_outside is None
    return None if empty else checks


def read_reference(path: Path, where: str) -> dict:
    """A result.json given as the file or its directory, read and checked.

    (:func:`pendid.identify.result_file.read_result`: one ConfigError line for a file that is not one.)
    """
    from pendid.identify.result_file import read_result

    path = Path(path)
    if path.is_dir():
        path = path / "result.json"
    if not path.is_file():
        raise ConfigError(f"{where}: expected a result.json of pendid identify, found no file {path}")
    return read_result(path)


# ------------------------------------------------------------------ evaluation
@dataclass(frozen=True)
class Check:
    """One check: what it tests, the value found, the limit, and whether it holds.

    ``kind`` is ``fit`` (value and limit in %), ``drift`` (in interval units,
    signed: positive when the value grew), or ``whiteness`` (share of lags).
    """

    kind: str
    name: str
    passed: bool
    value: float | None
    limit: float
    message: str


@dataclass
class CheckReport:
    """Every check of one result; ``passed`` when all hold (and when there is none)."""

    checks: list[Check] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    @property
    def failed(self) -> list[Check]:
        return [c for c in self.checks if not c.passed]

    def summary(self) -> str:
        """One line: ``all 6 checks hold`` or ``2 of 6 checks failed: <first failure>; <second>``."""
        if not self.checks:
            return "no checks configured"
        if self.passed:
            return f"all {len(self.checks)} checks hold"
        failed = self.failed
        shown = "; ".join(c.message for c in failed[:3]) + ("; ..." if len(failed) > 3 else "")
        return f"{len(failed)} of {len(self.checks)} checks failed: {shown}"

    def to_json(self) -> dict:
        return {"passed": self.passed, "summary": self.summary(), "notes": list(self.notes),
                "items": [asdict(c) for c in self.checks]}


def half_width(entry: dict) -> float | None:
    """Half-width of a parameter's 95 % interval (``result.json``'s ``ci95``), or None without a finite one."""
    ci = entry.get("ci95")
    if not ci or any(v is None or not math.isfinite(v) for v in ci):
        return None
    return (ci[1] - ci[0]) / 2.0


def drift(before: dict, after: dict) -> float | None:
    """Signed drift of a parameter between two results, in units of their 95 % intervals.

    ``(after - before) / sqrt(h_before^2 + h_after^2)`` with ``h`` each
    interval's half-width: ``|drift| > 1`` says the two values differ by more
    than their intervals allow (a two-sample test at about 95 %).  None when
    either result has no finite value or interval, or both intervals are
    zero wide.
    """
    a, b = before.get("value"), after.get("value")
    ha, hb = half_width(before), half_width(after)
    if a is None or b is None or ha is None or hb is None:
        return None
    scale = math.hypot(ha, hb)
    return (b - a) / scale if scale > 0 else None


def _fit_runs(data: dict) -> tuple[str, dict]:
    """The runs ``min_fit`` and whiteness apply to: the validation runs, else the training runs."""
    fit = data.get("fit", {})
    if fit.get("validation"):
        return "validation", fit["validation"]
    return "train", fit.get("train", {})


def _fit_checks(checks: ChecksConfig, data: dict, notes: list[str]) -> list[Check]:
    """One check per run and output; a fit that is undefined (an output constant on the run) is noted, not checked."""
    role, runs = _fit_runs(data)
    tests = data.get("residual_tests", {})
    out, constant = [], []
    for run, fits in runs.items():
        for output, value in fits.items():
            limit = checks.min_fit.get(output) if isinstance(checks.min_fit, dict) else checks.min_fit
            if limit is None:
                continue
            if value is None and output in tests.get(run, {}):  # simulated, but the fit has no denominator
                constant.append(f"{run} {output}")
                continue
            ok = value is not None and value >= limit
            found = (f"{value:.1f} % {'>=' if ok else '<'}" if value is not None
                     else "no fit (the simulation diverged) vs")
            out.append(Check("fit", f"fit {role} {run} {output}", ok, value, float(limit),
                             f"fit of {output} on {role} run {run}: {found} {limit:g} %"))
    if constant:
        notes.append("fit not checked where the output is constant on the run (the fit is undefined): "
                     + ", ".join(constant))
    return out


def _whiteness_checks(checks: ChecksConfig, data: dict) -> list[Check]:
    role, runs = _fit_runs(data)
    tests = data.get("residual_tests", {})
    limit = checks.max_lags_outside
    out = []
    for run, fits in runs.items():
        for output in fits:
            t = tests.get(run, {}).get(output)
            if t is None:
                out.append(Check("whiteness", f"whiteness {role} {run} {output}", False, None, limit,
                                 f"residuals of {output} on {role} run {run}: no residual test (the run diverged)"))
                continue
            share = max(t["auto_outside"], t["cross_outside"])
            ok = share <= limit
            out.append(Check("whiteness", f"whiteness {role} {run} {output}", ok, share, limit,
                             f"residuals of {output} on {role} run {run}: {100 * share:.0f} % of lags outside the "
                             f"99 % band {'<=' if ok else '>'} {100 * limit:g} %"))
    return out


def drift_checks(before: dict, after: dict, limit: float, names: list[str] | None = None,
                 notes: list[str] | None = None) -> list[Check]:
    """One drift check per parameter: ``|drift(before, after)| <= limit``.

    ``names``: the parameters to check (each must have a finite interval in
    both, else its check fails); default the free parameters of ``after``
    with a finite interval in both (the others are named in ``notes``).
    """
    pa, pb = before.get("parameters", {}), after.get("parameters", {})
    strict = names is not None
    if names is None:
        names = [n for n, e in pb.items() if e.get("free")]
    out = []
    skipped = []
    for name in names:
        k = drift(pa[name], pb[name]) if name in pa and name in pb else None
        if k is None:
            if strict:
                out.append(Check("drift", f"drift {name}", False, None, limit,
                                 f"drift of {name}: no finite value and 95 % interval in both results"))
            else:
                skipped.append(name)
            continue
        ok = abs(k) <= limit
        out.append(Check("drift", f"drift {name}", ok, k, limit,
                         f"drift of {name}: {pa[name]['value']:.4g} -> {pb[name]['value']:.4g} "
                         f"{pb[name].get('unit', '')} is {k:+.2f} intervals, {'within' if ok else 'beyond'} "
                         f"{limit:g}".replace("  ", " ")))
    if skipped and notes is not None:
        notes.append("drift not checked (no finite value and 95 % interval in both results): " + ", ".join(skipped))
    return out


def evaluate(checks: ChecksConfig | None, data: dict, reference: dict | None = None) -> CheckReport:
    """Every check of ``checks`` on a result document (``result.json``'s content); ``reference`` for drift."""
    report = CheckReport()
    if checks is None:
        return report
    if checks.min_fit is not None:
        report.checks += _fit_checks(checks, data, report.notes)
    if checks.max_drift is not None and reference is not None:
        report.checks += drift_checks(reference, data, checks.max_drift, checks.parameters, report.notes)
    if checks.max_lags_outside is not None:
        report.checks += _whiteness_checks(checks, data)
    if not report.checks:  # a check that tests nothing must not pass silently
        report.checks.append(Check("checks", "checks", False, None, float("nan"),
                                   "the checks found nothing to test in this result (see the notes)"))
    return report


def record_checks(directory: Path, cfg, data: dict, checks: ChecksConfig | None) -> CheckReport:
    """Evaluate ``checks`` on a result written into ``directory`` and add them to its ``result.json``."""
    from pendid.io import write_json

    reference = None
    if checks is not None and checks.reference is not None:
        reference = read_reference(cfg.resolve(checks.reference), f"{cfg.path}: checks.reference")
    report = evaluate(checks, data, reference)
    if checks is not None:
        data["checks"] = report.to_json()
        write_json(Path(directory) / "result.json", data)
    return report


# ------------------------------------------------------------------ outputs
def markdown(report: CheckReport, title: str, *, lines: list[str] = ()) -> str:
    """A Markdown summary for a CI page: a verdict line, ``lines`` (context), a table of the checks."""
    verdict = "PASSED" if report.passed else "FAILED"
    out = [f"### {title}: {verdict}", "", report.summary() + ".", ""]
    out += list(lines) + ([""] if lines else [])
    if report.checks:
        out += ["| check | found | limit | result |", "|---|---|---|---|"]
        for c in report.checks:
            out.append(f"| {_cell(c.name)} | {_shown(c.kind, c.value)} | {_shown(c.kind, c.limit, limit=True)} | "
                       f"{'pass' if c.passed else '**FAIL**'} |")
        out.append("")
    out += [f"- {n}" for n in report.notes]
    return "\n".join(out).rstrip() + "\n"


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _shown(kind: str, value: float | None, *, limit: bool = False) -> str:
    if value is None or not math.isfinite(value):
        return "–"
    if kind == "fit":
        return f"{'>= ' if limit else ''}{value:.1f} %"
    if kind == "whiteness":
        return f"{'<= ' if limit else ''}{100 * value:.0f} %"
    return f"within ±{value:g}" if limit else f"{value:+.2f}"


def junit_xml(report: CheckReport, suite: str) -> str:
    """A JUnit XML document: one testsuite, one testcase per check (a ``failure`` element when it fails)."""
    root = ET.Element("testsuites", name="pendid", tests=str(len(report.checks)), failures=str(len(report.failed)))
    ts = ET.SubElement(root, "testsuite", name=suite, tests=str(len(report.checks)),
                       failures=str(len(report.failed)), errors="0", skipped="0")
    for c in report.checks:
        case = ET.SubElement(ts, "testcase", classname=f"pendid.checks.{c.kind}", name=c.name)
        if not c.passed:
            failure = ET.SubElement(case, "failure", message=c.message, type=c.kind)
            failure.text = c.message
        else:
            ET.SubElement(case, "system-out").text = c.message
    if report.notes:
        ET.SubElement(ts, "system-out").text = "\n".join(report.notes)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


@dataclass(frozen=True)
class CheckOutputs:
    """Where a command writes its check report: ``--summary`` (Markdown), ``--junit`` (XML), and
    ``$GITHUB_STEP_SUMMARY`` (appended to) when that variable is set."""

    summary: Path | None = None
    junit: Path | None = None
    overwrite: bool = False

    @classmethod
    def from_args(cls, args: Any) -> "CheckOutputs":
        """From a command's ``--summary``, ``--junit`` and ``--overwrite``, checked before any work."""
        out = cls(summary=Path(args.summary) if getattr(args, "summary", None) else None,
                  junit=Path(args.junit) if getattr(args, "junit", None) else None,
                  overwrite=bool(getattr(args, "overwrite", False)))
        for option, path in (("--summary", out.summary), ("--junit", out.junit)):
            if path is None:
                continue
            if path.exists() and not (out.overwrite and path.is_file()):
                raise ConfigError(f"{option}: {path} exists (give --overwrite to replace it)"
                                  if path.is_file() else f"{option}: {path} exists and is not a file")
            for folder in (path.parent, *path.parent.parents):  # created when written; a file on the way is not
                if folder.exists() and not folder.is_dir():
                    raise ConfigError(f"{option}: expected a directory for {path}, found the file {folder}")
        return out

    def write(self, report: CheckReport, title: str, *, lines: list[str] = ()) -> list[Path]:
        """Write the summary and the JUnit file, append the summary to ``$GITHUB_STEP_SUMMARY``; the paths written."""
        from pendid.io import write_text

        written = []
        text = markdown(report, title, lines=lines)
        for path in (self.summary, self.junit):
            if path is not None:
                try:
                    path.parent.mkdir(parents=True, exist_ok=True)
                except OSError as exc:
                    raise OutputError(f"{path}: cannot create its directory ({exc.strerror})") from None
        if self.summary is not None:
            write_text(self.summary, text)
            written.append(self.summary)
        if self.junit is not None:
            write_text(self.junit, junit_xml(report, title))
            written.append(self.junit)
        step = os.environ.get("GITHUB_STEP_SUMMARY")
        if step:
            try:
                with open(step, "a", encoding="utf-8") as fh:
                    fh.write(text + "\n")
            except OSError as exc:
                raise OutputError(f"$GITHUB_STEP_SUMMARY: cannot append to {step} ({exc.strerror})") from None
        return written


def fit_lines(data: dict) -> list[str]:
    """The fits of a result as Markdown list lines (context for the summary)."""
    out = []
    for role in ("train", "validation"):
        for run, fits in data.get("fit", {}).get(role, {}).items():
            text = ", ".join(f"{k} {_shown('fit', v)}" for k, v in fits.items())
            out.append(f"- fit {role} `{_cell(run)}`: {text}")
    return out


def report_checks(data: dict, outputs: CheckOutputs, title: str, *, lines: list[str] | None = None,
                  to_stderr: bool = False) -> int:
    """Print a result's checks (``data["checks"]``), write the summary and JUnit files; the exit code.

    Each failed check is a line on standard output; the one-line summary
    goes to standard error when a check fails (``to_stderr``: every line,
    beside a command's ``--json`` answer).  Returns 1 when a check failed,
    else 0.
    """
    import sys

    out = sys.stderr if to_stderr else sys.stdout

    stored = data.get("checks")
    report = CheckReport(checks=[Check(**c) for c in stored["items"]], notes=list(stored["notes"])) \
        if stored else CheckReport()
    for c in report.checks:
        if not c.passed:
            print(f"  check FAILED: {c.message}", file=out)
    for note in report.notes:
        print(f"  check note: {note}", file=out)
    if report.checks:
        print(f"checks: {report.summary()}", file=out)
    for path in outputs.write(report, title, lines=fit_lines(data) if lines is None else lines):
        print(f"wrote {path}", file=out)
    if not report.passed:
        print(f"{title}: check failed: {report.summary()}", file=sys.stderr)  # the one line a CI log shows
        return 1
    return 0
