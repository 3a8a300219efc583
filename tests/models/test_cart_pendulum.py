"""Tests of the pendulum on a velocity-steered cart (seed 004)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
import scipy.linalg

from pendid import get_model
from pendid.linear import linearize
from pendid.models.cart_pendulum import ENCODER_COUNTS_PER_REV, GRAVITY, MEASUREMENT_VARIANCE
from pendid.simulate import simulate

G = GRAVITY


@pytest.fixture(scope="module")
def model():
    return get_model("cart_pendulum")


def _params(model, **overrides):
    return model.parameter_vector("seed004", overrides)


def _upward_crossing_times(t, s):
    """Times at which ``s`` crosses zero upwards, linearly interpolated."""
    idx = np.nonzero((s[:-1] < 0) & (s[1:] >= 0))[0]
    return t[idx] - s[idx] * (t[idx + 1] - t[idx]) / (s[idx + 1] - s[idx])


def _release(model, p, theta0, duration, dt=1e-3):
    """Release from ``theta0`` at rest, cart at rest (v_c = 0)."""
    n = int(round(duration / dt)) + 1
    return simulate(model, p, [0.0, theta0, 0.0], np.zeros((n, 1)), dt, method="rk4", substeps=2)


# ----------------------------------------------------------------- structure
def test_signals_follow_seed004(model):
    # seed 004 eq. 4-5 (states), §1.2 (input v_c), eq. 7 (outputs x, theta)
    assert model.state_names == ["x", "theta", "v_tan"]
    assert [s.unit for s in model.states] == ["m", "rad", "m/s"]
    assert model.input_names == ["v_c"]
    assert model.output_names == ["x", "theta"]
    assert model.parameter_names == ["L", "zeta", "m"]
    joint = model.joint("pendulum")
    assert (joint.position, joint.unit) == ("theta", "N m")
    assert joint.velocity not in model.state_names  # theta_dot is not a state here
    assert model.conservative == {"zeta": 0.0}


def test_joint_velocity_is_theta_dot(model):
    # The pendulum joint's velocity is theta_dot = (v_tan - v_c cos(theta)) / L (seed 004 eq. 4),
    # an expression in states, input and L; it must equal d(theta)/dt of the model.
    vel = ca.Function("w", [model.x, model.u, model.p], [model.joint_velocity("pendulum")])
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = rng.normal(size=3) * [0.1, 1.0, 0.5]
        u = rng.normal(size=1) * 0.3
        p = _params(model, L=rng.uniform(0.08, 0.15))
        L = p[model.parameter_index("L")]
        w = float(vel(x, u, p))
        assert w == pytest.approx((x[2] - u[0] * math.cos(x[1])) / L, rel=1e-12)
        assert w == pytest.approx(float(model.f(x, u, p)[model.state_index("theta")]), rel=1e-12)


def test_preset_holds_seed004_values(model):
    # seed 004 §1.4: L = 0.1258 m, zeta = 0.0327
    p = _params(model)
    assert p[model.parameter_index("L")] == pytest.approx(0.1258, abs=0.0)
    assert p[model.parameter_index("zeta")] == pytest.approx(0.0327, abs=0.0)
    for q in model.parameters:
        assert q.lower <= p[model.parameter_index(q.name)] <= q.upper


@pytest.mark.parametrize("preset", ["seed004"])
def test_preset_gives_finite_f_and_equilibria(model, preset):
    p = model.parameter_vector(preset)
    xdot = np.array(model.f([0.02, 1.3, -0.4], [0.3], p)).ravel()
    assert xdot.shape == (3,) and np.all(np.isfinite(xdot))
    for name in ("down", "upright"):
        eq = model.equilibrium(name)
        assert np.allclose(np.array(model.f(eq.x, eq.u, p)).ravel(), 0.0, atol=1e-12)
    assert model.equilibrium("upright").x[1] == pytest.approx(math.pi)


# ------------------------------------------------------- seed 004 numbers
def test_swing_period_071_gives_length_01253():
    # seed 004 §1.4, eq. 17-18 with damping neglected: T = 0.71 s -> L = g / omega^2.
    omega = 2 * math.pi / 0.71
    L = G / omega**2
    # 9.81 / (2 pi / 0.71)^2 = 0.12526 m (computed)
    assert L == pytest.approx(0.1253, abs=5e-5)


def test_small_oscillation_period_linear(model):
    # Undamped model with L = g / (2 pi / 0.71)^2 (seed 004 §1.4): the oscillatory
    # eigenvalues of the linearisation about "down" are +-i 2 pi / 0.71.
    L = G / (2 * math.pi / 0.71) ** 2
    lin = linearize(model, _params(model, L=L, zeta=0.0), at="down")
    omega = np.max(np.abs(lin.eigenvalues.imag))
    assert 2 * math.pi / omega == pytest.approx(0.71, rel=1e-9)
    assert np.allclose(lin.eigenvalues.real, 0.0, atol=1e-12)


def test_small_oscillation_period_simulated(model):
    # Release from 0.01 rad: zero crossings of theta are one period 0.71 s apart.
    # The amplitude correction T0 * theta0^2 / 16 = 4.4e-6 s (computed) is below the tolerance.
    L = G / (2 * math.pi / 0.71) ** 2
    res = _release(model, _params(model, L=L, zeta=0.0), 0.01, 5.0)
    crossings = _upward_crossing_times(res.t, res.x[:, 1])
    assert len(crossings) >= 6
    assert np.diff(crossings) == pytest.approx(0.71, abs=1e-4)


def test_seed_lengths_are_consistent_with_the_same_swing(model):
    # seed 004 §1.4: L = 0.1258 m with zeta = 0.0327 and L' = 0.1259 m with damping
    # neglected both come from one measured period, printed as T = 0.71 s.
    lin_damped = linearize(model, _params(model, L=0.1258, zeta=0.0327), at="down")
    lin_undamped = linearize(model, _params(model, L=0.1259, zeta=0.0), at="down")
    period_damped = 2 * math.pi / np.max(np.abs(lin_damped.eigenvalues.imag))
    period_undamped = 2 * math.pi / np.max(np.abs(lin_undamped.eigenvalues.imag))
    # both 0.7119 s (computed); four-digit rounding of L allows about 1e-4 s
    assert period_damped == pytest.approx(period_undamped, abs=2e-4)
    assert round(period_damped, 2) == 0.71


def test_logarithmic_decrement_recovers_zeta(model):
    # seed 004 eq. 15-16: zeta = delta / sqrt((2 pi)^2 + delta^2), delta = ln(theta(t) / theta(t + T));
    # the preset's zeta = 0.0327 (seed 004 §1.4) must come back from a simulated free swing.
    res = _release(model, _params(model), 0.02, 4.0)
    theta = res.x[:, 1]
    peaks = np.nonzero((theta[1:-1] > theta[:-2]) & (theta[1:-1] >= theta[2:]) & (theta[1:-1] > 0))[0] + 1
    assert len(peaks) >= 4
    delta = np.log(theta[peaks[:-1]] / theta[peaks[1:]])
    zeta = delta / np.sqrt((2 * math.pi) ** 2 + delta**2)
    assert zeta == pytest.approx(0.0327, rel=1e-3)


def test_linearisation_matches_seed_eq11(model):
    # seed 004 eq. 11-13 about xi_0 = 0, v_c0 = 0, with c / (m L^2) = 2 zeta omega_n (eq. 19).
    p = _params(model)
    L, zeta = 0.1258, 0.0327
    c_over_mL2 = 2 * zeta * math.sqrt(G / L)
    F = np.array([[0, 0, 0], [0, 0, 1 / L], [0, -G, -c_over_mL2]])
    Gv = np.array([[1], [-1 / L], [c_over_mL2]])
    lin = linearize(model, p, at="down")
    assert np.allclose(lin.A, F, rtol=1e-12, atol=1e-12)
    assert np.allclose(lin.B, Gv, rtol=1e-12, atol=1e-12)
    assert np.array_equal(lin.C, np.array([[1.0, 0, 0], [0, 1.0, 0]]))  # eq. 7
    assert np.array_equal(lin.D, np.zeros((2, 1)))


def test_jacobian_matches_seed_eq32_away_from_equilibrium(model):
    # seed 004 eq. 32 (EKF, damping neglected) is I + Ts * df/dxi of eq. 25;
    # so df/dxi = (A - I) / Ts at any state and input.
    L = 0.1258
    p = _params(model, zeta=0.0)
    x, theta, v_tan, v_c = 0.3, 0.7, 0.4, 0.25
    th_dot = (v_tan - v_c * math.cos(theta)) / L
    expected = np.array(
        [
            [0, 0, 0],
            [0, v_c * math.sin(theta) / L, 1 / L],
            [
                0,
                -G * math.cos(theta) - th_dot * v_c * math.cos(theta) - (v_c * math.sin(theta)) ** 2 / L,
                -v_c * math.sin(theta) / L,
            ],
        ]
    )
    lin = linearize(model, p, x0=[x, theta, v_tan], u0=[v_c])
    assert np.allclose(lin.A, expected, rtol=1e-12, atol=1e-12)


def test_transfer_functions(model):
    # seed 004 eq. 14: H_x(s) = 1 / s.  For theta, with c = 0, eliminating v_tan from
    # s theta = (v_tan - v_c) / L, s v_tan = -g theta gives H_theta(s) = -s / (L s^2 + g)
    # (computed; the seed's -1/(s L) drops the v_tan coupling).
    L = 0.1258
    lin = linearize(model, _params(model, zeta=0.0), at="down")
    s = 2.0j
    H = lin.C @ np.linalg.solve(s * np.eye(3) - lin.A, lin.B) + lin.D
    assert H[0, 0] == pytest.approx(1 / s, rel=1e-12)
    assert H[1, 0] == pytest.approx(-s / (L * s**2 + G), rel=1e-12)


def test_measurement_variances_seed004(model):
    # seed 004 eq. 27; R_theta is half an encoder step squared: (0.5 * 2 pi / 1024)^2 (§2).
    assert set(MEASUREMENT_VARIANCE) == set(model.output_names)
    assert ENCODER_COUNTS_PER_REV == 1024
    assert MEASUREMENT_VARIANCE["theta"] == pytest.approx((0.5 * 2 * math.pi / 1024) ** 2, rel=1e-4)
    assert MEASUREMENT_VARIANCE["x"] == 2.7878e-9


def test_upright_is_unstable_with_rate_sqrt_g_over_L(model):
    # theta'' = (g / L) (theta - pi) about upright with zeta = 0: eigenvalues +-sqrt(g/L) and 0 (computed).
    L = 0.1258
    eig = np.sort(linearize(model, _params(model, zeta=0.0), at="upright").eigenvalues.real)
    assert eig == pytest.approx([-math.sqrt(G / L), 0.0, math.sqrt(G / L)], abs=1e-9)


# ---------------------------------------------------- joint torque, energy
def test_joint_torque_is_the_seed_damping_torque(model):
    # seed 004 eq. 2: the damping torque -c theta_dot acts on the pendulum joint; so the
    # undamped model driven by tau = -c theta_dot must equal the damped model, at any
    # state and input, with c = 2 zeta m L^2 sqrt(g / L) (eq. 19).
    L, zeta, m = 0.1258, 0.0327, 0.05
    p_damped = _params(model, L=L, zeta=zeta, m=m)
    p_free = _params(model, L=L, zeta=0.0, m=m)
    c = 2 * zeta * m * L**2 * math.sqrt(G / L)
    rng = np.random.default_rng(4)
    for _ in range(5):
        x = rng.normal(size=3) * [0.1, 1.0, 0.5]
        u = rng.normal(size=1) * 0.3
        theta_dot = (x[2] - u[0] * math.cos(x[1])) / L
        lhs = np.array(model.f(x, u, p_damped)).ravel()
        rhs = np.array(model.f_tau(x, u, p_free, [-c * theta_dot])).ravel()
        assert np.allclose(lhs, rhs, rtol=1e-12, atol=1e-12)


def test_joint_torque_power_equals_energy_rate(model):
    # Cart at rest: dE/dt = tau * theta_dot (a generalised force on theta does work tau dtheta).
    p = _params(model, zeta=0.0)
    L = 0.1258
    grad_E = ca.Function("gE", [model.x, model.p], [ca.gradient(model.energy, model.x)])
    rng = np.random.default_rng(40)
    for _ in range(5):
        x = rng.normal(size=3) * [0.1, 1.0, 0.5]
        tau = rng.normal()
        xdot = np.array(model.f_tau(x, [0.0], p, [tau])).ravel()
        dE = float(np.dot(np.array(grad_E(x, p)).ravel(), xdot))
        assert dE == pytest.approx(tau * x[2] / L, rel=1e-10, abs=1e-14)


def test_energy_conserved_without_damping(model):
    p = model.parameter_vector("seed004", model.conservative)
    dt, n = 1e-3, 10001  # 10 s
    res = simulate(model, p, [0.0, 1.0, 0.2], np.zeros((n, 1)), dt, method="rk4", substeps=4)
    E = np.array(model.energy_function.map(n)(res.x.T, np.tile(p[:, None], (1, n)))).ravel()
    assert np.max(np.abs(E - E[0])) / E[0] < 1e-6


def test_energy_decays_with_damping(model):
    p = _params(model)
    dt, n = 1e-3, 3001
    res = simulate(model, p, [0.0, 1.0, 0.0], np.zeros((n, 1)), dt, method="rk4", substeps=4)
    E = np.array(model.energy_function.map(n)(res.x.T, np.tile(p[:, None], (1, n)))).ravel()
    assert np.all(np.diff(E) <= 1e-15)
    assert E[-1] < 0.8 * E[0]


# ------------------------------------------------ nonlinear vs linearised
@pytest.mark.parametrize(
    "at, dx0, v_c, horizon",
    [
        ("down", [1e-4, 2e-3, -1e-4], 1e-4, 1.0),
        ("upright", [1e-4, 1e-5, 1e-5], 1e-5, 0.5),
    ],
)
def test_nonlinear_agrees_with_linearisation(model, at, dx0, v_c, horizon):
    p = _params(model)
    lin = linearize(model, p, at=at)
    dt = 1e-3
    n = int(round(horizon / dt)) + 1
    x0 = np.array(lin.x0) + dx0
    res = simulate(model, p, x0, np.full((n, 1), v_c), dt, method="rk4", substeps=2)
    # exact linear response to a constant input: expm of the augmented matrix [[A, B], [0, 0]]
    M = np.zeros((4, 4))
    M[:3, :3], M[:3, 3:] = lin.A, lin.B
    z0 = np.concatenate([dx0, [v_c]])
    lin_x = np.array([scipy.linalg.expm(M * t) @ z0 for t in res.t[::50]])[:, :3]
    err = res.x[::50] - lin.x0 - lin_x
    scale = np.max(np.abs(lin_x), axis=0)
    # the neglected terms are of order |dx|^2 relative to the linear response (|dx| <= 2e-3;
    # observed <= 2e-6), so 1e-4 leaves margin while a wrong A or B fails by far
    assert np.all(np.max(np.abs(err), axis=0) <= 1e-4 * scale + 1e-12)

