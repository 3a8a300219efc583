"""Identification reports rendered from ``result.json`` (Markdown and self-contained HTML).

The report is a function of ``result.json`` and the PNG figures beside it,
so ``pendid report DIR`` re-renders it without refitting.
"""

from __future__ import annotations

import base64
import html
import math
import re
import string
from pathlib import Path
from typing import Any

__all__ = ["render_markdown", "render_html", "write_reports", "md_text", "md_code", "figure_lines", "figures_in", "is_figure_name"]

#: characters with a meaning in Markdown wherever they stand (``(``, ``)``, ``!`` only after ``[``, ``]``)
_MD_ALWAYS = set("\\`*[]<>#|~&")
_CODE_SAFE = re.compile(r"[A-Za-z0-9 _.,:;/@+=%-]*")
_FIGURE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*\.png")
_FIGURE_LINE = re.compile(r"!\[([A-Za-z0-9._-]+)\]\(([A-Za-z0-9._-]+)\)")
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def md_text(value: Any) -> str:
    """``value`` as Markdown that renders as exactly its text, on one line (never markup).

    Line breaks and other unprintable characters become spaces; every
    character Markdown (CommonMark, GitHub tables) could read as markup is
    backslash-escaped: ``\\ ` * [ ] < > # | ~ &``, ``_`` unless
    between two letters or digits, and a leading ``-``, ``+``, ``=``, ``1.`` or ``1)``,
    ``://`` and ``www.`` (autolinks).
    """
    text = "".join(ch if ch.isprintable() else " " for ch in str(value))
    out = []
    for k, ch in enumerate(text):
        if ch in _MD_ALWAYS:
            out.append("\\" + ch)
        elif ch == "_" and not (0 < k < len(text) - 1 and text[k - 1].isalnum() and text[k + 1].isalnum()):
            out.append("\\_")
        elif k == 0 and ch in "-+=":
            out.append("\\" + ch)
        elif ch in ".)" and text[:k].isdigit() and k > 0:
            out.append("\\" + ch)
        elif ch == ":" and text.startswith("//", k + 1):
            out.append("\\:")
        elif ch == "." and text[max(0, k - 3):k].lower() == "www":
            out.append("\\.")
        else:
            out.append(ch)
    return "".join(out)


def md_code(value: Any) -> str:
    """``value`` as a Markdown code span when it holds only plain characters, else as :func:`md_text`."""
    text = str(value)
    if text and _CODE_SAFE.fullmatch(text) and text.strip() == text and "://" not in text:
        return f"`{text}`"
    return md_text(text)


def is_figure_name(name: Any) -> bool:
    """Whether ``name`` can be a figure pendid wrote: a plain ``*.png`` file name, no directory."""
    return isinstance(name, str) and _FIGURE_NAME.fullmatch(name) is not None and ".." not in name


def figure_lines(figures: Any, skipped: Any = False) -> list[str]:
    """The ``## Figures`` section: one image line per figure name (others, such as paths, left out).

    ``skipped`` (a result's ``figures_skipped``): the section says no figures were drawn.
    """
    if skipped is True:
        return ["## Figures", "", "None drawn: figures were skipped on request (`--no-figures`).", ""]
    names = [f for f in (figures if isinstance(figures, list) else []) if is_figure_name(f)]
    lines = ["## Figures", ""] if names else []
    for name in names:
        lines += [f"![{name}]({name})", ""]
    return lines


def _figure_data(directory: Path, name: str) -> str | None:
    """base64 of a PNG file ``name`` directly inside ``directory`` (not a link, not elsewhere), else None."""
    if not is_figure_name(name):
        return None
    path = directory / name
    try:
        if path.is_symlink() or not path.is_file() or path.resolve().parent != directory.resolve():
            return None
        data = path.read_bytes()
    except OSError:
        return None
    if not data.startswith(_PNG_MAGIC):
        return None
    return base64.b64encode(data).decode()


def _num(value: Any, digits: int = 4) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)):
        if not math.isfinite(value):
            return "–"
        return f"{value:.{digits}g}"
    return md_text(value)


def _pct(value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value:.1f} %"


def _names(names) -> str:
    return ", ".join(md_text(n) for n in names) or "none"


def _fit_table(fit: dict[str, dict[str, float]], title: str) -> list[str]:
    if not fit:
        return []
    outputs: list[str] = []
    for per_run in fit.values():
        for name in per_run:
            if name not in outputs:
                outputs.append(name)
    lines = [f"**{title}**", "", "| run | " + " | ".join(md_text(o) for o in outputs) + " |",
             "|---|" + "---|" * len(outputs)]
    for run, per_run in fit.items():
        lines.append(f"| {md_text(run)} | " + " | ".join(_pct(per_run.get(o)) for o in outputs) + " |")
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
        shown = ", ".join(md_text(b) for b in bad[:6]) + (f" and {len(bad) - 6} more" if len(bad) > 6 else "")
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
            f"| {md_text(name)} | {md_text(p.get('unit', ''))} | {_num(p.get('nominal'))} | {_num(p.get('value'))} | {_num(p.get('std'), 2)} "
            f"| {lead} | {other} | [{_num(p.get('lower'))}, {_num(p.get('upper'))}] "
            f"| {_num(p.get('free'))} | {_num(p.get('at_bound')) if p.get('free') else '–'} |"
        )
        for run, e in p.get("per_run", {}).items():  # fitted per run: the row above is the training mean
            gn, rb = _interval(e.get("ci95_gn", e.get("ci95"))), _interval(e.get("ci95_robust"))
            lead, other = (rb, gn) if robust_leads else (gn, rb)
            lines.append(
                f"| {md_text(name)} [{md_text(run)}] | {md_text(p.get('unit', ''))} | | {_num(e.get('value'))} "
                f"| {_num(e.get('std'), 2)} | {lead} | {other} | | {md_text(e.get('role', ''))} run "
                f"| {_num(e.get('at_bound'))} |"
            )
    if any(p.get("per_run") for p in params.values()):
        lines += ["", "A parameter fitted per run shows the mean over the training runs (with the interval of "
                  "that mean), then each run's own value; a validation run's own value is re-estimated on that "
                  "run with the shared parameters fixed."]
    return lines


def render_markdown(result: dict, figures: list[str] | None = None) -> str:
    """The report as Markdown (figures linked by file name; every text from the result escaped as text)."""
    figures = list(result.get("figures", [])) if figures is None else figures
    params = result.get("parameters", {})
    free = [n for n, p in params.items() if p.get("free")]
    runs = result.get("runs", {})
    train = [n for n, r in runs.items() if r.get("role") == "train"]
    val = [n for n, r in runs.items() if r.get("role") == "validation"]
    lines = [
        f"# Identification report: {md_text(result.get('name') or result.get('model'))}",
        "",
        f"Model {md_code(result.get('model'))} (preset {md_code(result.get('preset'))}"
        + (f", effects {', '.join(md_code(e) for e in result.get('effects', []))}" if result.get("effects") else "")
        + f"), {len(free)} free parameter(s) ({_names(free)}) fitted by the simulation error method "
        f"to {len(train)} training run(s) ({_names(train)}); "
        f"{len(val)} validation run(s) ({_names(val)}).",
        "",
        f"- solver: {md_code(result.get('solver'))}, shooting: {md_code(result.get('shooting', 'single'))}"
        + (", closed loop with the known controller" if result.get("closed_loop") else ""),
        f"- status: **{md_text(result.get('status'))}** after {_num(result.get('iterations'))} iteration(s); "
        f"cost {_num(result.get('cost'), 6)} (initial {_num(result.get('initial_cost'), 6)})",
        f"- pendid {md_text(result.get('pendid_version'))}, config {md_code(result.get('config'))} "
        f"(sha256 {md_code(str(result.get('config_sha256'))[:12])}…)",
        "",
    ]
    warnings = result.get("warnings", [])
    lines += ["## Identifiability warnings", ""]
    lines += ([f"- {md_text(w)}" for w in warnings] if warnings
              else ["- none: no free parameter at a bound, no pair with |correlation| > 0.95"])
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
                lines.append(f"| {md_text(run)} | {md_text(out)} | {_pct(100 * t.get('auto_outside', float('nan')))} "
                             f"| {_pct(100 * t.get('cross_outside', float('nan')))} | {_num(t.get('white'))} |")
        lines.append("")
    lines += figure_lines(figures, result.get("figures_skipped", False))
    return "\n".join(lines) + "\n"


def _cells(row: str) -> list[str]:
    """The cells of a Markdown table row (``\\|`` is a ``|`` inside a cell)."""
    row = row.strip()
    row = row[1:] if row.startswith("|") else row
    row = row[:-1] if row.endswith("|") and not row.endswith("\\|") else row
    return re.split(r"(?<!\\)\|", row)


def render_html(markdown: str, directory: Path) -> str:
    """A self-contained HTML page of the Markdown: tables, lists, headings, and the figures embedded.

    A figure is embedded only from an image line naming a plain ``*.png``
    file directly inside ``directory`` that is a PNG (no path, no link); all
    text is HTML-escaped.
    """
    body: list[str] = []
    table: list[str] = []
    in_list = False
    directory = Path(directory)

    def flush_table():
        if not table:
            return
        rows = [_cells(r) for r in table if not set(r.replace("|", "").strip()) <= {"-"}]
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
        figure = _FIGURE_LINE.fullmatch(line)
        if figure and figure.group(1) == figure.group(2):
            name = figure.group(1)
            data = _figure_data(directory, name)
            if data is not None:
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
    """One line of Markdown as HTML: backslash escapes, `code` and **bold**; everything else escaped."""
    out: list[str] = []
    bold = False
    i = 0
    while i < len(text):
        ch = text[i]
        if ch == "\\" and i + 1 < len(text) and text[i + 1] in string.punctuation:
            out.append(html.escape(text[i + 1]))
            i += 2
        elif ch == "`" and text.find("`", i + 1) > i:
            j = text.find("`", i + 1)
            out.append(f"<code>{html.escape(text[i + 1:j])}</code>")
            i = j + 1
        elif text.startswith("**", i) and (bold or "**" in text[i + 2:]):
            out.append("</b>" if bold else "<b>")
            bold = not bold
            i += 2
        else:
            out.append(html.escape(ch))
            i += 1
    if bold:
        out.append("</b>")
    return "".join(out)


def figures_in(directory: Path, figures: Any) -> list[str]:
    """The names of ``figures`` that are PNG files directly inside ``directory`` (what a report may show)."""
    return [f for f in (figures if isinstance(figures, list) else []) if _figure_data(Path(directory), f) is not None]


def write_reports(directory: Path, result: dict) -> None:
    """Write ``report.md`` and ``report.html`` into ``directory`` atomically."""
    from pendid.io import write_text

    md = render_markdown(result, figures_in(directory, result.get("figures", [])))
    write_text(directory / "report.md", md)
    write_text(directory / "report.html", render_html(md, directory))
