"""Figures; the only package that imports matplotlib (non-interactive Agg backend).

Computation modules never import this one: they hand arrays to these
functions, which return the figure, and :func:`save` writes it as PNG.
One module per kind of work: :mod:`~pendid.plotting.identification`, :mod:`~pendid.plotting.fleet`,
:mod:`~pendid.plotting.estimation`, :mod:`~pendid.plotting.swingup`,
:mod:`~pendid.plotting.diagnosis`, :mod:`~pendid.plotting.forces`; :mod:`~pendid.plotting.base` holds
``plt``, :func:`save`, :func:`~pendid.plotting.base.envelope` (long traces thinned to the pixels) and
:func:`~pendid.plotting.base.fixed_layout`.  :mod:`~pendid.plotting.jobs` draws an identification's
figures one picklable job each, and :mod:`~pendid.plotting.pool` runs such jobs in worker processes.
"""

from __future__ import annotations

from pendid.plotting.base import plt, save
from pendid.plotting.diagnosis import plot_residual_spectrum, plot_score_ranking, plot_signature
from pendid.plotting.estimation import plot_estimates_with_bands, plot_nis
from pendid.plotting.fleet import plot_fleet
from pendid.plotting.identification import (
    plot_correlation_matrix,
    plot_correlations,
    plot_frequency_response,
    plot_measured_vs_simulated,
    plot_residuals,
)
from pendid.plotting.swingup import animate_rig, plot_solve_times, plot_swingup_input, plot_swingup_states

__all__ = [
    "plt", "save",
    "plot_measured_vs_simulated", "plot_residuals", "plot_correlations", "plot_correlation_matrix",
    "plot_frequency_response",
    "plot_estimates_with_bands", "plot_nis",
    "plot_fleet",
    "plot_swingup_states", "plot_swingup_input", "plot_solve_times", "animate_rig",
    "plot_signature", "plot_score_ranking", "plot_residual_spectrum",
]
