"""The figures of an identification, one job each: plain data in, one PNG saved, its file name out.

Each function draws one figure of :func:`pendid.identify.writer.write_identification`
from a run's view (arrays and names: time, measured, simulated, inputs) and
``labels`` (the model's name, signal names and units, no CasADi object), and
saves it (:func:`~pendid.plotting.base.save`): picklable arguments, so a
:class:`~pendid.plotting.pool.FigurePool` worker can draw it as well as the
calling process.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pendid import plotting

__all__ = ["fit_figure", "residuals_figure", "correlation_figure", "frequency_figure", "correlation_matrix_figure"]


def _median_step(t: np.ndarray) -> float:
    """The median sampling period of a view's time stamps (the gap rows of a split run left out), s."""
    return float(np.nanmedian(np.diff(t[np.isfinite(t)])))


def fit_figure(rf, labels, fits: dict, initial_fits: dict | None, path: Path) -> str:
    """measured against the identified (and the starting) simulation of one recorded run, fit % in the legend."""
    label, start = "simulated (identified)", "simulated (starting values)"
    sims, shown = {label: rf.y_sim}, {label: fits}
    styles = {start: {"color": "0.55", "lw": 1.0, "ls": "--"}, "multiple-shooting segments": {"ls": ":"}}
    if rf.y_initial is not None:
        sims[start] = rf.y_initial
        shown[start] = initial_fits or {}
    if rf.y_segments is not None:
        sims["multiple-shooting segments"] = rf.y_segments
        shown["multiple-shooting segments"] = rf.fit_segments or {}
    fig = plotting.plot_measured_vs_simulated(
        rf.t, rf.y, sims, labels.output_names, [s.unit for s in labels.outputs], title=f"{labels.name}: {rf.name}",
        u=rf.u, input_names=labels.input_names, input_units=[s.unit for s in labels.inputs],
        role="training" if rf.role == "train" else "validation", fits=shown, styles=styles,
    )
    return plotting.save(fig, path, crop=False).name


def correlation_figure(rf, labels, measured: list[int], path: Path) -> str:
    """Residual autocorrelation and residual-input cross-correlation of one recorded run, lags in s."""
    from pendid.metrics import residual_autocorrelation, residual_input_crosscorrelation

    names = labels.output_names
    resid = rf.y - rf.y_sim  # NaN where not measured
    auto, cross, band, lags = {}, {}, 0.0, None
    joined = np.isfinite(rf.t)  # a split run's pieces without the gap rows
    resid, u = np.nan_to_num(resid[joined], nan=0.0), rf.u[joined]  # a masked sample: 0 (measured_residual)
    for i in measured:
        a = residual_autocorrelation(resid[:, i])
        auto[names[i]] = a.values
        band = a.band
        for j in range(labels.nu):
            if np.ptp(u[:, j]) == 0:
                continue
            c = residual_input_crosscorrelation(resid[:, i], u[:, j])
            cross[f"{names[i]} x {labels.input_names[j]}"] = c.values
            lags = c.lags
    if lags is None:
        m = len(next(iter(auto.values()))) - 1
        lags = np.arange(-m, m + 1)
    fig = plotting.plot_correlations(lags, auto, cross, band, title=f"residual tests: {rf.name} ({rf.role})",
                                     dt=_median_step(rf.t))
    return plotting.save(fig, path, crop=False).name


def frequency_figure(rf, labels, measured: list[int], path: Path, check=None) -> str | None:
    """The chirp check (measured and simulated ``Y/U``, magnitude and phase) of a chirp run, else None.

    ``check``: the run's :func:`pendid.metrics.chirp_check` when the caller has
    it already (:func:`pendid.identify.writer._chirp_checks`, also result.json's
    mismatch), so it is not computed twice; None: computed here, when the run is a chirp.
    """
    if check is None:
        from pendid.metrics import chirp_check, looks_like_chirp

        dt = _median_step(rf.t)
        if rf.pieces != 1 or labels.nu != 1 or not looks_like_chirp(rf.u[:, 0], dt):
            return None
        if not np.all(np.isfinite(rf.y[:, measured])):  # masked samples: the spectra need every sample
            return None
        check = chirp_check(rf.u[:, 0], rf.y[:, measured], rf.y_sim[:, measured], dt)
    names = labels.output_names
    band = check.band
    fig = plotting.plot_frequency_response(
        check.frequency[band],
        {names[i]: check.response_measured[band, k] for k, i in enumerate(measured)},
        {names[i]: check.response_simulated[band, k] for k, i in enumerate(measured)},
        title=f"frequency check (chirp): {rf.name}", units={s.name: s.unit for s in labels.outputs},
        input_name=labels.input_names[0], input_unit=labels.inputs[0].unit,
    )
    return plotting.save(fig, path, crop=False).name


def residuals_figure(rf, labels, measured: list[int], path: Path) -> str:
    """The residual (measured - simulated) of one recorded run over time, one panel per measured output."""
    resid = rf.y - rf.y_sim  # NaN (a gap in the plot) where not measured
    names, units = labels.output_names, [s.unit for s in labels.outputs]
    fig = plotting.plot_residuals(rf.t, resid[:, measured], [names[i] for i in measured],
                                  [units[i] for i in measured], title=f"residuals: {rf.name} ({rf.role})")
    return plotting.save(fig, path, crop=False).name


def correlation_matrix_figure(corr: np.ndarray, names: list[str], undetermined: list[bool], notes: list[str],
                              path: Path) -> str:
    """The parameter correlation matrix, undetermined entries grey (:func:`~pendid.plotting.plot_correlation_matrix`)."""
    fig = plotting.plot_correlation_matrix(corr, names, undetermined=undetermined, notes=notes)
    return plotting.save(fig, path, crop=False).name
