"""Reports: Markdown that shows text as text, HTML pages of it, and the identification report.

:mod:`~pendid.report.markdown` holds what every report uses (:func:`md_text`,
:func:`md_code`, figure lines, :func:`render_html`);
:mod:`~pendid.report.identification` renders ``result.json`` as the
identification report, opening with :mod:`~pendid.report.verdict`.
"""

from __future__ import annotations

from pendid.report.identification import render_markdown, write_reports
from pendid.report.markdown import figure_lines, figures_in, is_figure_name, md_code, md_text, render_html

__all__ = ["render_markdown", "render_html", "write_reports", "md_text", "md_code", "figure_lines", "figures_in",
           "is_figure_name"]
