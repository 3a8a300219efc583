"""Identification reports rendered from ``result.json`` (Markdown and self-contained HTML).

The report is a function of ``result.json`` and the PNG figures beside it,
so ``pendid report DIR`` re-renders it without refitting.
"""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path
from typing import Any

__all__ = ["render_markdown", "render_html", "write_reports"]


def _num(value: Any, digits: int = 4) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)):
        if not math.isfinite(value):
            return "–"
        return f"{value:.{digits}g}"
    return str(value)


def _pct(value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value:.1f} %"


def _fit_table(fit: dict[str, dict[str, float]], title: str) -> list[str]:
    if not fit:
        return []
    outputs: list[str] = []
    for per_run in fit.values():
        for name in per_run:
            if name not in outputs:
                outputs.append(name)
    lines = [f"**{title}**", "", "| run | " + " | ".join(outputs) + " |", "|---|" + "---|" * len(outputs)]
    for run, per_run in fit.items():
        lines.append(f"| {run} | " + " | ".join(_pct(per_run.get(o)) for o in outputs) + " |")
    return lines + [""]


def _not_white(result: dict) -> list[str]:
    """``run:output`` pairs whose residual tests (result.json ``residual_tests``) say "not white"."""
    tests = result.get("residual_tests")
    if not isinstance(tests, dict):
        return []
    return [f"{run}:{out}" for run, per in tests.items() if isinstance(per, dict)
            for out, t in per.items() if isinstance(t, dict) and t.get("white") is False]


def _interval(ci: Any) -> str:
    return f"[{_num(ci[0])}, {_num(ci[1])}]" if isinstance(ci, (list, tuple)) and len(ci) == 2 else "–"


def _parameter_table(params: dict, result: dict) -> list[str]:
    """The parameter table with both 95 % intervals, the one that leads first, and the flag for non-white residuals."""
    intervals = result.get("intervals") if isinstance(result.get("intervals"), dict) else {}
    robust_leads = intervals.get("lead") == "robust"
    lines = []
    if robust_leads:
        lines += ["The robust 95 % interval (HAC sandwich: Newey-West over each run, Bartlett kernel, Andrews' "
                  "bandwidth) leads, and `std` is its standard deviation; it holds when the model is slightly "
                  "wrong and the residuals are correlated. The Gauss-Newton interval beside it assumes white "
                  "residuals and a right model.", ""]
    bad = _not_white(result)
    if bad:
        shown = ", ".join(bad[:6]) + (f" and {len(bad) - 6} more" if len(bad) > 6 else "")
        lines += [f"**Intervals flagged:** the residual tests say \"not white\" for {shown}: the Gauss-Newton "
                  "interval is too narrow there; read the robust one (and the model may miss an effect: "
                  "`pendid diagnose`).", ""]
    first, second = ("robust", "Gauss-Newton") if robust_leads else ("Gauss-Newton", "robust")
    lines += [f"| parameter | unit | nominal | identified | std | 95 % interval ({first}) | 95 % interval ({second}) "
              "| bounds | free | at bound |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for name, p in params.items():
        gn = _interval(p.get("ci95_gn", p.get("ci95"))) + (" ⚠" if bad and p.get("free") else "")
        rb = _interval(p.get("ci95_robust"))
        lead, other = (rb, gn) if robust_leads else (gn, rb)
        lines.append(
            f"| {name} | {p.get('unit', '')} | {_num(p.get('nominal'))} | {_num(p.get('value'))} | {_num(p.get('std'), 2)} "
            f"| {lead} | {other} | [{_num(p.get('lower'))}, {_num(p.get('upper'))}] "
            f"| {_num(p.get('free'))} | {_num(p.get('at_bound')) if p.get('free') else '–'} |"
        )
    return lines


def render_markdown(result: dict, figures: list[str] | None = None) -> str:
    """The report as Markdown (figures linked by file name)."""
    figures = list(result.get("figures", [])) if figures is None else figures
    params = result.get("parameters", {})
    free = [n for n, p in params.items() if p.get("free")]
    runs = result.get("runs", {})
    train = [n for n, r in runs.items() if r.get("role") == "train"]
    val = [n for n, r in runs.items() if r.get("role") == "validation"]
    lines = [
        f"# Identification report: {result.get('name') or result.get('model')}",
        "",
        f"Model `{result.get('model')}` (preset `{result.get('preset')}`"
        + (f", effects {', '.join(f'`{e}`' for e in result.get('effects', []))}" if result.get("effects") else "")
        + f"), {len(free)} free parameter(s) ({', '.join(free) or 'none'}) fitted by the simulation error method "
        f"to {len(train)} training run(s) ({', '.join(train) or 'none'}); "
        f"{len(val)} validation run(s) ({', '.join(val) or 'none'}).",
        "",
        f"- solver: `{result.get('solver')}`, shooting: `{result.get('shooting', 'single')}`"
        + (", closed loop with the known controller" if result.get("closed_loop") else ""),
        f"- status: **{result.get('status')}** after {result.get('iterations')} iteration(s); "
        f"cost {_num(result.get('cost'), 6)} (initial {_num(result.get('initial_cost'), 6)})",
        f"- pendid {result.get('pendid_version')}, config `{result.get('config')}` (sha256 `{str(result.get('config_sha256'))[:12]}…`)",
        "",
    ]
    warnings = result.get("warnings", [])
    lines += ["## Identifiability warnings", ""]
    lines += [f"- {w}" for w in warnings] if warnings else ["- none: no free parameter at a bound, no pair with |correlation| > 0.95"]
    lines += ["", "## Parameters", ""] + _parameter_table(params, result)
    lines += ["", "## Fit", "", "Fit % = 100 (1 - ||y - ŷ|| / ||y - mean(y)||) (seed 002 eq. A2).", ""]
    fit = result.get("fit", {})
    lines += _fit_table(fit.get("train", {}), "training runs")
    lines += _fit_table(fit.get("validation", {}), "validation runs")
    tests = result.get("residual_tests", {})
    if tests:
        lines += ["## Residual tests", "",
                  "Share of lags outside the 99 % band (autocorrelation lags 1..L; cross-correlation lags -L..L).", "",
                  "| run | output | autocorrelation | cross-correlation | white |", "|---|---|---|---|---|"]
        for run, per in tests.items():
            for out, t in per.items():
                lines.append(f"| {run} | {out} | {_pct(100 * t.get('auto_outside', float('nan')))} "
                             f"| {_pct(100 * t.get('cross_outside', float('nan')))} | {_num(t.get('white'))} |")
        lines.append("")
    if figures:
        lines += ["## Figures", ""]
        for fig in figures:
            lines += [f"![{fig}]({fig})", ""]
    return "\n".join(lines) + "\n"


def render_html(markdown: str, directory: Path) -> str:
    """A self-contained HTML page: the Markdown's tables and lists, figures embedded as base64."""
    body: list[str] = []
    table: list[str] = []
    in_list = False

    def flush_table():
        if not table:
            return
        rows = [r.strip().strip("|").split("|") for r in table if not set(r.replace("|", "").strip()) <= {"-"}]
        out = ["<table>"]
        for k, cells in enumerate(rows):
            tag = "th" if k == 0 else "td"
            out.append("<tr>" + "".join(f"<{tag}>{_inline(c.strip())}</{tag}>" for c in cells) + "</tr>")
        out.append("</table>")
        body.append("\n".join(out))
        table.clear()

    for line in markdown.splitlines():
        if line.startswith("|"):
            table.append(line)
            continue
        flush_table()
        if line.startswith("- "):
            if not in_list:
                body.append("<ul>")
                in_list = True
            body.append(f"<li>{_inline(line[2:])}</li>")
            continue
        if in_list:
            body.append("</ul>")
            in_list = False
        if line.startswith("!["):
            name = line[line.index("(") + 1 : line.rindex(")")]
            path = directory / name
            if path.is_file():
                data = base64.b64encode(path.read_bytes()).decode()
                body.append(f'<p><img alt="{html.escape(name)}" src="data:image/png;base64,{data}" style="max-width:100%"></p>')
        elif line.startswith("## "):
            body.append(f"<h2>{_inline(line[3:])}</h2>")
        elif line.startswith("# "):
            body.append(f"<h1>{_inline(line[2:])}</h1>")
        elif line.strip():
            body.append(f"<p>{_inline(line)}</p>")
    flush_table()
    if in_list:
        body.append("</ul>")
    style = ("body{font-family:sans-serif;max-width:1000px;margin:2em auto;}table{border-collapse:collapse}"
             "td,th{border:1px solid #ccc;padding:2px 6px;font-size:90%}code{background:#f3f3f3}")
    return f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>pendid report</title><style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n"


def _inline(text: str) -> str:
    out = html.escape(text)
    import re

    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    out = re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", out)
    return out


def write_reports(directory: Path, result: dict) -> None:
    """Write ``report.md`` and ``report.html`` into ``directory`` atomically."""
    from pendid.io import write_text

    md = render_markdown(result)
    write_text(directory / "report.md", md)
    write_text(directory / "report.html", render_html(md, directory))
