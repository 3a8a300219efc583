"""A swing-up config's controllers run on its true plant, and their results written to a directory.

:func:`run_swingup_experiment` runs every controller the config's ``runs:``
name (the NMPC, seed 002's energy baseline) on the same true plant from the
same initial state (:func:`pendid.nmpc.experiment.run_controller`) and
gathers ``swingup.json``'s content; :func:`write_swingup` writes

* one CSV per controller, named by its run in ``runs:``: time, true states,
  measured outputs (``<output>_measured``), the state the controller saw
  (``<state>_estimate``), inputs and the mode (1 while the LQR catch holds);
* ``<run>_solves.csv`` for the NMPC: time, solve time, iterations, success;
* ``swingup.json``: the metrics of each controller (:func:`pendid.nmpc.swingup_metrics`),
  the plant and controller model, seed 002's published numbers next to
  ours when ``reference: seed002``, provenance;
* ``states.png``, ``input.png``, ``solve_time.png`` and ``<run>.gif``
  (an animation of the rig).

``pendid swingup`` (:mod:`pendid.commands.swingup`) calls both inside its
atomic result directory.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pendid import progress
from pendid.io import provenance, write_json, write_text
from pendid.models.base import PlantModel
from pendid.nmpc.experiment import SEED002_SWINGUP, SwingupSetup, run_controller, seed002_row
from pendid.nmpc.harness import ClosedLoopResult
from pendid.lab.writer import format_csv

__all__ = ["SWINGUP_FILES", "SwingupOutcome", "run_swingup_experiment", "write_swingup", "trajectory_table",
           "solves_table"]

#: files every swing-up result holds beside the runs' CSVs
SWINGUP_FILES = ("swingup.json", "states.png", "input.png", "solve_time.png")


@dataclass(frozen=True)
class SwingupOutcome:
    """The runs of a swing-up config.

    Attributes
    ----------
    summary : dict
        ``swingup.json``'s content.
    results : dict
        Controller name -> ``(run config, ClosedLoopResult)``, in the order of ``runs:``.
    """

    summary: dict
    results: dict


def run_swingup_experiment(setup: SwingupSetup) -> SwingupOutcome:
    """Run every controller of the setup's config; ``swingup.json``'s content and the trajectories."""
    summary = _summary(setup)
    results = _run_controllers(setup, summary)
    summary.update(provenance(setup.cfg))
    return SwingupOutcome(summary=summary, results=results)


def write_swingup(directory: str | Path, setup: SwingupSetup, outcome: SwingupOutcome, *, figures: bool = True) -> None:
    """Write the trajectories, solve logs, ``swingup.json`` and figures of ``outcome`` into ``directory``.

    ``figures`` False: no PNG and no GIF, and ``swingup.json`` says ``figures_skipped``
    (``setup.sw.animation`` False: the PNGs without the GIFs).
    """
    directory = Path(directory)
    _write_tables(directory, setup.model, outcome.results)
    if not figures:
        outcome.summary["figures_skipped"] = True
    write_json(directory / "swingup.json", outcome.summary)
    if figures:
        _write_plots(directory, setup, outcome.summary, outcome.results)


def trajectory_table(model: PlantModel, res: ClosedLoopResult) -> tuple[list[str], np.ndarray]:
    """Columns and rows of a controller's trajectory CSV (module docstring)."""
    columns = ["t", *model.state_names, *(f"{n}_measured" for n in model.output_names),
               *(f"{n}_estimate" for n in model.state_names), *model.input_names, "mode"]
    mode = (res.mode == "balance").astype(float)[:, None]
    table = np.hstack([res.t[:, None], res.x, res.y, res.x_hat, res.u, mode])
    return columns, table


def solves_table(res: ClosedLoopResult) -> tuple[list[str], np.ndarray]:
    """Columns and rows of the NMPC's solve log (one row per solve)."""
    columns = ["t", "solve_time", "iterations", "success", "fallback", "cold"]
    rows = [[s.t, s.solve_time, s.iterations, float(s.success), float(s.fallback), float(s.cold)] for s in res.solves]
    return columns, np.array(rows, dtype=float).reshape(-1, len(columns))


def _summary(setup: SwingupSetup) -> dict:
    """swingup.json's description of the plant, the controller model and the task (controllers still empty)."""
    cfg, sw, model, plant = setup.cfg, setup.sw, setup.model, setup.plant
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


def _run_controllers(setup: SwingupSetup, summary: dict) -> dict:
    """Run each controller of ``cfg.runs``; fills ``summary["controllers"]`` (and seed 002's table), returns name -> (run config, result)."""
    cfg, sw = setup.cfg, setup.sw
    results = {}
    steps = int(round(sw.duration / sw.dt)) + 1  # one controller step per sample (pendid.nmpc.harness.closed_loop)
    for run_cfg in cfg.runs:
        name = run_cfg.display_name
        with progress.phase(f"swing-up {name}", total=steps, unit="steps"):  # SwingupController.step reports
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


def _write_tables(directory: Path, model: PlantModel, results: dict) -> None:
    """One trajectory CSV per controller and, for the NMPC, its solve log."""
    for name, (run_cfg, res) in results.items():
        columns, table = trajectory_table(model, res)
        stem = Path(run_cfg.file).name
        write_text(directory / stem, format_csv(columns, table))
        if res.solves:
            columns, table = solves_table(res)
            write_text(directory / f"{Path(stem).stem}_solves.csv", format_csv(columns, table))


def _write_plots(directory: Path, setup: SwingupSetup, summary: dict, results: dict) -> None:
    """states.png, input.png, solve_time.png and the animations, drawn by :mod:`pendid.plotting`."""
    from pendid import plotting
    from pendid.nmpc.geometry import rig_drawing

    sw, model = setup.sw, setup.model
    title = f"{model.name} swing-up ({summary['plant']['preset']} plant, {sw.observer.type})"
    with progress.phase("figures", unit="figures"):
        _write_figures(directory, setup, results, title)
    if sw.animation:
        for name, (run_cfg, res) in results.items():
            ok = np.all(np.isfinite(res.x), axis=1)
            drawing = rig_drawing(model, setup.p, res.x[ok])
            with progress.phase(f"animation {name}", unit="frames"):  # pendid.plotting.animate_rig reports
                plotting.animate_rig(
                    directory / f"{Path(run_cfg.file).stem}.gif", res.t[ok], drawing.lines, drawing.fixed,
                    drawing.xlim, drawing.ylim, title=f"{model.name}: {name}", labels=drawing.labels,
                )


def _write_figures(directory: Path, setup: SwingupSetup, results: dict, title: str) -> None:
    """states.png, input.png and (NMPC) solve_time.png."""
    from pendid import plotting

    sw, model = setup.sw, setup.model
    t = next(iter(results.values()))[1].t
    units = [s.unit for s in model.states]
    fig = plotting.plot_swingup_states(
        t, {n: r.x for n, (_, r) in results.items()}, model.state_names, units, title=title,
        bounds={k: tuple(v) for k, v in sw.state_bounds.items()},
        switch_times={n: r.switch_times for n, (_, r) in results.items()},
    )
    plotting.save(fig, directory / "states.png")
    fig = plotting.plot_swingup_input(
        t, {n: r.u for n, (_, r) in results.items()}, model.input_names, [s.unit for s in model.inputs],
        setup.u_limits, title=title,
    )
    plotting.save(fig, directory / "input.png")
    solves = {n: (np.array([s.t for s in r.solves]), np.array([s.solve_time for s in r.solves]))
              for n, (_, r) in results.items() if r.solves}
    if solves:
        period = sw.controllers.nmpc.dt
        fig = plotting.plot_solve_times(solves, period, title=f"{model.name}: NMPC solve time per step")
        plotting.save(fig, directory / "solve_time.png")
