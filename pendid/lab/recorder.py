"""``pendid record``'s recorder: every run of a record config through the virtual lab.

For each run of ``record.runs``: sampling instants (:mod:`pendid.lab.sampler`),
the input, reference and feedforward programmes (:mod:`pendid.lab.programmes`),
then the true plant (:mod:`pendid.lab.plant`) open loop in one ``mapaccum``,
or closed loop with the config's controller (:mod:`pendid.lab.loop`), and
the CSV table in the columns of the config's ``runs:``.  The controller of
the top-level ``controller:`` section sees the *measured* outputs (a
state-feedback controller sees the true state, as with a perfect observer);
a linear-quadratic or pole-placement gain is designed on the config's
nominal model (:func:`pendid.parameters.config_parameter_values`), as a lab
designs on its own model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pendid.errors import ConfigError
from pendid.lab.loop import closed_loop
from pendid.lab.plant import TruePlant, build_true_plant, raise_diverged
from pendid.lab.programmes import signal
from pendid.lab.sampler import run_generator, sampling_instants
from pendid.lab.schema import RecordConfig, parse_record_config
from pendid.models.base import PlantModel

__all__ = ["RecordedRun", "Recording", "record", "record_plant"]


@dataclass(frozen=True)
class RecordedRun:
    """One recorded run, in the model's signal order and units.

    Attributes
    ----------
    name : str
    file : str
        CSV file name inside the output directory.
    t : ndarray, shape (N,)
        Sampling instants, s.
    u : ndarray, shape (N, nu)
        Input applied from each instant to the next (zero-order hold).
    y : ndarray, shape (N, ny)
        Measured outputs (noise, quantisation).
    y_true : ndarray, shape (N, ny)
        Outputs of the true plant at the instants.
    x : ndarray, shape (N, nx)
        True states.
    reference : ndarray, shape (N, nr) or None
    feedforward : ndarray, shape (N, nu) or None
    columns : list of str
        CSV header.
    table : ndarray, shape (N, len(columns))
        CSV values (in the columns' units, mapping inverted).
    """

    name: str
    file: str
    role: str
    closed_loop: bool
    description: str | None
    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    y_true: np.ndarray
    x: np.ndarray
    reference: np.ndarray | None
    feedforward: np.ndarray | None
    reference_names: tuple[str, ...]
    columns: tuple[str, ...]
    table: np.ndarray


@dataclass(frozen=True)
class Recording:
    """All runs of a record config, the true model and parameters."""

    model: PlantModel
    p: np.ndarray
    config: RecordConfig
    method: str
    runs: tuple[RecordedRun, ...]
    truth: dict


def _to_column(values: np.ndarray, spec) -> np.ndarray:
    """Invert a config column mapping ``value = sign * scale * column + offset``."""
    if spec.scale == 1.0 and spec.offset == 0.0 and spec.sign == 1:
        return values
    return (values - spec.offset) / (spec.sign * spec.scale)


def record_plant(cfg, rec: RecordConfig) -> TruePlant:
    """The true plant of a record config: ``record.truth`` on the config's rig, exact delay."""
    from pendid.config import config_base_model

    truth = rec.truth
    return build_true_plant(
        config_base_model(cfg), preset=truth.preset or cfg.preset, effects=truth.effects,
        result_file=cfg.resolve(cfg.parameters_from) if cfg.parameters_from else None,
        parameters=truth.parameters, integration=rec.integration, sensors=rec.sensors, dt=rec.dt, delay="exact",
    )


def _run_signals(spec, model: PlantModel, controller, t: np.ndarray, prog_rng, dt: float):
    """Open-loop input, or closed-loop reference and feedforward, of one run."""
    if not spec.closed_loop:
        u_open = np.column_stack([signal(spec.inputs.get(i, []), t, prog_rng, dt) for i in model.input_names])
        return u_open, None, None, ()
    ref_names = tuple(controller.reference_names(model))
    reference = np.column_stack(
        [signal(spec.reference.get(r, []), t, prog_rng, dt) for r in ref_names]
    ) if ref_names else np.zeros((t.size, 0))
    feedforward = np.column_stack([signal(spec.feedforward.get(i, []), t, prog_rng, dt) for i in model.input_names])
    return None, reference, feedforward, ref_names


def _simulate_run(plant: TruePlant, t, x0, u_open, noise_rng, policy=None):
    """True states, true outputs, measured outputs and inputs of one run.

    Open loop, the whole run is one ``mapaccum`` over the integration pieces;
    closed loop, :func:`pendid.lab.loop.closed_loop` steps it sample by sample.
    """
    model = plant.model
    # measurement noise drawn up front, so the stream does not depend on the loop
    noise = noise_rng.standard_normal(size=(t.size, model.ny))
    x0 = np.asarray(x0, dtype=float)
    if policy is None:
        U = np.asarray(u_open, dtype=float).reshape(t.size, model.nu)
        X, Y = plant.open_loop(x0, t, U)
        return X, Y, plant.sensors.measure(Y, noise), U
    run = closed_loop(plant, policy, x0, t, noise)
    if run.diverged:
        raise_diverged(t, run.diverged_at)
    return run.x, run.y_true, run.y, run.u


def _table(cfg, run_cfg, run_index: int, model: PlantModel, t, U, Ym, reference, feedforward, ref_names):
    """CSV columns and values of one run (the config's column mappings inverted)."""
    # (signal names, the run's column mapping, values): every input has a column (checked by the schema)
    blocks = [(model.input_names, run_cfg.inputs, U), (model.output_names, run_cfg.outputs, Ym)]
    if reference is not None:
        blocks += [(ref_names, run_cfg.reference, reference), (model.input_names, run_cfg.feedforward, feedforward)]
    columns = ["t"]
    table = [t]
    for names, mapping, values in blocks:
        for i, name in enumerate(names):
            if name in mapping:
                columns.append(mapping[name].column)
                table.append(_to_column(values[:, i], mapping[name]))
    if len(set(columns)) != len(columns):
        dup = sorted({c for c in columns if columns.count(c) > 1})
        raise ConfigError(f"{cfg.path}: runs[{run_index}]: column name(s) {', '.join(dup)} used twice")
    return tuple(columns), np.column_stack(table)


def record(cfg, rec: RecordConfig | None = None) -> Recording:
    """Record every run of a loaded config (see :mod:`pendid.record`).

    Parameters
    ----------
    cfg : pendid.config.ExperimentConfig
        A config with a ``record:`` section.
    rec : RecordConfig, optional
        The parsed section (default: parsed from ``cfg``).

    Returns
    -------
    Recording
    """
    from pendid.lab.writer import truth_document

    if rec is None:
        rec = parse_record_config(cfg)
    plant = record_plant(cfg, rec)
    model, p = plant.model, plant.p
    controller = None
    run_names = [r.display_name for r in cfg.runs]
    if any(spec.closed_loop for spec in rec.runs.values()):
        controller = _controller(cfg, model)

    runs = []
    for name, spec in rec.runs.items():
        index = run_names.index(name)
        run_cfg = cfg.runs[index]
        n = int(math.floor(spec.duration / rec.dt + 1e-9)) + 1
        t = sampling_instants(n, rec.dt, rec.time_jitter, run_generator(rec.seed, name, 1))
        x0 = np.zeros(model.nx)
        for state, value in spec.initial_state.items():
            x0[model.state_index(state)] = value
        u_open, reference, feedforward, ref_names = _run_signals(
            spec, model, controller, t, run_generator(rec.seed, name, 0), rec.dt)
        policy = None
        if spec.closed_loop:
            policy = controller.policy(model, rec.dt, reference=reference, feedforward=feedforward)
        X, Y, Ym, U = _simulate_run(plant, t, x0, u_open, run_generator(rec.seed, name, 2), policy)
        columns, table = _table(cfg, run_cfg, index, model, t, U, Ym, reference, feedforward, ref_names)
        runs.append(RecordedRun(
            name=name, file=Path(run_cfg.file).name, role=run_cfg.role, closed_loop=spec.closed_loop,
            description=spec.description, t=t, u=U, y=Ym, y_true=Y, x=X, reference=reference,
            feedforward=feedforward, reference_names=ref_names, columns=columns, table=table,
        ))
    truth = truth_document(cfg, rec, model, p, plant.method, runs, controller)
    return Recording(model=model, p=p, config=rec, method=plant.method, runs=tuple(runs), truth=truth)


def _controller(cfg, model: PlantModel):
    """The config's controller, designed on the nominal model (it runs on the true ``model``)."""
    from pendid.config import config_model
    from pendid.controllers import build_controller
    from pendid.parameters import config_parameter_values

    nominal_model = config_model(cfg)
    return build_controller(cfg.controller, nominal_model, config_parameter_values(cfg, nominal_model))
