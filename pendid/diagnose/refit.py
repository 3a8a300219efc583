"""Fits on the ladder: the base model and each extension, with fit, validation SSE, AIC and BIC.

A :class:`Fit` holds what the diagnosis compares: the parameters with their
intervals, every run simulated with them, the fit per output on training and
validation runs, the weighted residual sum of squares of each training
(run, output) group, the weighted validation SSE, and the information
criteria from the Gaussian likelihood with one unknown variance per group
(the groups of :mod:`pendid.identify.uncertainty`)::

    -2 log L = sum_g n_g log(RSS_g / n_g)
    AIC = -2 log L + 2 k,   BIC = -2 log L + k log(n)

with ``k`` the estimated quantities (free parameters and initial states)
and ``n = sum_g n_g``.

Extensions are refitted with :class:`pendid.identify.Identifier`, all base
free parameters free again, started from the current estimates and the
score test's linearised step for the new effect's parameters.  A model with
an input delay is refitted by :func:`pendid.diagnose.delay_refit.least_squares_fit` instead: the same
fitter (:func:`pendid.identify.solvers.gauss_newton`), covariance
(:mod:`pendid.identify.uncertainty`), bounds (:class:`pendid.identify.parameters.ParameterSet`
on :func:`_parameter_specs`) and sensitivity engine (:func:`pendid.identify.seeds.run_sensitivities`),
with a start delay searched over whole samples and the controller started as the score tests start it.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from pendid.config import IdentifyConfig, ParameterConfig, SimulationConfig
from pendid.data import Run
from pendid.errors import IdentificationError
from pendid.identify import Identifier, simulate_runs
from pendid.identify.parameters import ParameterSet
from pendid.metrics import fit_percent
from pendid.models.base import PlantModel

if TYPE_CHECKING:  # pragma: no cover
    from pendid.config import ExperimentConfig
    from pendid.controllers import Controller
    from pendid.identify import IdentificationResult

__all__ = ["Context", "Fit", "fit_from_result", "assemble_fit", "residual_groups", "refit", "refit_freeing",
           "simulate_fit", "consistent_runs", "reconcile_x0"]


@dataclass
class Context:
    """What every fit of one diagnosis shares: runs, weights, options, controller."""

    runs: list[Run]
    weights: np.ndarray
    parameters: Mapping[str, ParameterConfig]
    preset: str | None
    identify: IdentifyConfig
    simulation: SimulationConfig
    controller: "Controller | None" = None
    jit: bool | str = "auto"
    p_start: np.ndarray | None = None  # the base model's start values (preset and parameters.*.value)
    base_model: PlantModel | None = None  # the config's model, whose output map the runs' initial states read
    config: "ExperimentConfig | None" = None  # what a worker rebuilds this context from (pendid.diagnose.jobs)
    refit_iterations: int | None = None  # a candidate refit's iteration limit (diagnose.refit_iterations)

    @property
    def train(self) -> list[Run]:
        return [r for r in self.runs if r.role == "train"]

    @property
    def validation(self) -> list[Run]:
        return [r for r in self.runs if r.role != "train"]


@dataclass
class Fit:
    """One rung of the ladder (or one refitted candidate).

    Attributes
    ----------
    effects : tuple of str
        Effects added to the base model.
    model : PlantModel
    values : ndarray, shape (np,)
    free : list of str
    std, ci95, at_bound : per-parameter arrays (NaN / False where not estimated)
        ``std`` and ``ci95`` are the lead (robust) interval of :mod:`pendid.identify.uncertainty`.
    std_gn, ci95_gn, ci95_robust : per-parameter arrays, optional
        The Gauss-Newton standard deviation and interval, and the robust interval.
    x0 : dict run -> initial state used
    y_sim : dict run -> simulated outputs (N, ny)
    fit : dict
        ``{"train": {run: {output: %}}, "validation": {...}}``.
    groups : list of (run, output, n, rss)
        Training residual groups, weighted.
    validation_sse : float
        Weighted SSE over the validation runs (inf if a simulation diverged).
    validation_groups : list of (run, output, n, rss)
    n_estimated : int
        Free parameters plus estimated initial states.
    """

    effects: tuple[str, ...]
    model: PlantModel
    values: np.ndarray
    free: list[str]
    std: np.ndarray
    ci95: np.ndarray
    at_bound: np.ndarray
    x0: dict
    y_sim: dict
    fit: dict
    groups: list
    validation_sse: float
    validation_groups: list
    n_estimated: int
    status: str = "converged"
    warnings: list[str] = field(default_factory=list)
    seconds: float = 0.0
    solver: str = "gauss_newton"
    std_gn: np.ndarray | None = None
    ci95_gn: np.ndarray | None = None
    ci95_robust: np.ndarray | None = None
    #: identify.objective: with prediction_error, ``y_sim`` holds the filter's one-step predictions (its
    #: residuals are the innovations), ``likelihood`` the training runs' -2 log L, ``noise`` the estimated
    #: noise standard deviations and ``states`` the filtered states (:mod:`pendid.diagnose.likelihood`)
    objective: str = "simulation_error"
    likelihood: float | None = None
    noise: dict | None = None
    states: dict | None = None

    # ------------------------------------------------------------- criteria
    @property
    def n_residuals(self) -> int:
        return int(sum(g[2] for g in self.groups))

    @property
    def neg2loglik(self) -> float:
        if self.likelihood is not None:  # prediction error: the filter's own likelihood
            return self.likelihood
        out = 0.0
        for _, _, n, rss in self.groups:
            if n == 0:
                continue
            if not (np.isfinite(rss) and rss > 0):
                return float("inf") if not np.isfinite(rss) else -float("inf")
            out += n * math.log(rss / n)
        return out

    @property
    def aic(self) -> float:
        return self.neg2loglik + 2 * self.n_estimated

    @property
    def bic(self) -> float:
        return self.neg2loglik + self.n_estimated * math.log(max(self.n_residuals, 1))

    @property
    def train_sse(self) -> float:
        return float(sum(g[3] for g in self.groups))

    @property
    def label(self) -> str:
        return "base" if not self.effects else "base + " + " + ".join(self.effects)

    def value(self, name: str) -> float:
        return float(self.values[self.model.parameter_index(name)])

    def std_determined(self, i: int) -> float:
        """Gauss-Newton standard deviation of parameter ``i`` (what the data can determine; the lead ``std`` if absent)."""
        return float(self.std_gn[i]) if self.std_gn is not None else float(self.std[i])

    def parameter(self, name: str) -> dict:
        i = self.model.parameter_index(name)
        q = self.model.parameters[i]
        free = name in self.free

        def ci(a):
            return [float(a[i, 0]), float(a[i, 1])] if free and a is not None else None

        return {
            "value": float(self.values[i]),
            "std": float(self.std[i]) if free else None,
            "ci95": ci(self.ci95),
            "ci95_gn": ci(self.ci95_gn),
            "ci95_robust": ci(self.ci95_robust),
            "unit": q.unit,
            "free": free,
            "at_bound": bool(self.at_bound[i]),
            "nominal": float(q.nominal),
            "lower": float(q.lower),
            "upper": float(q.upper),
        }

    def mean_fit(self, role: str) -> dict[str, float]:
        """Output -> fit % averaged over the runs of ``role`` (``train`` or ``validation``)."""
        acc: dict[str, list[float]] = {}
        for per in self.fit.get(role, {}).values():
            for out, v in per.items():
                acc.setdefault(out, []).append(v)
        return {k: float(np.mean(v)) if np.all(np.isfinite(v)) else float("nan") for k, v in acc.items()}


# ------------------------------------------------------------------ helpers
def residual_groups(model: PlantModel, runs: Sequence[Run], y_sim: Mapping[str, np.ndarray], weights: np.ndarray):
    """``[(run, output, n, rss)]``: weighted residual sum of squares of each measured (run, output) group."""
    out = []
    for run in runs:
        ys = y_sim[run.name]
        for i, name in enumerate(model.output_names):
            if name not in run.measured or weights[i] <= 0:
                continue
            y = run.y[:, i]
            keep = np.isfinite(y)
            e = y[keep] - ys[keep, i]
            rss = float(weights[i] * (e @ e)) if np.all(np.isfinite(e)) else float("inf")
            out.append((run.name, name, int(keep.sum()), rss))
    return out


def series_groups(runs: Sequence[Run]) -> dict[str, list[Run]]:
    """Series name -> its runs, in order: a run split into pieces (config ``split``) is one series."""
    out: dict[str, list[Run]] = {}
    for run in runs:
        out.setdefault(run.series, []).append(run)
    return out


def _fit_table(model: PlantModel, runs: Sequence[Run], y_sim: Mapping[str, np.ndarray]) -> dict:
    """Role -> series -> output -> fit %: a split run's fit is over all its pieces together."""
    table: dict = {"train": {}, "validation": {}}
    for series, pieces in series_groups(runs).items():
        per = {}
        for i, name in enumerate(model.output_names):
            if name in pieces[0].measured:
                y = np.concatenate([r.y[:, i] for r in pieces])
                ys = np.concatenate([y_sim[r.name][:, i] for r in pieces])
                per[name] = float(fit_percent(y, ys)) if np.all(np.isfinite(ys)) else float("nan")
        table["train" if pieces[0].role == "train" else "validation"][series] = per
    return table


def assemble_fit(ctx: Context, model, effects, values, free, std, ci95, at_bound, x0, y_sim, n_estimated,
              status, warnings, seconds, solver, *, std_gn=None, ci95_gn=None, ci95_robust=None) -> Fit:
    """A :class:`Fit` from its parts: fit tables, residual groups and validation SSE computed here."""
    val = ctx.validation
    vgroups = residual_groups(model, val, y_sim, ctx.weights)
    vsse = float(sum(g[3] for g in vgroups))
    return Fit(
        effects=tuple(effects), model=model, values=np.asarray(values, dtype=float), free=list(free),
        std=std, ci95=ci95, at_bound=at_bound, x0=dict(x0), y_sim=dict(y_sim),
        fit=_fit_table(model, ctx.runs, y_sim), groups=residual_groups(model, ctx.train, y_sim, ctx.weights),
        validation_sse=vsse if np.isfinite(vsse) else float("inf"), validation_groups=vgroups,
        n_estimated=int(n_estimated), status=status, warnings=list(warnings), seconds=float(seconds), solver=solver,
        std_gn=std_gn, ci95_gn=ci95_gn, ci95_robust=ci95_robust,
    )


def fit_from_result(ctx: Context, model: PlantModel, result: "IdentificationResult", effects=(), seconds=0.0) -> Fit:
    """A :class:`Fit` from an :class:`~pendid.identify.IdentificationResult` (by prediction error: its filter's)."""
    if result.objective == "prediction_error":
        from pendid.diagnose.likelihood import likelihood_fit

        return likelihood_fit(ctx, model, result, effects, seconds)
    y_sim = {rf.name: rf.y_sim for rf in result.runs}
    x0 = {rf.name: rf.x0 for rf in result.runs}
    n_est = len(result.free_names) + len(ctx.train) * len(result.estimated_initial_states)
    return assemble_fit(
        ctx, model, effects, result.values, result.free_names, result.std, result.ci95, result.at_bound, x0, y_sim,
        n_est, result.status, result.warnings, seconds, result.solver,
        std_gn=result.std_gn, ci95_gn=result.ci95_gn, ci95_robust=result.ci95_robust,
    )


def simulate_fit(ctx: Context, model: PlantModel, values: np.ndarray, x0: Mapping[str, np.ndarray],
                 runs: Sequence[Run] | None = None) -> dict:
    """Run name -> simulated outputs with parameters ``values`` from ``x0``, of ``runs`` (default: every run).

    A check that compares training SSEs passes ``ctx.train``: each run is
    simulated on its own, so its outputs are the same either way.
    """
    runs = ctx.runs if runs is None else runs
    sims = simulate_runs(model, values, runs, controller=ctx.controller, simulation=ctx.simulation, x0=dict(x0))
    return {name: s.y for name, s in sims.items()}


def _parameter_specs(ctx: Context, current: Fit, model: PlantModel, starts: Mapping[str, float],
                     *, from_start: bool = False) -> dict:
    """Parameter specs of a refit: the config's, started at the current estimates, new effect parameters free."""
    specs: dict[str, dict] = {}
    for name, spec in ctx.parameters.items():
        d = spec.model_dump()
        if d.get("tie") is None and name in current.model.parameter_names and not from_start:
            d["value"] = current.value(name)
        specs[name] = d
    for name in current.free:
        if name not in specs:
            specs[name] = {"value": current.value(name), "free": True}
    for name, value in starts.items():
        specs[name] = {"value": float(value), "free": True}
    return specs


# ------------------------------------------------------------------ refits
def refit(ctx: Context, current: Fit, effect: str, starts: Mapping[str, float], *, from_start: bool = False) -> Fit:
    """Refit the current model with ``effect`` added (base free parameters free again).

    Parameters
    ----------
    ctx : Context
    current : Fit
        The rung being extended.
    effect : str
        Effect name (``coulomb_friction:arm``).
    starts : mapping
        Start values of the effect's parameters (all of them).
    from_start : bool
        Start the base parameters from the config's start values (preset and
        ``parameters.*.value``) instead of the current estimates.

    Returns
    -------
    Fit
    """
    from pendid.effects import apply_effects

    t0 = time.perf_counter()
    full, ctx = ctx, _candidate_context(ctx)  # a fit from the config's start values keeps identify's limit
    model = apply_effects(current.model, [effect])
    effects = current.effects + (effect,)
    if model.input_delay is not None and ctx.identify.objective != "prediction_error":  # a fixed delay: the likelihood's
        from pendid.diagnose.delay_refit import least_squares_fit

        return least_squares_fit(ctx, current, model, effects, starts, t0)
    specs = _parameter_specs(ctx, current, model, starts, from_start=from_start)
    from pendid.effects import effect_info

    info = effect_info(effect, model)
    if info.kind in ("input_sign", "output_sign"):
        # a sign is a discrete hypothesis: fit the rest with it fixed at its start (reversed), then free it;
        # freed at once, the relaxed sign acts as a gain and can lead the fit into another valley
        sign = info.parameter_names[0]
        fixed = {**specs, sign: {"value": float(starts.get(sign, -1.0)), "free": False}}
        runs = consistent_runs(ctx, model, ParameterSet.build(model, parameters=fixed, preset=ctx.preset).values)
        first, first_free = _identify(full if from_start else ctx, model, fixed, runs, effect, estimate_only=True)
        specs = {**specs, **{n: {**specs.get(n, {}), "value": float(first[model.parameter_index(n)])}
                             for n in first_free}}
    start_values = ParameterSet.build(model, parameters=specs, preset=ctx.preset).values
    runs = consistent_runs(ctx, model, start_values)
    if runs is not ctx.runs and info.kind not in ("input_sign", "output_sign"):
        # initial states read from outputs the effect changes: redo them with the fitted values and refit once more
        values, free = _identify(ctx, model, specs, runs, effect, estimate_only=True)
        specs = {**specs, **{n: {**specs.get(n, {}), "value": float(values[model.parameter_index(n)])}
                             for n in free}}
        runs = consistent_runs(ctx, model, values)
    result = _identify(ctx, model, specs, runs, effect)
    return fit_from_result(ctx, model, result, effects, time.perf_counter() - t0)


def refit_base_from(ctx: Context, base: Fit, donor: Fit) -> Fit:
    """The base model refitted from the base parameters of ``donor`` (a refit of base + effect), with identify's limit.

    A base fit that stayed where its simulation leaves the runs (a closed-loop
    simulation of long runs, stuck at its start) can be restarted from the
    values of a candidate's refit that did find a model following the runs.
    """
    t0 = time.perf_counter()
    model = base.model
    start = dataclasses.replace(base, values=np.asarray(donor.values[: model.np_], dtype=float).copy())
    specs = _parameter_specs(ctx, start, model, {})
    runs = consistent_runs(ctx, model, ParameterSet.build(model, parameters=specs, preset=ctx.preset).values)
    result = _identify(ctx, model, specs, runs, f"the base restarted from the {donor.label} refit")
    return fit_from_result(ctx, model, result, (), time.perf_counter() - t0)


def _candidate_context(ctx: Context) -> Context:
    """``ctx`` with a candidate refit's iteration limit (``refit_iterations``, when below ``identify.max_iterations``).

    A prediction-error refit keeps identify's limit: its noise terms move by
    decades in log-variance (a process noise that stood in for the missing
    effect falls to its floor), which took IPOPT 33 iterations for a Coulomb
    friction on the virtual DFKI pendulum, where 30 stopped it short.
    """
    limit = ctx.refit_iterations
    if limit is None or limit >= ctx.identify.max_iterations or ctx.identify.objective == "prediction_error":
        return ctx
    return dataclasses.replace(ctx, identify=ctx.identify.model_copy(update={"max_iterations": int(limit)}))


def refit_freeing(ctx: Context, fit: Fit, names: Sequence[str], effect: str) -> Fit:
    """Refit ``fit``'s own model with its free parameters and ``names`` free, started at ``fit``'s values.

    The same fitter as :func:`refit` (the delay refit's on a model with an
    input delay); ``effect`` names the refit in error messages.  Used to free
    a kept friction's smoothing width (:func:`pendid.diagnose.choice.width_refit`).
    """
    t0 = time.perf_counter()
    start = dataclasses.replace(fit, free=list(fit.free) + [n for n in names if n not in fit.free])
    model = fit.model
    if model.input_delay is not None and ctx.identify.objective != "prediction_error":  # a fixed delay: the likelihood's
        from pendid.diagnose.delay_refit import least_squares_fit

        return least_squares_fit(ctx, start, model, fit.effects, {}, t0)
    specs = _parameter_specs(ctx, start, model, {n: fit.value(n) for n in names})
    runs = consistent_runs(ctx, model, ParameterSet.build(model, parameters=specs, preset=ctx.preset).values)
    result = _identify(ctx, model, specs, runs, effect)
    return fit_from_result(ctx, model, result, fit.effects, time.perf_counter() - t0)


def _identify(ctx: Context, model: PlantModel, specs: dict, runs: Sequence[Run], effect: str,
              *, estimate_only: bool = False):
    """The refit's identification result; ``estimate_only``: only ``(values, free names)``, for a fit that starts another."""
    est = Identifier(
        model, parameters=specs, preset=ctx.preset, options=ctx.identify, controller=ctx.controller,
        simulation=ctx.simulation, jit=ctx.jit,
    )
    try:
        return est.fit_values(runs) if estimate_only else est.fit(runs).result_
    except (IdentificationError, np.linalg.LinAlgError, RuntimeError) as exc:
        raise IdentificationError(f"refit with {effect} failed: {exc}") from None


def consistent_runs(ctx: Context, model: PlantModel, p: np.ndarray) -> list[Run]:
    """The runs with initial states that agree with ``model``'s outputs (the same list when nothing changes).

    A run's initial state takes a state that an output measures directly
    from that output's first sample (:mod:`pendid.data`), and a joint
    velocity from the slope of the measured position; that reads the base
    model's output map.  An output effect (offset, sign) changes the map, so
    the state that produced the first sample is another one: it is solved
    from ``h(x0, p) = y[0]`` (two Newton steps in that state), and the joint
    velocity is divided by the output's slope ``dh/dx``.  States whose value
    did not come from the first sample (given in the config) are left alone.
    """
    import casadi as ca

    from pendid.identify.runs import output_state_map

    base_model = ctx_base_model(ctx, model)
    smap = output_state_map(base_model)
    if not smap or not any(e.startswith(("output_",)) for e in model.effects):
        return ctx.runs
    hj = ca.Function("hj", [model.x, model.p], [model.y, ca.jacobian(model.y, model.x)])
    names = model.state_names
    velocity_of = {names.index(j.position): names.index(j.velocity) for j in model.joints
                   if j.position in names and j.velocity in names}
    out, changed = [], False
    for run in ctx.runs:
        x0 = np.asarray(run.x0, dtype=float).copy()
        for j, i in smap.items():
            y0 = run.y[0, i]
            if model.output_names[i] not in run.measured or not np.isfinite(y0):
                continue
            if abs(run.x0[j] - y0) > 1e-12 * max(1.0, abs(y0)):
                continue  # not read from the first sample
            g = 1.0
            for _ in range(2):
                y, J = (np.array(v) for v in hj(x0, p))
                g = float(J[i, j])
                if abs(g) < 1e-12:
                    break
                x0[j] += (y0 - float(y[i, 0])) / g
            if j in velocity_of and abs(g) > 1e-12 and abs(g - 1.0) > 1e-12:
                x0[velocity_of[j]] = run.x0[velocity_of[j]] / g
        if not np.array_equal(x0, run.x0):
            changed = True
        out.append(dataclasses.replace(run, x0=x0))
    return out if changed else ctx.runs


def reconcile_x0(ctx: Context, model: PlantModel, p: np.ndarray, x0: Mapping[str, np.ndarray]) -> dict:
    """``x0`` with the states read from the runs' first samples made consistent with ``model`` at ``p``.

    States the identification estimates keep their value from ``x0``.
    """
    runs = consistent_runs(ctx, model, p)
    if runs is ctx.runs:
        return dict(x0)
    estimated = {model.state_index(n) for n in ctx.identify.estimate_initial_state}
    out = {}
    for run, fixed in zip(ctx.runs, runs):
        x = np.asarray(x0.get(run.name, run.x0), dtype=float).copy()
        for j in range(model.nx):
            if j not in estimated and fixed.x0[j] != run.x0[j]:
                x[j] = fixed.x0[j]
        out[run.name] = x
    return out


def ctx_base_model(ctx: Context, model: PlantModel) -> PlantModel:
    """The model without any output effects (whose output map the data's initial states read)."""
    return ctx.base_model if ctx.base_model is not None else model

