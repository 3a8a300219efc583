"""``pendid diagnose CONFIG --out DIR``: name what the model gets wrong, extend it, measure the gain.

Identifies the base model of the config (or reads ``diagnose.base_result``),
then runs :func:`pendid.diagnose.diagnose` and writes into ``DIR``
(atomically; an existing ``DIR`` only with ``--overwrite``):

- ``diagnosis.json``: ``cause`` (the kept effects in order, or ``[]``),
  ``verdict`` (the sentence), ``candidates`` (every candidate of every step:
  name, statistic, p-value, and when refitted its parameters with intervals,
  training and validation fit, AIC, BIC and the decision), ``ladder`` (base,
  base + first effect, ... with fits per output on training and validation
  runs), ``steps`` (residual tests of each rung), options, timing and
  provenance (pendid version, config and data hashes);
- ``diagnosis.md`` and ``diagnosis.html`` (sentence first, ladder table,
  candidate tables, residual tests, figures embedded);
- figures: the evidence for each candidate, the residual against the
  signature of each effect found (before and after), the validation runs
  simulated by the base and the extended model, residual spectra and
  autocorrelations.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pendid.config import config_model, load_config
from pendid.data import load_runs
from pendid.io import config_inputs, output_dir, provenance, run_file_stems, to_jsonable, write_json

__all__ = ["run", "run_diagnose", "write_diagnosis"]


def write_diagnosis(directory: Path, cfg, runs, diagnosis, *, figures: bool = True) -> dict:
    """Write diagnosis.json, the figures (unless not ``figures``) and the reports of ``diagnosis`` into ``directory``."""
    from pendid import progress
    from pendid.diagnose.report import write_figures, write_reports

    data = diagnosis.to_dict()
    data.update({
        "name": cfg.name,
        "preset": cfg.preset or diagnosis.model.default_preset,
        "effects": list(diagnosis.model.effects),
        "runs": {r.name: {"role": r.role, "file": str(r.file), "samples": int(r.n_samples), "dt": r.dt,
                          "notes": list(r.notes)} for r in runs},
        **provenance(cfg, runs),
    })
    if figures:
        with progress.phase("figures", unit="figures"):
            data["figures"] = write_figures(diagnosis, directory)
    else:
        data.update(figures=[], figures_skipped=True)
    if diagnosis.discovery is not None:  # the smoothed force per run and joint, with its std
        data["discovery"]["force_files"] = [f.name for f in diagnosis.discovery.write_forces(directory)]
    data = to_jsonable(data)
    write_json(directory / "diagnosis.json", data)
    write_reports(directory, data)
    return data


def run_diagnose(config: str | Path, out: str | Path, *, overwrite: bool = False, log=None, params=None,
                 figures: bool = True, workers: int | None = None, scheduler: str | None = None) -> dict:
    """Load the config and its runs, diagnose, write ``out``; returns the diagnosis.json dict.

    ``workers`` / ``scheduler`` (over the config's ``identify.executor``): where
    the candidate refits run (:mod:`pendid.diagnose.jobs`).
    """
    from pendid.diagnose import diagnose, parse_diagnose_config
    from pendid.executor import Executor

    cfg = load_config(config, params=params)  # params: --params result.json
    options = parse_diagnose_config(cfg)
    executor = Executor.from_options(cfg.identify.executor, workers=workers, scheduler=scheduler)
    model = config_model(cfg)
    runs = load_runs(cfg, model)
    model = config_model(cfg, runs)  # effect bounds from the data's scale
    run_file_stems(cfg, runs, series=True)  # a name that cannot be a file name is refused before the search
    with output_dir(out, overwrite=overwrite, inputs=config_inputs(cfg, runs)) as tmp:
        diagnosis = diagnose(cfg, model, runs, options, log=log, executor=executor)
        data = write_diagnosis(tmp, cfg, runs, diagnosis, figures=figures)
    return data


def run(args: argparse.Namespace) -> int:
    # the search's progress (candidates k of n, refits) goes to the listener of pendid.progress, on stderr
    data = run_diagnose(args.config, args.out, overwrite=args.overwrite, params=args.params,
                        figures=not getattr(args, "no_figures", False),
                        workers=getattr(args, "workers", None), scheduler=getattr(args, "scheduler", None))
    print(data["verdict"])
    for rung in data["ladder"]:
        fits = ", ".join(f"{k} {v:.1f} %" if v is not None else f"{k} –" for k, v in rung["mean_validation_fit"].items())
        print(f"  {rung['label']}: validation {fits}; BIC {rung['bic']:.6g}" if rung["bic"] is not None
              else f"  {rung['label']}: validation {fits}")
    print(f"wrote {args.out}")
    return 0
