"""Two identification results side by side: how a rig moved from one recording day to the next.

:func:`compare_results` takes two ``result.json`` documents (A, the earlier,
and B) and gives, per parameter, both values, their 95 % intervals and the
drift from A to B in units of those intervals (:func:`pendid.checks.drift`),
and per run and output both fits and the change (runs matched by name), with
the mean fit per output over each role's runs (comparable when the two days'
runs are named differently).  :func:`overlay_figures` re-simulates B's runs
with A's and with B's parameters (B's config, one rollout:
:func:`pendid.identify.estimator.simulate_runs`) and draws both over the
measurement.  ``pendid compare --fail-drift K`` turns the drifts into checks
(:func:`pendid.checks.drift_checks`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pendid.checks import drift
from pendid.errors import ConfigError

__all__ = ["compare_results", "comparison_lines", "comparison_markdown", "overlay_figures"]


def _mean(values) -> float | None:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(finite)) if finite else None


def _diff(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else b - a


def compare_results(a: dict, b: dict) -> dict:
    """Parameters (values, intervals, drift) and fits (per run, mean per role) of results A and B.

    Raises
    ------
    ConfigError
        When A and B are results of different models.

    Returns
    -------
    dict
        ``parameters``: name -> ``{unit, a, b, ci95_a, ci95_b, drift}`` for
        every parameter free in either result (``drift`` None without a finite
        interval in both); ``fit``: role -> run -> output -> ``{a, b, change}``
        in % (None where a result lacks the run); ``mean_fit``: role -> output
        -> ``{a, b, change}``, the mean over that role's runs of each result.
    """
    if a.get("model") != b.get("model"):
        raise ConfigError(f"DIR_B: model: expected the model of DIR_A ({a.get('model')}), found {b.get('model')}; "
                          "compare two results of one rig")
    pa, pb = a.get("parameters", {}), b.get("parameters", {})
    parameters = {}
    for name in list(pa) + [n for n in pb if n not in pa]:
        ea, eb = pa.get(name, {}), pb.get(name, {})
        if not (ea.get("free") or eb.get("free")):
            continue
        parameters[name] = {"unit": eb.get("unit") or ea.get("unit", ""), "a": ea.get("value"), "b": eb.get("value"),
                            "ci95_a": ea.get("ci95"), "ci95_b": eb.get("ci95"),
                            "drift": drift(ea, eb) if ea and eb else None}
    fit: dict = {}
    mean_fit: dict = {}
    for role in ("train", "validation"):
        fa, fb = a.get("fit", {}).get(role, {}), b.get("fit", {}).get(role, {})
        runs = list(fa) + [r for r in fb if r not in fa]
        if not runs:
            continue
        fit[role] = {}
        for run in runs:
            ra, rb = fa.get(run, {}), fb.get(run, {})
            fit[role][run] = {out: {"a": ra.get(out), "b": rb.get(out), "change": _diff(ra.get(out), rb.get(out))}
                              for out in list(ra) + [o for o in rb if o not in ra]}
        outputs = {o for r in list(fa.values()) + list(fb.values()) for o in r}
        mean_fit[role] = {}
        for out in sorted(outputs):
            ma, mb = _mean(r.get(out) for r in fa.values()), _mean(r.get(out) for r in fb.values())
            mean_fit[role][out] = {"a": ma, "b": mb, "change": _diff(ma, mb)}
    return {"model": [a.get("model"), b.get("model")], "parameters": parameters, "fit": fit, "mean_fit": mean_fit}


def _num(v, spec: str = ".4g") -> str:
    return "–" if v is None or not math.isfinite(v) else format(v, spec)


def _ci(ci) -> str:
    if not ci or any(v is None for v in ci):
        return ""
    return f" [{_num(ci[0])}, {_num(ci[1])}]"


def comparison_lines(cmp: dict, label_a: str = "A", label_b: str = "B") -> list[str]:
    """The comparison as text lines: parameters (A, B, drift) then fits (A, B, change)."""
    lines = [f"parameters ({label_a} -> {label_b}; drift in units of the two 95 % intervals):"]
    for name, e in cmp["parameters"].items():
        lines.append(f"  {name:<12} {_num(e['a']):>11}{_ci(e['ci95_a'])} -> {_num(e['b']):>11}{_ci(e['ci95_b'])} "
                     f"{e['unit']}  drift {_num(e['drift'], '+.2f')}")
    lines.append("fit % (A -> B, change):")
    for role, runs in cmp["fit"].items():
        for run, outs in runs.items():
            text = ", ".join(f"{o} {_num(v['a'], '.1f')} -> {_num(v['b'], '.1f')} ({_num(v['change'], '+.1f')})"
                             for o, v in outs.items())
            lines.append(f"  {role:<10} {run}: {text}")
        mean = cmp["mean_fit"].get(role, {})
        text = ", ".join(f"{o} {_num(v['a'], '.1f')} -> {_num(v['b'], '.1f')} ({_num(v['change'], '+.1f')})"
                         for o, v in mean.items())
        lines.append(f"  {role:<10} mean over runs: {text}")
    return lines


def comparison_markdown(cmp: dict) -> list[str]:
    """The comparison as Markdown tables (lines), for the summary of ``pendid compare``."""
    out = ["| parameter | A | B | drift |", "|---|---|---|---|"]
    for name, e in cmp["parameters"].items():
        out.append(f"| {name} | {_num(e['a'])}{_ci(e['ci95_a'])} | {_num(e['b'])}{_ci(e['ci95_b'])} {e['unit']} | "
                   f"{_num(e['drift'], '+.2f')} |")
    out += ["", "| role | run | output | fit A % | fit B % | change |", "|---|---|---|---|---|---|"]
    for role, runs in cmp["fit"].items():
        for run, outs in runs.items():
            for o, v in outs.items():
                out.append(f"| {role} | {run.replace('|', '/')} | {o} | {_num(v['a'], '.1f')} | "
                           f"{_num(v['b'], '.1f')} | {_num(v['change'], '+.1f')} |")
    return out


def overlay_figures(dir_a: Path, dir_b: Path, data_b: dict, out: Path) -> list[str]:
    """Figures of B's runs: measured, simulated with A's and with B's parameters; the file names written.

    ``dir_a``, ``dir_b``: the result directories (or their result.json).
    B's config (``result.json``'s ``config``) gives the runs and the model;
    A's parameters are taken as ``--params`` would (a parameter A lacks keeps
    B's config value).  Raises ConfigError when B's config is gone or A's
    parameters do not fit its model.
    """
    from pendid import plotting
    from pendid.config import config_model, load_config
    from pendid.controllers import build_controller
    from pendid.data import load_runs
    from pendid.identify.estimator import simulate_runs
    from pendid.io import run_file_stems
    from pendid.metrics import fit_percent
    from pendid.parameters import config_parameter_values, run_parameter_values

    config = data_b.get("config")
    if not config or not Path(config).is_file():
        raise ConfigError(f"{dir_b}/result.json: config: the figures re-simulate B's runs and need its config, "
                          f"found no file {config!r}")
    def result_json(path: Path) -> Path:
        return Path(path) / "result.json" if Path(path).is_dir() else Path(path)

    cfgs = {"A": load_config(config, params=result_json(dir_a)), "B": load_config(config, params=result_json(dir_b))}
    model = config_model(cfgs["B"])
    runs = load_runs(cfgs["B"], model)
    model = config_model(cfgs["B"], runs)
    stems = run_file_stems(cfgs["B"], runs)
    simulated = {}
    for label, cfg in cfgs.items():  # one rollout of every run with each result's parameters
        p = config_parameter_values(cfg, model)
        own = {run_.name: run_parameter_values(cfg, model, run_, p)[0] for run_ in runs}
        loop = build_controller(cfg.controller, model, p) if cfg.simulation.closed_loop else None
        simulated[label] = simulate_runs(model, p, runs, controller=loop, simulation=cfg.simulation,
                                         run_parameters=own)
    written = []
    for run_ in runs:
        sims, fits = {}, {}
        for label in cfgs:
            y = simulated[label][run_.name].y
            sims[label] = np.where(np.isfinite(y), y, np.nan)
            fits[label] = {n: float(fit_percent(run_.y[:, i], y[:, i])) for i, n in enumerate(model.output_names)
                           if n in run_.measured}
        fig = plotting.plot_measured_vs_simulated(
            run_.t, run_.y, sims, model.output_names, [s.unit for s in model.outputs],
            title=f"{model.name}: {run_.name}, A = {Path(dir_a).name}, B = {Path(dir_b).name}", u=run_.u,
            input_names=model.input_names, input_units=[s.unit for s in model.inputs], role=run_.role, fits=fits)
        name = f"fit_{stems[run_.name]}.png"
        plotting.save(fig, Path(out) / name)
        written.append(name)
    return written
