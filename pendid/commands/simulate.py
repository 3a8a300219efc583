"""``pendid simulate CONFIG --out DIR``: simulate every run with its measured input.

For each run: the model (preset, overrides, extensions) is simulated from the
run's initial state, open loop with the recorded input, or in closed loop
with the config's controller (``simulation.closed_loop: true``), using the
run's reference and feedforward columns.  Writes (``<run>``: the run's name
as a file name, :func:`pendid.io.safe_file_name`) ``<run>.csv`` (time,
simulated outputs, the input that drove the model), ``<run>.png``
(measured against simulated; one per recorded run, a split run's pieces
joined with a gap between them) and ``simulate.json`` (fit per output, whether
the simulation diverged, provenance).  ``diverged`` is true when the
simulation stops being finite or an output leaves the recorded range by
more than the range's width (:func:`pendid.simulate.departure`: a balanced
pendulum the model lets fall); ``departed`` says which output, when and how.  With ``--params`` a parameter the
result fitted per run takes that run's own value when the run's data file
is one the result saw, else the mean (:func:`pendid.parameters.run_parameter_values`;
``simulate.json`` says which, per run).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pendid.config import config_model, load_config
from pendid.controllers import build_controller
from pendid.data import Run, load_runs
from pendid.io import config_inputs, output_dir, provenance, run_file_stems, write_json, write_text
from pendid.models.base import PlantModel
from pendid.parameters import config_parameter_values, run_parameter_values
from pendid.simulate import SimulationResult, departure, simulate, simulate_closed_loop

__all__ = ["run", "run_simulate", "simulate_run", "config_parameters", "fit_percent"]


def fit_percent(y: np.ndarray, y_hat: np.ndarray) -> float:
    """``100 (1 - ||y - y_hat|| / ||y - mean(y)||)`` (seed 002 eq. A2, :func:`pendid.metrics.fit_percent`:
    samples where ``y`` is NaN, not measured, are left out); ``-inf`` for a diverged simulation."""
    from pendid import metrics

    if not np.all(np.isfinite(y_hat)):
        return float("-inf")
    return float(metrics.fit_percent(y, y_hat))


def config_parameters(cfg, model: PlantModel) -> np.ndarray:
    """Parameter vector of a config (:func:`pendid.parameters.config_parameter_values`)."""
    return config_parameter_values(cfg, model)


def simulate_run(cfg, model: PlantModel, p: np.ndarray, run_: Run) -> SimulationResult:
    """Simulate one run open loop, or closed loop when the config asks for it."""
    sim = cfg.simulation
    h = run_.intervals if run_.irregular else None  # recorded intervals of a jittered run
    if sim.closed_loop:
        controller = build_controller(cfg.controller, model, p)
        return simulate_closed_loop(
            model, controller, p, run_.x0, run_.dt, run_.n_samples,
            reference=run_.reference_for(controller.reference_names(model)), feedforward=run_.feedforward,
            method=sim.integrator, substeps=sim.substeps, intervals=h,
        )
    return simulate(model, p, run_.x0, run_.u, run_.dt, method=sim.integrator, substeps=sim.substeps, intervals=h)


def _joined(pieces: list[tuple[np.ndarray, ...]]) -> tuple[np.ndarray, ...]:
    """A split run's pieces ``(t, y, y_sim, u)`` end to end, a NaN row between two pieces (a gap in the plot)."""
    if len(pieces) == 1:
        return pieces[0]
    joined = []
    for arrays in zip(*pieces):
        parts = []
        for k, a in enumerate(arrays):
            if k:
                parts.append(np.full((1,) + a.shape[1:], np.nan))
            parts.append(a)
        joined.append(np.concatenate(parts))
    return tuple(joined)


def run_simulate(config: str | Path, out: str | Path, *, overwrite: bool = False, params=None,
                 figures: bool = True) -> dict:
    cfg = load_config(config, params=params)  # params: --params result.json
    model = config_model(cfg)
    p = config_parameters(cfg, model)
    runs = load_runs(cfg, model)
    stems = run_file_stems(cfg, runs)
    figure_stems = run_file_stems(cfg, runs, series=True)  # one figure per recorded run
    series: dict[str, tuple[str, list]] = {}
    from pendid import progress

    summary: dict = {
        "model": model.name,
        "preset": cfg.preset or model.default_preset,
        "effects": list(model.effects),
        "parameters": dict(zip(model.parameter_names, p.tolist())),
        "closed_loop": cfg.simulation.closed_loop,
        "runs": {},
        **provenance(cfg, runs),
        **({} if figures else {"figures_skipped": True}),
    }
    recorded: dict[str, list] = {}  # a split run's pieces are judged against the whole recorded run's range
    for run_ in runs:
        recorded.setdefault(run_.series or run_.name, []).append(run_.y)
    with output_dir(out, overwrite=overwrite, inputs=config_inputs(cfg, runs)) as tmp:
        for run_ in runs:
            # a parameter --params fitted per run: this run's own value when the result saw its data file
            p_run, per_run = run_parameter_values(cfg, model, run_, p)
            res = simulate_run(cfg, model, p_run, run_)
            t = run_.t
            header = ["t"] + [f"{n}_sim" for n in model.output_names] + [f"{n}_applied" for n in model.input_names]
            table = np.column_stack([t, res.y, res.u])
            lines = [",".join(header)] + [",".join(f"{v:.10g}" for v in row) for row in table]
            write_text(tmp / f"{stems[run_.name]}.csv", "\n".join(lines) + "\n")
            fits = {
                name: fit_percent(run_.y[:, i], res.y[:, i])
                for i, name in enumerate(model.output_names)
                if name in run_.measured
            }
            # diverged: not finite, or an output left the recorded range by more than its width (a fallen pendulum)
            departed = departure(t, res.y, run_.y, model.output_names,
                                 np.vstack(recorded[run_.series or run_.name]))
            summary["runs"][run_.name] = {
                "role": run_.role,
                "samples": run_.n_samples,
                "dt": run_.dt,
                "diverged": bool(res.diverged or departed),
                "departed": departed,
                "fit_percent": fits,
                "notes": list(run_.notes),
                **({"per_run_parameters": per_run} if per_run else {}),
            }
            y_plot = np.where(np.isfinite(res.y), res.y, np.nan)
            series.setdefault(run_.series or run_.name, (run_.role, []))[1].append((t, run_.y, y_plot, res.u))
        if figures:
            with progress.phase("figures", total=len(series), unit="figures"):
                _figures(model, series, figure_stems, tmp)
        write_json(tmp / "simulate.json", summary)
    return summary


def _figures(model: PlantModel, series: dict, figure_stems: dict, tmp: Path) -> None:
    """``<run>.png`` of each recorded run: measured against simulated (a split run's pieces joined)."""
    from pendid import plotting

    for name, (role, pieces) in series.items():
        t, y, y_sim, u = _joined(pieces)
        fig = plotting.plot_measured_vs_simulated(
            t, y, {"simulated": y_sim}, model.output_names, [s.unit for s in model.outputs],
            title=f"{model.name}: {name}", u=u, input_names=model.input_names,
            input_units=[s.unit for s in model.inputs], role=role,
        )
        plotting.save(fig, tmp / f"{figure_stems[name]}.png")


def run(args: argparse.Namespace) -> int:
    summary = run_simulate(args.config, args.out, overwrite=args.overwrite, params=args.params,
                           figures=not getattr(args, "no_figures", False))
    for name, info in summary["runs"].items():
        fits = ", ".join(f"{k} {v:.1f} %" for k, v in info["fit_percent"].items())
        flag = " DIVERGED" if info["diverged"] else ""
        print(f"{name} ({info['role']}, {info['samples']} samples): fit {fits}{flag}")
    print(f"wrote {args.out}")
    return 0
