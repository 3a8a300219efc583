"""Tests of the rotary inverted (Furuta) pendulum model.

Published numbers come from seed 003 (Furuta pendulum virtual lab, Imperial)
Part IV section 1 and Part V, and seed 002 (rotary inverted pendulum, Polimi)
chapters 2-5; every other number is computed here, as its comment says.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from pendid import get_model
from pendid.errors import ConfigError
from pendid.linear import linearize, lqr, place_poles
from pendid.models.furuta import GRAVITY, QUBE_SERVO2
from pendid.simulate import simulate

PRESETS = ["srv02_seed003", "srv02_seed002_nominal", "srv02_seed002_identified", "qube_servo2", "qube_servo2_identified"]

# seed 003 Part IV section 1.1 (downward position), state [theta, alpha, theta_dot, alpha_dot]
A_DOWN_003 = [
    [0, 0, 1, 0],
    [0, 0, 0, 1],
    [0, 52.837, -19.507, 0.654],
    [0, -98.082, 19.469, -1.214],
]
B_DOWN_003 = [0, 0, 35.066, -34.997]
EIG_DOWN_003 = [0, -17.376, -1.673 + 6.936j, -1.673 - 6.936j]
# seed 003 Part IV section 1.2 (upward position)
A_UP_003 = [
    [0, 0, 1, 0],
    [0, 0, 0, 1],
    [0, 52.837, -19.507, -0.654],
    [0, 98.082, -19.469, -1.214],
]
B_UP_003 = [0, 0, 35.066, 34.997]
EIG_UP_003 = [0, -22.840, 7.372, -5.253]
# seed 003 Part V section 2 (LQR, Q = diag(0.01, 1, 1, 1)) and section 1.2 (pole placement)
Q_003 = [0.01, 1.0, 1.0, 1.0]
K_LQR_DOWN_003 = [0.0316, -0.8247, 0.0875, -0.0966]  # R = 10
EIG_LQR_DOWN_003 = [-0.0494, -2.0693 + 6.3241j, -2.0693 - 6.3241j, -22.9819]
K_LQR_UP_003 = [-0.0100, 12.6269, -1.1253, 1.5628]  # R = 100
EIG_LQR_UP_003 = [-0.0177, -5.3501, -7.1760, -23.4105]
K_PP_UP_003 = [-1.0414, 14.4046, -1.3955, 1.8348]  # poles {-3, -23, -4, -6}
K_PP_DOWN_003 = [-2.7167, 21.1114, -2.2576, 2.7844]  # poles {-3, -18, -8, -10}, Part V section 1.1


@pytest.fixture(scope="module")
def model():
    return get_model("furuta")


def _lin(model, preset, at, **overrides):
    return linearize(model, model.parameter_vector(preset, overrides), at=at)


def _sorted(z):
    z = np.asarray(z, dtype=complex)
    return z[np.lexsort((z.imag, z.real))]


def _assert_published(actual, published):
    # seed values are rounded to the digits printed: relative 1e-3 or absolute 1e-3
    np.testing.assert_allclose(np.asarray(actual), np.asarray(published), rtol=1e-3, atol=1e-3)


# ----------------------------------------------------------------- structure
def test_signals_joints_and_presets(model):
    assert model.state_names == ["theta", "alpha", "theta_dot", "alpha_dot"]
    assert [s.unit for s in model.states] == ["rad", "rad", "rad/s", "rad/s"]
    assert model.input_names == ["V"] and model.inputs[0].unit == "V"
    assert model.output_names == ["theta", "alpha"]
    arm, pendulum = model.joint("arm"), model.joint("pendulum")
    assert (arm.position, arm.velocity, arm.unit) == ("theta", "theta_dot", "N m")
    assert (pendulum.position, pendulum.velocity, pendulum.unit) == ("alpha", "alpha_dot", "N m")
    assert sorted(model.presets) == sorted(PRESETS)
    assert model.default_preset == "srv02_seed003"
    assert model.conservative == {"Br": 0.0, "Bp": 0.0, "km": 0.0}
    assert model.equilibrium("upright").x == (0.0, 0.0, 0.0, 0.0)
    assert model.equilibrium("down").x == (0.0, math.pi, 0.0, 0.0)


def test_unknown_equilibrium_and_preset_are_refused(model):
    with pytest.raises(ConfigError, match="no equilibrium 'inverted'.*upright"):
        linearize(model, model.parameter_vector(), at="inverted")
    with pytest.raises(ConfigError, match="no preset 'qube'.*qube_servo2"):
        model.parameter_vector("qube")


@pytest.mark.parametrize("preset", PRESETS)
def test_preset_inside_bounds_finite_f_and_equilibria(model, preset):
    p = model.parameter_vector(preset)
    for q in model.parameters:
        assert q.lower <= p[model.parameter_index(q.name)] <= q.upper, q.name
    xdot = np.array(model.f([0.4, 2.0, -1.5, 3.0], [2.5], p)).ravel()
    assert xdot.shape == (4,) and np.all(np.isfinite(xdot))
    for name in ("down", "upright"):
        eq = model.equilibrium(name)
        assert np.allclose(np.array(model.f(eq.x, eq.u, p)).ravel(), 0.0, atol=1e-12)
        lin = linearize(model, p, at=name)
        for mat in (lin.A, lin.B, lin.C, lin.D):
            assert np.all(np.isfinite(mat))
        np.testing.assert_array_equal(lin.C, [[1, 0, 0, 0], [0, 1, 0, 0]])


@pytest.mark.parametrize("preset", PRESETS)
def test_upright_has_one_unstable_mode_and_down_none(model, preset):
    # Furuta pendulum physics: one pole at 0 (free arm angle) at both equilibria,
    # exactly one right-half-plane pole upright, none hanging.
    up = _lin(model, preset, "upright").eigenvalues
    down = _lin(model, preset, "down").eigenvalues
    assert np.sum(up.real > 1e-9) == 1
    assert np.all(down.real < 1e-9)
    assert np.min(np.abs(up)) < 1e-9 and np.min(np.abs(down)) < 1e-9


# ------------------------------------------------- seed 003 published numbers
def test_seed003_downward_linearisation(model):
    lin = _lin(model, "srv02_seed003", "down")
    _assert_published(lin.A, A_DOWN_003)
    _assert_published(lin.B.ravel(), B_DOWN_003)
    _assert_published(_sorted(lin.eigenvalues), _sorted(EIG_DOWN_003))


def test_seed003_upright_linearisation(model):
    lin = _lin(model, "srv02_seed003", "upright")
    _assert_published(lin.A, A_UP_003)
    _assert_published(lin.B.ravel(), B_UP_003)
    _assert_published(_sorted(lin.eigenvalues), _sorted(EIG_UP_003))


def test_seed003_lqr_gains_and_closed_loop_poles(model):
    down = _lin(model, "srv02_seed003", "down")
    K = lqr(down, Q_003, 10.0)
    _assert_published(K.ravel(), K_LQR_DOWN_003)
    _assert_published(_sorted(np.linalg.eigvals(down.A - down.B @ K)), _sorted(EIG_LQR_DOWN_003))
    up = _lin(model, "srv02_seed003", "upright")
    K = lqr(up, Q_003, 100.0)
    _assert_published(K.ravel(), K_LQR_UP_003)
    _assert_published(_sorted(np.linalg.eigvals(up.A - up.B @ K)), _sorted(EIG_LQR_UP_003))


def test_seed003_pole_placement_gains(model):
    up = _lin(model, "srv02_seed003", "upright")
    _assert_published(place_poles(up, [-3, -23, -4, -6]).ravel(), K_PP_UP_003)
    # Seed 003 prints K_d for the *downward* poles {-3, -18, -8, -10}, but its numbers are
    # what `place` gives with the upright (A, B): reproduced here as published.
    _assert_published(place_poles(up, [-3, -18, -8, -10]).ravel(), K_PP_DOWN_003)


# ------------------------------------------------- seed 002 published numbers
# Table 2.1 prints J_a, J_p, B_p to one significant digit, so the model built
# from it matches seed 002's own matrices to a few per cent only: 5 % here.
def test_seed002_identified_upright_poles(model):
    # seed 002 section 4.1: poles of Eq. 1.25 {0; 6.41; -6.42; -17.02}
    eig = _sorted(_lin(model, "srv02_seed002_identified", "upright").eigenvalues).real
    np.testing.assert_allclose(eig[[0, 1, 3]], [-17.02, -6.42, 6.41], rtol=0.05)
    assert abs(eig[2]) < 1e-9


def test_seed002_identified_downward_transfer_function(model):
    # seed 002 eqs. 3.1-3.2: G_Vtheta = 27.22 (s^2 + 0.46 s + 42.42) / (s (s + 16.25)(s^2 + 0.79 s + 43.12))
    lin = _lin(model, "srv02_seed002_identified", "down")
    eig = _sorted(lin.eigenvalues)
    assert eig[0].real == pytest.approx(-16.25, rel=0.05)
    assert abs(eig[1]) == pytest.approx(math.sqrt(43.12), rel=0.05)  # natural frequency of the pair
    assert abs(eig[-1]) < 1e-9
    # leading numerator coefficient of G_Vtheta (s^2 term) is B[theta_dot]
    assert lin.B[2, 0] == pytest.approx(27.22, rel=0.05)
    # zeros of G_Vtheta: s^2 + 0.46 s + 42.42, i.e. C (sI - A)^-1 B = 0 for C = e_theta
    zeros = scipy.linalg.eigvals(
        np.block([[lin.A, lin.B], [np.array([[1.0, 0, 0, 0]]), np.zeros((1, 1))]]),
        np.block([[np.eye(4), np.zeros((4, 1))], [np.zeros((1, 5))]]),
    )
    zeros = zeros[np.isfinite(zeros)]
    assert zeros.size == 2
    np.testing.assert_allclose(np.abs(zeros), math.sqrt(42.42), rtol=0.05)
    # Table 3.1: DC gain of G_Vthetadot 1.65 rad/s per V; steady state of [alpha, theta_dot, alpha_dot]
    sub = [1, 2, 3]
    x_ss = -np.linalg.solve(lin.A[np.ix_(sub, sub)], lin.B[sub, 0])
    assert x_ss[1] == pytest.approx(1.65, rel=0.05)


def test_seed002_identified_upright_energy(model):
    # seed 002 section 5.2: E_d = 2 g m_p l_p = 0.073 J (upright at rest, potential eq. 5.3)
    E = model.energy_function([0.0, 0.0, 0.0, 0.0], model.parameter_vector("srv02_seed002_identified"))
    assert float(E) == pytest.approx(0.073, abs=5e-4)
    E_down = model.energy_function([0.0, math.pi, 0.0, 0.0], model.parameter_vector("srv02_seed002_identified"))
    assert abs(float(E_down)) < 1e-12


def _alpha_resonance(lin):
    w = np.linspace(1.0, 15.0, 2801)
    gain = [abs(np.linalg.solve(1j * wk * np.eye(4) - lin.A, lin.B[:, 0])[1]) for wk in w]
    return w[int(np.argmax(gain))]


def test_seed002_nominal_alpha_resonance_supports_jp_reading(model):
    # seed 002 Table 2.4: nominal model's alpha resonance at 6.30-6.60 rad/s (on the data's
    # frequency grid).  With J_p = 1.2e-3 the preset resonates within 10 % of 6.6 rad/s;
    # with the printed 1.2e-2 it would sit near 3.6 rad/s.
    w_read = _alpha_resonance(_lin(model, "srv02_seed002_nominal", "down"))
    w_printed = _alpha_resonance(_lin(model, "srv02_seed002_nominal", "down", Jp=1.2e-2))
    assert w_read == pytest.approx(6.6, rel=0.10)
    assert w_printed < 4.0


# ------------------------------------------------------------- QUBE-Servo 2
def test_qube_preset_maps_the_makers_values(model):
    p = dict(zip(model.parameter_names, model.parameter_vector("qube_servo2")))
    q = QUBE_SERVO2
    assert (p["Rm"], p["kt"], p["km"]) == (8.4, 0.042, 0.042)
    assert (p["Kg"], p["eta_g"], p["eta_m"]) == (1.0, 1.0, 1.0)
    assert (p["mp"], p["r"], p["Br"], p["Bp"]) == (0.024, 0.085, 0.0015, 0.0005)
    assert p["lp"] == pytest.approx(0.129 / 2, rel=1e-15)
    assert p["Jp"] == pytest.approx(0.024 * 0.129**2 / 12, rel=1e-15)
    assert p["Jarm"] == pytest.approx(q["Jm"] + q["Jh"] + q["mr"] * q["Lr"] ** 2 / 12, rel=1e-15)


def _recorded_pd_spectral_radius(lin, alpha_sign):
    """Spectral radius of the QUBE balance loop of ../shared/data/README.md, discretised exactly.

    The README's controller: u = (kp + kd D)(measured - target) summed over theta and alpha,
    kp_theta = 6.0, kd_theta = 1.8, kp_alpha = 30.0, kd_alpha = 2.5, D(z) = (tau/(1+tau Ts))
    (1 - z^-1)/(1 - z^-1/(1+tau Ts)), tau = 50, Ts = 0.002 s; zero-order hold on u.
    ``alpha_sign`` maps the model's alpha to the recorded one.
    """
    Ts, tau = 0.002, 50.0
    M = scipy.linalg.expm(np.block([[lin.A, lin.B], [np.zeros((1, 5))]]) * Ts)
    Ad, Bd = M[:4, :4], M[:4, 4:]
    c = 1.0 / (1.0 + tau * Ts)
    gd = tau * c
    C = np.hstack([np.diag([1.0, alpha_sign]), np.zeros((2, 2))])  # recorded [theta, alpha]
    kp, kd = np.array([6.0, 30.0]), np.array([1.8, 2.5])
    # closed-loop state [x (4), y[k-1] (2), d[k-1] (2)], d = gd (y - y_prev) + c d_prev
    u_row = np.concatenate([(kp + kd * gd) @ C, -kd * gd, kd * c])
    Z = np.zeros((8, 8))
    Z[:4, :4] = Ad
    Z[:4, :] += Bd @ u_row[None, :]
    Z[4:6, :4] = C
    Z[6:8, :4] = gd * C
    Z[6:8, 4:6] = -gd * np.eye(2)
    Z[6:8, 6:8] = c * np.eye(2)
    return np.max(np.abs(np.linalg.eigvals(Z)))


def test_qube_preset_is_balanced_by_the_recorded_pd_loop_with_mirrored_alpha(model):
    # The real QUBE loop balanced the pendulum; in the model it does so only when the
    # recorded alpha counts the other way from this model's alpha (computed here).
    up = _lin(model, "qube_servo2", "upright")
    assert _recorded_pd_spectral_radius(up, alpha_sign=-1.0) < 1.0
    assert _recorded_pd_spectral_radius(up, alpha_sign=+1.0) > 1.05


# ------------------------------------------------------------------- joints
def test_joint_torques_act_as_generalised_forces(model):
    p = model.parameter_vector()
    names = model.parameter_names
    get = dict(zip(names, p))
    x = np.array([0.3, 0.7, 0.0, -1.2])  # theta_dot = 0: no back-e.m.f.
    V = 1.7
    tau_m = get["eta_g"] * get["Kg"] * get["eta_m"] * get["kt"] * V / get["Rm"]
    # motor torque and an external arm torque of the same size are the same generalised force
    np.testing.assert_allclose(
        np.array(model.f_tau(x, [0.0], p, [tau_m, 0.0])).ravel(), np.array(model.f(x, [V], p)).ravel(), rtol=1e-12
    )
    # viscous damping equals an external joint torque -B * velocity on the same joint
    x = np.array([0.3, 0.7, 0.9, -1.2])
    p_free = model.parameter_vector(overrides={"Br": 0.0, "Bp": 0.0})
    tau = [-get["Br"] * x[2], -get["Bp"] * x[3]]
    np.testing.assert_allclose(
        np.array(model.f_tau(x, [V], p_free, tau)).ravel(), np.array(model.f(x, [V], p)).ravel(), rtol=1e-12
    )


# ------------------------------------------------------- energy and dynamics
@pytest.mark.parametrize("preset", ["srv02_seed003", "qube_servo2"])
def test_energy_is_conserved_without_damping(model, preset):
    p = model.parameter_vector(preset, model.conservative)
    get = dict(zip(model.parameter_names, p))
    scale = 2.0 * get["mp"] * GRAVITY * get["lp"]  # potential energy upright at rest
    x0 = [0.2, 2.0, 1.5, -3.0]  # large swing with arm motion
    dt, n = 1e-3, 10_001  # 10 s
    res = simulate(model, p, x0, np.zeros((n, 1)), dt, method="rk4", substeps=4)
    E = np.array(model.energy_function.map(n)(res.x.T, np.tile(p[:, None], (1, n)))).ravel()
    assert np.all(np.isfinite(E)) and np.ptp(res.x[:, 1]) > 1.0
    assert np.max(np.abs(E - E[0])) / scale < 1e-6


@pytest.mark.parametrize(
    ("preset", "at", "dx0", "du"),
    [
        ("srv02_seed003", "down", [2e-3, -3e-3, 1e-2, 2e-2], 0.05),
        ("srv02_seed003", "upright", [1e-4, 2e-4, -1e-4, 3e-4], 0.002),
        ("qube_servo2", "upright", [1e-4, -2e-4, 1e-4, 2e-4], 0.002),
    ],
)
def test_nonlinear_matches_linearisation_near_equilibrium(model, preset, at, dx0, du):
    p = model.parameter_vector(preset)
    lin = linearize(model, p, at=at)
    dt, n = 1e-3, 501  # 0.5 s
    res = simulate(model, p, lin.x0 + np.array(dx0), np.full((n, 1), lin.u0[0] + du), dt, method="rk4", substeps=4)
    # linear response with a constant input step: expm of the augmented matrix [[A, B], [0, 0]]
    M = np.block([[lin.A, lin.B], [np.zeros((1, 5))]])
    z0 = np.concatenate([dx0, [du]])
    lin_x = np.array([scipy.linalg.expm(M * tk)[:4] @ z0 for tk in res.t])
    dev = res.x - lin.x0
    peak = np.max(np.abs(lin_x), axis=0)
    assert np.all(peak > 1e-4)
    # only second-order terms differ at these amplitudes: under 0.2 % of each peak
    # (measured here: at most 3e-4 of the peak)
    assert np.all(np.max(np.abs(dev - lin_x), axis=0) < 2e-3 * peak)
