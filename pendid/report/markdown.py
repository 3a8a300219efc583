"""Markdown that shows text as text, and self-contained HTML pages of it (figures embedded).

Every report pendid writes (identification, diagnosis) is Markdown built
with :func:`md_text` and :func:`md_code` and turned into one HTML page by
:func:`render_html`, which embeds only PNG files pendid wrote into the
result directory.
"""

from __future__ import annotations

import base64
import html
import math
import re
import string
from pathlib import Path
from typing import Any

__all__ = ["render_html", "md_text", "md_code", "figure_lines", "figures_in", "is_figure_name", "number", "percent", "names"]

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


def number(value: Any, digits: int = 4) -> str:
    """A number for a report: ``digits`` significant digits, ``yes``/``no`` for a bool, ``–`` when missing."""
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)):
        if not math.isfinite(value):
            return "–"
        return f"{value:.{digits}g}"
    return md_text(value)


def percent(value: Any) -> str:
    """A percentage with one decimal (``83.3 %``), ``–`` when missing or not a number."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return "–"
    return f"{value:.1f} %"


def names(items) -> str:
    """Names as text, comma separated (``none`` for none)."""
    return ", ".join(md_text(n) for n in items) or "none"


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
        elif line.startswith("### "):
            body.append(f"<h3>{_inline(line[4:])}</h3>")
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
