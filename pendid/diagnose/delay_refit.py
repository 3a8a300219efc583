"""The refit of a model with an input delay: identify's fitter and covariance on identify's sensitivity engine.

The diagnosis refits a delay in open and closed loop with the controller's
initial state and start delays of its own (:func:`_best_delay_start`), on
the runs' initial states as the score tests see them.  :class:`_DelayProblem`
offers the least-squares interface of
:func:`pendid.identify.solvers.gauss_newton` and
:func:`pendid.identify.uncertainty.covariance_factor` on the forward
sensitivities of :func:`pendid.identify.seeds.run_sensitivities` (the
chunk functions of :class:`pendid.identify.Problem`), so the refit runs the
one engine, the one fitter and the one covariance (Gauss-Newton and robust
intervals) of identify, with the bounds of :class:`pendid.identify.parameters.ParameterSet`
(the config's, within the parameters' hard limits).  In open loop both
paths reach one optimum (tests/identify/test_fitter.py).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from pendid.diagnose.linearization import sensitivities, weighted_rows
from pendid.diagnose.refit import Context, Fit, _parameter_specs, assemble_fit, simulate_fit
from pendid.identify.parameters import ParameterSet
from pendid.identify.problem import Evaluation
from pendid.identify.solvers import gauss_newton
from pendid.identify.uncertainty import covariance_factor, parameter_uncertainty
from pendid.models.base import PlantModel

__all__ = ["least_squares_fit"]


@dataclass
class _DelayEvaluation(Evaluation):
    """An :class:`~pendid.identify.problem.Evaluation` that carries its dense Jacobian (``d r / d z``)."""

    jac: np.ndarray | None = None


class _DelayProblem:
    """Weighted residuals of a set of runs over ``z = [q / scale; x0 entries / scale]``, as a least-squares problem.

    It has the interface :func:`pendid.identify.solvers.gauss_newton` and
    :func:`pendid.identify.uncertainty.covariance_factor` use (single
    shooting: ``n_z``, ``n_reduced``, ``bounds``, ``evaluate``,
    ``dense_jacobian``, ``row_groups``, ``group_names``), on the forward
    sensitivities of :func:`pendid.identify.seeds.run_sensitivities`.
    """

    shooting = "single"

    def __init__(self, ctx: Context, model: PlantModel, p_fixed: np.ndarray, pidx, runs, sidx, x0s, qscale, sscale,
                 lb, ub):
        self.ctx, self.model, self.p_fixed = ctx, model, np.asarray(p_fixed, dtype=float)
        self.pidx, self.runs, self.sidx = list(pidx), list(runs), list(sidx)
        self.x0s = {k: np.asarray(v, dtype=float) for k, v in x0s.items()}
        self.qscale, self.sscale = np.asarray(qscale, dtype=float), np.asarray(sscale, dtype=float)
        self.lb, self.ub = np.asarray(lb, dtype=float), np.asarray(ub, dtype=float)
        self.delay_index = None if model.input_delay is None else model.parameter_index(model.input_delay)
        self.dt = min(r.dt for r in runs)
        self.row_groups = np.zeros(0, dtype=int)
        self.group_names: list[tuple[str, str]] = []
        self._row_samples = (np.zeros(0, dtype=int), np.zeros(0, dtype=int))

    @property
    def nq(self) -> int:
        return len(self.pidx)

    @property
    def n_z(self) -> int:
        return self.nq + len(self.runs) * len(self.sidx)

    n_reduced = n_z

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.lb, self.ub

    def unpack(self, z):
        p = self.p_fixed.copy()
        p[self.pidx] = z[: self.nq] * self.qscale
        x0 = {}
        ns = len(self.sidx)
        for k, run in enumerate(self.runs):
            x = self.x0s[run.name].copy()
            x[self.sidx] = z[self.nq + k * ns : self.nq + (k + 1) * ns] * self.sscale
            x0[run.name] = x
        return p, x0

    def _sensitivities(self, p, x0, D):
        return sensitivities(self.model, p, self.runs, D, weights=self.ctx.weights, x0=x0,
                             controller=self.ctx.controller, simulation=self.ctx.simulation, jit=self.ctx.jit)

    def cost(self, z) -> float:
        """``||r(z)||^2`` (inf when the simulation diverges)."""
        ev = self.evaluate(z)
        return ev.cost if np.all(np.isfinite(ev.r)) else float("inf")

    def evaluate(self, z, *, jacobian: bool = False) -> _DelayEvaluation:
        """Weighted residuals ``sqrt(w) (y - yhat)`` and, with ``jacobian``, ``d r / d z``."""
        z = np.asarray(z, dtype=float)
        p, x0 = self.unpack(z)
        nx = self.model.nx
        nz = nx + self.model.np_
        if not jacobian:
            sens = self._sensitivities(p, x0, np.zeros((nz, 0)))
            r = np.concatenate([weighted_rows(self.model, s, self.ctx.weights)[0] for s in sens])
            return _DelayEvaluation(r=r, defects=np.zeros(0))
        p_jac = p.copy()
        if self.delay_index is not None and self.delay_index in self.pidx:
            s = p[self.delay_index] / self.dt
            if abs(s - round(s)) < 1e-7:  # kink of the interpolated delay: take the right derivative
                p_jac[self.delay_index] = (round(s) + 1e-6) * self.dt
        ns = len(self.sidx)
        D = np.zeros((nz, self.nq + ns))
        for j, i in enumerate(self.pidx):
            D[nx + i, j] = 1.0
        for j, i in enumerate(self.sidx):
            D[i, self.nq + j] = 1.0
        sens = self._sensitivities(p_jac, x0, D)
        if not np.array_equal(p_jac, p):
            for s, e in zip(sens, self._sensitivities(p, x0, np.zeros((nz, 0)))):
                s.y = e.y
        rs, Js, groups, names, samples = [], [], [], [], []
        for k, s in enumerate(sens):
            r, J, idx = weighted_rows(self.model, s, self.ctx.weights)
            full = np.zeros((r.size, self.n_z))
            full[:, : self.nq] = J[:, : self.nq] * self.qscale
            full[:, self.nq + k * ns : self.nq + (k + 1) * ns] = J[:, self.nq :] * self.sscale
            rs.append(r)
            Js.append(full)
            outs = sorted(set(idx[:, 1].tolist()))
            groups.append(len(names) + np.searchsorted(outs, idx[:, 1]))
            names += [(s.run.name, self.model.output_names[o]) for o in outs]
            samples.append(idx[:, 0])
        self.row_groups, self.group_names = np.concatenate(groups), names
        self._row_samples = (np.concatenate([np.full(a.size, k) for k, a in enumerate(samples)]),
                             np.concatenate(samples))
        # r = sqrt(w) (y - yhat): d r / d z = -sqrt(w) d yhat / d z
        return _DelayEvaluation(r=np.concatenate(rs), defects=np.zeros(0), lin=[], jac=-np.vstack(Js))

    def dense_jacobian(self, ev: _DelayEvaluation) -> np.ndarray:
        return ev.jac

    def row_samples(self) -> tuple[np.ndarray, np.ndarray]:
        """Run and sample of each residual row of the last evaluation with the Jacobian."""
        return self._row_samples


def _best_delay_start(prob: _DelayProblem, z0: np.ndarray, jd: int) -> np.ndarray:
    """Start of the delay: the best of the given start and whole-sample delays (other parameters fixed)."""
    best_z, best_cost = z0, prob.cost(z0)
    dt = prob.dt
    upper = prob.ub[jd] * prob.qscale[jd]
    for j in range(0, int(min(upper / dt, 40)) + 1):
        z = z0.copy()
        z[jd] = min(j * dt / prob.qscale[jd], prob.ub[jd])
        cost = prob.cost(z)
        if cost < best_cost:
            best_z, best_cost = z, cost
    return best_z


def _delay_start(ctx: Context, current: Fit, model: PlantModel, starts: Mapping[str, float]):
    """Start values, bounds and scales of a delay refit: ``(values, free, lower, upper, qscale)``.

    The bounds are those of the refit's :class:`~pendid.identify.parameters.ParameterSet`
    (the parameter specs of every refit, :func:`pendid.diagnose.refit._parameter_specs`):
    the model's, overridden by the config's, within the hard limits.
    """
    n_old = current.model.np_
    values = np.concatenate([current.values, [q.nominal for q in model.parameters[n_old:]]])
    for name, v in starts.items():
        values[model.parameter_index(name)] = v
    new_params = [q.name for q in model.parameters[n_old:]]
    free = list(current.free) + [n for n in new_params if n not in current.free]
    free = [n for n in model.parameter_names if n in free]
    pset = ParameterSet.build(model, parameters=_parameter_specs(ctx, current, model, starts), preset=ctx.preset)
    lower, upper = pset.lower, pset.upper
    values = np.clip(values, lower, upper)
    qscale = np.array([ParameterSet._scale_of(model, model.parameter_index(n), values, lower, upper) for n in free])
    return values, free, lower, upper, qscale


def _fit_delay_problem(ctx: Context, prob: _DelayProblem, z0: np.ndarray):
    """identify's fitter on a delay problem; returns the outcome and its final evaluation (with Jacobian)."""
    opts = ctx.identify
    out = gauss_newton(prob, z0, max_iterations=opts.max_iterations, tolerance=opts.tolerance)
    ev = out.evaluation if out.evaluation is not None else prob.evaluate(out.z, jacobian=True)
    return out, ev


def least_squares_fit(ctx: Context, current: Fit, model: PlantModel, effects, starts: Mapping[str, float], t0=None) -> Fit:
    """Refit a model with an input delay: free base parameters, effect parameters and initial states.

    identify's fitter (:func:`pendid.identify.solvers.gauss_newton`, bounded
    Levenberg-Marquardt) on the weighted simulation-error residuals of the
    training runs, with Jacobians by CasADi forward AD through the rollout
    (the delay through the simulator's interpolated delayed input), and
    identify's covariance (:mod:`pendid.identify.uncertainty`).  The delay
    starts at the better of the given start and every whole-sample delay.
    Validation runs get their estimated initial states with the parameters
    fixed.
    """
    t0 = time.perf_counter() if t0 is None else t0
    values, free, lower, upper, qscale = _delay_start(ctx, current, model, starts)
    pidx = [model.parameter_index(n) for n in free]
    sidx = [model.state_index(n) for n in ctx.identify.estimate_initial_state]
    x0s = {r.name: current.x0.get(r.name, r.x0) for r in ctx.runs}
    sscale = np.ones(len(sidx))
    for j, i in enumerate(sidx):
        vals = [abs(x0s[r.name][i]) for r in ctx.train]
        sscale[j] = max(max(vals) if vals else 1.0, 1e-2)
    train = ctx.train
    n_states = len(train) * len(sidx)
    lb = np.concatenate([lower[pidx] / qscale, np.full(n_states, -np.inf)])
    ub = np.concatenate([upper[pidx] / qscale, np.full(n_states, np.inf)])
    prob = _DelayProblem(ctx, model, values, pidx, train, sidx, x0s, qscale, sscale, lb, ub)
    z0 = np.clip(np.concatenate([values[pidx] / qscale] + [x0s[r.name][sidx] / sscale for r in train]), lb, ub)
    if model.input_delay in free:
        z0 = _best_delay_start(prob, z0, free.index(model.input_delay))
    outcome, ev = _fit_delay_problem(ctx, prob, z0)
    p, x0_train = prob.unpack(outcome.z)
    x0_all = {**x0s, **x0_train}
    warnings: list[str] = []
    for run in ctx.validation if sidx else []:  # validation initial states with the parameters fixed
        inf = np.full(len(sidx), np.inf)
        probv = _DelayProblem(ctx, model, p, [], [run], sidx, x0s, np.zeros(0), sscale, -inf, inf)
        outv, _ = _fit_delay_problem(ctx, probv, x0s[run.name][sidx] / sscale)
        x0_all[run.name] = probv.unpack(outv.z)[1][run.name]
    std = np.full(model.np_, np.nan)
    ci95 = np.full((model.np_, 2), np.nan)
    at_bound = np.zeros(model.np_, dtype=bool)
    intervals: dict = {}
    if np.all(np.isfinite(ev.r)) and np.all(np.isfinite(ev.jac)) and ev.jac.size:
        B, blind, null = covariance_factor(prob, ev)
        unc = parameter_uncertainty(
            B, blind, null, ev.r, prob.row_groups, prob.group_names, n_free=len(pidx), scale=qscale,
            values=p[pidx], lower=lower[pidx], upper=upper[pidx], names=free,
            units=[model.parameters[i].unit for i in pidx], row_samples=prob.row_samples(),
        )
        std[pidx] = unc.std
        ci95[pidx] = unc.ci95
        at_bound[pidx] = unc.at_bound
        warnings.extend(unc.warnings)
        for key, part in (("std_gn", unc.std_gn), ("ci95_gn", unc.ci95_gn), ("ci95_robust", unc.ci95_robust)):
            intervals[key] = np.full((model.np_, 2) if key.startswith("ci95") else model.np_, np.nan)
            intervals[key][pidx] = part
    if outcome.status != "converged":
        warnings.append(f"the solver did not converge: {outcome.status} ({outcome.message})")
    y_sim = simulate_fit(ctx, model, p, x0_all)
    return assemble_fit(ctx, model, effects, p, free, std, ci95, at_bound, x0_all, y_sim, len(pidx) + n_states,
                        outcome.status, warnings, time.perf_counter() - t0, "gauss_newton", **intervals)
