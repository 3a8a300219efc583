"""The Rauch-Tung-Striebel pass and the force a joint lacks (pendid.estimate: ``smooth``, ``JointForce``).

The backward pass is checked against the exact Gaussian posterior of a small
linear system (conditioning the stacked states on every measurement at
once, a dense solve); the force against a true plant that carries a spring
the filter's model lacks (:mod:`pendid.effects.spring`), simulated with
:func:`pendid.simulate.simulate`.  Numbers measured here say so.
"""

from __future__ import annotations

import numpy as np
import pytest

from pendid import get_model
from pendid.effects import apply_effects
from pendid.errors import ConfigError
from pendid.estimate import ExtendedKalmanFilter, JointForce, LinearKalmanFilter, rts_backward
from pendid.simulate import simulate


def _linear_kf(A, C, Q, R, x0, P0, Y):
    """A plain numpy Kalman filter of ``x+ = A x + w``, ``y = C x + v``: the reference the backward pass gets."""
    n, nz = Y.shape[0], A.shape[0]
    xp, Pp = x0.copy(), P0.copy()
    out = {k: [] for k in ("x", "P", "xn", "Pn")}
    for k in range(n):
        S = C @ Pp @ C.T + R
        K = Pp @ C.T @ np.linalg.inv(S)
        x = xp + K @ (Y[k] - C @ xp)
        P = (np.eye(nz) - K @ C) @ Pp
        xp, Pp = A @ x, A @ P @ A.T + Q
        for key, v in zip(("x", "P", "xn", "Pn"), (x, P, xp, Pp)):
            out[key].append(v)
    return {k: np.array(v) for k, v in out.items()}


def test_rts_backward_is_the_exact_gaussian_posterior():
    """On a linear-Gaussian system the smoother is exact: its means and covariances equal the batch
    posterior of all states given all measurements (measured agreement 1e-12 and better)."""
    rng = np.random.default_rng(3)
    nz, n = 3, 25
    A = np.array([[1.0, 0.1, 0.0], [-0.2, 0.95, 0.1], [0.0, 0.0, 1.0]])
    C = np.array([[1.0, 0.0, 0.0]])
    Q, R = np.diag([1e-4, 1e-3, 1e-2]), np.array([[0.05]])
    x0, P0 = np.zeros(nz), np.eye(nz)
    Y = rng.normal(size=(n, 1))
    kf = _linear_kf(A, C, Q, R, x0, P0, Y)
    xs, Ps = rts_backward(kf["x"], kf["P"], kf["xn"], kf["Pn"], np.repeat(A[None], n, axis=0))
    # batch prior of the stacked states X = [x_0; ...; x_{n-1}]: x_k = A x_{k-1} + w_k
    T = np.zeros((n * nz, n * nz))
    for i in range(n):
        for j in range(i + 1):
            T[i * nz:(i + 1) * nz, j * nz:(j + 1) * nz] = np.linalg.matrix_power(A, i - j)
    W = np.zeros((n * nz, n * nz))
    W[:nz, :nz] = P0
    for i in range(1, n):
        W[i * nz:(i + 1) * nz, i * nz:(i + 1) * nz] = Q
    prior = T @ W @ T.T
    H = np.kron(np.eye(n), C)
    gain = prior @ H.T @ np.linalg.inv(H @ prior @ H.T + np.kron(np.eye(n), R))
    mean = (gain @ Y.reshape(-1)).reshape(n, nz)
    cov = prior - gain @ H @ prior
    assert np.max(np.abs(xs - mean)) < 1e-9
    for k in range(n):
        assert np.max(np.abs(Ps[k] - cov[k * nz:(k + 1) * nz, k * nz:(k + 1) * nz])) < 1e-9


@pytest.fixture(scope="module")
def spring_run():
    """DFKI pendulum whose true plant has a spring of 0.3 N m/rad the model lacks, 4 s at 100 Hz,
    torque sine and square wave, a 4096-count encoder with 2 mrad of noise."""
    model = get_model("simple_pendulum")
    p = model.parameter_vector("dfki")
    true = apply_effects(model, ["spring:pendulum"])
    pt = true.parameter_vector("dfki", {"k_spring_pendulum": 0.3})
    dt, n = 0.01, 400
    t = np.arange(n) * dt
    u = (0.5 * np.sin(2 * np.pi * 0.7 * t) + 0.2 * np.sign(np.sin(2 * np.pi * 1.9 * t)))[:, None]
    sim = simulate(true, pt, [0.5, 0.0], u, dt, substeps=8)
    step, noise = 2 * np.pi / 4096, 0.002
    y = np.round((sim.y + noise * np.random.default_rng(0).standard_normal(sim.y.shape)) / step) * step
    ekf = ExtendedKalmanFilter(model, p, dt, measurement_variance={"q": noise**2 + step**2 / 12},
                               forces=[JointForce("pendulum", std=0.5, random_walk=1.0)])
    filtered, smoothed = ekf.smooth(y, u, x0=[0.5, 0.0])
    return {"truth": -0.3 * sim.x[:, 0], "filtered": filtered, "smoothed": smoothed, "ekf": ekf}


def test_smoothed_force_is_the_missing_spring_within_its_band(spring_run):
    """The smoothed force_pendulum follows the spring's -k q (RMS 0.26 N m) to an RMS error of
    0.036 N m (measured), less than half the filter's (0.095 N m: it lags), and lies within two
    standard deviations of it after the first 0.2 s (measured: every sample)."""
    truth, f, s = spring_run["truth"], spring_run["filtered"], spring_run["smoothed"]
    est, std = s.estimate("force_pendulum"), s.std_of("force_pendulum")
    skip = 20
    rms = lambda e: float(np.sqrt(np.mean(e[skip:] ** 2)))  # noqa: E731
    assert rms(est - truth) < 0.25 * rms(truth)
    assert rms(est - truth) < 0.5 * rms(f.estimate("force_pendulum") - truth)
    assert np.mean(np.abs(est - truth)[skip:] < 2 * std[skip:]) > 0.95
    # the smoother uses every sample: never less certain than the filter
    assert np.all(s.std <= f.std + 1e-12)
    assert s.kind == "ekf_rts" and s.names == ("q", "q_dot", "force_pendulum")
    assert s.units[-1] == "N m"


def test_the_filter_model_carries_the_force_as_a_joint_effect_does(spring_run):
    """The force enters as a joint force: at 1 N m the acceleration rises by 1 / J."""
    ekf = spring_run["ekf"]
    m = ekf.model
    J = ekf.p[m.parameter_index("J")]
    x, u = [0.2, 0.1], [0.0]
    p1 = ekf.p.copy()
    p1[m.parameter_index("force_pendulum")] = 1.0
    a0 = float(m.f(x, u, ekf.p)[1])
    a1 = float(m.f(x, u, p1)[1])
    assert a1 - a0 == pytest.approx(1.0 / J, rel=1e-12)


def test_bad_forces_are_refused():
    model = get_model("simple_pendulum")
    p = model.parameter_vector("dfki")
    kw = {"measurement_variance": {"q": 1e-6}}
    with pytest.raises(ConfigError, match="no joint named 'arm'"):
        ExtendedKalmanFilter(model, p, 0.01, forces=[JointForce("arm", 0.1, 1.0)], **kw)
    with pytest.raises(ConfigError, match="given twice"):
        ExtendedKalmanFilter(model, p, 0.01, forces=[JointForce("pendulum", 0.1, 1.0)] * 2, **kw)
    with pytest.raises(ConfigError, match="std > 0"):
        ExtendedKalmanFilter(model, p, 0.01, forces=[JointForce("pendulum", 0.0, 1.0)], **kw)
    with pytest.raises(ConfigError, match="nonlinear step"):
        LinearKalmanFilter(model, p, 0.01, at="down", forces=[JointForce("pendulum", 0.1, 1.0)], **kw)
