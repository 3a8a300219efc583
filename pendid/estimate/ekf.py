"""Extended and linear Kalman filters built from a plant model's own CasADi expressions.

Filter
------
A discrete-time extended Kalman filter (EKF) whose prediction is the model's
own zero-order-hold step ``x[k+1] = F(x[k], u[k], p)``
(:func:`pendid.discretization.fixed_step`: RK4 with sub-steps, or an implicit
integrator for stiff models) and whose Jacobians ``A = dF/dz``,
``G = dF/du`` and ``H = dh/dz`` come from CasADi's automatic differentiation of
that step and of the output map ``h``.  Nothing is differentiated by hand.

The filtered state ``z`` is the model state, optionally augmented with input
disturbances and parameters (random walks); what is filtered and with which
noise (``R``, ``Q``, ``Sigma_u``, ``P0``) is :mod:`pendid.estimate.augmentation`.

Sample convention (that of :mod:`pendid.simulate`): ``y[k] = h(x[k]) + v[k]``,
``u[k]`` acts on ``[t_k, t_k + dt)``.  The filter starts from the prior
``z[0|-1] = z0``, ``P[0|-1] = P0`` and, at every sample ``k``,

1. *update* with ``y[k]``: innovation ``e = y - h(z[k|k-1])``,
   ``S = H P H' + R``, gain ``K = P H' S^-1``, ``z[k|k] = z + K e``,
   ``P[k|k] = (I - K H) P (I - K H)' + K R K'`` (Joseph form: stays symmetric
   positive semi-definite), normalised innovation squared
   ``NIS = e' S^-1 e`` (chi-square with ``m`` = number of measured outputs
   degrees of freedom when the filter is consistent);
2. *predict* with ``u[k]``: ``z[k+1|k] = F_aug(z[k|k], u[k])``,
   ``P[k+1|k] = A P A' + Q + G Sigma_u G'``.

Whole run inside CasADi
-----------------------
One filter step is one CasADi ``Function`` of
``([z; vec(P)], y[k], u[k], p) -> ([z; vec(P)] next, per-sample outputs)``
(the covariance travels flattened beside the state);
:meth:`KalmanFilter.run_function` rolls it over a run with ``fold`` (CasADi's
``mapaccum`` keeping the last accumulator), so a run is one CasADi call, or
one per :data:`CHUNK` samples for longer runs; no Python call per sample.
The call reads and writes numpy arrays in place (:func:`pendid.compile.evaluate`).  With
``jit=True`` the step is compiled to machine code first
(:func:`pendid.compile.compile_copy`).

Smoother
--------
:meth:`KalmanFilter.smooth` runs the filter and then the Rauch-Tung-Striebel
backward pass (:func:`pendid.estimate.kalman_step.rts_backward`): every
estimate then uses the whole run, before and after it, and a random-walk
state (a parameter, an input disturbance, the force a joint lacks,
:class:`JointForce`) no longer lags behind what it tracks.

Likelihood
----------
:meth:`KalmanFilter.likelihood_step` is the same step with the noise as
inputs and the innovations' negative log-likelihood accumulated: the
prediction-error objective of :mod:`pendid.identify.prediction_error`.

Linear filter
-------------
:class:`~pendid.estimate.linear_kf.LinearKalmanFilter` is this filter on the
first-order expansion of ``F`` and ``h`` at an equilibrium (seeds 002
section 4.3.2 and 004 section 2).
"""

from __future__ import annotations

import dataclasses
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from pendid.compile import compile_copy, evaluate
from pendid.delay import delayed_inputs
from pendid.discretization import Discretization, fixed_step
from pendid.errors import ConfigError, DataError
from pendid.estimate.augmentation import (
    AugmentedParameter,
    InputDisturbance,
    JointForce,
    augmented_model,
    force_parameters,
    forced_model,
    augmented_names,
    check_augmentation,
    direct_states,
    input_variances,
    prior_variances,
    process_covariance,
)
from pendid.estimate.kalman_step import kalman_step, likelihood_step, measured_rows, rts_backward
from pendid.estimate.noise import positive_variances
from pendid.estimate.result import FilterResult
from pendid.models.base import PlantModel

__all__ = [
    "CHUNK",
    "AugmentedParameter",
    "InputDisturbance",
    "JointForce",
    "KalmanFilter",
    "ExtendedKalmanFilter",
    "FilterResult",
    "rts_backward",
]


#: Largest number of samples filtered by one CasADi call.  Longer runs are cut
#: into chunks of this size, the filter's state carried across.  Building a
#: ``mapaccum`` of 100 000 or more steps takes seconds with CasADi 3.8
#: (measured: 0.4 s for 99 999 steps of the Furuta filter, 4.9 s for 100 000),
#: below that a fraction of a second.
CHUNK = 50_000


class KalmanFilter:
    """A Kalman filter on a plant model's discretised step; base of the EKF and the linear KF.

    Parameters
    ----------
    model : PlantModel
    p : array, shape (np,)
        Parameter values (preset, identified ``result.json``, ...).
    dt : float
        Sampling period in s.
    measurement_variance : mapping output name -> float
        Variance of each measured output, in the output's unit squared; the
        outputs named are the ones the filter uses, in the model's output
        order (:func:`pendid.estimate.noise.encoder_variance`).
    process_variance : mapping state name -> float, optional
        Per-sample variance added to the model state's prediction (unit^2).
    input_variance : mapping input name -> float, optional
        Variance per sample of white zero-order-hold noise on an input
        (input unit^2); enters as ``G Sigma_u G'`` with ``G = dF/du``.
    parameters : sequence of AugmentedParameter
        Parameters estimated alongside the states.
    disturbances : sequence of InputDisturbance
        Additive input disturbances estimated alongside the states.
    forces : sequence of JointForce
        Generalised forces the model lacks, one per joint named, estimated
        alongside the states as random walks (``force_<joint>``): the
        filter's :attr:`model` is then the rig with these forces added
        (:func:`pendid.estimate.augmentation.forced_model`) and ``p`` is
        extended by their initial values.
    method : {"rk4", "collocation", "cvodes"}, optional
        Integrator of the step (default: :func:`pendid.discretization.default_method`).
    substeps : int
        Integrator steps per sample.
    jit : bool
        Compile the filter step to machine code with the system's C compiler
        (:func:`pendid.compile.compile_copy`); 5 to 8 times faster per sample on the
        Furuta filter (``scripts/bench_ekf.py``), at a compile time of 0.2 to
        1 s.

    Attributes
    ----------
    names, units : tuple of str
        Filtered states: model states, ``d_<input>`` disturbances, augmented
        parameters, then the ``force_<joint>`` forces.
    nz : int
        Number of filtered states.
    measured : tuple of str
        Outputs the filter uses, in the order of its measurement columns.
    R, Q : ndarray
        Measurement covariance (m x m) and constant per-sample process
        covariance (nz x nz, random walks included; the input noise term
        ``G Sigma_u G'`` is added at every step).
    input_variance : ndarray, shape (nu,)
        Per-sample variance of the input noise.
    """

    kind = "kf"

    def __init__(
        self,
        model: PlantModel,
        p: Sequence[float],
        dt: float,
        *,
        measurement_variance: Mapping[str, float],
        process_variance: Mapping[str, float] | None = None,
        input_variance: Mapping[str, float] | None = None,
        parameters: Sequence[AugmentedParameter] = (),
        disturbances: Sequence[InputDisturbance] = (),
        forces: Sequence[JointForce] = (),
        method: str | None = None,
        substeps: int = 4,
        jit: bool = False,
    ):
        self.jit = bool(jit)
        self.p = np.asarray(p, dtype=float).reshape(-1)
        if self.p.size != model.np_:
            raise ConfigError(f"filter: model {model.name} has {model.np_} parameters, found {self.p.size} values")
        self.forces = tuple(forces)
        if self.forces:
            model = forced_model(model, self.forces)
            self.p = np.concatenate([self.p, [f.initial for f in self.forces]])
        self.model = model
        if not dt > 0:
            raise ConfigError(f"dt: expected a positive sampling period, found {dt!r}")
        self.dt = float(dt)
        self.method = method
        self.substeps = int(substeps)
        if not measurement_variance:
            raise ConfigError("measurement_variance: expected at least one measured output")
        for name in measurement_variance:
            model.output_index(name)
        # the model's output order, whatever the mapping's order
        self.measured = tuple(n for n in model.output_names if n in measurement_variance)
        self.output_rows = [model.output_index(n) for n in self.measured]
        self.R = np.diag(
            positive_variances({n: measurement_variance[n] for n in self.measured}, "measurement_variance", allow_zero=False)
        )
        self.parameters = tuple(parameters) + force_parameters(self.forces)
        self.disturbances = tuple(disturbances)
        check_augmentation(model, self.parameters, self.disturbances)
        self.names, self.units = augmented_names(model, self.parameters, self.disturbances)
        self.nz = len(self.names)
        self.Q = process_covariance(model, self.dt, process_variance, self.parameters, self.disturbances)
        self.input_variance = input_variances(model, input_variance)
        self._functions: dict = {}
        self._aug = self._augmented_functions()

    # ------------------------------------------------------------ the model
    def _transition(self) -> tuple[ca.Function, ca.Function]:
        """``(F(x, u, p) -> x_next, h(x, p) -> y)`` the filter predicts and measures with."""
        return fixed_step(self.model, Discretization(self.method, self.substeps), self.dt), self.model.h

    def _augmented_functions(self) -> dict[str, ca.Function]:
        """Augmented step, output map and their Jacobians (:func:`pendid.estimate.augmentation.augmented_model`)."""
        F, h = self._transition()
        return augmented_model(self.model, F, h, self.nz, self.parameters, self.disturbances, self.output_rows)

    # ------------------------------------------------------------- one step
    @property
    def step_function(self) -> ca.Function:
        """One filter step ``(acc, y, u, p) -> (acc_next, out)``.

        ``acc = [z[k|k-1]; vec(P[k|k-1])]`` (column-major); ``out`` stacks
        ``z[k|k]``, ``sqrt(diag P[k|k])``, ``h(z[k|k-1])``, ``h(z[k|k])``,
        the innovation, ``sqrt(diag S)`` and the NIS.
        """
        return self._step(False)

    @property
    def smoother_step_function(self) -> ca.Function:
        """:attr:`step_function` whose ``out`` also holds what the smoother needs.

        After the filter's outputs: ``vec(P[k|k])``, ``z[k+1|k]``,
        ``vec(P[k+1|k])`` and ``vec(A_k)`` (column-major).
        """
        return self._step(True)

    def _step(self, full: bool) -> ca.Function:
        key = "step_full" if full else "step"
        if key in self._functions:
            return self._functions[key]
        sym = self._aug["sym"]
        nz, m, nu = self.nz, len(self.measured), self.model.nu
        acc = sym.sym("acc", nz + nz * nz)
        yw = sym.sym("y", 2 * m)  # the measured outputs over their mask (kalman_step.measured_rows)
        u = sym.sym("u", nu)
        p = sym.sym("p", self.model.np_)
        P = ca.reshape(acc[nz:], nz, nz)
        st = kalman_step(self._aug, acc[:nz], P, yw[:m], u, p, ca.DM(self.R), ca.DM(self.Q), self.input_variance,
                         yw[m:])
        acc_next = ca.densify(ca.vertcat(st.z_next, ca.reshape(st.P_next, nz * nz, 1)))
        parts = [st.z_post, ca.sqrt(ca.fmax(ca.diag(st.P_post), 0)), st.y_pred, st.y_post, st.innovation,
                 ca.sqrt(ca.diag(st.S)), st.nis]
        if full:
            parts += [ca.reshape(st.P_post, nz * nz, 1), st.z_next, ca.reshape(st.P_next, nz * nz, 1),
                      ca.reshape(st.A, nz * nz, 1)]
        out = ca.densify(ca.vertcat(*parts))
        fun = ca.Function("kf_step", [acc, yw, u, p], [acc_next, out], ["acc", "y", "u", "p"], ["acc_next", "out"])
        self._functions[key] = fun
        return fun

    def likelihood_step(self, noise_states: Sequence[int]) -> ca.Function:
        """One step of the innovations' likelihood with the noise as inputs (:func:`pendid.estimate.kalman_step.likelihood_step`).

        ``noise_states``: the filtered states with an estimated diffusion.
        """
        key = ("likelihood", tuple(int(i) for i in noise_states))
        if key not in self._functions:
            self._functions[key] = likelihood_step(self, key[1])
        return self._functions[key]

    def run_function(self, n_samples: int, *, full: bool = False) -> ca.Function:
        """The filter over ``n_samples`` samples in one CasADi call: ``step.fold``.

        ``run(acc0, Y, U, Pcols) -> (acc_N, OUT)`` with ``Y`` ``2m x N`` (the
        outputs over their mask, :func:`~pendid.estimate.kalman_step.measured_rows`),
        ``U`` ``nu x N`` and the parameters repeated in ``np x N``; ``acc_N`` is the
        accumulator after the last sample, ``OUT[:, k]`` the per-sample outputs
        of :attr:`step_function` (``full``: of :attr:`smoother_step_function`).
        ``fold`` is ``mapaccum`` that keeps only the last accumulator.
        """
        if n_samples < 1:
            raise DataError(f"filter: expected at least 1 sample, found {n_samples}")
        key = ("run", int(n_samples), bool(full))
        if key not in self._functions:
            self._functions[key] = self._compiled(full).fold(int(n_samples))
        return self._functions[key]

    @property
    def compiled_step(self) -> ca.Function:
        """:attr:`step_function`, compiled to machine code when the filter was built with ``jit=True``."""
        return self._compiled(False)

    def _compiled(self, full: bool) -> ca.Function:
        key = ("compiled", bool(full))
        if key not in self._functions:
            step = self._step(full)
            self._functions[key] = compile_copy(step) if self.jit else step
        return self._functions[key]

    def direct_states(self) -> dict[str, str]:
        """Measured output name -> the model state it reads directly (:func:`pendid.estimate.augmentation.direct_states`)."""
        return direct_states(self.model, self.p, self.measured, self.output_rows)

    # -------------------------------------------------------- initial prior
    def initial_state(self, x0: Sequence[float]) -> np.ndarray:
        """Augmented prior mean: ``x0``, the disturbances' and parameters' initial values."""
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.size != self.model.nx:
            raise ConfigError(f"filter: model {self.model.name} has {self.model.nx} states, initial state has {x0.size}")
        d0 = [dist.initial for dist in self.disturbances]
        p0 = [
            self.p[self.model.parameter_index(ap.name)] if ap.initial is None else ap.initial for ap in self.parameters
        ]
        return np.concatenate([x0, np.asarray(d0, dtype=float), np.asarray(p0, dtype=float)])

    def initial_covariance(self, overrides: Mapping[str, float] | None = None) -> np.ndarray:
        """Diagonal prior covariance ``P0`` (:func:`pendid.estimate.augmentation.prior_variances`).

        A state that a measured output reads directly gets that output's
        measurement variance, any other model state ``1`` (unit^2),
        disturbances and parameters their ``std^2``; ``overrides`` maps names
        of :attr:`names` to variances.
        """
        return prior_variances(self.model, self.names, self.R, self.measured, self.direct_states(),
                               self.parameters, self.disturbances, overrides)

    # ----------------------------------------------------------------- run
    def filter(
        self,
        y: np.ndarray,
        u: np.ndarray,
        *,
        x0: Sequence[float],
        P0: np.ndarray | None = None,
        t: np.ndarray | None = None,
    ) -> FilterResult:
        """Filter one run.

        Parameters
        ----------
        y : ndarray, shape (N, m) or (N, ny)
            Measurements: either the filter's measured outputs in the order of
            :attr:`measured`, or all model outputs (the measured columns are
            taken).
        u : ndarray, shape (N, nu)
            Inputs, zero-order hold (the recorded plant input).
        x0 : array, shape (nx,)
            Prior mean of the model state at the first sample.
        P0 : ndarray, shape (nz, nz), optional
            Prior covariance (default :meth:`initial_covariance`).
        t : ndarray, shape (N,), optional
            Time stamps in s (default ``k dt``).
        """
        OUT, acc, y = self._run(y, u, x0, P0, full=False)
        return self._result(OUT, acc, y, t if t is not None else np.arange(y.shape[0]) * self.dt)

    def plant_input(self, u: np.ndarray) -> np.ndarray:
        """The input ``(N, nu)`` as the plant sees it: delayed by the model's input delay at :attr:`p`, if any."""
        model = self.model
        if model.input_delay is not None:
            delay = self.p[model.parameter_index(model.input_delay)]
            if delay > 0:
                upper = model.parameter(model.input_delay).upper
                return np.array(delayed_inputs(ca.DM(u.T), delay, self.dt, max(upper, delay))).T
        return u

    def _run(self, y, u, x0, P0, *, full: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Checked inputs through the folded step: ``(OUT (N, n_out), last accumulator, measured y)``."""
        model = self.model
        y = np.asarray(y, dtype=float)
        if y.ndim == 1:
            y = y[:, None]
        u = np.asarray(u, dtype=float)
        if u.ndim == 1:
            u = u[:, None]
        n = y.shape[0]
        if y.shape[1] == model.ny and len(self.measured) != model.ny:
            y = y[:, self.output_rows]
        if y.shape[1] != len(self.measured):
            raise DataError(f"filter: expected {len(self.measured)} measured output columns, found {y.shape[1]}")
        if u.shape != (n, model.nu):
            raise DataError(f"filter: expected inputs of shape ({n}, {model.nu}), found {u.shape}")
        if np.any(np.isinf(y)):
            k = int(np.flatnonzero(np.any(np.isinf(y), axis=1))[0])
            raise DataError(f"filter: measured outputs have inf, first at sample {k} (NaN marks a sample the "
                            "sensor did not measure: the update skips it)")
        if not np.all(np.isfinite(u)):
            raise DataError("filter: inputs have NaN or inf")
        u = self.plant_input(u)
        z0 = self.initial_state(x0)
        P0 = self.initial_covariance() if P0 is None else np.asarray(P0, dtype=float)
        if P0.shape != (self.nz, self.nz):
            raise ConfigError(f"filter: expected an initial covariance of shape ({self.nz}, {self.nz}), found {P0.shape}")
        acc0 = np.concatenate([z0, P0.reshape(-1, order="F")])
        # One CasADi call per chunk of at most CHUNK samples (CHUNK: see its
        # comment), the accumulator carried from one chunk to the next.
        outs = []
        acc = acc0
        yw = measured_rows(y)
        for start in range(0, n, CHUNK):
            stop = min(start + CHUNK, n)
            p_cols = np.repeat(self.p[:, None], stop - start, axis=1)
            acc_next, OUT = evaluate(self.run_function(stop - start, full=full),
                                     [acc, yw[:, start:stop], u[start:stop].T, p_cols])
            acc = acc_next[:, 0]
            outs.append(OUT)
        return np.hstack(outs).T, acc, y

    def smooth(
        self,
        y: np.ndarray,
        u: np.ndarray,
        *,
        x0: Sequence[float],
        P0: np.ndarray | None = None,
        t: np.ndarray | None = None,
    ) -> tuple[FilterResult, FilterResult]:
        """Filter one run, then smooth it backwards (Rauch-Tung-Striebel, module docstring).

        Parameters as for :meth:`filter`.

        Returns
        -------
        filtered, smoothed : FilterResult
            ``filtered`` is :meth:`filter`'s result.  ``smoothed`` holds the
            smoothed estimates ``z[k|N]`` and their standard deviations
            ``sqrt(diag P[k|N])`` in ``x`` and ``std``, the outputs
            ``h(z[k|N])`` in ``y_est``, and the filter's predictions,
            innovations and NIS unchanged (``kind``: ``<kind>_rts``).
        """
        OUT, acc, y = self._run(y, u, x0, P0, full=True)
        t = t if t is not None else np.arange(y.shape[0]) * self.dt
        nz, m = self.nz, len(self.measured)
        base = 2 * nz + 4 * m + 1
        filtered = self._result(OUT[:, :base], acc, y, t)
        n = OUT.shape[0]
        P_post, z_next, P_next, A = np.split(OUT[:, base:], np.cumsum([nz * nz, nz, nz * nz]), axis=1)
        P_post = P_post.reshape(n, nz, nz, order="F")
        P_next = P_next.reshape(n, nz, nz, order="F")
        A = A.reshape(n, nz, nz, order="F")
        xs, Ps = rts_backward(filtered.x, P_post, z_next, P_next, A)
        std = np.sqrt(np.clip(np.einsum("kii->ki", Ps), 0.0, None))
        h_map = self._aug["h"].map(n)
        y_s = np.array(h_map(xs.T, np.repeat(self.p[:, None], n, axis=1))[0], dtype=float).T
        smoothed = dataclasses.replace(filtered, x=xs, std=std, y_est=y_s, kind=f"{self.kind}_rts")
        return filtered, smoothed

    def _result(self, OUT: np.ndarray, acc_last: np.ndarray, y: np.ndarray, t: np.ndarray) -> FilterResult:
        nz, m = self.nz, len(self.measured)
        cuts = np.cumsum([nz, nz, m, m, m, m])
        x, std, y_pred, y_est, innov, innov_std, nis = np.split(OUT, cuts, axis=1)
        unmeasured = ~np.isfinite(y)  # a masked sample: no innovation (NaN)
        innov = np.where(unmeasured, np.nan, innov)
        innov_std = np.where(unmeasured, np.nan, innov_std)
        # the NIS band is chi-square with every output's degree of freedom: a sample missing one has no NIS
        nis = np.where(unmeasured.any(axis=1, keepdims=True), np.nan, nis)
        return FilterResult(
            t=np.asarray(t, dtype=float),
            names=self.names,
            units=self.units,
            x=x,
            std=std,
            output_names=self.measured,
            output_units=tuple(self.model.outputs[i].unit for i in self.output_rows),
            y=y,
            y_pred=y_pred,
            y_est=y_est,
            innovation=innov,
            innovation_std=innov_std,
            nis=nis[:, 0],
            P_final=acc_last[nz:].reshape(nz, nz, order="F"),
            kind=self.kind,
        )


class ExtendedKalmanFilter(KalmanFilter):
    """The EKF: prediction by the model's own discretised step, Jacobians by AD at the estimate.

    See :class:`KalmanFilter` for the parameters.
    """

    kind = "ekf"

