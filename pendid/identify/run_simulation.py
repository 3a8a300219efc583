"""Simulating runs with identified parameters, their fits, and the weight of each output in a cost.

:func:`simulate_runs` is the one simulation of a set of runs with a parameter
vector (open loop on the recorded input, or closed loop with the controller)
that the identifier, its result, the comparisons and both objectives
(simulation error, prediction error) report their fits with.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from pendid.config import SimulationConfig
from pendid.data import Run
from pendid.errors import ConfigError
from pendid.identify.runs import controller_initial_state, run_reference
from pendid.metrics import fit_percent, noise_variance, nrmse
from pendid.models.base import PlantModel
from pendid.simulate import SimulationResult, simulate, simulate_closed_loop

if TYPE_CHECKING:  # pragma: no cover
    from pendid.controllers import Controller

__all__ = ["simulate_runs", "output_weights", "output_fits"]


def output_weights(model: PlantModel, runs: Sequence[Run], weights: str | Mapping[str, float]) -> np.ndarray:
    """Weight of each model output in the cost.

    ``"auto"``: one over the noise variance of the output, estimated from the
    high-frequency part of each run's measurement (:func:`pendid.metrics.noise_variance`)
    and pooled over the runs in proportion to their samples.  A mapping gives
    the weights of the outputs it names; measured outputs it does not name
    get weight 1.  Outputs no run measures get weight 0.
    """
    ny = model.ny
    measured = np.zeros(ny, dtype=bool)
    for run in runs:
        measured |= run.output_mask(model)
    w = np.zeros(ny)
    if isinstance(weights, str):
        if weights != "auto":
            raise ConfigError(f"identify.weights: expected 'auto' or a mapping output -> weight, found {weights!r}")
        for i in np.flatnonzero(measured):
            num = den = 0.0
            for run in runs:
                if run.output_mask(model)[i]:
                    v = noise_variance(run.y[:, i])
                    if np.isfinite(v):
                        num += run.n_samples * v
                        den += run.n_samples
            w[i] = den / num if num > 0 else 1.0
        return w
    for name, value in weights.items():
        if name not in model.output_names:
            raise ConfigError(
                f"identify.weights.{name}: model {model.name} has no output {name!r} "
                f"(have: {', '.join(model.output_names)})"
            )
        if not (np.isfinite(value) and value >= 0):
            raise ConfigError(f"identify.weights.{name}: expected a weight >= 0, found {value!r}")
    for i in np.flatnonzero(measured):
        w[i] = float(weights.get(model.output_names[i], 1.0))
    return w


def simulate_runs(
    model: PlantModel,
    p: Sequence[float],
    runs: Sequence[Run],
    *,
    controller: "Controller | None" = None,
    simulation: SimulationConfig | None = None,
    x0: Mapping[str, Sequence[float]] | None = None,
    c0: Mapping[str, Sequence[float]] | None = None,
    run_parameters: Mapping[str, Sequence[float]] | None = None,
) -> dict[str, SimulationResult]:
    """Simulate each run with parameters ``p``: open loop on the recorded input, or closed loop.

    Parameters
    ----------
    model : PlantModel
    p : array, shape (np,)
        Full parameter vector, model order.
    runs : sequence of Run
    controller : Controller, optional
        When given, every run is simulated with it in the loop, driven by the
        run's reference and feedforward (zeros when absent).
    simulation : SimulationConfig, optional
        Integrator and sub-steps.
    x0 : mapping run name -> initial state, optional
        Default: each run's ``x0``.
    c0 : mapping run name -> controller state, optional
        Closed loop: the controller's state at the first sample.  Default:
        :func:`pendid.identify.problem.controller_initial_state`.
    run_parameters : mapping run name -> parameter vector, optional
        A run's own full parameter vector (parameters fitted per run); default ``p``.

    Returns
    -------
    dict
        Run name -> :class:`~pendid.simulate.SimulationResult` (NaN after a divergence).
    """
    sim = simulation or SimulationConfig()
    out: dict[str, SimulationResult] = {}
    p_all = np.asarray(p, dtype=float)
    for run in runs:
        p = np.asarray((run_parameters or {}).get(run.name, p_all), dtype=float)
        start = np.asarray((x0 or {}).get(run.name, run.x0), dtype=float)
        try:
            with np.errstate(all="ignore"):
                h = run.intervals if run.irregular else None  # recorded intervals of a jittered run
                if controller is None:
                    res = simulate(model, p, start, run.u, run.dt, method=sim.integrator, substeps=sim.substeps,
                                   intervals=h)
                else:
                    res = simulate_closed_loop(
                        model, controller, p, start, run.dt, run.n_samples,
                        reference=run_reference(run, controller, model), feedforward=run.feedforward,
                        c0=np.asarray((c0 or {}).get(run.name, controller_initial_state(model, controller, run)),
                                      dtype=float),
                        method=sim.integrator, substeps=sim.substeps, intervals=h,
                    )
            out[run.name] = SimulationResult(t=run.t.copy(), x=res.x, y=res.y, u=res.u)
        except RuntimeError:  # an implicit integrator failed: report the run as diverged
            n = run.n_samples
            out[run.name] = SimulationResult(
                t=run.t.copy(), x=np.full((n, model.nx), np.nan), y=np.full((n, model.ny), np.nan),
                u=np.full((n, model.nu), np.nan),
            )
    return out


def output_fits(model: PlantModel, run: Run, y_sim: np.ndarray) -> tuple[dict, dict]:
    """Fit percent and NRMSE of every output ``run`` measures against ``y_sim`` (N, ny): two dicts output -> value."""
    fits, errs = {}, {}
    for i, name in enumerate(model.output_names):
        if name not in run.measured:
            continue
        fits[name] = float(fit_percent(run.y[:, i], y_sim[:, i]))
        errs[name] = float(nrmse(run.y[:, i], y_sim[:, i]))
    return fits, errs
