"""The diagnosis ladder by prediction error (``identify.objective: prediction_error``).

The same ladder as the simulation error method's (:mod:`pendid.diagnose.engine`),
with every quantity taken from the extended Kalman filter of the likelihood
(:mod:`pendid.identify.prediction_error`) instead of a simulation:

* a rung's fit (:func:`likelihood_fit`) is a prediction-error identification
  (the one fitter, :class:`pendid.identify.Identifier`, with the config's
  ``identify`` section): its ``y_sim`` holds the filter's one-step
  predictions ``h(x[k|k-1])`` with the estimated noise, so its residuals are
  the innovations, its fit % the one-step fit, its training and validation
  SSE the weighted innovations' sums of squares;
* the criterion is the likelihood's: ``BIC = -2 log L + k log N`` with
  ``-2 log L`` the training innovations' (the fit's ``cost``), ``k`` the free
  parameters and free noise terms, ``N`` the scalar innovations;
* the validation gain is the relative fall of the validation runs' weighted
  one-step SSE (each fit's filter, with its own noise);
* the residual analysis runs on the innovations, against the filtered states
  (whiteness of the innovations is the prediction-error model check);
* the score test (:func:`likelihood_score_tests`) is a Lagrange-multiplier
  test from the likelihood's gradient and Fisher information at the rung's
  estimate, the candidate's parameters at their neutral values
  (:meth:`pendid.identify.prediction_error.LikelihoodProblem.score_parts`)::

      s  = -dNLL/dbeta + I_ba I_aa^+ dNLL/da          (the efficient score)
      V  = I_bb - I_ba I_aa^+ I_ab                    (its variance)
      LM = s' V^+ s  ~  chi2(q)

  ``a`` the rung's free parameters and noise terms not at a bound, ``beta``
  the candidate's parameters whose information is not zero at neutral.  A
  parameter bounded at its neutral value is tested one-sided, as the
  simulation error tests are; the share of the residual a candidate
  explains (which ranks ties) is ``LM / N``, ``N`` the scalar innovations
  (for least squares ``LM = N R^2``).

What this ladder does not do: an input delay cannot be freed by the
likelihood (it is refused), so ``input_delay`` is not tested; a parameter
with no information at its neutral value (a saturation's inverse limit, a
spring's rest position while its stiffness is zero) is not tested through
it; and the sign checks that simulate a reversed sign are skipped (the
score test of a sign is its tangent).
"""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from pendid.diagnose.refit import assemble_fit, residual_groups
from pendid.diagnose.score import DUPLICATE_TOLERANCE, ScoreTest, _chi2_logsf
from pendid.discretization import Discretization
from pendid.effects import apply_effects, effect_info
from pendid.errors import ConfigError, PendidError

if TYPE_CHECKING:  # pragma: no cover
    from pendid.data import Run
    from pendid.diagnose.refit import Context, Fit
    from pendid.identify import IdentificationResult
    from pendid.models.base import PlantModel

__all__ = ["OBJECTIVE", "likelihood_fit", "predictions", "prediction_sims", "likelihood_contribution",
           "likelihood_score_tests", "fit_from_json", "noise_alarms"]

OBJECTIVE = "prediction_error"


def _disc(ctx: "Context") -> Discretization:
    return Discretization(ctx.simulation.integrator, ctx.simulation.substeps)


def predictions(ctx: "Context", model: "PlantModel", values: np.ndarray, noise: Mapping[str, float],
                x0: Mapping[str, np.ndarray], runs: Sequence["Run"] | None = None) -> tuple[dict, dict]:
    """Every run's one-step predictions and filtered states with parameters ``values`` and noise ``noise``.

    Parameters
    ----------
    noise : mapping
        ``process:<state>`` and ``measurement:<output>`` -> standard deviation
        (:func:`pendid.identify.prediction_error.noise_filters`).
    x0 : mapping
        Run name -> the filter's prior mean of the state (the run's own when absent).

    Returns
    -------
    y_pred : dict
        Run name -> ``h(x[k|k-1])``, shape (N, ny), NaN on the outputs the filter does not measure.
    states : dict
        Run name -> ``x[k|k]``, shape (N, nx), model units.
    """
    from pendid.identify.prediction_error import noise_filters

    disc = _disc(ctx)
    runs = ctx.runs if runs is None else runs
    filters = noise_filters(model, np.asarray(values, dtype=float), dict(noise), runs, method=disc.method,
                            substeps=disc.substeps)
    y_pred, states = {}, {}
    for run in runs:
        kf = filters.get(run.name)
        y = np.full((run.n_samples, model.ny), np.nan)
        x = np.full((run.n_samples, model.nx), np.nan)
        if kf is not None:
            try:
                res = kf.filter(run.y, run.u, x0=x0.get(run.name, run.x0), t=run.t)
                for j, name in enumerate(res.output_names):
                    y[:, model.output_index(name)] = res.y_pred[:, j]
                x = res.x[:, : model.nx]
            except (RuntimeError, PendidError):
                y[:] = np.inf  # the filter failed: the run counts as diverged
        y_pred[run.name], states[run.name] = y, x
    return y_pred, states


def prediction_sims(ctx: "Context", fit: "Fit") -> dict:
    """Run name -> the fit's predictions as a simulation's fields (``x``, ``y``, ``u``: the recorded input)."""
    return {run.name: SimpleNamespace(x=fit.states[run.name], y=fit.y_sim[run.name], u=run.u) for run in ctx.runs}


def _noise_values(noise: Mapping[str, dict] | None) -> dict[str, float]:
    return {k: float(e["value"]) for k, e in (noise or {}).items()}


def likelihood_fit(ctx: "Context", model: "PlantModel", result: "IdentificationResult", effects=(),
                   seconds: float = 0.0) -> "Fit":
    """A rung from a prediction-error result: the one-step predictions of its filter, its likelihood, BIC's ``k``.

    ``k`` counts the free parameters and the free noise terms.
    """
    noise = _noise_values(result.noise)
    x0 = {rf.name: rf.x0 for rf in result.runs}
    y_pred, states = predictions(ctx, model, result.values, noise, x0)
    n_noise = sum(1 for e in (result.noise or {}).values() if e.get("free"))
    fit = assemble_fit(ctx, model, effects, result.values, result.free_names, result.std, result.ci95,
                       result.at_bound, x0, y_pred, len(result.free_names) + n_noise, result.status,
                       result.warnings, seconds, result.solver, ci95_robust=result.ci95_robust)
    return dataclasses.replace(fit, objective=OBJECTIVE, likelihood=float(result.cost), noise=dict(result.noise or {}),
                               states=states)


def fit_from_json(ctx: "Context", model: "PlantModel", data: dict, path, values, free, std, ci95, at_bound,
                  x0: dict) -> "Fit":
    """The base rung from an earlier prediction-error ``result.json`` (its ``noise`` and ``cost``).

    Raises
    ------
    ConfigError
        The result was not fitted by prediction error (it has no noise to filter with).
    """
    if data.get("objective") != OBJECTIVE or not data.get("noise") or data.get("cost") is None:
        raise ConfigError(f"{path}: objective: the config fits by prediction_error, the result by "
                          f"{data.get('objective', 'simulation_error')} (no noise estimates to filter with); "
                          "identify by prediction error first, or leave out --params")
    noise = {k: dict(e) for k, e in data["noise"].items()}
    y_pred, states = predictions(ctx, model, values, _noise_values(noise), x0)
    n_est = len(free) + sum(1 for e in noise.values() if e.get("free"))
    fit = assemble_fit(ctx, model, (), values, free, std, ci95, at_bound, x0, y_pred, n_est,
                       data.get("status", "converged"), list(data.get("warnings", [])), 0.0, data.get("solver", ""))
    return dataclasses.replace(fit, objective=OBJECTIVE, likelihood=float(data["cost"]), noise=noise, states=states)


def likelihood_contribution(ctx: "Context", fit: "Fit", effect: str) -> float:
    """Relative fall of the validation one-step SSE that ``effect`` itself brings in ``fit``.

    ``1 - SSE_v(fit) / SSE_v(fit with the effect's parameters at neutral)``,
    both filtered with ``fit``'s noise (the engine's
    :func:`pendid.diagnose.keep.effect_contribution` by prediction error).
    """
    values = fit.values.copy()
    for q in effect_info(effect, fit.model).parameters:
        values[fit.model.parameter_index(q.name)] = q.nominal
    y_pred, _ = predictions(ctx, fit.model, values, _noise_values(fit.noise), fit.x0, ctx.validation)
    sse0 = float(sum(g[3] for g in residual_groups(fit.model, ctx.validation, y_pred, ctx.weights)))
    if not np.isfinite(sse0):
        return 1.0 if np.isfinite(fit.validation_sse) else float("nan")
    return 1.0 - fit.validation_sse / sse0 if sse0 > 0 else float("nan")


#: a process noise this many decades above its floor (its start less NOISE_DECADES) stands in for something
NOISE_ALARM_DECADES = 2.0


def noise_alarms(ctx: "Context", fit: "Fit") -> list[str]:
    """The free process noises on joint velocities of a prediction-error rung far above their floor, in words.

    Empty: none.  Only a velocity's noise counts: a missing generalised force
    enters the velocity's equation (on the virtual QUBE balanced upright, the
    angles keep 2.5e-4 and 4.5e-4 rad/sqrt(s) once the arm's friction is
    found, from the encoders' quantisation, while the velocities' fall to
    their floor).

    The innovations are judged white with the process noise the fit
    estimated, and a force the model lacks shows as process noise instead of
    a correlated innovation (on the virtual DFKI pendulum, whose lab records
    none, a missing Coulomb friction or quadratic drag puts 0.1-0.14
    rad/s/sqrt(s) on ``q_dot``, clean runs leave it at its floor): a noise
    :data:`NOISE_ALARM_DECADES` decades above its floor is the
    prediction-error ladder's alarm beside non-white innovations.
    """
    from pendid.identify.prediction_error import NOISE_DECADES

    if fit.objective != OBJECTIVE or not fit.noise:
        return []
    initial = ctx.identify.process_noise.initial
    velocities = {f"process:{j.velocity}" for j in fit.model.joints}  # where a missing force drives the state
    out = []
    for name, e in fit.noise.items():
        if not (name in velocities and e.get("free") and e.get("value") is not None):
            continue
        start = float(initial.get(name.split(":", 1)[1], np.nan) if isinstance(initial, dict) else initial)
        floor = start * 10.0 ** -NOISE_DECADES
        if np.isfinite(floor) and float(e["value"]) > floor * 10.0 ** NOISE_ALARM_DECADES:
            ci = e.get("ci95")
            band = f" [{ci[0]:.3g}, {ci[1]:.3g}]" if ci else ""
            out.append(f"{name} = {float(e['value']):.3g}{band} {e.get('unit', '')} (its floor {floor:.3g})")
    return out


# ------------------------------------------------------------------ score tests
def _problem(ctx: "Context", fit: "Fit", model: "PlantModel", new: Sequence[str]):
    """The likelihood of the training runs on ``model`` at ``fit``'s estimate, ``new`` parameters free at neutral."""
    from pendid.diagnose.refit import _parameter_specs
    from pendid.identify.parameters import ParameterSet
    from pendid.identify.prediction_error import LikelihoodProblem

    specs = _parameter_specs(ctx, fit, model, {n: model.parameter(n).nominal for n in new})
    params = ParameterSet.build(model, parameters=specs, preset=ctx.preset)
    noise = _noise_values(fit.noise)
    opts = ctx.identify.model_copy(update={
        "process_noise": ctx.identify.process_noise.model_copy(update={"initial": {
            k.split(":", 1)[1]: v for k, v in noise.items() if k.startswith("process:")}}),
        "measurement_noise": ctx.identify.measurement_noise.model_copy(update={"initial": {
            k.split(":", 1)[1]: v for k, v in noise.items() if k.startswith("measurement:")}}),
    })
    train = [dataclasses.replace(r, x0=np.asarray(fit.x0.get(r.name, r.x0), dtype=float)) for r in ctx.train]
    disc = _disc(ctx)
    return LikelihoodProblem.build(model, params, train, weights=ctx.weights, options=opts, method=disc.method,
                                   substeps=disc.substeps, jit=ctx.jit)


def _pinv(M: np.ndarray) -> tuple[np.ndarray, int]:
    """Pseudo-inverse of a symmetric positive semi-definite matrix (scaled by its diagonal first) and its rank."""
    d = np.sqrt(np.clip(np.diag(M), 0.0, None))
    d = np.where(d > 0, d, 1.0)
    lam, V = np.linalg.eigh(M / np.outer(d, d))
    ok = lam > 1e-10 * max(float(lam.max(initial=0.0)), 1e-300)
    return ((V[:, ok] / lam[ok]) @ V[:, ok].T) / np.outer(d, d), int(ok.sum())


def _not_testable(name: str, model: "PlantModel") -> str:
    """Why the likelihood ladder does not test ``name`` ('' when it does)."""
    if effect_info(name, model).kind == "input_delay":
        return ("objective prediction_error takes the input delay fixed (a free delay is refused): "
                "not tested by this ladder")
    return ""


def likelihood_score_tests(ctx: "Context", fit: "Fit", names: Sequence[str]) -> dict[str, ScoreTest]:
    """Lagrange-multiplier tests of the effects ``names`` at the prediction-error rung ``fit`` (module docstring).

    All candidates go on one extended model (at neutral it is ``fit``'s
    model), so one pass of the filter's derivatives gives every candidate's
    score and information; a candidate that cannot join the others is
    tested on its own model.

    Returns
    -------
    dict
        Name -> :class:`pendid.diagnose.score.ScoreTest`, in the order of ``names``.
    """
    out: dict[str, ScoreTest] = {}
    plan = []
    for name in names:
        why = _not_testable(name, fit.model)
        if why:
            out[name] = ScoreTest(name, status="not testable", note=why)
            continue
        try:
            apply_effects(fit.model, [name])
        except PendidError as exc:
            out[name] = ScoreTest(name, status="not testable", note=str(exc).splitlines()[0][:200])
            continue
        plan.append(name)
    try:
        groups = [plan] if plan else []
        models = [apply_effects(fit.model, plan)] if plan else []
    except PendidError:
        groups, models = [[n] for n in plan], [apply_effects(fit.model, [n]) for n in plan]
    for group, model in zip(groups, models):
        widths = {w for n in group for w in effect_info(n, model).smoothing}  # a friction's width stays fixed
        new = [q.name for q in model.parameters[fit.model.np_:] if q.name not in widths]
        try:
            problem = _problem(ctx, fit, model, new)  # its start is the rung's estimate, the candidates at neutral
            grads, info = problem.score_parts(problem.initial_z())
        except (PendidError, RuntimeError, np.linalg.LinAlgError, ValueError) as exc:
            for name in group:
                out[name] = ScoreTest(name, status="failed", note=str(exc).splitlines()[0][:200])
            continue
        for name in group:
            out[name] = _test_one(name, fit, problem, grads, info)
    return {n: out[n] for n in names}


def _nuisance(fit: "Fit", problem, new: set[str]) -> np.ndarray:
    """Columns of ``z`` the rung estimated and left off its bounds: its free parameters and noise terms."""
    cols = [j for j, n in enumerate(problem.q_names)
            if n not in new and not fit.at_bound[fit.model.parameter_index(n)]]
    free_noise = [n for j, n in enumerate(problem.noise_names) if problem.noise_free[j]]
    cols += [problem.n_q + k for k, n in enumerate(free_noise) if not (fit.noise or {}).get(n, {}).get("at_bound")]
    return np.array(cols, dtype=int)


def _test_one(name: str, fit: "Fit", problem, grads: np.ndarray, info: np.ndarray) -> ScoreTest:
    """The LM test of one candidate from the extended problem's per-sample gradients and information."""
    eff = effect_info(name, problem.model)
    pnames = [q.name for q in eff.parameters if q.name not in eff.smoothing and q.name in problem.q_names]
    cols = np.array([problem.q_names.index(n) for n in pnames], dtype=int)
    a = _nuisance(fit, problem, {q.name for q in problem.model.parameters[fit.model.np_:]})
    g = grads.sum(axis=0)
    zero = np.diag(info)[cols] <= 0.0
    if cols.size == 0 or np.all(zero):
        return ScoreTest(name, status="not testable",
                         note="the innovations of these runs do not depend on it at its neutral value")
    b = cols[~zero]
    Iaa_inv = _pinv(info[np.ix_(a, a)])[0] if a.size else np.zeros((0, 0))
    Iba = info[np.ix_(b, a)]
    s = -(g[b] - Iba @ Iaa_inv @ g[a])  # the efficient score of log L
    V = info[np.ix_(b, b)] - Iba @ Iaa_inv @ Iba.T
    V = 0.5 * (V + V.T)
    left = np.clip(np.diag(V), 0.0, None) / np.diag(info)[b]  # the share of its information the rung lacks
    if np.all(left < DUPLICATE_TOLERANCE):
        corr = np.abs(Iba) / np.sqrt(np.outer(np.diag(info)[b], np.diag(info)[a]))
        who = [problem.q_names[a[j]] if a[j] < problem.n_q else "noise" for j in np.argmax(corr, axis=1)]
        who = sorted(set(who))
        return ScoreTest(name, status="duplicate", independent=float(np.sqrt(left.max())), confounded_with=who,
                         note="duplicates free base parameter(s) " + ", ".join(who))
    Vinv, q = _pinv(V)
    stat = max(float(s @ Vinv @ s), 0.0)
    step = Vinv @ s  # the scaled Newton step of the candidate's parameters from neutral
    values = {}
    for j, col in enumerate(b):
        qn = problem.q_names[col]
        par = problem.model.parameter(qn)
        values[qn] = float(np.clip(par.nominal + step[j] * problem.q_scale[col], par.lower, par.upper))
    sign = 0
    if b.size == 1:
        par = problem.model.parameter(problem.q_names[b[0]])
        sign = 1 if par.nominal <= par.lower else (-1 if par.nominal >= par.upper else 0)
    if sign and np.sign(step[0]) != sign:
        p, logsf = 1.0, 0.0
    else:
        logsf = _chi2_logsf(stat, q) + (math.log(0.5) if sign else 0.0)
        p = float(math.exp(logsf))
    n = max(grads.shape[0] * max(len(problem.measured), 1), 1)
    test = ScoreTest(name, statistic=stat, dof=q, p_value=p, log10_p=logsf / math.log(10), explained=min(1.0, stat / n),
                     variant="likelihood LM" + ("" if not zero.any() else
                                               f" ({', '.join(n for n, zz in zip(pnames, zero) if zz)} at neutral: "
                                               "no information, not tested)"),
                     independent=float(np.sqrt(left.max())), start=values)
    test.starts = [dict(values)]
    return test
