"""``pendid identify CONFIG --out DIR`` and ``pendid report DIR``.

Fits the config's free parameters by the simulation error method
(:func:`pendid.identify.identify`), then writes into ``DIR`` (atomically;
an existing ``DIR`` only with ``--overwrite``):

- ``result.json``: parameters (value, std, ci95, bounds, nominal, free,
  at_bound), fit per run and output on training and validation runs, NRMSE,
  cost, iterations, status, solver, residual tests, provenance (pendid
  version, config and data hashes);
- ``report.md`` and ``report.html`` (figures embedded);
- figures: measured against simulated per run, residuals, residual auto- and
  cross-correlation with their 99 % bands, parameter correlation matrix, and
  the frequency-domain check for chirp runs.

``pendid report DIR`` re-renders the reports from ``result.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from pendid.config import config_model, load_config
from pendid.data import load_runs
from pendid.errors import ConfigError, IdentificationError
from pendid.io import config_inputs, output_dir, provenance, run_file_stems, to_jsonable, write_json
from pendid.report import write_reports

__all__ = ["run", "rerender", "run_identify", "residual_tests", "write_identification"]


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
        fig = plotting.plot_correlation_matrix(np.atleast_2d(result.correlation), result.free_names)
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


def write_identification(tmp: Path, cfg, model, runs, result) -> dict:
    """Write result.json, figures and reports of an identification into ``tmp``.

    ``cfg`` may be None (an identification made in Python, :func:`pendid.api.write_report`):
    no config name or hash then, and figure names from the run names.
    """
    from pendid.io import file_stems

    data = result.to_dict()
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
    data["figures"] = _figures(result, model, tmp, stems)
    write_json(tmp / "result.json", data)
    write_reports(tmp, to_jsonable(data))
    return data


def run_identify(config: str | Path, out: str | Path, *, overwrite: bool = False, log=None) -> dict:
    from pendid.identify import identify

    cfg = load_config(config)
    model = config_model(cfg)
    runs = load_runs(cfg, model)
    model = config_model(cfg, runs)  # effect bounds from the data's scale
    if not any(r.role == "train" for r in runs):
        raise ConfigError(f"{cfg.path}: runs: expected at least one run with role: train")
    if not any(pc.free for pc in cfg.parameters.values()):
        raise ConfigError(f"{cfg.path}: parameters: no parameter is free; mark at least one with free: true")
    run_file_stems(cfg, runs, series=True)  # a name that cannot be a file name is refused before the fit
    with output_dir(out, overwrite=overwrite, inputs=config_inputs(cfg, runs)) as tmp:
        result = identify(cfg, model, runs, log=log)
        if not np.isfinite(result.cost):  # nothing was fitted: refuse rather than write a result of None
            raise IdentificationError(
                f"{cfg.path}: {result.status}: {result.message}; nothing was fitted (check the initial values, "
                "the input scale and the integrator, or try identify.shooting: multiple)"
            )
        data = write_identification(tmp, cfg, model, runs, result)
    return data


def _num(value, spec: str) -> str:
    """``value`` formatted with ``spec``, or ``–`` for a missing (None) or non-finite one."""
    if isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value):
        return format(value, spec)
    return "–"


def _print_summary(data: dict, out: str) -> None:
    """The result in a few lines on stdout: status, free parameters with 95 % intervals, fits, warnings."""
    print(f"{data['model']}: {data['solver']} — {data['status']} after {data['iterations']} iterations, "
          f"cost {_num(data['cost'], '.6g')}")
    for name, p in data["parameters"].items():
        if p["free"]:
            ci = p["ci95"] or [None, None]
            flag = "  AT BOUND" if p["at_bound"] else ""
            interval = (f" 95 % [{_num(ci[0], '.4g')}, {_num(ci[1], '.4g')}] {p.get('unit', '')}"
                        if ci[0] is not None and ci[1] is not None else "")
            print(f"  {name:<12} {_num(p['value'], '<12.6g')}{interval}{flag}")
    for role in ("train", "validation"):
        for run_name, fits in data["fit"].get(role, {}).items():
            text = ", ".join(f"{k} {_num(v, '.1f')} %" for k, v in fits.items())
            print(f"  fit {role:<10} {run_name}: {text}")
    for w in data.get("warnings", []):
        print(f"  warning: {w}")
    print(f"wrote {out}")


def run(args: argparse.Namespace) -> int:
    def log(msg: str) -> None:
        # progress on stdout: a failing run ends with its one error line alone on stderr
        print(msg, flush=True)

    data = run_identify(args.config, args.out, overwrite=args.overwrite, log=log)
    _print_summary(data, args.out)
    return 0


def rerender(args: argparse.Namespace) -> int:
    """``pendid report DIR``: re-render report.md and report.html from DIR/result.json.

    A result.json that is not UTF-8, not JSON, or not shaped like the one
    ``pendid identify`` writes is refused with one line naming the key.
    """
    from pendid.identify.result_file import read_result

    directory = Path(args.dir)
    path = directory / "result.json"
    if not path.is_file():
        raise ConfigError(f"{directory}: no result.json (is this a `pendid identify` output directory?)")
    data = read_result(path)
    write_reports(directory, data)
    print(f"re-rendered {directory / 'report.md'} and {directory / 'report.html'}")
    return 0
