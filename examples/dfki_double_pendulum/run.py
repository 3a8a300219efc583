"""Drive pendid on the DFKI double pendulum from Python, with the rig file ``rig.py`` beside this script.

The configs in this folder say ``model: rig.py``: the intended form, which the
``pendid`` command line resolves once it accepts a path to a rig file.  Until
then (and for a notebook) this script does what ``pendid identify`` and
``pendid diagnose`` do, with the model built by ``rig.build()`` instead of
looked up by name; nothing in pendid is patched::

    python examples/dfki_double_pendulum/run.py simulate examples/dfki_double_pendulum/simulate_lab.yaml --out results/dfki_dp_lab
    python examples/dfki_double_pendulum/run.py identify examples/dfki_double_pendulum/identify.yaml --out results/dfki_dp_identify
    python examples/dfki_double_pendulum/run.py diagnose examples/dfki_double_pendulum/diagnose.yaml --out results/dfki_dp_diagnose
    python examples/dfki_double_pendulum/run.py compare results/dfki_dp_identify/result.json \
        --lab results/dfki_dp_lab_model_1 results/dfki_dp_lab_model_2

Every command writes into a new ``--out`` directory (``--overwrite`` to
replace one), as the ``pendid`` commands do.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np

from pendid.commands.diagnose import write_diagnosis
from pendid.identify.writer import write_identification
from pendid.commands.simulate import config_parameters, fit_percent, simulate_run
from pendid.config import ExperimentConfig, file_sha256, format_validation_error, read_yaml
from pendid.data import load_runs
from pendid.effects import apply_effects
from pendid.errors import ConfigError, PendidError
from pendid.io import output_dir, provenance, write_json
from pendid.models import PlantModel

HERE = Path(__file__).resolve().parent

__all__ = ["load_rig", "load", "simulate_fits", "main"]


def load_rig(path: str | Path):
    """Import a rig file and return its module (``build()`` returns the PlantModel)."""
    path = Path(path).resolve()
    if not path.is_file():
        raise ConfigError(f"{path}: rig file not found")
    spec = importlib.util.spec_from_file_location(f"_rig_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception as exc:  # a user's file: any error becomes one line naming it
        raise ConfigError(f"{path}: rig file does not import: {type(exc).__name__}: {exc}") from None
    if not callable(getattr(module, "build", None)):
        raise ConfigError(f"{path}: rig file has no build() function")
    return module


def load(config: str | Path):
    """Read a config whose ``model:`` is a rig file; returns ``(cfg, model, runs)``.

    The config is validated by pendid's own schema; the model is the rig's
    ``build()`` with the config's ``extensions`` applied, as
    :func:`pendid.config.config_model` does for a built-in rig.
    """
    path = Path(config)
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found")
    raw = read_yaml(path)
    try:
        cfg = ExperimentConfig.model_validate(raw)
    except Exception as err:  # pydantic's ValidationError
        raise ConfigError(format_validation_error(path, err)) from None
    cfg = cfg.model_copy(update={"path": path.resolve(), "sha256": file_sha256(path)})
    if not cfg.model.endswith(".py"):
        raise ConfigError(f"{path}: model: expected a rig file (rig.py), found {cfg.model!r}")
    rig = cfg.resolve(cfg.model)
    try:
        base = load_rig(rig).build()
    except PendidError:
        raise
    except Exception as exc:
        raise ConfigError(f"{rig}: build() raised {type(exc).__name__}: {exc}") from None
    if not isinstance(base, PlantModel):
        raise ConfigError(f"{rig}: build() returned {type(base).__name__}, expected a PlantModel")
    model = apply_effects(base, cfg.extensions)
    return cfg, model, load_runs(cfg, model)


def simulate_fits(cfg, model, runs, p=None) -> dict:
    """Fit % per run (split runs joined) and output of the config's parameters, simulated from each piece's start."""
    p = config_parameters(cfg, model) if p is None else p
    joined: dict[str, dict[str, list]] = {}
    for run_ in runs:
        res = simulate_run(cfg, model, p, run_)
        per = joined.setdefault(run_.series or run_.name, {})
        for i, name in enumerate(model.output_names):
            if name in run_.measured:
                per.setdefault(name, ([], []))
                per[name][0].append(run_.y[:, i])
                per[name][1].append(res.y[:, i])
    return {run_name: {k: fit_percent(np.concatenate(a), np.concatenate(b)) for k, (a, b) in per.items()}
            for run_name, per in joined.items()}


def _simulate(args) -> int:
    cfg, model, runs = load(args.config)
    fits = simulate_fits(cfg, model, runs)
    roles = {r.series or r.name: r.role for r in runs}
    with output_dir(args.out, overwrite=args.overwrite) as tmp:
        write_json(tmp / "simulate.json", {"model": model.name, "preset": cfg.preset, "fit": fits,
                                          "roles": roles, **provenance(cfg, runs)})
    for name, per in fits.items():
        print(f"{name} ({roles[name]}): " + ", ".join(f"{k} {v:.1f} %" for k, v in per.items()))
    print(f"wrote {args.out}")
    return 0


def _identify(args) -> int:
    from pendid.identify import identify

    cfg, model, runs = load(args.config)
    with output_dir(args.out, overwrite=args.overwrite) as tmp:
        result = identify(cfg, model, runs, log=lambda m: print(m, file=sys.stderr, flush=True))
        data = write_identification(tmp, cfg, model, runs, result)
    print(f"{data['model']}: {data['solver']}, {data['status']} after {data['iterations']} iterations, "
          f"cost {data['cost']:.6g}")
    for name, par in data["parameters"].items():
        if par["free"]:
            ci = par["ci95"] or [float("nan")] * 2
            flag = "  AT BOUND" if par["at_bound"] else ""
            print(f"  {name:<6} {par['value']:<12.6g} 95 % [{ci[0]:.4g}, {ci[1]:.4g}] {par.get('unit', '')}{flag}")
    for role in ("train", "validation"):
        for run_name, fits in data["fit"].get(role, {}).items():
            print(f"  fit {role:<10} {run_name}: " + ", ".join(
                f"{k} {v:.1f} %" if v is not None else f"{k} -" for k, v in fits.items()))
    for warning in data.get("warnings", []):
        print(f"  warning: {warning}")
    print(f"wrote {args.out}")
    return 0


def _diagnose(args) -> int:
    from pendid.diagnose import diagnose
    from pendid.diagnose.config import DiagnoseConfig

    cfg, model, runs = load(args.config)
    try:
        options = DiagnoseConfig.model_validate(cfg.diagnose or {})
    except Exception as err:
        raise ConfigError(format_validation_error(cfg.path, err, section="diagnose")) from None
    with output_dir(args.out, overwrite=args.overwrite) as tmp:
        diagnosis = diagnose(cfg, model, runs, options, log=lambda m: print(m, file=sys.stderr, flush=True))
        data = write_diagnosis(tmp, cfg, runs, diagnosis)
    print(data["verdict"])
    for rung in data["ladder"]:
        fits = ", ".join(f"{k} {v:.1f} %" for k, v in rung["mean_validation_fit"].items() if v is not None)
        print(f"  {rung['label']}: validation {fits}; BIC {rung['bic']:.6g}" if rung["bic"] is not None
              else f"  {rung['label']}: validation {fits}")
    print(f"wrote {args.out}")
    return 0


def _fit_rows(results: list[dict]) -> list[str]:
    """Markdown rows: run, role, then q1 / q2 / q1_dot / q2_dot fit % of each result."""
    rows = []
    first = results[0]["fit"]
    for role in ("train", "validation"):
        for run_name in first.get(role, {}):
            cells = []
            for data in results:
                fits = data["fit"].get(role, {}).get(run_name, {})
                cells.append(" / ".join(f"{fits[k]:.1f}" if fits.get(k) is not None else "–" for k in fits))
            rows.append(f"| {run_name} | {role} | " + " | ".join(cells) + " |")
    return rows


def _compare(args) -> int:
    """Print the parameter table, the five combinations and (given the lab results) the fit table."""
    rig = load_rig(HERE / "rig.py")
    data = json.loads(Path(args.result).read_text())
    pars = data["parameters"]
    ours = {k: v["value"] for k, v in pars.items()}
    print("| parameter | unit | lab model_1.0 | lab model_2.0 | pendid | pendid 95 % interval |")
    print("|---|---|---:|---:|---:|---|")
    for n in rig.LAB_MODEL_2:
        ci = pars[n].get("ci95") if pars[n]["free"] else None
        ci_text = f"[{ci[0]:.4g}, {ci[1]:.4g}]" if ci else "fixed"
        print(f"| {n} | {pars[n].get('unit', '')} | {rig.LAB_MODEL_1[n]:.4g} | {rig.LAB_MODEL_2[n]:.4g} | "
              f"{ours[n]:.4g} | {ci_text} |")
    combos = [rig.base_parameters(v) for v in (rig.LAB_MODEL_1, rig.LAB_MODEL_2, ours)]
    print()
    print("| combination | lab model_1.0 | lab model_2.0 | pendid | pendid / model_2.0 |")
    print("|---|---:|---:|---:|---:|")
    for k in combos[0]:
        print(f"| {k} | {combos[0][k]:.5g} | {combos[1][k]:.5g} | {combos[2][k]:.5g} | "
              f"{combos[2][k] / combos[1][k]:.3f} |")
    if args.lab:
        labs = [json.loads((Path(d) / "result.json").read_text()) for d in args.lab]
        print()
        print("| run | role | " + " | ".join(lab.get("name", "") for lab in labs) + " | pendid |")
        print("|---|---|" + "---|" * (len(labs) + 1))
        for row in _fit_rows(labs + [data]):
            print(row)
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in ("simulate", "identify", "diagnose"):
        s = sub.add_parser(name)
        s.add_argument("config")
        s.add_argument("--out", required=True)
        s.add_argument("--overwrite", action="store_true")
    c = sub.add_parser("compare")
    c.add_argument("result", help="result.json of identify.yaml")
    c.add_argument("--lab", nargs="*", default=[], help="result directories of lab_model_1.yaml, lab_model_2.yaml")
    args = parser.parse_args(argv)
    try:
        return {"simulate": _simulate, "identify": _identify, "diagnose": _diagnose, "compare": _compare}[
            args.command](args)
    except PendidError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
