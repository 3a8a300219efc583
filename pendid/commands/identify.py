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
from pathlib import Path

import numpy as np

from pendid.config import config_model, load_config
from pendid.data import load_runs
from pendid.errors import ConfigError, IdentificationError
from pendid.io import config_inputs, output_dir, run_file_stems, to_jsonable
from pendid.report import write_reports

from pendid.identify.writer import residual_tests, write_identification  # noqa: F401  (re-exported)

__all__ = ["run", "rerender", "run_identify", "residual_tests", "write_identification"]


def run_identify(config: str | Path, out: str | Path, *, overwrite: bool = False, log=None,
                 workers: int | None = None, scheduler: str | None = None,
                 fail_under: float | None = None, figures: bool = True) -> dict:
    from pendid.checks import parse_checks_config, record_checks
    from pendid.executor import Executor
    from pendid.identify import identify

    cfg = load_config(config)
    executor = Executor.from_options(cfg.identify.executor, workers=workers, scheduler=scheduler)
    model = config_model(cfg)
    runs = load_runs(cfg, model)
    model = config_model(cfg, runs)  # effect bounds from the data's scale
    if not any(r.role == "train" for r in runs):
        raise ConfigError(f"{cfg.path}: runs: expected at least one run with role: train")
    if not any(pc.free for pc in cfg.parameters.values()):
        raise ConfigError(f"{cfg.path}: parameters: no parameter is free; mark at least one with free: true")
    run_file_stems(cfg, runs, series=True)  # a name that cannot be a file name is refused before the fit
    checks = parse_checks_config(cfg, model, fail_under=fail_under)  # bad checks refused before the fit
    with output_dir(out, overwrite=overwrite, inputs=config_inputs(cfg, runs)) as tmp, \
            _figure_pool(figures, workers) as pool:  # workers import matplotlib while the fit runs
        result = identify(cfg, model, runs, log=log, executor=executor)
        if not np.isfinite(result.cost):  # nothing was fitted: refuse rather than write a result of None
            raise IdentificationError(
                f"{cfg.path}: {result.status}: {result.message}; nothing was fitted (check the initial values, "
                "the input scale and the integrator, or try identify.shooting: multiple)"
            )
        data = write_identification(tmp, cfg, model, runs, result, figures=figures, pool=pool)
        record_checks(tmp, cfg, data, checks)  # result.json's "checks"
    return data


def _figure_pool(figures: bool, workers: int | None):
    """The figures' worker processes (:class:`~pendid.plotting.pool.FigurePool`): none without figures or with
    ``--workers 1``, else two when half a core is free (:data:`~pendid.plotting.pool.MIN_FREE_CORES`)."""
    if not figures or workers == 1:
        import contextlib

        return contextlib.nullcontext(None)
    from pendid.plotting.pool import FigurePool

    return FigurePool()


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
            print(f"  {name:<12} {_num(p['value'], '<12.6g')}{interval}{flag}"
                  + ("  (mean over the training runs)" if p.get("per_run") else ""))
            for run_name, e in p.get("per_run", {}).items():  # fitted per run: each run's own value
                ci = e.get("ci95") or [None, None]
                print(f"    [{run_name}] {_num(e['value'], '.6g')} 95 % [{_num(ci[0], '.4g')}, {_num(ci[1], '.4g')}]"
                      f" {p.get('unit', '')} ({e.get('role')})")
    for role in ("train", "validation"):
        for run_name, fits in data["fit"].get(role, {}).items():
            text = ", ".join(f"{k} {_num(v, '.1f')} %" for k, v in fits.items())
            print(f"  fit {role:<10} {run_name}: {text}")
    from pendid.identify.fleet import fleet_summary_lines
    from pendid.report.verdict import summary_lines

    for line in fleet_summary_lines(data):  # identify.fleet: the population in a few lines
        print(f"  {line}")
    for line in summary_lines(to_jsonable(data)):  # merged per parameter, as report.md's verdict
        print(f"  {line}")
    print(f"wrote {out}")


def run(args: argparse.Namespace) -> int:
    from pendid.checks import CheckOutputs, report_checks

    outputs = CheckOutputs.from_args(args)  # --summary / --junit refused before the fit
    # the fit's progress (iterations, cost, step) goes to the listener of pendid.progress, on stderr
    data = run_identify(args.config, args.out, overwrite=args.overwrite,
                        workers=getattr(args, "workers", None), scheduler=getattr(args, "scheduler", None),
                        fail_under=getattr(args, "fail_under", None), figures=not getattr(args, "no_figures", False))
    _print_summary(data, args.out)
    return report_checks(data, outputs, f"pendid identify {data.get('name') or data['model']}")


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
