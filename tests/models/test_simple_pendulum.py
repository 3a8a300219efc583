"""Tests of the torque-driven simple pendulum (DFKI torque-limited pendulum)."""

from __future__ import annotations

import math
import re

import casadi as ca
import numpy as np
import pytest
import scipy.linalg

from pendid import get_model
from pendid.linear import linearize
from pendid.models.simple_pendulum import GRAVITY
from pendid.simulate import simulate

from tests.paths import SHARED_DATA

G = GRAVITY
DFKI_DIR = SHARED_DATA / "dfki_simple_pendulum"
needs_dfki = pytest.mark.skipif(not DFKI_DIR.is_dir(), reason="../shared/data/dfki_simple_pendulum absent")

# pd_system_identification_result.txt (the lab's identification of its rig)
J_ID, MCX_ID, FV_ID = 0.06259, 0.1022, 0.04707


@pytest.fixture(scope="module")
def model():
    return get_model("simple_pendulum")


def _params(model, preset="dfki", **overrides):
    return model.parameter_vector(preset, overrides)


def _upward_crossing_times(t, s):
    """Times at which ``s`` crosses zero upwards, linearly interpolated."""
    idx = np.nonzero((s[:-1] < 0) & (s[1:] >= 0))[0]
    return t[idx] - s[idx] * (t[idx + 1] - t[idx]) / (s[idx + 1] - s[idx])


# ----------------------------------------------------------------- structure
def test_signals_and_joint(model):
    assert model.state_names == ["q", "q_dot"]
    assert [s.unit for s in model.states] == ["rad", "rad/s"]
    assert model.input_names == ["tau"]
    assert model.output_names == ["q"]
    assert model.parameter_names == ["J", "m_cx", "Fv"]
    joint = model.joint("pendulum")
    assert (joint.position, joint.velocity, joint.unit) == ("q", "q_dot", "N m")
    assert ca.is_equal(model.joint_velocity("pendulum"), model.x[model.state_index("q_dot")])
    assert model.conservative == {"Fv": 0.0}
    assert model.default_preset == "dfki"


def test_dfki_preset_is_the_labs_identification(model):
    # pd_system_identification_result.txt: J = 6.259e-02, m*cx = 1.022e-01, Fv = 4.707e-02
    p = _params(model)
    assert p.tolist() == [J_ID, MCX_ID, FV_ID]


def test_dfki_nominal_preset_is_point_mass_from_yaml(model):
    # sp_parameters_ilqr.yaml: mass 0.6755 kg, length 0.4 m, damping 0.35, inertia None -> J = m l^2
    p = _params(model, "dfki_nominal")
    assert p == pytest.approx([0.6755 * 0.4**2, 0.6755 * 0.4, 0.35], rel=1e-15)


@pytest.mark.parametrize("preset", ["dfki", "dfki_nominal"])
def test_presets_give_finite_f_and_equilibria(model, preset):
    p = model.parameter_vector(preset)
    for q in model.parameters:
        assert q.lower <= p[model.parameter_index(q.name)] <= q.upper
    xdot = np.array(model.f([1.2, -3.0], [0.7], p)).ravel()
    assert xdot.shape == (2,) and np.all(np.isfinite(xdot))
    for name in ("down", "upright"):
        eq = model.equilibrium(name)
        assert np.allclose(np.array(model.f(eq.x, eq.u, p)).ravel(), 0.0, atol=1e-12)


# ------------------------------------------------------ shared DFKI files
@needs_dfki
def test_presets_match_the_published_files(model):
    text = (DFKI_DIR / "pd_system_identification_result.txt").read_text()
    published = {
        key: float(re.search(rf"^{re.escape(key)}\s*=\s*([-+0-9.eE]+)", text, re.M).group(1))
        for key in ("J", "m*cx", "Fv")
    }
    p = _params(model)
    assert p[model.parameter_index("J")] == published["J"]
    assert p[model.parameter_index("m_cx")] == published["m*cx"]
    assert p[model.parameter_index("Fv")] == published["Fv"]

    import yaml

    cfg = yaml.safe_load((DFKI_DIR / "sp_parameters_ilqr.yaml").read_text())
    assert cfg["inertia"] in (None, "None")  # the lab's plant then uses J = m l^2
    p_nom = _params(model, "dfki_nominal")
    assert p_nom == pytest.approx(
        [cfg["mass"] * cfg["length"] ** 2, cfg["mass"] * cfg["length"], cfg["damping"]], rel=1e-15
    )
    assert cfg["gravity"] == G


@needs_dfki
def test_data_convention_zero_is_hanging_down():
    # Every swing-up run starts hanging down at q ~ 0 and ends upright at q = pi (mod 2 pi),
    # the model's "down" and "upright" equilibria.
    for run in ("ddp", "direct_collocation", "ilqr", "energy_shaping", "pd_system_identification"):
        data = np.loadtxt(DFKI_DIR / f"{run}_measured.csv", delimiter=",", skiprows=1)
        q = data[:, 1]
        assert abs(q[0]) < 0.01
        wrapped = (q[-1] + math.pi) % (2 * math.pi) - math.pi
        assert abs(abs(wrapped) - math.pi) < 0.05


# -------------------------------------------------------- linear facts
def test_small_oscillation_period_linear(model):
    # Without friction: omega_n = sqrt(m_cx g / J), T = 2 pi sqrt(J / (m_cx g)) = 1.5699 s (computed).
    T = 2 * math.pi * math.sqrt(J_ID / (MCX_ID * G))
    assert T == pytest.approx(1.5699, abs=1e-4)
    lin = linearize(model, _params(model, Fv=0.0), at="down")
    assert 2 * math.pi / np.max(np.abs(lin.eigenvalues.imag)) == pytest.approx(T, rel=1e-12)
    assert np.allclose(lin.eigenvalues.real, 0.0, atol=1e-12)


def test_small_oscillation_period_simulated(model):
    # Release from 0.01 rad without friction: zero crossings one period apart; the amplitude
    # correction T theta0^2 / 16 = 1e-5 s (computed) is below the tolerance.
    T = 2 * math.pi * math.sqrt(J_ID / (MCX_ID * G))
    dt = 1e-3
    n = 8001
    res = simulate(model, _params(model, Fv=0.0), [0.01, 0.0], np.zeros((n, 1)), dt, method="rk4", substeps=2)
    crossings = _upward_crossing_times(res.t, res.x[:, 0])
    assert len(crossings) >= 4
    assert np.diff(crossings) == pytest.approx(T, abs=1e-4)


def test_damped_eigenvalues_at_down(model):
    # J s^2 + Fv s + m_cx g = 0: s = -Fv / (2 J) +- i sqrt(m_cx g / J - (Fv / (2 J))^2) (computed).
    a, b = MCX_ID * G / J_ID, FV_ID / J_ID
    omega_d = math.sqrt(a - b**2 / 4)
    expected = [complex(-b / 2, -omega_d), complex(-b / 2, omega_d)]
    eig = sorted(linearize(model, _params(model), at="down").eigenvalues, key=lambda z: z.imag)
    assert np.allclose(eig, expected, rtol=1e-12)


def test_upright_has_one_unstable_eigenvalue(model):
    # Without friction: J dq'' = m_cx g dq about q = pi, so s = +-sqrt(m_cx g / J) = +-4.0023 1/s (computed).
    rate = math.sqrt(MCX_ID * G / J_ID)
    assert rate == pytest.approx(4.0023, abs=1e-4)
    eig = np.sort(linearize(model, _params(model, Fv=0.0), at="upright").eigenvalues.real)
    assert eig == pytest.approx([-rate, rate], rel=1e-12)
    # with friction: s = (-b +- sqrt(b^2 + 4 a)) / 2, exactly one positive (computed)
    a, b = MCX_ID * G / J_ID, FV_ID / J_ID
    eig = np.sort(linearize(model, _params(model), at="upright").eigenvalues.real)
    assert eig == pytest.approx([(-b - math.sqrt(b**2 + 4 * a)) / 2, (-b + math.sqrt(b**2 + 4 * a)) / 2], rel=1e-12)
    assert np.sum(eig > 0) == 1


def test_linear_matrices(model):
    # A = [[0, 1], [-+m_cx g / J, -Fv / J]], B = [0, 1 / J], C = [1, 0], D = 0 (computed by hand).
    p = _params(model)
    for at, sign in (("down", -1.0), ("upright", 1.0)):
        lin = linearize(model, p, at=at)
        assert np.allclose(lin.A, [[0, 1], [sign * MCX_ID * G / J_ID, -FV_ID / J_ID]], rtol=1e-12)
        assert np.allclose(lin.B, [[0], [1 / J_ID]], rtol=1e-12)
        assert np.array_equal(lin.C, [[1.0, 0.0]])
        assert np.array_equal(lin.D, [[0.0]])


# ---------------------------------------------------- joint torque, energy
def test_joint_torque_acts_like_motor_torque(model):
    p = _params(model)
    rng = np.random.default_rng(7)
    for _ in range(5):
        x = rng.normal(size=2) * [2.0, 3.0]
        tau_motor, tau_ext = rng.normal(size=2)
        lhs = np.array(model.f_tau(x, [tau_motor], p, [tau_ext])).ravel()
        rhs = np.array(model.f(x, [tau_motor + tau_ext], p)).ravel()
        assert np.allclose(lhs, rhs, rtol=1e-12, atol=1e-14)


def test_joint_torque_reproduces_viscous_friction(model):
    # An external torque -Fv q_dot on the joint, with Fv = 0 in the base, is the base's friction.
    rng = np.random.default_rng(8)
    for _ in range(5):
        x = rng.normal(size=2) * [2.0, 3.0]
        lhs = np.array(model.f(x, [0.3], _params(model))).ravel()
        rhs = np.array(model.f_tau(x, [0.3], _params(model, Fv=0.0), [-FV_ID * x[1]])).ravel()
        assert np.allclose(lhs, rhs, rtol=1e-12, atol=1e-14)


def test_power_balance(model):
    # dE/dt = (tau + tau_ext) q_dot - Fv q_dot^2 (computed from the equation of motion)
    p = _params(model)
    grad_E = ca.Function("gE", [model.x, model.p], [ca.gradient(model.energy, model.x)])
    rng = np.random.default_rng(9)
    for _ in range(5):
        x = rng.normal(size=2) * [2.0, 3.0]
        tau_motor, tau_ext = rng.normal(size=2)
        xdot = np.array(model.f_tau(x, [tau_motor], p, [tau_ext])).ravel()
        dE = float(np.dot(np.array(grad_E(x, p)).ravel(), xdot))
        assert dE == pytest.approx((tau_motor + tau_ext) * x[1] - FV_ID * x[1] ** 2, rel=1e-10, abs=1e-14)


def test_energy_conserved_without_friction(model):
    p = model.parameter_vector("dfki", model.conservative)
    dt, n = 1e-3, 10001  # 10 s
    res = simulate(model, p, [2.5, 1.0], np.zeros((n, 1)), dt, method="rk4", substeps=4)
    E = np.array(model.energy_function.map(n)(res.x.T, np.tile(p[:, None], (1, n)))).ravel()
    assert np.max(np.abs(E - E[0])) / E[0] < 1e-6


def test_energy_decays_with_friction(model):
    p = _params(model)
    dt, n = 1e-3, 3001
    res = simulate(model, p, [2.5, 0.0], np.zeros((n, 1)), dt, method="rk4", substeps=4)
    E = np.array(model.energy_function.map(n)(res.x.T, np.tile(p[:, None], (1, n)))).ravel()
    assert np.all(np.diff(E) <= 1e-15)
    assert E[-1] < 0.8 * E[0]


# ------------------------------------------------ nonlinear vs linearised
@pytest.mark.parametrize(
    "at, dx0, tau, horizon",
    [
        ("down", [2e-3, -1e-3], 1e-3, 1.5),
        ("upright", [1e-4, 1e-4], 1e-4, 0.8),
    ],
)
def test_nonlinear_agrees_with_linearisation(model, at, dx0, tau, horizon):
    p = _params(model)
    lin = linearize(model, p, at=at)
    dt = 1e-3
    n = int(round(horizon / dt)) + 1
    res = simulate(model, p, lin.x0 + dx0, np.full((n, 1), tau), dt, method="rk4", substeps=2)
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2:] = lin.A, lin.B
    z0 = np.concatenate([dx0, [tau]])
    lin_x = np.array([scipy.linalg.expm(M * t) @ z0 for t in res.t[::50]])[:, :2]
    err = res.x[::50] - lin.x0 - lin_x
    scale = np.max(np.abs(lin_x), axis=0)
    # the neglected sin terms are of order |dq|^2 relative to the linear response (|dq| < 1e-2),
    # so 1e-4 leaves margin while a wrong A or B fails by far
    assert np.all(np.max(np.abs(err), axis=0) <= 1e-4 * scale + 1e-12)
