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
    from pendid.metrics import measured_residual, residual_autocorrelation, residual_input_crosscorrelation

    out: dict = {}
    for rf in result.runs:
        if rf.diverged:
            continue
        per: dict = {}
        for i, name in enumerate(model.output_names):
            if name not in rf.measured:
                continue
            e = measured_residual(rf.y[:, i], rf.y_sim[:, i])  # 0 at a masked sample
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
    pieces joined without them (consecutive in time).  ``y_initial`` is the
    starting model's simulation (None when it was not simulated).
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
                                         y_initial=rf.y_initial, y_segments=rf.y_segments,
                                         fit_segments=rf.fit_segments, diverged=rf.diverged,
                                         measured=rf.measured, pieces=1))
            continue

        def join(attr, pieces=pieces):
            parts = []
            for k, r in enumerate(pieces):
                a = getattr(r, attr)
                if a is None:
                    return None
                if k:
                    parts.append(np.full((1,) + a.shape[1:], np.nan))
                parts.append(a)
            return np.concatenate(parts)

        views.append(SimpleNamespace(
            name=name, role=pieces[0].role, t=join("t"), y=join("y"), y_sim=join("y_sim"), u=join("u"),
            y_initial=join("y_initial"), y_segments=None, fit_segments=None,
            diverged=any(r.diverged for r in pieces), measured=pieces[0].measured, pieces=len(pieces),
        ))
    return views


def correlation_entries(result) -> tuple[list[bool], list[str]]:
    """Per row of ``result.correlation``: whether the runs leave it undetermined (no finite Gauss-Newton
    standard deviation: its correlations are not defined), and a note for its label (``at bound``)."""
    undetermined, notes = [], []
    std = result.std_gn if result.std_gn is not None else result.std
    for entry in result.entry_names:
        name, _, series = entry.partition("[")
        i = result.parameter_names.index(name) if name in result.parameter_names else None
        if series and name in result.per_run and series[:-1] in result.per_run[name]:
            e = result.per_run[name][series[:-1]]
            sd, at_bound = e.get("std_gn", e.get("std")), bool(e.get("at_bound"))
        elif i is not None:
            sd, at_bound = std[i], bool(result.at_bound[i])
        else:
            sd, at_bound = float("nan"), False
        lost = sd is None or not np.isfinite(sd)
        undetermined.append(bool(lost))
        notes.append("not identifiable" if lost else ("at bound" if at_bound else ""))
    return undetermined, notes


def _labels(model):
    """The names and units of ``model`` a figure shows, as plain picklable data (for :mod:`pendid.plotting.jobs`)."""
    from types import SimpleNamespace

    def signals(specs):
        return [SimpleNamespace(name=s.name, unit=s.unit) for s in specs]

    return SimpleNamespace(name=model.name, output_names=list(model.output_names), input_names=list(model.input_names),
                           nu=model.nu, outputs=signals(model.outputs), inputs=signals(model.inputs))


#: the order the workers take the figures in, most expensive first (so that none is left alone at the end):
#: CPU s per figure measured on the quickstart (a 10 500-sample chirp): frequency 0.55, parameter
#: correlation 0.3, residual correlations 0.23-0.26, fit 0.2-0.39, residuals 0.1
_FIGURE_ORDER = ("frequency", "matrix", "correlation", "fit", "residuals")


def _start_figures(result, model, tmp: Path, stems: dict[str, str], pool=None, checks=None, start=None):
    """Start the figures of an identification into ``tmp``; ``stems``: each recorded run's file stem.

    Each figure is a job of :mod:`pendid.plotting.jobs`, handed to ``pool``'s
    workers (a :class:`~pendid.plotting.pool.FigurePool`), or drawn here
    without one.  The figures that show the identified model only are handed
    over first; then ``start()`` (the starting model's simulation) runs here
    while they are drawn, and the measured-against-simulated figures, which
    show that simulation too, follow.  ``checks``: the chirp checks
    (:func:`_chirp_checks`), drawn as they are.  Returns a function that waits
    for them and returns the file names, in the same order either way
    (per recorded run: fit, residuals, correlation, frequency; then the
    parameter correlation; then the fleet).
    """
    from pendid.plotting import jobs as figure_jobs
    from pendid.plotting.pool import submit_jobs

    labels = _labels(model)
    checks = checks or {}
    ranked: list = []  # (kind, -samples, place, job)

    def add(kind: str, place: tuple, rf, job) -> None:
        ranked.append((_FIGURE_ORDER.index(kind), -len(rf.t) if rf is not None else 0, place, job))

    for k, rf in enumerate(_series_views(result)):
        if rf.diverged:
            continue
        stem = stems[rf.name]
        measured = [i for i, n in enumerate(labels.output_names) if n in rf.measured]
        add("residuals", (k, 1), rf, (figure_jobs.residuals_figure, (rf, labels, measured, tmp / f"residuals_{stem}.png")))
        add("correlation", (k, 2), rf,
            (figure_jobs.correlation_figure, (rf, labels, measured, tmp / f"correlation_{stem}.png")))
        if rf.pieces == 1 and rf.name in checks:
            add("frequency", (k, 3), rf, (figure_jobs.frequency_figure,
                                          (rf, labels, checks[rf.name][0], tmp / f"frequency_{stem}.png",
                                           checks[rf.name][1])))
    if result.free_names:
        undetermined, notes = correlation_entries(result)
        add("matrix", (len(result.runs) + 1, 0), None,
            (figure_jobs.correlation_matrix_figure, (np.atleast_2d(result.correlation), list(result.entry_names),
                                                     undetermined, notes, tmp / "parameter_correlation.png")))
    first = sorted(ranked, key=lambda e: e[:2])
    pending = [(first, submit_jobs([e[3] for e in first], pool))]
    if start is not None:
        start()  # the starting model, simulated while the workers draw
    fits = {series: per for role in result.fit.values() for series, per in role.items()}
    initial = result.initial_fit
    initial = {series: per for role in initial.values() for series, per in role.items()} if initial else {}
    ranked.clear()
    for k, rf in enumerate(_series_views(result)):  # views again: with the starting model's simulation now
        add("fit", (k, 0), rf, (figure_jobs.fit_figure, (rf, labels, fits.get(rf.name, {}), initial.get(rf.name),
                                                         tmp / f"fit_{stems[rf.name]}.png")))
    ranked.sort(key=lambda e: e[:2])
    pending.append((ranked, submit_jobs([e[3] for e in ranked], pool)))

    def collect() -> list[str]:
        placed = []
        for entries, wait in pending:
            placed += [(e[2], name) for e, name in zip(entries, wait())]
        files = [name for _, name in sorted(placed, key=lambda e: e[0]) if name]
        if result.fleet is not None:  # each run's own values over run order (pendid.identify.fleet)
            from pendid.identify.fleet import fleet_figure

            files.append(fleet_figure(result.fleet, tmp / "fleet.png",
                                      f"{model.name}: fleet of {len(result.fleet['members'])} runs"))
        return files

    return collect


def _chirp_checks(result, model) -> dict:
    """Each chirp run's check (measured against simulated ``Y/U``, :func:`pendid.metrics.chirp_check`), once.

    Returns run name -> (indices of its measured outputs, the check): what
    result.json's ``frequency_mismatch_db`` (:func:`_chirp_summary`) and the
    frequency figure show.  A diverged run, a model of several inputs, an
    input that is not a chirp and an output with masked samples (the spectra
    need every sample) have none.
    """
    from pendid.metrics import chirp_check, looks_like_chirp

    out = {}
    for rf in result.runs:
        dt = float(rf.t[1] - rf.t[0])
        if rf.diverged or model.nu != 1 or not looks_like_chirp(rf.u[:, 0], dt):
            continue
        measured = [i for i, n in enumerate(model.output_names) if n in rf.measured]
        if not np.all(np.isfinite(rf.y[:, measured])):
            continue
        out[rf.name] = (measured, chirp_check(rf.u[:, 0], rf.y[:, measured], rf.y_sim[:, measured], dt))
    return out


def _chirp_summary(checks: dict, model) -> dict:
    """result.json ``frequency_mismatch_db``: per chirp run and output, the RMS of the |Y/U| ratio in dB over the band."""
    return {name: {model.output_names[i]: float(check.mismatch_db[k]) for k, i in enumerate(measured)}
            for name, (measured, check) in checks.items()}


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


#: the name of the config's copy in a result directory
CONFIG_COPY = "config.yaml"


def _copy_config(tmp: Path, cfg) -> str | None:
    """Copy the config file, byte for byte, into ``tmp`` as :data:`CONFIG_COPY`; its name, or None without a file.

    The copy is the file whose SHA-256 result.json records (``config_sha256``):
    a config changed since it was read is refused rather than copied.
    """
    import hashlib

    from pendid.errors import ConfigError
    from pendid.io import write_bytes

    if cfg is None or cfg.path is None:
        return None
    try:
        raw = Path(cfg.path).read_bytes()
    except OSError as exc:
        raise ConfigError(f"{cfg.path}: cannot read the config again to copy it into the result ({exc.strerror})") from None
    digest = hashlib.sha256(raw).hexdigest()
    if cfg.sha256 is not None and digest != cfg.sha256:
        raise ConfigError(f"{cfg.path}: changed while pendid ran (sha256 {cfg.sha256[:12]}… when read, "
                          f"{digest[:12]}… now); run again on the config you mean")
    write_bytes(tmp / CONFIG_COPY, raw)
    return CONFIG_COPY


def _run_entries(runs) -> dict:
    """result.json ``runs``: each run's role, file, samples, sampling period (s), length (s), series and notes."""
    return {r.name: {"role": r.role, "file": str(r.file), "samples": int(r.n_samples), "dt": r.dt,
                     "duration_s": float(r.t[-1] - r.t[0]) if r.n_samples else 0.0, "irregular": bool(r.irregular),
                     "series": r.series or r.name, "notes": list(r.notes)} for r in runs}


def write_identification(tmp: Path, cfg, model, runs, result, *, figures: bool = True, pool=None) -> dict:
    """Write result.json, the config's copy, figures and reports of an identification into ``tmp``.

    ``figures`` False (``--no-figures``): none drawn; result.json says ``figures_skipped`` and so does the report.
    ``pool``: a :class:`~pendid.plotting.pool.FigurePool` whose workers draw the figures (None: drawn here).

    The starting model is simulated once here (:meth:`IdentificationResult.simulate_start`),
    so result.json holds its fit (``initial_fit``) beside the identified one.
    ``cfg`` may be None (an identification made in Python, :func:`pendid.api.write_report`):
    no config name, hash or copy then, and figure names from the run names.
    """
    from pendid.io import file_stems

    stems = (run_file_stems(cfg, runs, series=True) if cfg is not None else
             file_stems([(r.series or r.name, f"run {r.name!r}") for r in runs]))
    checks = _chirp_checks(result, model)  # once: result.json's mismatch and the frequency figure

    def start() -> None:
        result.simulate_start(model, runs)

    # a pool's workers draw while the starting model is simulated and the residual tests are computed here
    figures_done = _start_figures(result, model, tmp, stems, pool, checks, start) if figures else None
    if not figures:
        start()
    data = result.to_dict()
    _per_run_files(data, runs)
    data.update({
        "name": cfg.name if cfg is not None else None,
        "description": cfg.description if cfg is not None else None,
        "preset": (cfg.preset if cfg is not None else None) or model.default_preset,
        "effects": list(model.effects),
        "runs": _run_entries(runs),
        "residual_tests": residual_tests(result, model),
        "frequency_mismatch_db": _chirp_summary(checks, model),
        **provenance(cfg, runs),
    })
    copy = _copy_config(tmp, cfg)
    if copy is not None:
        data["config_copy"] = copy
    if figures_done is not None:
        with progress.phase("figures", unit="figures"):
            data["figures"] = figures_done()
    else:
        data.update(figures=[], figures_skipped=True)
    write_json(tmp / "result.json", data)
    write_reports(tmp, to_jsonable(data))
    return data
