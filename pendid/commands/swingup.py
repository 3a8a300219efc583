"""``pendid swingup CONFIG --out DIR``: swing-up in closed loop on the virtual lab's true plant.

Reads an experiment config with a ``swingup:`` section (:mod:`pendid.nmpc.config`),
runs every controller it names (the NMPC, seed 002's energy baseline) on the
same true plant from the same initial state, and writes into ``DIR``
(atomically: all or nothing):

* one CSV per controller, named by its run in ``runs:``: time, true states,
  measured outputs (``<output>_measured``), the state the controller saw
  (``<state>_estimate``), inputs and the mode (1 while the LQR catch holds);
* ``<run>_solves.csv`` for the NMPC: time, solve time, iterations, success;
* ``swingup.json``: the metrics of each controller (:func:`pendid.nmpc.swingup_metrics`),
  the plant and controller model, seed 002's published numbers next to
  ours when ``reference: seed002``, provenance;
* ``states.png``, ``input.png``, ``solve_time.png`` and ``<run>.gif``
  (an animation of the rig).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pendid.config import load_config
from pendid.io import config_inputs, file_stems, output_dir, provenance, write_json, write_text
from pendid.nmpc.config import parse_swingup_config
from pendid.nmpc.experiment import SEED002_SWINGUP, run_controller, seed002_row, setup_swingup
from pendid.record import format_csv

__all__ = ["run", "run_swingup"]


def _trajectory_table(model, res) -> tuple[list[str], np.ndarray]:
    columns = ["t", *model.state_names, *(f"{n}_measured" for n in model.output_names),
               *(f"{n}_estimate" for n in model.state_names), *model.input_names, "mode"]
    mode = (res.mode == "balance").astype(float)[:, None]
    table = np.hstack([res.t[:, None], res.x, res.y, res.x_hat, res.u, mode])
    return columns, table


def _solves_table(res) -> tuple[list[str], np.ndarray]:
    columns = ["t", "solve_time", "iterations", "success", "fallback", "cold"]
    rows = [[s.t, s.solve_time, s.iterations, float(s.success), float(s.fallback), float(s.cold)] for s in res.solves]
    return columns, np.array(rows, dtype=float).reshape(-1, len(columns))


def run_swingup(config: str | Path, out: str | Path, *, overwrite: bool = False, params=None) -> dict:
    """Run every controller of ``config`` and write the results into ``out``; returns swingup.json's content."""
    cfg = load_config(config, params=params)  # params: --params result.json
    sw = parse_swingup_config(cfg)
    written = ("swingup.json", "states.png", "input.png", "solve_time.png")
    file_stems([(Path(rc.file).name, f"{cfg.path}: runs[{i}].file") for i, rc in enumerate(cfg.runs)],
               clean=False, reserved=written)
    setup = setup_swingup(cfg, sw)
    model = setup.model
    # the runs' files are what this command writes, not inputs that --overwrite must keep
    with output_dir(out, overwrite=overwrite, inputs=config_inputs(cfg, run_files=False)) as tmp:
        summary = _summary(cfg, sw, setup)
        results = _run_controllers(cfg, sw, setup, summary)
        summary.update(provenance(cfg))

        _write_tables(tmp, model, results)
        write_json(tmp / "swingup.json", summary)
        _write_plots(tmp, sw, setup, summary, results)
    return summary


def _summary(cfg, sw, setup) -> dict:
    """swingup.json's description of the plant, the controller model and the task (controllers still empty)."""
    model, plant = setup.model, setup.plant
    summary: dict = {
        "model": model.name,
        "controller_model": {
            "preset": cfg.preset or model.default_preset,
            "effects": list(model.effects),
            "result": sw.controller_model.result,
            "scale": dict(sw.controller_model.scale),
            "fast_states": list(sw.controller_model.fast_states),
            "parameters": dict(zip(model.parameter_names, setup.p.tolist())),
        },
        "plant": {
            "preset": sw.plant.preset or cfg.preset or model.default_preset,
            "effects": list(plant.model.effects),
            "parameters": dict(zip(plant.model.parameter_names, plant.p.tolist())),
            "dt": sw.dt,
            "integration": sw.plant.integration.model_dump(),
            "sensors": {k: v.model_dump() for k, v in sw.plant.sensors.items()},
            "input_delay_samples": plant.delay_samples,
        },
        "observer": sw.observer.model_dump(),
        "initial_state": dict(zip(model.state_names, setup.x0.tolist())),
        "target": sw.target,
        "angles": list(sw.angles),
        "input_limit": dict(zip(model.input_names, setup.u_limits)),
        "state_bounds": {k: list(v) for k, v in sw.state_bounds.items()},
        "duration": sw.duration,
        "controllers": {},
    }
    return summary


def _run_controllers(cfg, sw, setup, summary: dict) -> dict:
    """Run each controller of ``cfg.runs``; fills ``summary["controllers"]`` (and seed 002's table), returns name -> (run config, result)."""
    results = {}
    for run_cfg in cfg.runs:
        name = run_cfg.display_name
        res, metrics = run_controller(setup, name)
        results[name] = (run_cfg, res)
        section = getattr(sw.controllers, name)
        summary["controllers"][name] = {"settings": section.model_dump(), "metrics": metrics}
    if sw.reference == "seed002":
        summary["seed002"] = {
            **SEED002_SWINGUP,
            "pendid": {name: seed002_row(entry["metrics"]) for name, entry in summary["controllers"].items()},
        }
    return results


def _write_tables(tmp: Path, model, results: dict) -> None:
    """One trajectory CSV per controller and, for the NMPC, its solve log."""
    for name, (run_cfg, res) in results.items():
        columns, table = _trajectory_table(model, res)
        stem = Path(run_cfg.file).name
        write_text(tmp / stem, format_csv(columns, table))
        if res.solves:
            columns, table = _solves_table(res)
            write_text(tmp / f"{Path(stem).stem}_solves.csv", format_csv(columns, table))


def _write_plots(tmp: Path, sw, setup, summary: dict, results: dict) -> None:
    """states.png, input.png, solve_time.png and the animations, drawn by :mod:`pendid.plotting`."""
    from pendid import plotting
    from pendid.nmpc.geometry import rig_drawing

    model = setup.model
    t = next(iter(results.values()))[1].t
    title = f"{model.name} swing-up ({summary['plant']['preset']} plant, {sw.observer.type})"
    units = [s.unit for s in model.states]
    fig = plotting.plot_swingup_states(
        t, {n: r.x for n, (_, r) in results.items()}, model.state_names, units, title=title,
        bounds={k: tuple(v) for k, v in sw.state_bounds.items()},
        switch_times={n: r.switch_times for n, (_, r) in results.items()},
    )
    plotting.save(fig, tmp / "states.png")
    fig = plotting.plot_swingup_input(
        t, {n: r.u for n, (_, r) in results.items()}, model.input_names, [s.unit for s in model.inputs],
        setup.u_limits, title=title,
    )
    plotting.save(fig, tmp / "input.png")
    solves = {n: (np.array([s.t for s in r.solves]), np.array([s.solve_time for s in r.solves]))
              for n, (_, r) in results.items() if r.solves}
    if solves:
        period = sw.controllers.nmpc.dt
        fig = plotting.plot_solve_times(solves, period, title=f"{model.name}: NMPC solve time per step")
        plotting.save(fig, tmp / "solve_time.png")
    if sw.animation:
        for name, (run_cfg, res) in results.items():
            ok = np.all(np.isfinite(res.x), axis=1)
            drawing = rig_drawing(model, setup.p, res.x[ok])
            plotting.animate_rig(
                tmp / f"{Path(run_cfg.file).stem}.gif", res.t[ok], drawing.lines, drawing.fixed,
                drawing.xlim, drawing.ylim, title=f"{model.name}: {name}", labels=drawing.labels,
            )


def _fmt(value, unit: str = "", digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}g}{unit}"


def run(args: argparse.Namespace) -> int:
    summary = run_swingup(args.config, args.out, overwrite=args.overwrite, params=args.params)
    print(f"{summary['model']} swing-up on the {summary['plant']['preset']} plant "
          f"({', '.join(summary['plant']['effects']) or 'no effects'}), observer {summary['observer']['type']}")
    for name, entry in summary["controllers"].items():
        m = entry["metrics"]
        line = (f"  {name}: {'success' if m['success'] else 'FAILED'}, swing-up time {_fmt(m['swingup_time'], ' s')}, "
                f"peak input {', '.join(f'{k} {v:.3g}' for k, v in m['peak_input'].items())}, "
                f"at limit {', '.join(f'{v:.3g} s' for v in m['time_at_input_limit'].values())}")
        if m["peak_positions"]:
            line += f", peak {', '.join(f'|{k}| {v:.3g}' for k, v in m['peak_positions'].items())}"
        sv = m.get("solver")
        if sv:
            line += (f"; solve median {1e3 * sv['median']:.3g} ms, p95 {1e3 * sv['p95']:.3g} ms, "
                     f"max {1e3 * sv['max']:.3g} ms (period {1e3 * sv['period']:.3g} ms)")
        print(line)
    print(f"wrote swingup.json, trajectories, figures to {args.out}")
    return 0
