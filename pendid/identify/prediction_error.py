"""Prediction-error identification: maximum likelihood of the extended Kalman filter's innovations.

``identify.objective: prediction_error`` fits the free parameters, and the
noise the filter needs, by maximising the likelihood of the one-step
innovations ``e_k = y_k - h(x[k|k-1])`` of pendid's one EKF
(:class:`pendid.estimate.ekf.ExtendedKalmanFilter`), as CTSM-R does for
grey-box stochastic differential equations (Kristensen, Madsen and
Joergensen 2004)::

    NLL(w) = sum_runs sum_k (e_k' S_k^-1 e_k + log det S_k + m log 2 pi) / 2

with ``S_k = H P[k|k-1] H' + R`` the innovation covariance.  The filter
corrects its state from the measurements at every sample, so an unstable
plant recorded open loop (or under a controller whose input is recorded)
is fitted without simulating it: the objective needs no closed-loop
simulation, and model error that makes a long simulation drift shows as
process noise instead of a diverging residual.

What is estimated: ``w = [q_scaled; log_q; log_r]``, the free parameters
scaled as the simulation error method scales them
(:class:`pendid.identify.parameters.ParameterSet`, the same bounds), the
logarithm of each process-noise diffusion variance ``sigma_i^2``
(``identify.process_noise``: ``Q = diag(sigma^2) dt`` on the named states;
state unit^2/s) and, with ``identify.measurement_noise.free``, of each
measurement variance (``R = diag(exp(log_r))``).  The log scale keeps every
covariance positive; each log-variance is bounded to four decades of
standard deviation either side of its start.

Everything is CasADi: the filter step with the noise as inputs
(:meth:`pendid.estimate.ekf.KalmanFilter.likelihood_step`, SX) is rolled
over each run with ``mapaccum``, the runs' likelihoods summed in
MX; CasADi's AD gives the exact gradient (reverse mode) and the Fisher
information of the innovations (forward mode), which IPOPT
(:func:`pendid.identify.solvers.nlp_solve`) uses as its Hessian: Fisher
scoring, the Gauss-Newton method of a likelihood.  The
covariance of the estimate is the inverse of that Hessian at the optimum
(:mod:`pendid.identify.likelihood_intervals`), restricted to the parameters and noise
terms not at a bound, with the sandwich ``H^-1 J H^-1`` beside it from every
sample's gradient (:meth:`LikelihoodProblem.score_parts`).

The fit % reported stays the simulation fit of the identified model
(:func:`pendid.identify.run_simulation.simulate_runs`, open or closed loop
as the config says) beside the one-step prediction fit of the filter with
the estimated noise (:func:`pendid.identify.likelihood_intervals.prediction_fits`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Sequence

import casadi as ca
import numpy as np

from pendid.config import IdentifyConfig
from pendid.data import Run
from pendid.discretization import Discretization
from pendid.errors import ConfigError
from pendid.compile import compile_copy
from pendid.estimate.ekf import ExtendedKalmanFilter
from pendid.estimate.kalman_step import measured_rows
from pendid.identify.parameters import ParameterEntries, ParameterSet
from pendid.identify.runs import controller_initial_state
from pendid.models.base import PlantModel

__all__ = ["LikelihoodProblem", "LikelihoodEvaluation", "NOISE_DECADES", "NOISE_AT_BOUND", "noise_filters"]

#: each noise standard deviation may move this many decades either side of its start
NOISE_DECADES = 4.0
#: a log-variance this close to its bound counts as at the bound (5 % in standard deviation)
NOISE_AT_BOUND = 0.1


@dataclass
class LikelihoodEvaluation:
    """The likelihood at one decision vector: ``cost = 2 NLL`` (``-2 log L``), the standardised innovations ``r``.

    The solvers read ``cost`` (their objective is ``cost / 2``), ``r`` and
    ``defects`` (none: nothing is continued between segments).
    """

    cost: float
    r: np.ndarray
    defects: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lin: None = None


@dataclass
class _RunFilter:
    """One training run with the filter that predicts it."""

    run: Run
    kf: ExtendedKalmanFilter
    loop0: np.ndarray  # the run's initial state (and the controller's, in closed loop): its simulation


@dataclass
class LikelihoodProblem(ParameterEntries):
    """The prediction-error likelihood of the training runs as a CasADi expression of the decision vector.

    Build with :meth:`build`.  It has the interface the ``nlpsol`` path of
    :func:`pendid.identify.solvers.nlp_solve` uses (``n_z``, ``bounds``,
    ``initial_z``, ``evaluate``, ``nlp_objective``) and the parameter layout of
    :class:`pendid.identify.problem.Problem` (``q_columns``, ``q_free``,
    ``q_names``, ``unpack``, ``run_parameters``), so the identifier reports it
    the same way.
    """

    model: PlantModel
    params: ParameterSet
    runs: list[_RunFilter]
    noise_states: tuple[int, ...]  # model states with process noise
    noise_names: tuple[str, ...]  # "process:<state>" and "measurement:<output>" of the noise entries of w
    noise_units: tuple[str, ...]
    noise0: np.ndarray  # start log-variances of every noise entry
    noise_free: np.ndarray  # bool per noise entry
    measured: tuple[int, ...]  # model outputs with a measurement-noise entry
    shooting: str = "single"
    notes: list[str] = field(default_factory=list)
    compile_time: float = 0.0
    jit_mode: bool | str = "auto"  # compile the run functions unless False
    jit: bool = False  # whether they run as machine code
    q_columns: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=int))
    q_free: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    q_names: tuple[str, ...] = ()
    series: tuple[str, ...] = ()
    _functions: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ build
    @classmethod
    def build(cls, model: PlantModel, params: ParameterSet, runs: Sequence[Run], *, weights: np.ndarray,
              options: IdentifyConfig, controller=None, method: str | None = None,
              substeps: int = 4, jit: bool | str = "auto") -> "LikelihoodProblem":
        """The likelihood of the training ``runs``; ``weights`` (one over each output's noise variance) start ``R``.

        ``jit``: compile the run functions to machine code (True or
        ``"auto"``: they evaluate every sample at every iteration) or not.

        Raises
        ------
        ConfigError
            An option the prediction-error objective does not take, a state
            or output the noise names that the model lacks, a free input delay.
        """
        _check_options(model, params, options)
        disc = Discretization(method, substeps)
        noise_states, sigma_q = _process_noise(model, options)
        measured = tuple(int(i) for i in np.flatnonzero(weights > 0))
        sigma_r = _measurement_noise(model, options, weights, measured)
        names = tuple(f"process:{model.state_names[i]}" for i in noise_states) + tuple(
            f"measurement:{model.output_names[i]}" for i in measured)
        units = tuple(f"{model.states[i].unit}/sqrt(s)" for i in noise_states) + tuple(
            model.outputs[i].unit for i in measured)
        free = np.array([options.process_noise.free] * len(noise_states)
                        + [options.measurement_noise.free] * len(measured), dtype=bool)
        p0 = params.values
        filters = []
        for run in runs:
            if run.irregular:
                raise ConfigError(
                    f"runs.{run.name}: objective prediction_error filters on a fixed sampling period; this run's "
                    f"time stamps jitter by more than 1 % (give the run a dt to resample it)")
            var = {model.output_names[i]: 1.0 / weights[i] for i in measured if model.output_names[i] in run.measured}
            if not var:
                raise ConfigError(f"runs.{run.name}: measures no output the fit weights")
            kf = ExtendedKalmanFilter(model, p0, run.dt, measurement_variance=var, method=disc.method,
                                      substeps=disc.substeps)
            loop0 = np.asarray(run.x0, dtype=float)
            if controller is not None:
                loop0 = np.concatenate([loop0, controller_initial_state(model, controller, run)])
            filters.append(_RunFilter(run, kf, loop0))
        problem = cls(model=model, params=params, runs=filters, noise_states=noise_states, noise_names=names,
                      noise_units=units, noise0=np.log(np.concatenate([sigma_q, sigma_r]) ** 2), noise_free=free,
                      measured=measured, jit_mode=jit)
        problem.q_columns, problem.q_free, problem.q_names, problem.series = params.entries(
            [r.run.series or r.run.name for r in filters])
        return problem

    # ------------------------------------------------------------- layout
    @property
    def n_q(self) -> int:
        return int(self.q_free.size)

    @property
    def n_noise(self) -> int:
        """Free noise entries of ``z`` (log-variances)."""
        return int(np.count_nonzero(self.noise_free))

    @property
    def n_z(self) -> int:
        return self.n_q + self.n_noise

    @property
    def n_reduced(self) -> int:
        return self.n_z

    @property
    def n_residuals(self) -> int:
        """Scalar innovations in the likelihood (measured outputs times samples, over the runs)."""
        return int(sum(r.run.n_samples * len(r.kf.measured) for r in self.runs))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Scaled parameter bounds, and ``NOISE_DECADES`` decades of standard deviation about each noise start."""
        span = 2.0 * NOISE_DECADES * np.log(10.0)
        n0 = self.noise0[self.noise_free]
        return (np.concatenate([self.q_lower / self.q_scale, n0 - span]),
                np.concatenate([self.q_upper / self.q_scale, n0 + span]))

    def initial_z(self) -> np.ndarray:
        return np.concatenate([self.params.q0[self.q_free] / self.q_scale, self.noise0[self.noise_free]])

    def unpack(self, z: np.ndarray) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
        """Physical parameter entries ``q``, each run's initial loop state and its (one) segment start."""
        q = np.asarray(z[: self.n_q], dtype=float) * self.q_scale
        x0s = [r.loop0.copy() for r in self.runs]
        return q, x0s, [x[None, :] for x in x0s]

    def noise(self, z: np.ndarray) -> np.ndarray:
        """Every noise entry's log-variance at ``z`` (the fixed ones at their start)."""
        out = self.noise0.copy()
        out[self.noise_free] = np.asarray(z[self.n_q:], dtype=float)
        return out

    def run_q(self, q: np.ndarray, r: int) -> np.ndarray:
        return np.asarray(q, dtype=float)[self.q_columns[r]]

    def run_parameters(self, q: np.ndarray) -> dict[str, np.ndarray]:
        return {s.run.name: self.params.full(self.run_q(q, r)) for r, s in enumerate(self.runs)}

    # ----------------------------------------------------------- the likelihood
    def _theta_map(self, r: int) -> tuple[np.ndarray, np.ndarray]:
        """Run ``r``'s ``theta = [q; log_q; log_r]`` as ``A z + b`` (its free values, the noise of its outputs)."""
        s = self.runs[r]
        nqn = len(self.noise_states)
        rows = list(range(self.params.n_free)) + list(range(nqn)) + [
            nqn + self.measured.index(i) for i in s.kf.output_rows]
        A = np.zeros((len(rows), self.n_z))
        b = np.zeros(len(rows))
        nf = self.params.n_free
        A[np.arange(nf), self.q_columns[r]] = self.q_scale[self.q_columns[r]]
        free_pos = np.cumsum(self.noise_free) - 1 + self.n_q  # column of each free noise entry
        for k, j in enumerate(rows[nf:], start=nf):
            if self.noise_free[j]:
                A[k, free_pos[j]] = 1.0
            else:
                b[k] = self.noise0[j]
        return A, b

    def _run_functions(self, r: int) -> dict[str, ca.Function]:
        """Run ``r``'s likelihood functions of ``(acc0, Y, U, pb, theta)``: ``nll`` and ``fisher_parts``.

        The filter step rolled over the run with ``mapaccum`` (CasADi), its
        data function inputs (never constants in the code), the gradient by
        reverse-mode AD (the Jacobian of ``nll``, compiled beside it) and the
        derivatives of the innovations and their covariances by forward-mode AD; compiled to machine code unless
        ``jit`` is False (:func:`pendid.compile.compile_copy`, a note and the
        virtual machine when compiling fails).
        """
        s = self.runs[r]
        key = (id(s.kf), s.run.n_samples)
        if key in self._functions:
            return self._functions[key]
        kf, n = s.kf, s.run.n_samples
        step = kf.likelihood_step(self.noise_states)
        nf, nqn, m = self.params.n_free, len(self.noise_states), len(kf.measured)
        acc0 = ca.MX.sym("acc0", step.size1_in(0))
        Y, U = ca.MX.sym("Y", 2 * m, n), ca.MX.sym("U", self.model.nu, n)  # Y: outputs over their mask
        theta = ca.MX.sym("theta", nf + nqn + m)
        pb = ca.MX.sym("pb", self.model.np_)  # the fixed parameters: an input, so the code serves any values
        p = pb + ca.DM(self.params.T) @ theta[:nf]
        ACC, OUT = step.mapaccum(n)(acc0, Y, U, ca.repmat(p, 1, n), ca.repmat(theta[nf: nf + nqn], 1, n),
                                    ca.repmat(theta[nf + nqn:], 1, n))
        nll = ACC[-1, n - 1]
        args, names = [acc0, Y, U, pb, theta], ["acc0", "Y", "U", "pb", "theta"]
        funs = {
            "nll": ca.Function("pe_nll", args, [nll], names, ["nll"]),
            "fisher_parts": ca.Function("pe_fisher_parts", args, [OUT, ca.jacobian(ca.vec(OUT), theta)], names,
                                        ["out", "jac"]),
        }
        if self.jit_mode is not False:
            t0 = time.perf_counter()
            funs = {k: compile_copy(f, notes=self.notes, jacobian=k == "nll") for k, f in funs.items()}
            self.compile_time += time.perf_counter() - t0
            self.jit = self.jit or any(f.class_name() != "MXFunction" for f in funs.values())
        self._functions[key] = funs
        return funs

    def _run_data(self, r: int) -> list[np.ndarray]:
        """Run ``r``'s ``acc0`` (prior state and covariance, no likelihood yet), ``Y``, ``U`` (the plant's input), ``pb``."""
        s = self.runs[r]
        kf = s.kf
        if ("data", r) not in self._functions:
            y = s.run.y[:, kf.output_rows]
            u = kf.plant_input(s.run.u)
            acc0 = np.concatenate([kf.initial_state(s.run.x0), kf.initial_covariance().reshape(-1, order="F"), [0.0]])
            self._functions[("data", r)] = [acc0[:, None], measured_rows(y), np.ascontiguousarray(u.T),
                                            self.params.p_fixed[:, None]]
        return self._functions[("data", r)]

    def nlp_objective(self, w):
        """``f = NLL(w)``, no constraints, and the Fisher information as the Hessian (Fisher scoring).

        The run functions are compiled with their Jacobians (reverse-mode
        AD), so ``nlpsol`` differentiates ``f`` for the exact gradient; the
        Fisher information (:meth:`fisher_information`, forward-mode AD) is
        the expected Hessian of the NLL, positive semi-definite as the
        Gauss-Newton matrix of a least-squares cost is.

        For :func:`pendid.identify.solvers.nlp_solve`; the solvers' cost is ``2 f``.
        """
        f = 0
        for r in range(len(self.runs)):
            A, b = self._theta_map(r)
            data = [ca.DM(d) for d in self._run_data(r)]
            f = f + self._run_functions(r)["nll"](*data, ca.DM(A) @ w + ca.DM(b))
        if "fisher_callback" not in self._functions:  # kept alive with the problem (nlpsol holds a reference)
            self._functions["fisher_callback"] = _FisherInformation(self)
        return f, ca.MX(0, 1), self._functions["fisher_callback"](w)

    def evaluate(self, z: np.ndarray, jacobian: bool = False) -> LikelihoodEvaluation:
        """``2 NLL`` at ``z`` (``jacobian``: unused); ``r`` holds the NLL, for the solvers' finiteness test."""
        total = 0.0
        with np.errstate(all="ignore"):
            try:
                for r in range(len(self.runs)):
                    A, b = self._theta_map(r)
                    total += float(self._run_functions(r)["nll"](*self._run_data(r), A @ np.asarray(z) + b))
            except RuntimeError:  # the filter's step failed (an implicit integrator)
                total = float("nan")
        return LikelihoodEvaluation(cost=2.0 * total, r=np.array([total]))

    def fisher_information(self, z: np.ndarray) -> np.ndarray:
        """The Fisher information of the innovations at ``z`` (scaled variables), shape (n_z, n_z).

        ``I = sum_k de_k' S_k^-1 de_k + tr(S_k^-1 dS_k S_k^-1 dS_k) / 2`` over
        every sample of every training run (Gaussian innovations; Astroem
        1980, Kristensen et al. 2004), the derivatives ``de_k``, ``dS_k`` of
        the innovations and their covariances from CasADi's forward AD.
        """
        return self.score_parts(z)[1]

    def score_parts(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every sample's gradient of the NLL and the Fisher information at ``z`` (scaled variables).

        From the same forward-AD derivatives ``de_k``, ``dS_k`` as the Fisher
        information, the gradient of sample ``k``'s term
        ``(e' S^-1 e + log det S) / 2`` is
        ``e' S^-1 de - e' S^-1 dS S^-1 e / 2 + tr(S^-1 dS) / 2``; their sum is
        the gradient of the NLL, their outer products the information's other
        estimate (the sandwich's middle, and the score tests of
        :mod:`pendid.diagnose.likelihood`).  A masked output contributes
        nothing (its innovation and derivatives are zero, its variance one).

        Returns
        -------
        gradients : ndarray, shape (N, n_z)
            One row per sample of every training run, in run order.
        information : ndarray, shape (n_z, n_z)
        """
        info = np.zeros((self.n_z, self.n_z))
        rows = []
        for r in range(len(self.runs)):
            A, b = self._theta_map(r)
            out, jac = self._run_functions(r)["fisher_parts"](*self._run_data(r), A @ z + b)
            m = len(self.runs[r].kf.measured)
            n = self.runs[r].run.n_samples
            out = np.asarray(out, dtype=float)
            J = np.asarray(jac, dtype=float).reshape(n, m + m * m, -1) @ A  # (n, m + m^2, n_z)
            S = out[m:].T.reshape(n, m, m)  # symmetric: the order of vec(S) does not matter
            e = out[:m].T  # (n, m)
            Si = np.linalg.inv(S)
            de, dS = J[:, :m, :], J[:, m:, :].reshape(n, m, m, -1)
            info += np.einsum("kia,kij,kjb->ab", de, Si, de)
            X = np.einsum("kij,kjla->kila", Si, dS)  # S^-1 dS_a
            info += 0.5 * np.einsum("kija,kjib->ab", X, X)
            a = np.einsum("ki,kij->kj", e, Si)  # e' S^-1
            rows.append(np.einsum("kj,kja->ka", a, de) - 0.5 * np.einsum("ki,kija,kj->ka", a, dS, a)
                        + 0.5 * np.einsum("kiia->ka", X))
        grads = np.vstack(rows) if rows else np.zeros((0, self.n_z))
        return grads, 0.5 * (info + info.T)

    def filters(self, z: np.ndarray, runs: Sequence[Run]) -> dict[str, ExtendedKalmanFilter]:
        """Run name -> the filter with the estimate's parameters and noise at ``z`` (for its predictions)."""
        q, _, _ = self.unpack(z)
        std = dict(zip(self.noise_names, np.exp(0.5 * self.noise(z))))
        p = self.params.full(q)  # shared parameters only (per_run is refused)
        kf = self.runs[0].kf
        return noise_filters(self.model, p, std, runs, method=kf.method, substeps=kf.substeps)


def noise_filters(model: PlantModel, p: np.ndarray, noise: dict[str, float], runs: Sequence[Run], *,
                  method: str, substeps: int) -> dict[str, ExtendedKalmanFilter]:
    """Run name -> the filter of the likelihood with parameters ``p`` and noise standard deviations ``noise``.

    ``noise`` maps ``process:<state>`` to a diffusion standard deviation
    (state unit/sqrt(s); per sample the variance ``sigma^2 dt``) and
    ``measurement:<output>`` to a measurement standard deviation (output
    unit), as ``result.json``'s ``noise`` holds them.  A run that measures
    none of the noise's outputs, or whose time stamps jitter, has no filter.
    """
    out = {}
    for run in runs:
        var = {name.split(":", 1)[1]: float(s) ** 2 for name, s in noise.items()
               if name.startswith("measurement:") and name.split(":", 1)[1] in run.measured}
        if not var or run.irregular:
            continue
        qvar = {name.split(":", 1)[1]: float(s) ** 2 * run.dt for name, s in noise.items()
                if name.startswith("process:")}
        out[run.name] = ExtendedKalmanFilter(model, p, run.dt, measurement_variance=var, process_variance=qvar,
                                             method=method, substeps=substeps)
    return out


def _check_options(model: PlantModel, params: ParameterSet, options: IdentifyConfig) -> None:
    """Refuse what the prediction-error objective does not do, naming the key."""
    if options.shooting != "single":
        raise ConfigError("identify.shooting: objective prediction_error filters every run whole (no segments to "
                          f"shoot); remove shooting: {options.shooting}")
    if options.estimate_initial_state:
        raise ConfigError("identify.estimate_initial_state: objective prediction_error estimates the state with the "
                          "filter from its prior; remove estimate_initial_state")
    if params.per_run:
        raise ConfigError(f"parameters.{params.per_run[0]}.per_run: not available with objective prediction_error")
    delay = model.input_delay
    if delay is not None and delay in params.free:
        raise ConfigError(f"parameters.{delay}.free: objective prediction_error takes the input delay fixed")


def _process_noise(model: PlantModel, options: IdentifyConfig) -> tuple[tuple[int, ...], np.ndarray]:
    """States with process noise and their start diffusion standard deviations (state unit/sqrt(s))."""
    initial = options.process_noise.initial
    if isinstance(initial, dict):
        for name in initial:
            if name not in model.state_names:
                raise ConfigError(f"identify.process_noise.initial.{name}: model {model.name} has no state {name!r} "
                                  f"(have: {', '.join(model.state_names)})")
        idx = tuple(i for i, n in enumerate(model.state_names) if n in initial)
        return idx, np.array([float(initial[model.state_names[i]]) for i in idx])
    return tuple(range(model.nx)), np.full(model.nx, float(initial))


def _measurement_noise(model: PlantModel, options: IdentifyConfig, weights: np.ndarray,
                       measured: tuple[int, ...]) -> np.ndarray:
    """Start measurement standard deviation of every weighted output: ``1/sqrt(weight)``, or as configured."""
    initial = options.measurement_noise.initial
    sigma = np.array([1.0 / np.sqrt(weights[i]) for i in measured])
    if isinstance(initial, dict):
        for name, value in initial.items():
            i = model.output_names.index(name) if name in model.output_names else -1
            if i not in measured:
                have = ", ".join(model.output_names[j] for j in measured)
                raise ConfigError(f"identify.measurement_noise.initial.{name}: not an output the fit measures "
                                  f"(have: {have})")
            sigma[measured.index(i)] = float(value)
    return sigma


class _FisherInformation(ca.Callback):
    """``w -> fisher_information(w)`` as a CasADi function (the ``nlpsol`` Hessian of the likelihood)."""

    def __init__(self, problem: LikelihoodProblem):
        ca.Callback.__init__(self)
        self.problem = problem
        self.construct("pe_fisher_information", {})

    def get_n_in(self) -> int:
        return 1

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int):
        return ca.Sparsity.dense(self.problem.n_z, 1)

    def get_sparsity_out(self, i: int):
        return ca.Sparsity.dense(self.problem.n_z, self.problem.n_z)

    def eval(self, arg):
        return [ca.DM(self.problem.fisher_information(np.array(arg[0], dtype=float).ravel()))]
