"""The true plant of a closed-loop run, and what the controller sees of it.

:class:`TruePlant` is the virtual lab's plant (:mod:`pendid.lab.plant`): the rig's
base model with effects (friction, delay, ...) at their true values,
integrated between samples with a step much finer than the sampling period
(RK4 sub-steps, or an implicit integrator for a stiff rig), sampled with
quantised, optionally noisy sensors.  The controller's model is a different
object (preset or identified parameters, no hidden effects): the closed loop
tests a controller against a plant that differs from its model the way a
real rig does.

Observers turn the measured outputs into the state estimate the controller
acts on:

* :class:`TrueStateObserver` hands over the plant's state (an ideal observer).
* :class:`EncoderObserver` reconstructs the joint positions from the
  quantised outputs and their velocities with seed 002 §4.1's filtered
  derivative ``s / (1 + s / w_c)`` (``w_c = 125`` rad/s there), discretised
  by backward Euler; states that are neither (a motor current) are taken as
  measured.
* :class:`EKFObserver` is :mod:`pendid.estimate`'s extended Kalman filter on
  the controller's model, with measurement variances from the sensors.
"""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from pendid.errors import ConfigError
from pendid.lab.loop import TrueStateObserver
from pendid.lab.plant import TruePlant, build_true_plant
from pendid.models.base import PlantModel

__all__ = [
    "TruePlant",
    "true_plant",
    "TrueStateObserver",
    "EncoderObserver",
    "EKFObserver",
    "sensor_variances",
    "make_observer",
]


def true_plant(cfg, sw) -> TruePlant:
    """The true plant of a swing-up config (``swingup.plant``, defaults from the config).

    The virtual lab's plant (:func:`pendid.lab.plant.build_true_plant`), with the
    input delay as the interval mean over the period ``swingup.dt`` (the rig at
    rest, zero input, before the run).

    Parameters
    ----------
    cfg : pendid.config.ExperimentConfig
    sw : pendid.nmpc.config.SwingupConfig
    """
    from pendid.config import config_base_model

    plant = sw.plant
    return build_true_plant(
        config_base_model(cfg), preset=plant.preset or cfg.preset, effects=plant.effects,
        result_file=cfg.resolve(cfg.parameters_from) if cfg.parameters_from else None,
        parameters=plant.parameters, integration=plant.integration, sensors=plant.sensors, dt=sw.dt,
        delay="sample_mean",
    )


class EncoderObserver:
    """Joint positions from the measured outputs, velocities by a filtered derivative.

    Parameters
    ----------
    model : PlantModel
        The controller's model (its joints name the position and velocity states).
    p : array
        Its parameter values (only to evaluate the output map's Jacobian).
    dt : float
        Sampling period, s.
    cutoff : float
        ``w_c`` of ``s / (1 + s / w_c)``, rad/s.

    Notes
    -----
    The positions ``q`` solve ``y = C q`` in the least-squares sense, with
    ``C = dh/dq`` at the target: every rig here measures its joints linearly
    (the double pendulum's relative upper angle included).  The derivative is
    ``v_k = (v_{k-1} + w_c (q_k - q_{k-1})) / (1 + w_c dt)``, starting at rest.
    """

    name = "encoder"

    def __init__(self, model: PlantModel, p: Sequence[float], dt: float, cutoff: float):
        self.model = model
        self.dt = float(dt)
        self.cutoff = float(cutoff)
        self.pos = [model.state_index(j.position) for j in model.joints]
        self.vel = []
        for j in model.joints:
            if j.velocity not in model.state_names:
                raise ConfigError(
                    f"observer encoder: joint {j.name} of {model.name} has no velocity state; use true_state or ekf"
                )
            self.vel.append(model.state_index(j.velocity))
        jac = ca.Function("output_jacobian", [model.x, model.p], [ca.jacobian(model.y, model.x)])
        C = np.array(jac(np.zeros(model.nx), np.asarray(p, dtype=float)), dtype=float)[:, self.pos]
        if np.linalg.matrix_rank(C) < len(self.pos):
            raise ConfigError(f"observer encoder: the outputs of {model.name} do not determine every joint position")
        self.C_pinv = np.linalg.pinv(C)
        self.other = [i for i in range(model.nx) if i not in self.pos and i not in self.vel]

    def _positions(self, y: np.ndarray) -> np.ndarray:
        return self.C_pinv @ np.asarray(y, dtype=float)

    def reset(self, y: np.ndarray, x_true: np.ndarray) -> np.ndarray:
        self.q_prev = self._positions(y)
        self.v = np.zeros(len(self.vel))
        return self._state(self.q_prev, x_true)

    def _state(self, q: np.ndarray, x_true: np.ndarray) -> np.ndarray:
        x = np.zeros(self.model.nx)
        x[self.pos] = q
        x[self.vel] = self.v
        x[self.other] = np.asarray(x_true, dtype=float)[self.other]
        return x

    def update(self, y: np.ndarray, u_prev: np.ndarray, x_true: np.ndarray) -> np.ndarray:
        q = self._positions(y)
        a = self.cutoff * self.dt
        self.v = (self.v + self.cutoff * (q - self.q_prev)) / (1.0 + a)
        self.q_prev = q
        return self._state(q, x_true)

    def predict(self, u: np.ndarray) -> None:
        pass


class EKFObserver:
    """The extended Kalman filter of :mod:`pendid.estimate`, one sample at a time.

    Each sample the filter's step (update with ``y[k]``, then predict with
    ``u[k]``) is evaluated twice: once with the previous input to read the
    posterior ``x[k|k]`` the controller acts on (the update does not depend on
    the input), once with the input the controller chose, to predict.

    Parameters
    ----------
    model : PlantModel
        The controller's model (the filter predicts with it, not the plant).
    p : array
        Its parameter values.
    dt : float
        Sampling period, s.
    measurement_variance : dict
        Output -> variance (unit^2).
    input_variance, process_variance : dict
        See :class:`pendid.estimate.ExtendedKalmanFilter`.
    substeps : int
        Integrator steps of the prediction.
    jit : bool
        Compile the filter step.
    method : {"rk4", "collocation", "cvodes"}, optional
        Integrator of the prediction (default: the filter's, implicit for a stiff model).
    parameters : sequence of pendid.estimate.AugmentedParameter
        Model parameters filtered as random-walk states (:meth:`parameter_estimate`
        hands their posterior to an adaptive NMPC).
    """

    name = "ekf"

    def __init__(self, model, p, dt, measurement_variance, *, input_variance=None, process_variance=None,
                 substeps=2, jit=False, method=None, parameters=()):
        from pendid.estimate import ExtendedKalmanFilter

        self.model = model
        self.p = np.asarray(p, dtype=float)
        self.kf = ExtendedKalmanFilter(
            model, self.p, dt, measurement_variance=measurement_variance, input_variance=input_variance,
            process_variance=process_variance, substeps=substeps, jit=jit, method=method, parameters=parameters,
        )
        self._estimated = [model.parameter_index(ap.name) for ap in self.kf.parameters]
        bounds = [model.parameter(ap.name) for ap in self.kf.parameters]
        self._bounds = (np.array([b.lower for b in bounds], dtype=float), np.array([b.upper for b in bounds], dtype=float))
        self.z_post = None
        self.step = self.kf.compiled_step
        self.rows = list(self.kf.output_rows)
        self.nz = self.kf.nz
        # positions from the outputs for the prior, as the encoder observer does
        self._encoder = EncoderObserver(model, self.p, dt, 1.0)

    def reset(self, y: np.ndarray, x_true: np.ndarray) -> np.ndarray:
        x0 = self._encoder.reset(y, x_true)
        z0 = self.kf.initial_state(x0)
        P0 = self.kf.initial_covariance()
        self.acc = np.concatenate([z0, P0.ravel(order="F")])
        return self.update(y, np.zeros(self.model.nu), x_true)

    def update(self, y: np.ndarray, u_prev: np.ndarray, x_true: np.ndarray) -> np.ndarray:
        from pendid.estimate.kalman_step import measured_rows

        self._y = measured_rows(np.asarray(y, dtype=float)[self.rows][None, :])[:, 0]  # values over their mask
        _, out = self.step(self.acc, self._y, u_prev, self.p)
        self.z_post = np.array(out, dtype=float).ravel()[: self.nz]
        return self.z_post[: self.model.nx].copy()

    def parameter_estimate(self) -> np.ndarray:
        """The model's parameter values with the filtered ones at their latest posterior ``z[k|k]``.

        Each estimate is kept inside its parameter's bounds (the model's), so a filter
        still converging never hands the NMPC a non-physical model.
        """
        p = self.p.copy()
        if self._estimated and self.z_post is not None:
            lo, hi = self._bounds
            p[self._estimated] = np.clip(self.z_post[self.model.nx:self.model.nx + len(self._estimated)], lo, hi)
        return p

    def predict(self, u: np.ndarray) -> None:
        """Advance the filter with the input applied over the sample."""
        acc, _ = self.step(self.acc, self._y, u, self.p)
        self.acc = np.array(acc, dtype=float).ravel()


def sensor_variances(sw, model: PlantModel) -> dict[str, float]:
    """Measurement variance of every output: ``(0.5 step)^2 + noise_std^2`` from ``plant.sensors``.

    An output without a sensor entry is taken as exact up to 1e-6 of its unit.
    """
    out = {}
    for name in model.output_names:
        sensor = sw.plant.sensors.get(name)
        step = sensor.step if sensor is not None else None
        var = (0.5 * step) ** 2 if step else 1e-12
        if sensor is not None:
            var += sensor.noise_std**2
        out[name] = var
    return out


def make_observer(sw, model: PlantModel, p: Sequence[float]):
    """The observer of ``swingup.observer`` on the controller's model."""
    obs = sw.observer
    if obs.type == "true_state":
        return TrueStateObserver()
    if obs.type == "encoder":
        return EncoderObserver(model, p, sw.dt, obs.cutoff)
    from pendid.estimate import AugmentedParameter

    ekf = obs.ekf
    for name in ekf.input_std:
        model.input_index(name)
    for name in ekf.process_variance:
        model.state_index(name)
    return EKFObserver(
        model, p, sw.dt, sensor_variances(sw, model),
        input_variance={k: v**2 for k, v in ekf.input_std.items()},
        process_variance=dict(ekf.process_variance),
        substeps=ekf.substeps, jit=ekf.jit, method=ekf.method,
        parameters=[AugmentedParameter(name, std=a.std, initial=a.initial, random_walk=a.random_walk)
                    for name, a in ekf.augment_parameters.items()],
    )
