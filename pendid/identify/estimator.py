"""The estimator object, the config entry point, and simulation of runs."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np

from pendid.config import IdentifyConfig, SimulationConfig
from pendid.data import Run
from pendid.errors import ConfigError
from pendid.identify.parameters import ParameterSet
from pendid.identify.per_run import mean_weights, training_entries, validation_refits
from pendid.identify.problem import Problem
from pendid.identify.runs import controller_initial_state
from pendid.identify.result import IdentificationResult, RunFit
from pendid import progress
from pendid.identify.solvers import gauss_newton, nlp_solve
from pendid.identify.uncertainty import combination_intervals, problem_uncertainty
from pendid.identify.run_simulation import output_fits, output_weights, simulate_runs
from pendid.models.base import PlantModel

if TYPE_CHECKING:  # pragma: no cover
    from pendid.config import ExperimentConfig
    from pendid.controllers import Controller

__all__ = ["Identifier", "identify", "simulate_runs", "output_weights"]  # the last two: pendid.identify.run_simulation


class Identifier:
    """Simulation-error grey-box identification of a model's parameters from recorded runs.

    Parameters
    ----------
    model : PlantModel
    free : sequence of str, optional
        Parameters to estimate (besides those marked ``free`` in ``parameters``).
    parameters : mapping name -> ParameterConfig or dict, optional
        Per-parameter ``value`` (start or fixed value), ``lower``/``upper``
        bounds, ``free``, ``tie`` and ``per_run`` (one value per training run,
        :mod:`pendid.identify.per_run`; see :class:`pendid.config.ParameterConfig`).
    preset : str, optional
        Preset giving the start values (default: the model's default preset).
    effects : sequence, optional
        The config's ``extensions``; their ``values`` override the preset.
    options : IdentifyConfig
        Solver, shooting, segment length, weights, initial states estimated
        per run, iteration limit and tolerance.
    controller : Controller, optional
        The controller the runs were recorded under: every run is then
        simulated in closed loop, driven by its reference and feedforward.
    simulation : SimulationConfig
        Integrator and sub-steps.
    jit : bool or "auto"
        Compile the residual/Jacobian functions to machine code: at once
        (True), never (False), or once they have evaluated enough samples
        for the compile to pay off (``"auto"``, :class:`pendid.compile.OnDemand`).
    log : callable, optional
        Called with one line per solver trial step.

    Attributes
    ----------
    result_ : IdentificationResult
        Set by :meth:`fit`.
    problem_ : Problem
        The least-squares problem of the last fit.

    Examples
    --------
    >>> est = Identifier(model, free=["Jp", "Bp"], options=IdentifyConfig(solver="gauss_newton"))
    >>> est.fit(runs).result_.value("Jp")  # doctest: +SKIP
    """

    def __init__(
        self,
        model: PlantModel,
        *,
        free: Sequence[str] | None = None,
        parameters: Mapping[str, Any] | None = None,
        preset: str | None = None,
        effects: Sequence = (),
        options: IdentifyConfig | None = None,
        controller: "Controller | None" = None,
        simulation: SimulationConfig | None = None,
        jit: bool | str = "auto",
        log: Callable[[str], None] | None = None,
    ):
        self.model = model
        self.free = list(free or [])
        self.parameters = dict(parameters or {})
        self.preset = preset
        self.effects = list(effects)
        self.options = options or IdentifyConfig()
        self.controller = controller
        self.simulation = simulation or SimulationConfig()
        self.jit = jit
        self.log = log

    # ------------------------------------------------------------------ fit
    def fit(self, runs: Sequence[Run]) -> "Identifier":
        """Estimate the free parameters from the ``train`` runs; validate on the others.

        Returns
        -------
        self
        """
        problem, params, runs, weights, outcome, initial_cost, build_time = self._solve(runs)
        with progress.phase("intervals and validation"):
            self.result_ = self._result(problem, params, runs, weights, outcome, initial_cost, build_time)
        return self

    def fit_values(self, runs: Sequence[Run]) -> tuple[np.ndarray, list[str]]:
        """Only the estimate: the full parameter vector and the free names, as :meth:`fit` gives them in ``result_``.

        No intervals, no validation runs and no simulations of the runs (and no
        Jacobian at the final iterate): for a fit whose estimate only starts
        another fit.

        Returns
        -------
        values : ndarray, shape (np,)
            Estimated parameters, model units (a per-run parameter: the mean over the training runs).
        free : list of str
        """
        problem, params, _, _, outcome, _, _ = self._solve(runs, final_jacobian=False)
        q, _, _ = problem.unpack(outcome.z)
        return params.full(mean_weights(problem) @ q), list(params.free)

    def _solve(self, runs: Sequence[Run], *, final_jacobian: bool = True):
        """Build the problem and solve it: ``(problem, params, runs, weights, outcome, initial_cost, build_time)``."""
        runs = list(runs)
        if not runs:
            raise ConfigError("identify: no runs given")
        names = [r.name for r in runs]
        if len(set(names)) != len(names):
            raise ConfigError(f"identify: run names must be unique, found {names}")
        train = [r for r in runs if r.role == "train"]
        if not train:
            raise ConfigError("identify: no training runs (every run has role 'validation')")
        opts = self.options
        model = self.model
        for name in opts.estimate_initial_state:
            model.state_index(name)  # raises ConfigError naming the states
        if opts.solver not in ("gauss_newton", "sqp", "ipopt"):
            raise ConfigError(f"identify.solver: expected gauss_newton, sqp or ipopt, found {opts.solver!r}")
        params = ParameterSet.build(model, free=self.free, parameters=self.parameters, preset=self.preset,
                                    effects=self.effects)
        weights = output_weights(model, train, opts.weights)
        t_build = time.perf_counter()
        with progress.phase("building and compiling"):
            problem = self._build(params, train, weights)
        build_time = time.perf_counter() - t_build
        self.problem_ = problem
        z0 = problem.initial_z()  # inside the bounds (ParameterSet clips the start values)
        if opts.solver == "gauss_newton":
            outcome = gauss_newton(
                problem, z0, max_iterations=opts.max_iterations, tolerance=opts.tolerance, log=self.log,
                final_jacobian=final_jacobian,
            )
            initial_cost = outcome.history[0]  # its first evaluation is at z0: not simulated twice
        else:
            initial_cost = problem.evaluate(z0).cost
            outcome = nlp_solve(
                problem, z0, solver=opts.solver, max_iterations=opts.max_iterations, tolerance=opts.tolerance
            )
        self.outcome_ = outcome
        return problem, params, runs, weights, outcome, initial_cost, build_time

    def _build(self, params: ParameterSet, train: list[Run], weights: np.ndarray):
        """The problem of ``identify.objective``: simulation-error least squares, or the prediction-error likelihood."""
        opts = self.options
        if opts.objective == "prediction_error":
            from pendid.identify.prediction_error import LikelihoodProblem

            return LikelihoodProblem.build(self.model, params, train, weights=weights, options=opts,
                                           controller=self.controller, method=self.simulation.integrator,
                                           substeps=self.simulation.substeps, jit=self.jit)
        return Problem.build(
            self.model, params, train,
            weights=weights,
            estimate_initial_state=opts.estimate_initial_state,
            shooting=opts.shooting,
            segment_length=opts.segment_length,
            controller=self.controller,
            method=self.simulation.integrator,
            substeps=self.simulation.substeps,
            jit=self.jit,
            threads=opts.threads,
        )

    # -------------------------------------------------------------- results
    def _result(self, problem: Problem, params: ParameterSet, runs, weights, outcome, initial_cost, build_time):
        """The result of a solved fit: intervals at the estimate, every run's fits, the warnings of both."""
        model = self.model
        warnings = list(params.warnings) + list(problem.notes)
        z = outcome.z
        q, x0s, _ = problem.unpack(z)
        p = params.full(mean_weights(problem) @ q)  # a per-run parameter: the mean over the training runs
        ev = outcome.evaluation
        units = [par.unit for par in model.parameters]
        finite = ev is not None and np.all(np.isfinite(ev.r)) and ev.lin is not None
        # the training runs simulated with the estimate (compiled chunks): the last Jacobian evaluation's outputs,
        # or a rollout while the intervals are computed here
        if finite and getattr(ev, "simulated", None) is not None:
            done = _compiled_simulations(problem, z, finite, ev)
            compiled = lambda: done  # noqa: E731
        else:
            compiled = _in_background(lambda: _compiled_simulations(problem, z, finite),
                                      getattr(problem, "threads", 1))
        likelihood = self.options.objective == "prediction_error"
        if likelihood:
            from pendid.identify.likelihood_intervals import likelihood_intervals, prediction_fits

            unc = likelihood_intervals(model, problem, params, z, q, units, warnings, finite=ev is not None
                                       and np.all(np.isfinite(ev.r)))
        else:
            unc = _uncertainty(model, problem, params, q, ev if finite else None, units, warnings)
        per_run = unc["per_run"]
        if outcome.status != "converged":
            warnings.append(f"the solver did not converge: {outcome.status} ({outcome.message})")
        if outcome.diverged_trials:
            warnings.append(
                f"{outcome.diverged_trials} trial step(s) were rejected because the simulation diverged"
            )
        fits = self._run_fits(problem, params, p, runs, weights, z, x0s, finite, warnings, per_run, compiled)
        if likelihood:  # beside the simulation fit, the filter's one-step predictions with the estimate
            predicted = prediction_fits(problem, z, runs)
            for rf in fits:
                rf.fit_prediction = predicted.get(rf.name)
        for name, target in params.tied.items():  # a parameter tied to a per-run one follows it run by run
            if target in per_run:
                per_run[name] = per_run[target]
        return self._assemble_result(problem, params, p, units, unc, weights, outcome, initial_cost, fits, warnings)

    def _assemble_result(self, problem: Problem, params: ParameterSet, p, units, unc: dict, weights, outcome,
                         initial_cost, fits: list, warnings: list[str]) -> IdentificationResult:
        """The :class:`IdentificationResult` of the parts :meth:`_result` computed.

        ``p`` the estimate (model units), ``unc`` the entries of :func:`_uncertainty` (or of ``likelihood_intervals``),
        ``fits`` every run's :class:`RunFit`."""
        model = self.model
        opts = self.options
        cost = outcome.evaluation.cost if outcome.evaluation is not None else float("nan")
        return IdentificationResult(
            model=model.name,
            parameter_names=model.parameter_names,
            units=units,
            values=p,
            nominal=params.nominal.copy(),
            initial=params.values.copy(),
            lower=params.lower.copy(),
            upper=params.upper.copy(),
            free=params.free_mask,
            tied=dict(params.tied),
            std=unc["std"],
            ci95=unc["ci95"],
            at_bound=unc["at_bound"],
            free_names=list(params.free),
            covariance_names=list(problem.q_names),
            covariance=unc["cov"],
            correlation=unc["corr"],
            cost=cost,
            initial_cost=initial_cost,
            iterations=outcome.iterations,
            status=outcome.status,
            message=outcome.message,
            solver=opts.solver,
            shooting=problem.shooting,
            closed_loop=self.controller is not None,
            weights={model.output_names[i]: float(w) for i, w in enumerate(weights) if w > 0},
            runs=fits,
            warnings=warnings,
            n_residuals=problem.n_residuals,
            dof=unc["dof"],
            residual_variance=unc["s2"],
            group_variance={f"{k[0]}:{k[1]}": v for k, v in unc["group_var"].items()},
            estimated_initial_states=list(opts.estimate_initial_state),
            evaluations=outcome.evaluations,
            diverged_trials=outcome.diverged_trials,
            compile_time=problem.compile_time,
            solve_time=outcome.solve_time,
            jit=problem.jit,
            cost_history=list(outcome.history),
            per_run=unc["per_run"],
            simulation=self.simulation,
            controller=self.controller,
            objective=opts.objective,
            noise=unc.get("noise"),
            **unc["intervals"],
        )

    def _run_fits(self, problem: Problem, params: ParameterSet, p, runs, weights, z, x0s, finite, warnings,
                  per_run: dict, compiled: Callable[[], dict]) -> list:
        """Every run simulated with the estimate (and, in multiple shooting, segment by segment): its fits.

        ``compiled()`` gives the training runs the compiled chunks simulated (:func:`_compiled_simulations`).

        A run simulates with its own values of the per-run parameters: a
        training run's fitted ones, a validation run's re-estimated ones
        (:func:`pendid.identify.per_run.validation_refits`, added to ``per_run``).
        """
        model = self.model
        val = [r for r in runs if r.role != "train"]
        nx = model.nx
        x0_map = {s.run.name: x0s[k][:nx] for k, s in enumerate(problem.runs)}
        c0_map = {s.run.name: x0s[k][nx:] for k, s in enumerate(problem.runs)}
        run_p = problem.run_parameters(problem.unpack(z)[0])
        loop0s, val_p, val_entries = validation_refits(self, params, p, val, weights, warnings)
        for name, loop0 in loop0s.items():
            if self.options.estimate_initial_state:
                x0_map[name], c0_map[name] = loop0[:nx], loop0[nx:]
        run_p.update(val_p)
        for name, entries in val_entries.items():
            per_run.setdefault(name, {}).update(entries)
        sims = compiled()
        rest = [r for r in runs if r.name not in sims]
        sims.update(simulate_runs(model, p, rest, controller=self.controller, simulation=self.simulation,
                                  x0=x0_map, c0=c0_map if self.controller is not None else None,
                                  run_parameters=run_p))
        seg_outputs: dict[str, np.ndarray] = {}
        if problem.shooting == "multiple" and finite:
            ev = self.outcome_.evaluation  # at z; a Jacobian evaluation has the segments' outputs
            if getattr(ev, "simulated", None) is None:
                ev = problem.evaluate(z, keep_outputs=True)
            for s, ys in zip(problem.runs, ev.simulated):
                full = np.full((s.run.n_samples, model.ny), np.nan)
                full[:, list(s.meas)] = ys
                seg_outputs[s.run.name] = full
        fits: list[RunFit] = []
        for run in runs:
            sim = sims[run.name]
            f, e = output_fits(model, run, sim.y)
            fseg = None
            if run.name in seg_outputs:
                fseg, _ = output_fits(model, run, seg_outputs[run.name])
            if not np.all(np.isfinite(sim.y)):
                warnings.append(
                    f"run {run.name}: simulating the whole run with the identified parameters diverges"
                    + (" (open loop: is the plant unstable? try shooting: multiple)" if self.controller is None else "")
                )
            fits.append(
                RunFit(
                    name=run.name, role=run.role, t=run.t, y=run.y, y_sim=sim.y, u=sim.u,
                    x0=np.asarray(x0_map.get(run.name, run.x0), dtype=float),
                    controller_state=None if self.controller is None else (
                        np.asarray(c0_map[run.name], dtype=float) if run.name in c0_map
                        else controller_initial_state(model, self.controller, run)),
                    measured=tuple(run.measured), output_names=tuple(model.output_names),
                    fit=f, nrmse=e, y_segments=seg_outputs.get(run.name), fit_segments=fseg, series=run.series,
                    parameters=np.asarray(run_p.get(run.name, p), dtype=float),
                )
            )
        return fits


def _in_background(fn: Callable[[], Any], threads: int) -> Callable[[], Any]:
    """``fn()`` on a thread of its own when ``threads > 1``; returns a function that waits and gives its result.

    For compiled-kernel work (which releases the GIL) beside numpy work in the
    calling thread; with one thread ``fn`` runs when its result is asked for.
    An exception of ``fn`` is raised there.
    """
    if threads <= 1:
        return fn
    import threading

    box: dict = {}

    def target() -> None:
        try:
            box["value"] = fn()
        except BaseException as exc:  # re-raised in the caller's thread
            box["error"] = exc

    worker = threading.Thread(target=target, name="pendid-background", daemon=True)
    worker.start()

    def wait():
        worker.join()
        if "error" in box:
            raise box["error"]
        return box["value"]

    return wait


def _compiled_simulations(problem: Problem, z: np.ndarray, finite: bool, ev=None) -> dict:
    """Training runs simulated with the estimate by the problem's compiled chunk functions, where they can be.

    A single-shooting, open-loop training run that measures every output of
    the model: the chunks of its fit simulate it from the fitted initial
    state with its own parameters, the rollout :func:`simulate_runs` would do
    in CasADi's virtual machine (the same discretisation; 20 % of a
    10 000-sample fit there).  ``ev``: an evaluation at ``z`` that has the
    outputs (the fit's last, a Jacobian evaluation), else the residual chunks
    roll the runs out.  Other runs: none (``simulate_runs``).

    Returns
    -------
    dict
        Run name -> :class:`~pendid.simulate.SimulationResult` (``x`` NaN, not kept: the fits use ``y`` and ``u``).
    """
    from pendid.simulate import SimulationResult

    model = problem.model
    if not finite or problem.shooting != "single" or problem.controller is not None:
        return {}
    full = [k for k, s in enumerate(problem.runs) if len(s.meas) == model.ny]
    if not full:
        return {}
    if ev is None or ev.simulated is None:
        ev = problem.evaluate(z, keep_outputs=True)
    out = {}
    for k in full:
        run, y = problem.runs[k].run, ev.simulated[k]
        if not np.all(np.isfinite(y)):
            continue  # a diverging run: simulate_runs says where
        ys = np.empty((run.n_samples, model.ny))
        ys[:, list(problem.runs[k].meas)] = y
        out[run.name] = SimulationResult(t=run.t.copy(), x=np.full((run.n_samples, model.nx), np.nan), y=ys,
                                         u=np.asarray(run.u, dtype=float))
    return out


def _interval_arrays(n_params: int, free_idx, combined: dict, unc, run_names: list[str]) -> dict:
    """The Gauss-Newton and robust intervals of :class:`IdentificationResult`, per model parameter."""
    out: dict = {"interval_lead": unc.lead, "bandwidth": dict(zip(run_names, unc.bandwidth))}
    for key in ("std_gn", "ci95_gn", "std_robust", "ci95_robust"):
        part = combined[key]
        full = np.full((n_params, 2) if key.startswith("ci95") else n_params, np.nan)
        full[free_idx] = part
        out[key] = full
    return out


def config_controller(cfg: "ExperimentConfig", model: PlantModel):
    """The config's controller when ``simulation.closed_loop`` is true (designed at the start parameters), else None."""
    if not cfg.simulation.closed_loop:
        return None
    if cfg.controller is None:
        raise ConfigError("simulation.closed_loop: true needs a controller section")
    from pendid.controllers import build_controller

    p_start = ParameterSet.build(model, parameters=cfg.parameters, preset=cfg.preset, effects=cfg.extensions).values
    return build_controller(cfg.controller, model, p_start)


def identify(cfg: "ExperimentConfig", model: PlantModel, runs: Sequence[Run], **kwargs) -> IdentificationResult:
    """Identify from a config: its ``parameters``, ``preset``, ``identify``, ``controller`` and ``simulation`` sections.

    The controller is put in the loop when ``simulation.closed_loop`` is true
    (its gain designed, if asked, on the model with the start parameters).
    Extra keyword arguments go to :class:`Identifier` (``jit``, ``log``);
    ``executor`` (a :class:`pendid.executor.Executor`) runs the fits of
    ``identify.starts`` and ``identify.bootstrap`` (:mod:`pendid.identify.multistart`)
    and the refits of ``identify.fleet`` (:mod:`pendid.identify.fleet`).
    """
    executor = kwargs.pop("executor", None)
    if cfg.identify.fleet is not None:  # every run refitted alone after the joint fit (pendid.identify.fleet)
        from pendid.identify.fleet import identify_fleet

        return identify_fleet(cfg, model, runs, executor=executor, **kwargs)
    if cfg.identify.starts > 1 or cfg.identify.bootstrap > 0:
        from pendid.identify.multistart import identify_parallel

        return identify_parallel(cfg, model, runs, executor=executor, **kwargs)
    controller = config_controller(cfg, model)
    est = Identifier(
        model,
        parameters=cfg.parameters,
        preset=cfg.preset,
        effects=cfg.extensions,
        options=cfg.identify,
        controller=controller,
        simulation=cfg.simulation,
        **kwargs,
    )
    return est.fit(runs).result_


def _uncertainty(model, problem: Problem, params: ParameterSet, q, ev, units, warnings: list[str]) -> dict:
    """Standard deviations, intervals, covariance and residual variances of the estimate (NaN when not computed).

    ``q`` are the problem's parameter entries (shared, and per-run copies);
    the per-parameter arrays hold a shared parameter's interval and a per-run
    parameter's interval of its mean over the training runs, ``per_run`` each
    copy's (:mod:`pendid.identify.per_run`).  ``ev`` is the evaluation at the
    estimate with its linearisation, or None when it is not finite; problems
    are appended to ``warnings``.  Tied parameters take the at-bound flag of
    their target.
    """
    nq = problem.n_q
    free_idx = params.free_index
    out = {
        "std": np.full(model.np_, np.nan), "ci95": np.full((model.np_, 2), np.nan),
        "at_bound": np.zeros(model.np_, dtype=bool), "cov": np.full((nq, nq), np.nan),
        "corr": np.full((nq, nq), np.nan), "s2": float("nan"), "dof": 0, "group_var": {}, "intervals": {},
    }
    unc = None
    if ev is not None and problem.n_reduced > 0:
        try:
            unc = problem_uncertainty(problem, ev, q, units)
        except (RuntimeError, np.linalg.LinAlgError) as exc:  # singular KKT matrix
            warnings.append(f"parameter covariance not computed: {exc}")
    if unc is not None:
        A = mean_weights(problem)
        combined = combination_intervals(unc, A, A @ q)
        out["std"][free_idx] = combined["std"]
        out["ci95"][free_idx] = combined["ci95"]
        out["intervals"] = _interval_arrays(model.np_, free_idx, combined, unc, [s.run.name for s in problem.runs])
        out["at_bound"][free_idx] = (A > 0) @ unc.at_bound > 0  # a per-run parameter: any copy at a bound
        out["cov"], out["corr"] = unc.covariance, unc.correlation
        out["s2"], out["dof"], out["group_var"] = unc.residual_variance, unc.dof, unc.group_variance
        warnings.extend(unc.warnings)
    out["per_run"] = training_entries(problem, q, unc)
    # tied parameters share the value (and uncertainty) of their target
    for name, target in params.tied.items():
        i, j = model.parameter_index(name), model.parameter_index(target)
        out["at_bound"][i] = out["at_bound"][j]
    return out
