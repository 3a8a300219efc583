"""Figures; the only package that imports matplotlib (non-interactive Agg backend).

Computation modules never import this one: they hand arrays to these
functions, which return the figure, and :func:`save` writes it as PNG.
One module per kind of work: :mod:`~pendid.plotting.identification`, :mod:`~pendid.plotting.fleet`,
:mod:`~pendid.plotting.estimation`, :mod:`~pendid.plotting.swingup`,
:mod:`~pendid.plotting.diagnosis`, :mod:`~pendid.plotting.forces`; :mod:`~pendid.plotting.base` holds
``plt``, :func:`save`, :func:`~pendid.plotting.base.envelope` (long traces thinned to the pixels) and
:func:`~pendid.plotting.base.fixed_layout`.  :mod:`~pendid.plotting.jobs` draws an identification's
figures one picklable job each, and :mod:`~pendid.plotting.pool` runs such jobs in worker processes.

The names below are imported on first use: ``from pendid.plotting import plot_fleet`` imports
:mod:`~pendid.plotting.fleet` (and matplotlib) then, while importing :mod:`~pendid.plotting.pool`
imports no matplotlib, so a command whose figures are drawn by workers never loads it itself.
"""

from __future__ import annotations

import importlib

#: each public name and the submodule it comes from; imported on first use (PEP 562), so that importing
#: :mod:`pendid.plotting.pool` (a command's figure workers) does not import matplotlib in the calling process
_WHERE = {
    "plt": "base", "save": "base",
    "plot_measured_vs_simulated": "identification", "plot_residuals": "identification",
    "plot_correlations": "identification", "plot_correlation_matrix": "identification",
    "plot_frequency_response": "identification",
    "plot_estimates_with_bands": "estimation", "plot_nis": "estimation",
    "plot_fleet": "fleet",
    "plot_swingup_states": "swingup", "plot_swingup_input": "swingup", "plot_solve_times": "swingup",
    "animate_rig": "swingup",
    "plot_signature": "diagnosis", "plot_score_ranking": "diagnosis", "plot_residual_spectrum": "diagnosis",
}

__all__ = list(_WHERE)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    globals()[name] = value  # the next look-up is an ordinary attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))
