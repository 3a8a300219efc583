"""The result of an identification: parameters, uncertainty, fits, and why the solver stopped."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pendid.io import json_number as _num
from pendid.metrics import fit_percent, nrmse

__all__ = ["RunFit", "IdentificationResult"]


@dataclass
class RunFit:
    """Measured and simulated signals of one run, and its fit.

    Attributes
    ----------
    name, role : str
        Run name and ``train`` or ``validation``.
    t : ndarray, shape (N,)
        Time in s.
    y : ndarray, shape (N, ny)
        Measured outputs (NaN columns: not measured).
    y_sim : ndarray, shape (N, ny)
        Outputs simulated over the whole run from ``x0`` with the identified
        parameters (open loop, or closed loop with the controller).
    u : ndarray, shape (N, nu)
        Input that drove the simulated plant (the recorded input in open
        loop, the simulated controller output in closed loop).
    x0 : ndarray, shape (nx,)
        Initial state used (estimated where asked).
    measured : tuple of str
        Names of the outputs measured in this run.
    fit : dict
        Output name -> fit percent (seed 002 eq. A2); NaN if the simulation diverged.
    nrmse : dict
        Output name -> NRMSE.
    controller_state : ndarray or None
        Closed loop: the controller's state at the first sample (estimated
        with the initial state, or from a warm-up).
    y_segments : ndarray, shape (N, ny) or None
        Multiple shooting (training runs): the outputs of the segment-wise
        simulations at the optimum, each segment from its own start state.
    fit_segments : dict or None
        Fit percent of ``y_segments``.
    series : str
        The recorded run this one is a piece of (config ``split``; its own
        name otherwise): fits are reported per series.
    parameters : ndarray, shape (np,) or None
        The full parameter vector this run was simulated with (its own values
        of the parameters fitted per run).
    y_initial : ndarray, shape (N, ny) or None
        Outputs simulated with the starting parameters (``initial``) from the
        run's configured initial state (:meth:`IdentificationResult.simulate_start`);
        None until simulated.
    """

    name: str
    role: str
    t: np.ndarray
    y: np.ndarray
    y_sim: np.ndarray
    u: np.ndarray
    x0: np.ndarray
    measured: tuple[str, ...]
    output_names: tuple[str, ...]
    fit: dict[str, float]
    nrmse: dict[str, float]
    controller_state: np.ndarray | None = None
    y_segments: np.ndarray | None = None
    fit_segments: dict[str, float] | None = None
    series: str = ""
    parameters: np.ndarray | None = None
    y_initial: np.ndarray | None = None
    #: objective prediction_error: output -> fit percent of the filter's one-step predictions
    fit_prediction: dict[str, float] | None = None

    @property
    def residual(self) -> np.ndarray:
        """``y - y_sim``, shape (N, ny)."""
        return self.y - self.y_sim

    @property
    def diverged(self) -> bool:
        return not bool(np.all(np.isfinite(self.y_sim)))


@dataclass
class IdentificationResult:
    """Everything an identification produced (``pendid identify`` writes it as result.json).

    Per-parameter arrays (``values``, ``nominal``, ``initial``, ``lower``,
    ``upper``, ``std``, ``ci95``, ``at_bound``, ``free``) have one entry per
    model parameter, model order; ``std`` and ``ci95`` are NaN for parameters
    that were not estimated.  ``covariance`` and ``correlation`` are over the
    parameter entries the fit estimated (``covariance_names`` order: the free
    parameters, ``free_names``, each per-run one once per training run), Gauss-Newton.

    Two intervals (:mod:`pendid.identify.uncertainty`): ``std_gn`` /
    ``ci95_gn`` from the Gauss-Newton covariance (white residuals, right
    model) and ``std_robust`` / ``ci95_robust`` from the HAC sandwich (holds
    under misspecification and correlated residuals; ``bandwidth``: its
    Bartlett bandwidth per training run, samples).  ``std`` and ``ci95`` are
    the one named by ``interval_lead`` (``robust`` whenever it was computed).

    Parameters fitted per run (``per_run: true``): ``values`` (and ``std``,
    ``ci95``) hold the mean over the training runs and its interval;
    ``per_run`` holds each series' own value, ``{name: {series: {role,
    value, std, ci95, std_gn, ci95_gn, std_robust, ci95_robust, at_bound}}}``
    (validation series: re-estimated with the shared parameters fixed,
    :mod:`pendid.identify.per_run`), and ``covariance_names`` names every copy
    ``name[series]``.
    """

    model: str
    parameter_names: list[str]
    units: list[str]
    values: np.ndarray
    nominal: np.ndarray
    initial: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    free: np.ndarray
    tied: dict[str, str]
    std: np.ndarray
    ci95: np.ndarray
    at_bound: np.ndarray
    free_names: list[str]
    covariance: np.ndarray
    correlation: np.ndarray
    cost: float
    initial_cost: float
    iterations: int
    status: str
    message: str
    solver: str
    shooting: str
    closed_loop: bool
    weights: dict[str, float]
    runs: list[RunFit]
    warnings: list[str] = field(default_factory=list)
    n_residuals: int = 0
    dof: int = 0
    residual_variance: float = float("nan")
    group_variance: dict = field(default_factory=dict)
    estimated_initial_states: list[str] = field(default_factory=list)
    evaluations: int = 0
    diverged_trials: int = 0
    compile_time: float = 0.0
    solve_time: float = 0.0
    jit: bool = False
    cost_history: list[float] = field(default_factory=list)
    std_gn: np.ndarray | None = None
    ci95_gn: np.ndarray | None = None
    std_robust: np.ndarray | None = None
    ci95_robust: np.ndarray | None = None
    interval_lead: str = "gauss_newton"
    bandwidth: dict[str, int] = field(default_factory=dict)
    per_run: dict[str, dict[str, dict]] = field(default_factory=dict)
    covariance_names: list[str] | None = None  # rows of covariance/correlation (default: free_names)
    #: ``identify.objective``: ``simulation_error`` or ``prediction_error`` (:mod:`pendid.identify.prediction_error`)
    objective: str = "simulation_error"
    #: prediction error: every noise standard deviation, ``name -> {value, ci95, unit, free, at_bound}``
    noise: dict | None = None
    #: ``identify.starts`` > 1: the starts' fits and optima (:mod:`pendid.identify.multistart`)
    multistart: dict | None = None
    #: ``identify.bootstrap`` > 0: the refits' intervals (:mod:`pendid.identify.bootstrap`)
    bootstrap: dict | None = None
    #: ``identify.fleet``: every run refitted alone, and the population (:mod:`pendid.identify.fleet`)
    fleet: dict | None = None
    #: the identified PlantModel (set by :func:`pendid.api.identify`): units in figures, reports without a config
    plant: Any = field(default=None, repr=False, compare=False)
    #: the runs it was fitted and validated on (set by :func:`pendid.api.identify`), for :func:`pendid.write_report`
    fitted_runs: list = field(default_factory=list, repr=False, compare=False)
    #: the SimulationConfig and the controller it was fitted with (set by the Identifier), for :meth:`simulate_start`
    simulation: Any = field(default=None, repr=False, compare=False)
    controller: Any = field(default=None, repr=False, compare=False)

    # --------------------------------------------------------------- access
    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def entry_names(self) -> list[str]:
        """Names of the rows of ``covariance`` and ``correlation``: ``free_names``, a per-run one as ``name[run]``."""
        return list(self.free_names if self.covariance_names is None else self.covariance_names)

    def value(self, name: str, run: str | None = None) -> float:
        """Identified (or fixed) value of parameter ``name``; with ``run``, that run's own value of a per-run one.

        Without ``run`` a per-run parameter gives its mean over the training runs.
        """
        if run is not None and name in self.per_run:
            rf = self.run(run)
            return float(self.per_run[name][rf.series or rf.name]["value"])
        return float(self.values[self.parameter_names.index(name)])

    def _per_run_entry(self, name: str) -> dict:
        """The result.json ``per_run`` entry of a per-run parameter: series -> value and intervals."""
        out = {}
        for series, e in self.per_run[name].items():
            out[series] = {"role": e["role"], "value": _num(e["value"])}
            for key in ("std", "ci95", "std_gn", "ci95_gn", "std_robust", "ci95_robust"):
                v = e[key]
                out[series][key] = [_num(v[0]), _num(v[1])] if key.startswith("ci95") else _num(v)
            out[series]["at_bound"] = bool(e["at_bound"])
        return out

    def parameter(self, name: str) -> dict:
        """The result.json entry of one parameter."""
        i = self.parameter_names.index(name)
        free = bool(self.free[i])
        entry = {
            "value": _num(self.values[i]),
            "std": _num(self.std[i]) if free else None,
            "ci95": [_num(self.ci95[i, 0]), _num(self.ci95[i, 1])] if free else None,
            **self._interval_entries(i, free),
            "lower": _num(self.lower[i]),
            "upper": _num(self.upper[i]),
            "nominal": _num(self.nominal[i]),
            "initial": _num(self.initial[i]),
            "free": free,
            "at_bound": bool(self.at_bound[i]),
            "unit": self.units[i],
        }
        if name in self.tied:
            entry["tied_to"] = self.tied[name]
        if name in self.per_run:
            entry["value_is"] = "mean over the training runs"
            entry["per_run"] = self._per_run_entry(name)
        return entry

    def _interval_entries(self, i: int, free: bool) -> dict:
        """``std_gn``, ``ci95_gn``, ``std_robust``, ``ci95_robust`` of parameter ``i`` (None where not estimated)."""
        out = {}
        for kind in ("gn", "robust"):
            std, ci = getattr(self, f"std_{kind}"), getattr(self, f"ci95_{kind}")
            ok = free and std is not None
            out[f"std_{kind}"] = _num(std[i]) if ok else None
            out[f"ci95_{kind}"] = [_num(ci[i, 0]), _num(ci[i, 1])] if ok else None
        return out

    def intervals(self) -> dict:
        """The result.json ``intervals`` entry: which interval leads, and what each one is."""
        if self.interval_lead == "likelihood":
            return {"lead": "likelihood", "ci95_likelihood": "prediction error: the inverse Fisher information of the "
                    "filter's innovations (maximum likelihood), entries at a bound held",
                    "ci95_robust": "sandwich H^-1 J H^-1: H the Fisher information, J the outer products of each "
                    "sample's gradient of the likelihood; holds when the model or its noise is misspecified"}
        return {
            "lead": self.interval_lead,
            "ci95_gn": "Gauss-Newton: s_g^2 (J^T J)^-1 per (run, output) group; assumes white residuals and a right model",
            "ci95_robust": "HAC sandwich: Newey-West over each run's score contributions, Bartlett kernel, Andrews' "
                           "AR(1) bandwidth; holds under misspecification and correlated residuals",
            "bandwidth": {k: int(v) for k, v in self.bandwidth.items()},
        }

    def run(self, name: str) -> RunFit:
        for r in self.runs:
            if r.name == name:
                return r
        raise KeyError(f"no run named {name!r} (have: {', '.join(r.name for r in self.runs)})")

    def _per_series(self, metric, signal: str = "y_sim") -> dict[str, dict[str, dict[str, float]]]:
        """Role -> series -> output -> ``metric(y, simulated)`` over the series' pieces together.

        ``signal``: the RunFit attribute holding the simulation (``y_sim``, ``y_initial``).
        """
        groups: dict[str, list[RunFit]] = {}
        for r in self.runs:
            groups.setdefault(r.series or r.name, []).append(r)
        out: dict[str, dict[str, dict[str, float]]] = {"train": {}, "validation": {}}
        for series, pieces in groups.items():
            if len(pieces) == 1 and signal == "y_sim":
                per = dict(pieces[0].fit if metric is fit_percent else pieces[0].nrmse)
            else:
                per = {}
                for name in pieces[0].fit:
                    i = pieces[0].output_names.index(name)
                    y = np.concatenate([r.y[:, i] for r in pieces])
                    ys = np.concatenate([getattr(r, signal)[:, i] for r in pieces])
                    with np.errstate(all="ignore"):
                        per[name] = float(metric(y, ys))
            out.setdefault(pieces[0].role, {})[series] = per
        return out

    @property
    def fit(self) -> dict[str, dict[str, dict[str, float]]]:
        """``{"train": {run: {output: percent}}, "validation": {...}}``; a split run's pieces count as one run."""
        return self._per_series(fit_percent)

    @property
    def nrmse(self) -> dict[str, dict[str, dict[str, float]]]:
        """Like :attr:`fit`, with the NRMSE."""
        return self._per_series(nrmse)

    @property
    def initial_fit(self) -> dict[str, dict[str, dict[str, float]]] | None:
        """Like :attr:`fit`, of the starting model (``initial`` parameters); None until :meth:`simulate_start`."""
        if not self.runs or any(r.y_initial is None for r in self.runs):
            return None
        return self._per_series(fit_percent, "y_initial")

    def simulate_start(self, model, runs) -> bool:
        """Simulate every run with the starting parameters (``initial``), once; sets each run's ``y_initial``.

        The same simulation as the identified one (:func:`pendid.identify.estimator.simulate_runs`,
        with the integrator and the controller the fit used), from each run's
        configured initial state.  Returns False, simulating nothing, when the
        result was fitted in closed loop but does not hold its controller.

        Parameters
        ----------
        model : PlantModel
            The identified model.
        runs : sequence of Run
            The runs it was fitted and validated on (names as in :attr:`runs`).
        """
        from pendid.identify.estimator import simulate_runs

        if self.closed_loop and self.controller is None:
            return False
        wanted = [run for run in runs if any(rf.name == run.name and rf.y_initial is None for rf in self.runs)]
        if wanted:
            sims = simulate_runs(model, self.initial, wanted, controller=self.controller, simulation=self.simulation)
            for rf in self.runs:
                if rf.name in sims:
                    rf.y_initial = sims[rf.name].y
        return self.initial_fit is not None

    # ------------------------------------------------------------ notebook
    def to_dataframe(self):
        """The parameter table as a pandas DataFrame, one row per model parameter.

        Columns: ``value``, ``unit``, ``free``, ``std``, ``ci95_low``, ``ci95_high``
        (NaN where not estimated), ``nominal``, ``initial``, ``lower``, ``upper``, ``at_bound``.
        """
        import pandas as pd

        ci = np.asarray(self.ci95, dtype=float).reshape(len(self.parameter_names), 2)
        return pd.DataFrame(
            {
                "value": np.asarray(self.values, dtype=float),
                "unit": list(self.units),
                "free": np.asarray(self.free, dtype=bool),
                "std": np.asarray(self.std, dtype=float),
                "ci95_low": ci[:, 0],
                "ci95_high": ci[:, 1],
                "nominal": np.asarray(self.nominal, dtype=float),
                "initial": np.asarray(self.initial, dtype=float),
                "lower": np.asarray(self.lower, dtype=float),
                "upper": np.asarray(self.upper, dtype=float),
                "at_bound": np.asarray(self.at_bound, dtype=bool),
            },
            index=pd.Index(list(self.parameter_names), name="parameter"),
        )

    def per_run_dataframe(self):
        """The per-run parameters as a pandas DataFrame, one row per (parameter, run).

        Columns: ``role``, ``value``, ``std``, ``ci95_low``, ``ci95_high``, ``at_bound``
        (the lead interval, :attr:`interval_lead`).
        """
        import pandas as pd

        rows, index = [], []
        for name, per in self.per_run.items():
            for series, e in per.items():
                index.append((name, series))
                rows.append({"role": e["role"], "value": e["value"], "std": e["std"], "ci95_low": e["ci95"][0],
                             "ci95_high": e["ci95"][1], "at_bound": e["at_bound"]})
        return pd.DataFrame(rows, index=pd.MultiIndex.from_tuples(index, names=["parameter", "run"]),
                            columns=["role", "value", "std", "ci95_low", "ci95_high", "at_bound"])

    def compare(self, run: str | None = None):
        """Measured against simulated outputs of one run (default: the first), fit % in the legend.

        Returns the matplotlib figure (:func:`pendid.plotting.plot_measured_vs_simulated`).
        """
        from pendid import plotting

        rf = self.runs[0] if run is None else self.run(run)
        names = list(rf.output_names)
        plant = self.plant
        units = [s.unit for s in plant.outputs] if plant is not None else [""] * len(names)
        label = "simulated (identified)"
        return plotting.plot_measured_vs_simulated(
            rf.t, rf.y, {label: rf.y_sim}, names, units, title=f"{self.model}: {rf.name}", u=rf.u,
            input_names=list(plant.input_names) if plant is not None else [f"u{j}" for j in range(rf.u.shape[1])],
            input_units=[s.unit for s in plant.inputs] if plant is not None else [""] * rf.u.shape[1],
            role="training" if rf.role == "train" else "validation", fits={label: rf.fit},
        )

    # ----------------------------------------------------------------- JSON
    def to_dict(self) -> dict:
        """JSON-ready dict with the result.json fields (NaN and inf as null)."""

        def table(d):
            return {role: {run: {k: _num(v) for k, v in outs.items()} for run, outs in runs.items()} for role, runs in d.items()}

        out = {
            "model": self.model,
            "parameters": {name: self.parameter(name) for name in self.parameter_names},
            "fit": table(self.fit),
            "nrmse": table(self.nrmse),
            "cost": _num(self.cost),
            "initial_cost": _num(self.initial_cost),
            "iterations": int(self.iterations),
            "status": self.status,
            "message": self.message,
            "solver": self.solver,
            "shooting": self.shooting,
            "closed_loop": self.closed_loop,
            "weights": {k: _num(v) for k, v in self.weights.items()},
            "intervals": self.intervals(),
            "correlation": {
                "parameters": self.entry_names,
                "matrix": [[_num(v) for v in row] for row in np.atleast_2d(self.correlation)] if self.free_names else [],
            },
            "warnings": list(self.warnings),
            "n_residuals": int(self.n_residuals),
            "dof": int(self.dof),
            "residual_variance": _num(self.residual_variance),
            "initial_states": {
                r.name: {
                    "x0": [_num(v) for v in r.x0],
                    "estimated": list(self.estimated_initial_states),
                    **({"controller_state": [_num(v) for v in r.controller_state]}
                       if r.controller_state is not None else {}),
                }
                for r in self.runs
            },
            "timing": {
                "compile_s": _num(self.compile_time),
                "solve_s": _num(self.solve_time),
                "jit": bool(self.jit),
                "evaluations": int(self.evaluations),
                "diverged_trials": int(self.diverged_trials),
            },
        }
        initial_fit = self.initial_fit
        if initial_fit is not None:
            out["initial_fit"] = table(initial_fit)
        if self.multistart is not None:
            out["multistart"] = self.multistart
        if self.bootstrap is not None:
            out["bootstrap"] = self.bootstrap
        if self.fleet is not None:
            out["fleet"] = self.fleet
        if self.objective != "simulation_error":
            out["objective"] = self.objective
            out["noise"] = self.noise
            out["fit_prediction"] = {r.name: {k: _num(v) for k, v in r.fit_prediction.items()}
                                     for r in self.runs if r.fit_prediction is not None}
        seg = {r.name: {k: _num(v) for k, v in r.fit_segments.items()} for r in self.runs if r.fit_segments is not None}
        if seg:
            out["fit_segments"] = seg
        return out

    def to_json(self, indent: int | None = 2) -> str:
        """:meth:`to_dict` as JSON text."""
        return json.dumps(self.to_dict(), indent=indent)

    def summary(self) -> str:
        """A plain-text parameter table and fit table."""
        lines = [f"{self.model}: {self.solver} ({self.shooting} shooting) — {self.status}, "
                 f"{self.iterations} iterations, cost {self.cost:.6g}"]
        lead = {"robust": "robust", "likelihood": "likelihood"}.get(self.interval_lead, "Gauss-Newton")
        lines.append(f"{'parameter':>12} {'value':>12} {'std':>10} {'ci95 (' + lead + ')':>25}  free")
        for i, name in enumerate(self.parameter_names):
            ci = f"[{self.ci95[i, 0]:.4g}, {self.ci95[i, 1]:.4g}]" if self.free[i] else ""
            sd = f"{self.std[i]:.3g}" if self.free[i] else ""
            flag = ("yes" if self.free[i] else ("tied" if name in self.tied else "")) + (" at bound" if self.at_bound[i] else "")
            flag += " (per run: mean over the training runs)" if name in self.per_run else ""
            lines.append(f"{name:>12} {self.values[i]:>12.6g} {sd:>10} {ci:>25}  {flag}")
            for series, e in self.per_run.get(name, {}).items():
                label = f"[{series}]"
                ci = f"[{e['ci95'][0]:.4g}, {e['ci95'][1]:.4g}]"
                lines.append(f"{label:>12} {e['value']:>12.6g} {e['std']:>10.3g} {ci:>25}  {e['role']}"
                             + (" at bound" if e["at_bound"] else ""))
        for role, table in self.fit.items():
            for name, per in table.items():
                fits = ", ".join(f"{k} {v:.1f} %" for k, v in per.items())
                lines.append(f"{role:>10} {name}: {fits}")
        lines.extend(f"warning: {w}" for w in self.warnings)
        return "\n".join(lines)
