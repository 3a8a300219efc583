"""An identification's result directory: residual tests, figures, ``result.json`` and the reports.

:func:`write_identification` is what ``pendid identify`` and
:func:`pendid.write_report` write into a result directory (the command's
temporary one, or a user's folder from Python).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pendid import progress
from pendid.io import provenance, run_file_stems, to_jsonable, write_json
from pendid.report import write_reports

__all__ = ["residual_tests", "write_identification"]


def residual_tests(result, model, max_lag: int | None = None) -> dict:
    """Residual autocorrelation and residual-input cross-correlation per run and output."""
    from pendid.metrics import residual_autocorrelation, residual_input_crosscorrelation

    out: dict = {}
    for rf in result.runs:
        if rf.diverged:
            continue
        per: dict = {}
        for i, name in enumerate(model.output_names):
            if name not in rf.measured:
                continue
            e = rf.y[:, i] - rf.y_sim[:, i]
            auto = residual_autocorrelation(e, max_lag, dt=float(rf.t[1] - rf.t[0]))
            cross = [residual_input_crosscorrelation(e, rf.u[:, j], max_lag) for j in range(model.nu)
                     if np.ptp(rf.u[:, j]) > 0]
            per[name] = {
                "auto_outside": auto.fraction_outside,
                "cross_outside": max((c.fraction_outside for c in cross), default=0.0),
                "white": bool(auto.white and all(c.white for c in cross)),
                "band": auto.band,
            }
        out[rf.name] = per
    return out


def _series_views(result) -> list:
    """One view per recorded run: a split run's pieces (config ``split``) joined, with NaN rows between them.

    Line plots show the gaps; the residual correlations are taken over the
    pieces joined without them (consecutive in time).
    """
    from types import SimpleNamespace

    groups: dict[str, list] = {}
    for rf in result.runs:
        groups.setdefault(rf.series or rf.name, []).append(rf)
    views = []
    for name, pieces in groups.items():
        if len(pieces) == 1:
            rf = pieces[0]
            views.append(SimpleNamespace(name=rf.name, role=rf.role, t=rf.t, y=rf.y, y_sim=rf.y_sim, u=rf.u,
                                         y_segments=rf.y_segments, diverged=rf.diverged, measured=rf.measured,
                                         pieces=1))
            continue

        def join(attr, pieces=pieces):
            parts = []
            for k, r in enumerate(pieces):
                a = getattr(r, attr)
                if k:
                    parts.append(np.full((1,) + a.shape[1:], np.nan))
                parts.append(a)
            return np.concatenate(parts)

        views.append(SimpleNamespace(
            name=name, role=pieces[0].role, t=join("t"), y=join("y"), y_sim=join("y_sim"), u=join("u"),
            y_segments=None, diverged=any(r.diverged for r in pieces), measured=pieces[0].measured,
            pieces=len(pieces),
        ))
    return views


def _figures(result, model, tmp: Path, stems: dict[str, str]) -> list[str]:
    """Figures of an identification into ``tmp``; ``stems``: each recorded run's file stem. Returns the file names."""
    from pendid import plotting
    from pendid.metrics import (
        chirp_check,
        looks_like_chirp,
        residual_autocorrelation,
        residual_input_crosscorrelation,
    )

    names = model.output_names
    units = [s.unit for s in model.outputs]
    files: list[str] = []
    for rf in _series_views(result):
        stem = stems[rf.name]
        sims = {"simulated (identified)": rf.y_sim}
        if rf.y_segments is not None:
            sims["multiple-shooting segments"] = rf.y_segments
        fig = plotting.plot_measured_vs_simulated(
            rf.t, rf.y, sims, names, units, title=f"{model.name}: {rf.name}", u=rf.u,
            input_names=model.input_names, input_units=[s.unit for s in model.inputs],
            role="training" if rf.role == "train" else "validation",
        )
        files.append(plotting.save(fig, tmp / f"fit_{stem}.png").name)
        if rf.diverged:
            continue
        measured = [i for i, n in enumerate(names) if n in rf.measured]
        resid = rf.y - rf.y_sim
        fig = plotting.plot_residuals(rf.t, resid[:, measured], [names[i] for i in measured],
                                      [units[i] for i in measured], title=f"residuals: {rf.name} ({rf.role})")
        files.append(plotting.save(fig, tmp / f"residuals_{stem}.png").name)
        auto, cross, band, lags = {}, {}, 0.0, None
        joined = np.isfinite(rf.t)  # a split run's pieces without the gap rows
        resid, u = resid[joined], rf.u[joined]
        for i in measured:
            a = residual_autocorrelation(resid[:, i])
            auto[names[i]] = a.values
            band = a.band
            for j in range(model.nu):
                if np.ptp(u[:, j]) == 0:
                    continue
                c = residual_input_crosscorrelation(resid[:, i], u[:, j])
                cross[f"{names[i]} x {model.input_names[j]}"] = c.values
                lags = c.lags
        if lags is None:
            lags = np.arange(-(len(next(iter(auto.values()))) - 1), len(next(iter(auto.values()))))
        fig = plotting.plot_correlations(lags, auto, cross, band, title=f"residual tests: {rf.name} ({rf.role})")
        files.append(plotting.save(fig, tmp / f"correlation_{stem}.png").name)
        dt = float(rf.t[1] - rf.t[0])
        if rf.pieces == 1 and model.nu == 1 and looks_like_chirp(rf.u[:, 0], dt):
            check = chirp_check(rf.u[:, 0], rf.y[:, measured], rf.y_sim[:, measured], dt)
            band_f = check.band
            fig = plotting.plot_frequency_response(
                check.frequency[band_f],
                {names[i]: check.measured[band_f, k] for k, i in enumerate(measured)},
                {names[i]: check.simulated[band_f, k] for k, i in enumerate(measured)},
                title=f"frequency check (chirp): {rf.name}",
            )
            files.append(plotting.save(fig, tmp / f"frequency_{stem}.png").name)
    if result.free_names:
        fig = plotting.plot_correlation_matrix(np.atleast_2d(result.correlation), result.entry_names)
        files.append(plotting.save(fig, tmp / "parameter_correlation.png").name)
    return files


def _chirp_summary(result, model) -> dict:
    from pendid.metrics import chirp_check, looks_like_chirp

    out = {}
    for rf in result.runs:
        dt = float(rf.t[1] - rf.t[0])
        if rf.diverged or model.nu != 1 or not looks_like_chirp(rf.u[:, 0], dt):
            continue
        measured = [i for i, n in enumerate(model.output_names) if n in rf.measured]
        check = chirp_check(rf.u[:, 0], rf.y[:, measured], rf.y_sim[:, measured], dt)
        out[rf.name] = {model.output_names[i]: float(check.mismatch_db[k]) for k, i in enumerate(measured)}
    return out


def _per_run_files(data: dict, runs) -> None:
    """Name the data file (path and SHA-256) of every series a per-run value belongs to, in ``data`` (result.json).

    A later command given this result (``--params``) uses a run's own value
    when its data file has the same SHA-256 (:func:`pendid.parameters.run_result_values`).
    """
    files = {}
    for run in runs:
        files.setdefault(run.series or run.name, {"file": str(run.file), "sha256": run.sha256})
    for entry in data.get("parameters", {}).values():
        for series, per in entry.get("per_run", {}).items():
            per.update(files.get(series, {}))


def write_identification(tmp: Path, cfg, model, runs, result, *, figures: bool = True) -> dict:
    """Write result.json, figures and reports of an identification into ``tmp``.

    ``figures`` False (``--no-figures``): none drawn; result.json says ``figures_skipped`` and so does the report.

    ``cfg`` may be None (an identification made in Python, :func:`pendid.api.write_report`):
    no config name or hash then, and figure names from the run names.
    """
    from pendid.io import file_stems

    data = result.to_dict()
    _per_run_files(data, runs)
    data.update({
        "name": cfg.name if cfg is not None else None,
        "preset": (cfg.preset if cfg is not None else None) or model.default_preset,
        "effects": list(model.effects),
        "runs": {r.name: {"role": r.role, "file": str(r.file), "samples": int(r.n_samples), "dt": r.dt,
                          "notes": list(r.notes)} for r in runs},
        "residual_tests": residual_tests(result, model),
        "frequency_mismatch_db": _chirp_summary(result, model),
        **provenance(cfg, runs),
    })
    stems = (run_file_stems(cfg, runs, series=True) if cfg is not None else
             file_stems([(r.series or r.name, f"run {r.name!r}") for r in runs]))
    if figures:
        with progress.phase("figures", unit="figures"):
            data["figures"] = _figures(result, model, tmp, stems)
    else:
        data.update(figures=[], figures_skipped=True)
    write_json(tmp / "result.json", data)
    write_reports(tmp, to_jsonable(data))
    return data
