"""State estimation on recorded runs, from the plant model's own CasADi expressions.

An extended Kalman filter predicts with the model's discretised step
(:func:`pendid.discretization.fixed_step`) and takes every Jacobian from
CasADi's AD (:mod:`pendid.estimate.ekf`); the linear Kalman filter at an
equilibrium is the same filter on the linearised step.  What is filtered
(states, input disturbances, parameters) and with which noise is
:mod:`pendid.estimate.augmentation`.  A whole run is one CasADi call (the filter step folded
with ``mapaccum``).  ``pendid estimate`` (:mod:`pendid.commands.estimate`)
runs them over a config's runs; :mod:`pendid.estimate.config` holds the
``estimate:`` schema.  Example::

    from pendid.estimate import ExtendedKalmanFilter, encoder_variance
    ekf = ExtendedKalmanFilter(model, p, 0.002,
                               measurement_variance={"theta": encoder_variance(2048),
                                                     "alpha": encoder_variance(2048)},
                               input_variance={"V": 0.01})
    res = ekf.filter(y, u, x0=x0)   # FilterResult
    res.estimate("alpha_dot"), res.std_of("alpha_dot"), res.nis_fraction(0.95)

The force a joint lacks, smoothed over the whole run (Rauch-Tung-Striebel)::

    ekf = ExtendedKalmanFilter(model, p, 0.002, measurement_variance=...,
                               forces=[JointForce("pendulum", std=0.1, random_walk=0.5)])
    filtered, smoothed = ekf.smooth(y, u, x0=x0)
    smoothed.estimate("force_pendulum"), smoothed.std_of("force_pendulum")   # N m
"""

from pendid.estimate.baseline import derivative_lowpass
from pendid.estimate.ekf import (
    CHUNK, AugmentedParameter, ExtendedKalmanFilter, InputDisturbance, JointForce, KalmanFilter, rts_backward,
)
from pendid.estimate.linear_kf import LinearKalmanFilter
from pendid.estimate.noise import continuous_kalman_gain, encoder_variance, nis_band
from pendid.estimate.result import FilterResult

__all__ = [
    "CHUNK",
    "AugmentedParameter",
    "ExtendedKalmanFilter",
    "FilterResult",
    "InputDisturbance",
    "JointForce",
    "KalmanFilter",
    "LinearKalmanFilter",
    "continuous_kalman_gain",
    "derivative_lowpass",
    "encoder_variance",
    "nis_band",
    "rts_backward",
]

# pendid.estimate is also the function pendid.api.estimate, whoever imports the package first
import sys as _sys  # noqa: E402

from pendid._callable import callable_package as _callable_package  # noqa: E402

_callable_package(_sys.modules[__name__], "pendid.api:estimate")
