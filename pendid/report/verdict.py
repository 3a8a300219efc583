"""What an identification report says first: how good the fit is, what is wrong, and what to run next.

Everything is read from ``result.json`` (so ``pendid report DIR`` says the
same from the folder alone): the fit per run and output, the starting
model's fit, each free parameter's bounds and interval, the correlation
matrix, the residual tests and the solver's status.  A parameter's findings
(at a bound, not identifiable, correlated) are merged into one line per
parameter, :func:`parameter_findings`; the warnings of ``result.json`` those
lines restate are left out of the report (:func:`restated`), the others are
shown as they are.
"""

from __future__ import annotations

import math
import re
import shlex
from dataclasses import dataclass, field
from typing import Any

from pendid.report.markdown import md_code, md_text, names, number, percent

__all__ = ["GOOD_FIT", "FAIR_FIT", "CORRELATION_LIMIT", "Finding", "parameter_findings", "finding_line",
           "restated", "verdict_lines", "fit_grade", "validation_fits"]

#: validation fit (%) from which a fit reads "good" / "fair" (below: "poor"); pendid's grading, said in the report
GOOD_FIT = 90.0
FAIR_FIT = 70.0
#: |correlation| above which two parameters are "strongly correlated" (as in the identification's warnings)
CORRELATION_LIMIT = 0.95


def _dict(value: Any) -> dict:
    return value if isinstance(value, dict) else {}


def _finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def fit_grade(value: Any) -> str:
    """``good`` (>= :data:`GOOD_FIT` %), ``fair`` (>= :data:`FAIR_FIT` %), ``poor``, or ``diverged`` (no number)."""
    if not _finite(value):
        return "diverged"
    return "good" if value >= GOOD_FIT else ("fair" if value >= FAIR_FIT else "poor")


_GRADE_ORDER = ["good", "fair", "poor", "diverged"]


def validation_fits(result: dict, role: str = "validation") -> dict[str, list[tuple[str, Any]]]:
    """Output -> [(run, fit %)] over the runs of ``role``, worst first (a diverged run, fit None, first of all)."""
    out: dict[str, list[tuple[str, Any]]] = {}
    for run, per in _dict(_dict(result.get("fit")).get(role)).items():
        for output, value in _dict(per).items():
            out.setdefault(output, []).append((run, value))
    for rows in out.values():
        rows.sort(key=lambda rv: rv[1] if _finite(rv[1]) else -math.inf)
    return out


# ------------------------------------------------------------------ parameters
@dataclass
class Finding:
    """What is wrong with one free parameter, from ``result.json``.

    Attributes
    ----------
    name, unit : str
    bound : str or None
        ``lower`` or ``upper`` when the estimate is at that bound.
    bound_value : float or None
    bound_runs : list of str
        A parameter fitted per run: the runs whose own value is at a bound.
    unidentifiable : bool
        No interval although the others have one: the fitted outputs do not depend on it.
    no_interval : bool
        No interval for any parameter (the covariance was not computed).
    wide : tuple of float or None
        The lead 95 % interval when it is wider than the value (it includes zero).
    correlated : list of (str, float)
        Parameter entries correlated with it beyond :data:`CORRELATION_LIMIT`, strongest first.
    """

    name: str
    unit: str = ""
    bound: str | None = None
    bound_value: float | None = None
    bound_runs: list[str] = field(default_factory=list)
    unidentifiable: bool = False
    no_interval: bool = False
    wide: tuple[float, float] | None = None
    correlated: list[tuple[str, float]] = field(default_factory=list)

    @property
    def undetermined(self) -> bool:
        """The data do not determine it: no interval, or one wider than the value."""
        return self.unidentifiable or self.wide is not None

    def __bool__(self) -> bool:
        return bool(self.bound or self.bound_runs or self.unidentifiable or self.no_interval or self.wide
                    or self.correlated)


def _entry_owner(entry: str, parameter_names: list[str]) -> str:
    """The parameter a correlation entry belongs to (``u_offset[run]`` -> ``u_offset``)."""
    if entry in parameter_names:
        return entry
    base = entry.split("[", 1)[0]
    return base if base in parameter_names else entry


def _correlated(result: dict, parameter_names: list[str], skip: set[str]) -> dict[str, list[tuple[str, float]]]:
    """Parameter -> [(other entry, correlation)] beyond the limit, from ``result.json``'s ``correlation``."""
    corr = _dict(result.get("correlation"))
    entries, matrix = corr.get("parameters"), corr.get("matrix")
    out: dict[str, list[tuple[str, float]]] = {}
    if not isinstance(entries, list) or not isinstance(matrix, list) or len(matrix) != len(entries):
        return out
    for i, a in enumerate(entries):
        row = matrix[i] if isinstance(matrix[i], list) and len(matrix[i]) == len(entries) else []
        owner = _entry_owner(str(a), parameter_names)
        for j, b in enumerate(entries):
            if not row or i == j or _entry_owner(str(b), parameter_names) == owner or {owner, str(b)} & skip:
                continue
            if _finite(row[j]) and abs(row[j]) > CORRELATION_LIMIT:
                out.setdefault(owner, []).append((str(b), float(row[j])))
    for partners in out.values():
        unique = {}
        for b, r in partners:
            if b not in unique or abs(r) > abs(unique[b]):
                unique[b] = r
        partners[:] = sorted(unique.items(), key=lambda br: -abs(br[1]))
    return out


def _bound_side(p: dict) -> tuple[str | None, float | None]:
    value, lower, upper = p.get("value"), p.get("lower"), p.get("upper")
    if not (p.get("at_bound") and _finite(value)):
        return None, None
    if _finite(lower) and (not _finite(upper) or abs(value - lower) <= abs(upper - value)):
        return "lower", lower
    return ("upper", upper) if _finite(upper) else (None, None)


def _has_interval(p: dict) -> bool:
    ci = p.get("ci95")
    return isinstance(ci, list) and len(ci) == 2 and all(_finite(c) for c in ci)


def parameter_findings(result: dict) -> list[Finding]:
    """One :class:`Finding` per free parameter that has one (model order)."""
    params = {n: p for n, p in _dict(result.get("parameters")).items() if isinstance(p, dict)}
    free = {n: p for n, p in params.items() if p.get("free")}
    any_interval = any(_has_interval(p) for p in free.values())
    unidentifiable = {n for n, p in free.items() if any_interval and not _has_interval(p)}
    correlated = _correlated(result, list(params), unidentifiable)
    out = []
    for name, p in free.items():
        f = Finding(name=name, unit=str(p.get("unit") or ""))
        f.bound, f.bound_value = _bound_side(p)
        f.bound_runs = [run for run, e in _dict(p.get("per_run")).items() if isinstance(e, dict) and e.get("at_bound")]
        if f.bound is not None:
            f.bound_runs = []
        f.unidentifiable = name in unidentifiable
        f.no_interval = not any_interval
        ci, value = p.get("ci95"), p.get("value")
        if _has_interval(p) and _finite(value) and (ci[1] - ci[0]) / 2 > abs(value):
            f.wide = (float(ci[0]), float(ci[1]))
        f.correlated = correlated.get(name, [])
        if f:
            out.append(f)
    return out


def finding_line(f: Finding) -> str:
    """The one line of a parameter's findings: what is wrong, then what it means.

    ``Br: at its upper bound (0.003 N m s/rad) and not identifiable (no interval: ...): the bound, not
    the data, sets its value.``
    """
    unit = f" {md_text(f.unit)}" if f.unit else ""
    what, means = [], []
    if f.bound:
        what.append(f"at its {f.bound} bound ({number(f.bound_value)}{unit})")
        means.append("the bound, not the data, sets its value, and its interval means nothing")
    if f.bound_runs:
        what.append(f"at a bound in run(s) {names(f.bound_runs)}")
        means.append("the bound, not the data, sets those runs' values")
    if f.unidentifiable:
        what.append("not identifiable (no interval: the fitted outputs do not determine it)")
    elif f.wide:
        what.append(f"not determined (95 % interval [{number(f.wide[0])}, {number(f.wide[1])}], wider than the value)")
    elif f.no_interval:
        what.append("without an interval (the covariance was not computed)")
    if f.unidentifiable and not f.bound:
        means.append("any value along a direction the data do not see fits as well")
    elif f.wide and not f.bound:
        means.append("these runs do not determine it")
    if f.correlated:
        shown = ", ".join(f"{md_text(b)} ({r:+.3f})" for b, r in f.correlated[:4])
        more = f" and {len(f.correlated) - 4} more" if len(f.correlated) > 4 else ""
        what.append(f"correlated with {shown}{more}")
        means.append("only a combination of it with " + ("that one" if len(f.correlated) == 1 else "those")
                     + " is determined")
    text = ", ".join(what[:-1]) + (" and " if len(what) > 1 else "") + what[-1]
    return f"**{md_text(f.name)}**: {text}: " + "; ".join(means) + "."


def restated(warning: Any, findings: list[Finding]) -> bool:
    """Whether a ``result.json`` warning says only what a parameter's line says (bound, identifiability, correlation)."""
    text = str(warning)
    by_name = {f.name: f for f in findings}
    for name, f in by_name.items():
        n = re.escape(name)
        if f.bound and re.match(rf"{n} is at its (lower|upper) bound ", text):
            return True
        if f.unidentifiable and re.match(rf"{n} is not identifiable from these runs", text):
            return True
        for other, _ in f.correlated:
            if re.match(rf"({n} and {re.escape(other)}|{re.escape(other)} and {n}) are strongly correlated", text):
                return True
    return False


# --------------------------------------------------------------------- verdict
def _not_white(result: dict) -> tuple[list[str], int]:
    """The ``run:output`` pairs whose residual tests say "not white", and how many were tested."""
    bad, tested = [], 0
    for run, per in _dict(result.get("residual_tests")).items():
        for out, t in _dict(per).items():
            if isinstance(t, dict) and isinstance(t.get("white"), bool):
                tested += 1
                if t["white"] is False:
                    bad.append(f"{run}:{out}")
    return bad, tested


def _runs_text(rows: list[tuple[str, Any]]) -> str:
    """Fits on runs, worst first: every one for up to three runs, else the worst and the best."""
    def one(run, value):
        return f"{percent(value) if _finite(value) else 'diverged'} on {md_text(run)}"

    if len(rows) <= 3:
        return ", ".join(one(r, v) for r, v in rows)
    return f"worst {one(*rows[0])}, best {one(*rows[-1])}, over {len(rows)} runs"


def _fit_bullets(result: dict, role: str) -> list[str]:
    """One bullet per output: its grade on the runs of ``role`` and the runs' fits, worst first."""
    lines = []
    training = validation_fits(result, "train")
    for output, rows in validation_fits(result, role).items():
        runs = _runs_text(rows)
        train = "" if role == "train" else "; training: " + _runs_text(training.get(output, []))
        lines.append(f"- {md_text(output)}: {fit_grade(rows[0][1])} ({runs}{train if training.get(output) else ''})")
    return lines


def _against_start(result: dict, role: str) -> str | None:
    """One bullet comparing the identified fit on the runs of ``role`` with the starting model's."""
    start = _dict(result.get("initial_fit"))
    if not start:
        return ("- Starting model: its fit is not in this `result.json` (written by an earlier pendid); "
                "identify again to see it beside the identified one.")
    rose, fell = [], []
    for run, per in _dict(_dict(result.get("fit")).get(role)).items():
        for output, value in _dict(per).items():
            before = _dict(_dict(start.get(role)).get(run)).get(output)
            if _finite(value) and _finite(before):
                (rose if value >= before else fell).append((run, output, before, value))
    if not rose and not fell:
        return None
    kind = "validation" if role == "validation" else "training"
    pairs = rose + fell
    text = "- Against the starting model (the preset and the config's values): the fit rose on " + (
        f"every {kind} run output" if not fell else f"{len(rose)} of {len(pairs)} {kind} run outputs")

    if fell:
        worst = sorted(fell, key=lambda x: x[3] - x[2])[:3]
        text += "; it fell on " + ", ".join(f"{md_text(r)} {md_text(o)} ({percent(a)} → {percent(b)})"
                                            for r, o, a, b in worst)
        text += (": the identified values trade these runs for the training ones, the mark of a model that lacks "
                 "something" if role == "validation" else "")
    return text + "."


def _headline(result: dict, role: str, findings: list[Finding], bad: list[str], n_free: int) -> str:
    fits = validation_fits(result, role)
    grades = [fit_grade(rows[0][1]) for rows in fits.values()]
    grade = max(grades, key=_GRADE_ORDER.index) if grades else None
    where = "the validation runs" if role == "validation" else "the training runs (there is no validation run)"
    worst = ", ".join(f"{md_text(o)} {percent(rows[0][1]) if _finite(rows[0][1]) else 'diverged'}"
                      for o, rows in fits.items())
    if grade == "diverged":
        diverged = sorted({r for rows in fits.values() for r, v in rows if not _finite(v)})
        parts = [f"the identified model's simulation diverges on {names(diverged)} ({worst} at worst)"]
    elif grade:
        parts = [f"{grade} fit on {where} ({worst}" + (" at worst)" if any(len(r) > 1 for r in fits.values()) else ")")]
    else:
        parts = ["no fit to judge (this result.json holds none)"]
    at_bound = [f for f in findings if f.bound]
    if at_bound:
        parts.append(f"{len(at_bound)} of {n_free} free parameters at a bound")
    undetermined = [f for f in findings if f.undetermined and not f.bound]
    if undetermined:
        parts.append(f"{len(undetermined)} free parameter{'s' if len(undetermined) > 1 else ''} "
                     "not determined by these runs")
    if bad:
        parts.append("residuals that are not white")
    if str(result.get("status")) not in ("converged", "None"):
        parts.insert(0, f"the solver stopped without converging ({md_text(result.get('status'))})")
    text = ", ".join(parts[:-1]) + (" and " if len(parts) > 1 else "") + parts[-1]
    if (at_bound or grade in ("poor", "diverged")) and bad:
        text += ": the model most likely lacks an effect"
    elif not at_bound and grade == "good" and result.get("status") == "converged":
        text += ": usable as it is; what is left is below" if undetermined or bad else ": nothing needs doing"
    return f"**{text[0].upper() + text[1:]}.**"


def _problem_bullets(result: dict, findings: list[Finding], bad: list[str], tested: int, n_free: int) -> list[str]:
    lines = []
    at_bound = [f.name for f in findings if f.bound]
    if at_bound:
        one = len(at_bound) == 1
        lines.append(f"- {len(at_bound)} of {n_free} free parameters {'is' if one else 'are'} at a bound "
                     f"({names(at_bound)}): {'the bound' if one else 'the bounds'}, not the data, "
                     f"{'sets its value, and its interval means' if one else 'set their values, and their intervals mean'}"
                     " nothing.")
    unid = [f.name for f in findings if f.unidentifiable and not f.bound]  # at a bound: said above
    wide = [f.name for f in findings if f.wide and not f.bound]
    if unid or wide:
        text = []
        if unid:
            text.append(f"{names(unid)} not identifiable (no interval)")
        if wide:
            text.append(f"{names(wide)} not determined (95 % interval wider than the value)")
        lines.append("- " + " and ".join(text) + ": these runs do not determine "
                     + ("its value." if len(unid) + len(wide) == 1 else "their values."))
    corr = sorted({f.name for f in findings if f.correlated}, key=[f.name for f in findings].index)
    if corr:
        lines.append(f"- {names(corr)} are correlated beyond ±{CORRELATION_LIMIT:g} with one another: only "
                     "combinations of them are determined.")
    if bad:
        lines.append(f"- The residuals are not white on {len(bad)} of {tested} run outputs: they hold structure the "
                     "model does not explain (an effect it lacks, or a sensor effect such as quantisation), and the "
                     "Gauss-Newton intervals are too narrow there (read the robust ones).")
    if at_bound and bad:
        lines.append("- Why, most likely: parameters pushed to their bounds while the residuals stay correlated are "
                     "the mark of an effect the model lacks (friction, an offset, a delay, a saturation): the free "
                     "parameters bend to stand in for it. Less often a bound is simply too tight.")
    if result.get("status") not in (None, "converged"):
        lines.append(f"- The solver stopped without converging: {md_text(result.get('status'))} "
                     f"({md_text(result.get('message') or '')}); the values are not an optimum.")
    return lines


def _diagnose_command(result: dict) -> str:
    config = result.get("config")
    if not isinstance(config, str) or not config:
        return "`pendid.diagnose(model, runs, free=...)` (this result was identified from Python, without a config)"
    stem = re.sub(r"[^A-Za-z0-9_.-]", "_", config.rsplit("/", 1)[-1].rsplit(".", 1)[0]) or "diagnosis"
    return md_code(f"pendid diagnose {shlex.quote(config)} --out {stem}_diagnosis")  # as a shell reads it


def _next_steps(result: dict, findings: list[Finding], bad: list[str], role: str) -> list[str]:
    lines = []
    grades = [fit_grade(rows[0][1]) for rows in validation_fits(result, role).values()]
    at_bound = any(f.bound or f.bound_runs for f in findings)
    poor = any(g in ("poor", "diverged") for g in grades)
    if at_bound or poor:
        lines.append(f"- Run {_diagnose_command(result)}: it tests candidate effects (friction, offsets, delays, "
                     "saturation, ...) against these residuals, adds the one that explains them and measures the gain "
                     "on the validation runs.")
    elif bad:
        lines.append(f"- Run {_diagnose_command(result)} to learn whether an effect explains the structure left in "
                     "the residuals: it tests candidate effects against them and says so when none is needed.")
    undetermined = [f.name for f in findings if f.undetermined and not f.bound]
    if undetermined:
        one = len(undetermined) == 1
        lines.append(("- Then, if " + ("it stays" if one else "they stay") + " undetermined, fix " if lines else "- Fix ")
                     + names(undetermined) + " (`free: false` in `parameters:`) at "
                     + ("a value" if one else "values") + " you trust, or add a run that excites "
                     + ("it." if one else "them."))
    if any(f.correlated for f in findings) and not at_bound:
        lines.append("- Fix one parameter of each correlated group, or add a run that separates them.")
    if role != "validation":
        lines.append("- Add a run with `role: validation`: the fit is measured only on the data it was fitted to.")
    if result.get("status") not in (None, "converged"):
        lines.append("- Let the solver finish: raise `identify.max_iterations`, start closer (`preset`, `value`), "
                     "or try `identify.shooting: multiple`.")
    if not lines:
        lines.append("- Nothing needs doing: the validation fit is good, the residuals are white and every free "
                     "parameter is determined inside its bounds.")
    return lines


def _role_and_free(result: dict) -> tuple[str, int]:
    """The runs the verdict judges (validation when there are any, else training) and the number of free parameters."""
    role = "validation" if _dict(_dict(result.get("fit")).get("validation")) else "train"
    n_free = sum(1 for p in _dict(result.get("parameters")).values() if isinstance(p, dict) and p.get("free"))
    return role, n_free


def verdict_lines(result: dict, findings: list[Finding]) -> list[str]:
    """The ``## Verdict`` section: a headline, the fit per output, what is wrong, and what to run next."""
    role, n_free = _role_and_free(result)
    bad, tested = _not_white(result)
    lines = ["## Verdict", "", _headline(result, role, findings, bad, n_free), ""]
    lines += [f"Fit on the {'validation' if role == 'validation' else 'training'} runs, per output (good from "
              f"{GOOD_FIT:g} %, fair from {FAIR_FIT:g} %, poor below):", ""]
    lines += _fit_bullets(result, role)
    start = _against_start(result, role)
    lines += [start] if start else []
    problems = _problem_bullets(result, findings, bad, tested, n_free)
    if problems:
        lines += ["", "What is wrong (one line per parameter under Parameters):", ""] + problems
    lines += ["", "What to run next:", ""] + _next_steps(result, findings, bad, role) + [""]
    return lines


def _plain(markdown: str) -> str:
    """A Markdown line as terminal text: bold, code and list marks removed."""
    return markdown.replace("**", "").replace("`", "").removeprefix("- ").strip()


def summary_lines(result: dict) -> list[str]:
    """The verdict for a terminal: the headline, one line per parameter with findings, the warnings
    those lines do not restate, and what to run next (the report's words, without Markdown)."""
    role, n_free = _role_and_free(result)
    findings = parameter_findings(result)
    bad, _ = _not_white(result)
    lines = [_plain(_headline(result, role, findings, bad, n_free))]
    lines += [_plain(finding_line(f)) for f in findings]
    warnings = [w for w in result.get("warnings", []) if isinstance(w, str)]
    lines += [f"warning: {w}" for w in warnings if not restated(w, findings)]
    lines += [f"next: {_plain(step)}" for step in _next_steps(result, findings, bad, role)]
    return lines

