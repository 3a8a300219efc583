"""The identification report, rendered from ``result.json`` (Markdown and self-contained HTML).

The report is a function of ``result.json`` and the PNG figures beside it,
so ``pendid report DIR`` re-renders it without refitting, from the folder
alone.  It reads top down as a user asks: the verdict
(:mod:`pendid.report.verdict`), the data, the starting model's fit beside
the identified one, the parameters with one line of findings per parameter,
the residual tests and the figures.  A key an older ``result.json`` lacks
is said to be missing where it would be shown.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

from pendid.report.markdown import (
    figure_lines,
    figures_in,
    md_code,
    md_text,
    names,
    number,
    percent,
    render_html,
)
from pendid.report.verdict import finding_line, parameter_findings, restated, verdict_lines

__all__ = ["render_markdown", "write_reports"]


def _dict(value: Any) -> dict:
    return value if isinstance(value, dict) else {}


def _finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _header(result: dict, present: set[str] | None) -> list[str]:
    params = _dict(result.get("parameters"))
    free = [n for n, p in params.items() if _dict(p).get("free")]
    runs = _dict(result.get("runs"))
    series = _series(runs)
    train = [s for s, rows in series.items() if _dict(rows[0][1]).get("role") == "train"]
    val = [s for s, rows in series.items() if _dict(rows[0][1]).get("role") == "validation"]
    lines = [f"# Identification report: {md_text(result.get('name') or result.get('model'))}", ""]
    if result.get("description"):
        lines += [md_text(result["description"]), ""]
    lines += [
        f"Model {md_code(result.get('model'))} (preset {md_code(result.get('preset'))}"
        + (f", effects {', '.join(md_code(e) for e in result.get('effects', []))}" if result.get("effects") else "")
        + f"), {len(free)} free parameter(s) ({names(free)}) fitted by the simulation error method "
        f"to {len(train)} training run(s) ({names(train)}); "
        f"{len(val)} validation run(s) ({names(val)}).",
        "",
        f"- solver: {md_code(result.get('solver'))}, shooting: {md_code(result.get('shooting', 'single'))}"
        + (", closed loop with the known controller" if result.get("closed_loop") else ""),
        f"- status: **{md_text(result.get('status'))}** after {number(result.get('iterations'))} iteration(s); "
        f"cost {number(result.get('cost'), 6)} (initial {number(result.get('initial_cost'), 6)})",
        f"- pendid {md_text(result.get('pendid_version'))}, config {md_code(result.get('config'))} "
        f"(sha256 {md_code(str(result.get('config_sha256'))[:12])}…)",
    ]
    copy = result.get("config_copy")
    if isinstance(copy, str) and copy and present is not None and copy not in present:
        lines.append(f"- the copy of the config, {md_code(copy)}, is missing from this folder")
    elif isinstance(copy, str) and copy:
        lines.append(f"- a copy of the config, byte for byte: {md_code(copy)} in this folder (its paths are "
                     "relative to the original's folder)")
    elif result.get("config"):
        lines.append("- no copy of the config in this folder (this result.json is from an earlier pendid)")
    return lines + [""]


def _series(runs: dict) -> dict[str, list[tuple[str, Any]]]:
    """Recorded run (series) -> [(run name, entry)]: a split run's pieces under the run they were cut from."""
    out: dict[str, list[tuple[str, Any]]] = {}
    for name, entry in runs.items():
        out.setdefault(str(_dict(entry).get("series") or name), []).append((name, entry))
    return out


def _duration(entry: dict) -> float | None:
    """A run's length in s: its recorded ``duration_s``, else (older results) ``(samples - 1) dt``."""
    if _finite(entry.get("duration_s")):
        return float(entry["duration_s"])
    if isinstance(entry.get("samples"), int) and _finite(entry.get("dt")):
        return (entry["samples"] - 1) * float(entry["dt"])
    return None


def _data_lines(result: dict) -> list[str]:
    """The ``## Data`` section: one row per recorded run with its role, file, length and sample rate."""
    runs = _dict(result.get("runs"))
    lines = ["## Data", ""]
    if not runs:
        return lines + ["This result.json names no runs.", ""]
    lines += ["| run | role | file | samples | length | sample rate | notes |", "|---|---|---|---|---|---|---|"]
    missing = False
    for series, rows in _series(runs).items():
        entries = [_dict(e) for _, e in rows]
        first = entries[0]
        role = {"train": "training", "validation": "validation"}.get(first.get("role"), md_text(first.get("role")))
        file = str(first.get("file") or "")
        samples = [e.get("samples") for e in entries]
        n = sum(samples) if all(isinstance(s, int) for s in samples) else None
        durations = [_duration(e) for e in entries]
        length = sum(durations) if all(d is not None for d in durations) else None
        dt = first.get("dt")
        rate = f"{1.0 / dt:.4g} Hz" if _finite(dt) and dt > 0 else "–"
        if first.get("irregular"):
            rate += " (median; jittered stamps kept)"
        notes = [str(x) for e in entries for x in (e.get("notes") if isinstance(e.get("notes"), list) else [])]
        if len(rows) > 1:  # the row says it once for all pieces (pendid.data's "piece k of n of run r")
            notes = [f"{len(rows)} pieces (split), each from its own initial state"] + [
                x for x in notes if not re.fullmatch(rf"piece \d+ of \d+ of run {re.escape(series)}", x)]
        missing |= n is None or length is None
        lines.append(f"| {md_text(series)} | {role} | {md_code(file.rsplit('/', 1)[-1]) if file else '–'} "
                     f"| {n if n is not None else '–'} | {f'{length:.4g} s' if length is not None else '–'} | {rate} "
                     f"| {md_text('; '.join(dict.fromkeys(notes)))} |")
    lines.append("")
    if missing:
        lines += ["A dash: this result.json does not record it (written by an earlier pendid).", ""]
    return lines


def _outputs(*tables: dict) -> list[str]:
    outputs: list[str] = []
    for table in tables:
        for per_run in _dict(table).values():
            for name in _dict(per_run):
                if name not in outputs:
                    outputs.append(name)
    return outputs


def _fit_lines(result: dict) -> list[str]:
    """The ``## Fit`` section: per run and output, the starting model's fit beside the identified one."""
    fit, start = _dict(result.get("fit")), result.get("initial_fit")
    have_start = isinstance(start, dict)
    start = _dict(start)
    lines = ["## Fit", "", "Fit % = 100 (1 - ||y - ŷ|| / ||y - mean(y)||) (seed 002 eq. A2): 100 is a perfect fit, "
             "0 no better than the mean. "
             + ("Each cell: the starting model (preset and config values, before the fit) → the identified one, "
                "both simulated over the whole run." if have_start else
                "This result.json has no `initial_fit` (written by an earlier pendid): only the identified model's "
                "fit is shown."), ""]
    predicted = _dict(result.get("fit_prediction"))
    if predicted:
        lines += ["Fitted by prediction error (maximum likelihood of the Kalman filter's one-step innovations): "
                  "after each simulation fit, in brackets, the fit of the filter's one-step predictions.", ""]
    for role, title in (("train", "training runs"), ("validation", "validation runs")):
        table = _dict(fit.get(role))
        if not table:
            continue
        outputs = _outputs(table)
        lines += [f"**{title}**", "", "| run | " + " | ".join(md_text(o) for o in outputs) + " |",
                  "|---|" + "---|" * len(outputs)]
        for run, per in table.items():
            before = _dict(_dict(start.get(role)).get(run))
            cells = []
            for o in outputs:
                now = percent(_dict(per).get(o))
                cells.append((f"{percent(before.get(o))} → {now}" if have_start else now)
                             + (f" (one-step {percent(_dict(predicted.get(run)).get(o))})" if run in predicted else ""))
            lines.append(f"| {md_text(run)} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def _interval(ci: Any) -> str:
    return f"[{number(ci[0])}, {number(ci[1])}]" if isinstance(ci, (list, tuple)) and len(ci) == 2 else "–"


def _not_white(result: dict) -> list[str]:
    tests = _dict(result.get("residual_tests"))
    return [f"{run}:{out}" for run, per in tests.items() for out, t in _dict(per).items()
            if isinstance(t, dict) and t.get("white") is False]


def _parameter_rows(params: dict, robust_leads: bool, flagged: bool, likelihood: bool = False) -> list[str]:
    first, second = ("robust", "Gauss-Newton") if robust_leads else ("Gauss-Newton", "robust")
    if likelihood:  # prediction error: the inverse Fisher information, and no second interval
        first = "likelihood"
    lines = [f"| parameter | unit | nominal | identified | std | 95 % interval ({first}) | 95 % interval ({second}) "
             "| bounds | free | at bound |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, p in params.items():
        p = _dict(p)
        gn = _interval(p.get("ci95_gn", p.get("ci95"))) + (" ⚠" if flagged and p.get("free") else "")
        rb = _interval(p.get("ci95_robust"))
        lead, other = (rb, gn) if robust_leads else (gn, rb)
        if likelihood:
            lead = _interval(p.get("ci95"))
        lines.append(
            f"| {md_text(name)} | {md_text(p.get('unit', ''))} | {number(p.get('nominal'))} | {number(p.get('value'))} "
            f"| {number(p.get('std'), 2)} | {lead} | {other} | [{number(p.get('lower'))}, {number(p.get('upper'))}] "
            f"| {number(p.get('free'))} | {number(p.get('at_bound')) if p.get('free') else '–'} |"
        )
        for run, e in _dict(p.get("per_run")).items():  # fitted per run: the row above is the training mean
            e = _dict(e)
            gn, rb = _interval(e.get("ci95_gn", e.get("ci95"))), _interval(e.get("ci95_robust"))
            lead, other = (rb, gn) if robust_leads else (gn, rb)
            lines.append(
                f"| {md_text(name)} [{md_text(run)}] | {md_text(p.get('unit', ''))} | | {number(e.get('value'))} "
                f"| {number(e.get('std'), 2)} | {lead} | {other} | | {md_text(e.get('role', ''))} run "
                f"| {number(e.get('at_bound'))} |"
            )
    return lines


def _noise_rows(noise: dict) -> list[str]:
    """Prediction error: the noise the filter estimated (standard deviations, with their 95 % intervals)."""
    if not noise:
        return []
    lines = ["", "Noise of the filter (process: diffusion per state; measurement: per output), standard deviations:",
             "", "| noise | unit | value | 95 % interval | free | at bound |", "|---|---|---|---|---|---|"]
    for name, e in noise.items():
        e = _dict(e)
        lines.append(f"| {md_text(name)} | {md_text(e.get('unit', ''))} | {number(e.get('value'))} "
                     f"| {_interval(e.get('ci95'))} | {number(e.get('free'))} | {number(e.get('at_bound'))} |")
    return lines


def _parameter_lines(result: dict) -> list[str]:
    """``## Parameters``: the table with both 95 % intervals, then one line of findings per parameter, then the
    warnings those lines do not restate."""
    params = _dict(result.get("parameters"))
    robust_leads = _dict(result.get("intervals")).get("lead") == "robust"
    lines = ["## Parameters", ""]
    if robust_leads:
        lines += ["The robust 95 % interval (HAC sandwich: Newey-West over each run, Bartlett kernel, Andrews' "
                  "bandwidth) leads, and `std` is its standard deviation; it holds when the model is slightly "
                  "wrong and the residuals are correlated. The Gauss-Newton interval beside it assumes white "
                  "residuals and a right model.", ""]
    bad = _not_white(result)
    if bad:
        shown = ", ".join(md_text(b) for b in bad[:6]) + (f" and {len(bad) - 6} more" if len(bad) > 6 else "")
        lines += [f"**Intervals flagged:** the residual tests say \"not white\" for {shown}: the Gauss-Newton "
                  "interval is too narrow there; read the robust one (and the model may miss an effect: "
                  "`pendid diagnose`).", ""]
    likelihood = _dict(result.get("intervals")).get("lead") == "likelihood"
    lines += _parameter_rows(params, robust_leads, bool(bad), likelihood)
    lines += _noise_rows(_dict(result.get("noise")))
    if any(_dict(p).get("per_run") for p in params.values()):
        lines += ["", "A parameter fitted per run shows the mean over the training runs (with the interval of "
                  "that mean), then each run's own value; a validation run's own value is re-estimated on that "
                  "run with the shared parameters fixed."]
    findings = parameter_findings(result)
    lines += ["", "### Findings per parameter", ""]
    lines += [f"- {finding_line(f)}" for f in findings] or [
        "- none: every free parameter is inside its bounds, with an interval narrower than its value, and no "
        "pair is correlated beyond ±0.95"]
    warnings = result.get("warnings") if isinstance(result.get("warnings"), list) else []
    others = [w for w in warnings if not restated(w, findings)]
    if others:
        lines += ["", "### Other warnings", ""] + [f"- {md_text(w)}" for w in others]
    return lines + [""]


def _residual_lines(result: dict) -> list[str]:
    tests = _dict(result.get("residual_tests"))
    if not tests:
        return []
    lines = ["## Residual tests", "",
             "Share of lags outside the 99 % band (autocorrelation lags 1..L; cross-correlation lags -L..L).", "",
             "| run | output | autocorrelation | cross-correlation | white |", "|---|---|---|---|---|"]
    for run, per in tests.items():
        for out, t in _dict(per).items():
            t = _dict(t)
            auto, cross = t.get("auto_outside"), t.get("cross_outside")
            lines.append(f"| {md_text(run)} | {md_text(out)} | {percent(100 * auto) if _finite(auto) else '–'} "
                         f"| {percent(100 * cross) if _finite(cross) else '–'} | {number(t.get('white'))} |")
    return lines + [""]


def render_markdown(result: dict, figures: list[str] | None = None, *, present: set[str] | None = None) -> str:
    """The report as Markdown (figures linked by file name; every text from the result escaped as text).

    ``present``: the names of the files in the result directory, when known
    (the header then says whether the config's copy is there).
    """
    from pendid.identify.bootstrap import bootstrap_lines
    from pendid.identify.fleet import fleet_lines
    from pendid.identify.multistart import multistart_lines

    figures = list(result.get("figures", [])) if figures is None else figures
    lines = _header(result, present)
    lines += verdict_lines(result, parameter_findings(result))
    lines += _data_lines(result)
    lines += _fit_lines(result)
    lines += _parameter_lines(result)
    lines += multistart_lines(result)
    lines += bootstrap_lines(result)
    lines += fleet_lines(result)
    lines += _residual_lines(result)
    lines += figure_lines(figures, result.get("figures_skipped", False))
    return "\n".join(lines) + "\n"


def write_reports(directory: Path, result: dict) -> None:
    """Write ``report.md`` and ``report.html`` into ``directory`` atomically."""
    from pendid.io import write_text

    directory = Path(directory)
    copy = result.get("config_copy")
    present = {copy} if isinstance(copy, str) and (directory / copy).is_file() else set()
    md = render_markdown(result, figures_in(directory, result.get("figures", [])), present=present)
    write_text(directory / "report.md", md)
    write_text(directory / "report.html", render_html(md, directory))
