"""Tests of the double inverted pendulum on a motor-driven cart (seed 001)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
import scipy.linalg

from pendid import get_model
from pendid.errors import ConfigError
from pendid.linear import linearize
from pendid.models.double_pendulum_cart import (
    CLAMP_SHARPNESS,
    FRICTION_SMOOTHING,
    GRAVITY,
    MOTOR_INERTIA_SEED001,
)
from pendid.models.smooth import smooth_clamp
from pendid.simulate import simulate

G = GRAVITY
IX, ITH1, ITH2, IXD, ITH1D, ITH2D, II = range(7)

# Table B values (seed 001 Appendix B), used for the hand computations below.
M0, M1, M2 = 0.84, 0.584, 0.21
I1, I2 = 2.678e-2, 5.217e-3
L1, L1CM, L2CM = 0.535, 0.355, 0.12
RC3, N = 30.32e-3, 5.0
KT, KE, KETA, KTACHO, KREF, RA, LA = 21.44e-3, 21.44e-3, 41.06e-3, 60.0, 1.0, 0.5, 65e-6
KD1, KD2, KDM = 4.0e-4, 4.0e-4, 6.06e-2
# Shorthands of the module docstring (computed from the values above).
H1, H2 = M1 * L1CM + M2 * L1, M2 * L2CM
A_, B_, C_ = I1 + M1 * L1CM**2 + M2 * L1**2, M2 * L1 * L2CM, I2 + M2 * L2CM**2
KT_LOOP = KE + KETA * KTACHO  # V s/rad, eq. 3.12


@pytest.fixture(scope="module")
def model():
    return get_model("double_pendulum_cart")


def _params(model, **overrides):
    return model.parameter_vector("seed001", overrides)


def _no_coulomb(model, **overrides):
    # seed 001's linear model (eqs. 3.28-3.49) carries the Coulomb terms as disturbance
    # inputs M_d1, M_d2, M_dm (omega, eq. 3.43), not in A; K_v1 = K_v2 = 0 already.
    return _params(model, Kd1=0.0, Kd2=0.0, Kdm=0.0, **overrides)


def _pendulum_subsystem(lin):
    """``A_p`` (4 x 4, states theta1, theta1_dot, theta2, theta2_dot) and ``B_2p`` of
    seed 001 eq. 3.32 from the full linearisation: the cart acceleration ``x_dd`` as input.

    The current enters the arms' rows only through the cart force, so with
    ``x_dd = X x + X_i i`` and ``theta_dd = P x + P_i i``, eliminating ``i`` gives
    ``theta_dd = (P - P_i X / X_i) x + (P_i / X_i) x_dd``.
    """
    A = lin.A
    X, Xi = A[IXD, :II], A[IXD, II]
    rows = []
    for r in (ITH1D, ITH2D):
        P, Pi = A[r, :II], A[r, II]
        rows.append((P - Pi * X / Xi, Pi / Xi))
    order = [ITH1, ITH1D, ITH2, ITH2D]
    Ap = np.zeros((4, 4))
    Ap[0, 1] = Ap[2, 3] = 1.0
    Ap[1] = rows[0][0][order]
    Ap[3] = rows[1][0][order]
    B2p = np.array([0.0, rows[0][1], 0.0, rows[1][1]])
    return Ap, B2p


# ---------------------------------------------------------------- structure
def test_signals_joints_and_flags(model):
    assert model.state_names == ["x", "theta1", "theta2", "x_dot", "theta1_dot", "theta2_dot", "i"]
    assert [s.unit for s in model.states] == ["m", "rad", "rad", "m/s", "rad/s", "rad/s", "A"]
    # seed 001 Table B.4: U "control signal (voltage)", the amplifier command of eq. 3.8
    assert model.input_names == ["U"] and model.inputs[0].unit == "V"
    # seed 001 eqs. 3.34 / 3.47: the rig measures x, theta1 and theta3 = theta2 - theta1
    assert model.output_names == ["x", "theta1", "theta3"]
    joints = {j.name: (j.position, j.velocity, j.unit) for j in model.joints}
    assert joints == {
        "cart": ("x", "x_dot", "N"),
        "link1": ("theta1", "theta1_dot", "N m"),
        "link2": ("theta2", "theta2_dot", "N m"),
    }
    assert model.stiff
    assert model.conservative == {
        "Kv1": 0.0, "Kv2": 0.0, "Kvm": 0.0, "Kd1": 0.0, "Kd2": 0.0, "Kdm": 0.0, "I_max": 0.0,
    }
    assert set(model.equilibria) == {"down", "upright", "down_up", "up_down"}


def test_outputs_are_cart_lower_joint_and_upper_joint(model):
    p = _params(model)
    x = np.array([0.12, 0.3, -0.2, 0.1, 0.5, -0.4, 1.5])
    y = np.array(model.h(x, p)).ravel()
    assert y == pytest.approx([0.12, 0.3, -0.5], abs=1e-15)


def test_preset_holds_table_b_values(model):
    p = _params(model)
    expected = {
        "m0": M0, "m1": M1, "m2": M2, "I1": I1, "I2": I2, "l1": L1, "l1cm": L1CM, "l2cm": L2CM,
        "rc3": RC3, "N": N, "Kt": KT, "Ke": KE, "Keta": KETA, "Ktacho": KTACHO, "Kref": KREF,
        "Ra": RA, "La": LA, "Kd1": KD1, "Kd2": KD2, "Kdm": KDM,
        "I_max": 8.0,  # seed 001 §3.7.2
        "Kv1": 0.0, "Kv2": 0.0,  # seed 001 §3.3.2-3.3.3
    }
    for name, value in expected.items():
        assert p[model.parameter_index(name)] == value, name
    # Im = I_rm + I_c, eqs. B.1-B.2: I_c = 0.5 (5.3e-3 * 5.3e-3^2 + (0.1 * 28.27e-3^2
    # + 2 * 0.675 * 30.32e-3^2 + 2 * 0.1 * 5e-3^2) / 25) = 2.6594e-5 (by hand), Im = 3.3064e-5
    assert MOTOR_INERTIA_SEED001 == pytest.approx(3.3064e-5, rel=1e-4)
    assert p[model.parameter_index("Im")] == MOTOR_INERTIA_SEED001
    for q in model.parameters:
        assert q.lower <= p[model.parameter_index(q.name)] <= q.upper, q.name
        assert q.lower <= model.conservative.get(q.name, q.lower) <= q.upper, q.name


@pytest.mark.parametrize("preset", ["seed001"])
def test_preset_gives_finite_f_and_equilibria(model, preset):
    p = model.parameter_vector(preset)
    xdot = np.array(model.f([0.1, 0.4, -0.3, 0.2, 1.0, -2.0, 3.0], [2.0], p)).ravel()
    assert xdot.shape == (7,) and np.all(np.isfinite(xdot))
    for eq in model.equilibria.values():
        assert np.allclose(np.array(model.f(eq.x, eq.u, p)).ravel(), 0.0, atol=1e-12), eq.name
    assert model.equilibrium("upright").x == (0.0,) * 7
    assert model.equilibrium("down").x[1:3] == (math.pi, math.pi)


def test_unknown_equilibrium_is_refused(model):
    with pytest.raises(ConfigError, match="no equilibrium 'inverted'.*have: down, upright"):
        model.equilibrium("inverted")


# ----------------------------------------------------- equations of motion
def _smooth_sign(v):
    return np.tanh(v / FRICTION_SMOOTHING)


def test_equations_are_euler_lagrange_of_appendix_a(model):
    # Independent derivation: L = T - P of seed 001 eqs. A.3-A.13 (positions A.5-A.7 differentiated
    # by CasADi) plus the rotor/belt kinetic energy Im theta_m_dot^2 / 2 with theta_m = N x / rc3
    # (eq. A.32); generalised forces from eqs. 3.13, A.17-A.18 (upper joint on theta2 - theta1,
    # Appendix D.2.2) and the external joint forces.  Must equal the model's f_tau.
    q = ca.SX.sym("q", 3)
    qd = ca.SX.sym("qd", 3)
    xc, t1, t2 = q[0], q[1], q[2]
    p1 = ca.vertcat(xc - L1CM * ca.sin(t1), L1CM * ca.cos(t1))
    p2 = ca.vertcat(xc - L1 * ca.sin(t1) - L2CM * ca.sin(t2), L1 * ca.cos(t1) + L2CM * ca.cos(t2))
    v1 = ca.jtimes(p1, q, qd)
    v2 = ca.jtimes(p2, q, qd)
    im = MOTOR_INERTIA_SEED001
    T = (
        0.5 * M0 * qd[0] ** 2 + 0.5 * M1 * ca.dot(v1, v1) + 0.5 * M2 * ca.dot(v2, v2)
        + 0.5 * I1 * qd[1] ** 2 + 0.5 * I2 * qd[2] ** 2 + 0.5 * im * (N / RC3 * qd[0]) ** 2
    )
    P = M1 * G * p1[1] + M2 * G * p2[1]
    Lag = T - P
    dL_dqd = ca.gradient(Lag, qd)
    Mq = ca.jacobian(dL_dqd, qd)
    rhs_no_Q = ca.gradient(Lag, q) - ca.jacobian(dL_dqd, q) @ qd
    lagrange = ca.Function("lag", [q, qd], [Mq, rhs_no_Q])

    p = _params(model, Kv1=2e-3, Kv2=3e-3, Kvm=1e-4)  # viscous terms on to check them too
    rng = np.random.default_rng(7)
    for _ in range(6):
        qv = rng.normal(size=3) * [0.2, 2.0, 2.0]
        qdv = rng.normal(size=3) * [0.3, 2.0, 2.0]
        cur = rng.normal() * 3.0
        tau = rng.normal(size=3) * [1.0, 0.05, 0.05]
        Mv, r = (np.array(v) for v in lagrange(qv, qdv))
        gear = N / RC3
        th3d = qdv[2] - qdv[1]
        upper = KD2 * _smooth_sign(th3d) + 3e-3 * th3d
        Q = np.array(
            [
                gear * (KT * cur - KDM * _smooth_sign(qdv[0]) - 1e-4 * gear * qdv[0]) + tau[0],
                -KD1 * _smooth_sign(qdv[1]) - 2e-3 * qdv[1] + upper + tau[1],
                -upper + tau[2],
            ]
        )
        qdd = np.linalg.solve(Mv, r.ravel() + Q)
        xs = np.concatenate([qv, qdv, [cur]])
        f = np.array(model.f_tau(xs, [0.7], p, tau)).ravel()
        assert f[:3] == pytest.approx(qdv, abs=0.0)
        assert f[3:6] == pytest.approx(qdd, rel=1e-10, abs=1e-12)


def test_cart_equation_is_seed_eq_3_24_coupling(model):
    # seed 001 eqs. 3.15, 3.22-3.24 (in appendix A's angle convention, F_cm = m_tot x_dd
    # - h1 th1_dd - h2 th2_dd at rest upright):  C_x x_dd - (rc3/N)(h1 th1_dd + h2 th2_dd) = Kt i,
    # C_x = Im N / rc3 + (rc3 / N)(M0 + M1 + M2).
    p = _no_coulomb(model)
    cx = MOTOR_INERTIA_SEED001 * N / RC3 + RC3 / N * (M0 + M1 + M2)
    for cur in (1.0, -3.0):
        f = np.array(model.f([0, 0, 0, 0, 0, 0, cur], [0.0], p)).ravel()
        lhs = cx * f[IXD] - RC3 / N * (H1 * f[ITH1D] + H2 * f[ITH2D])
        assert lhs == pytest.approx(KT * cur, rel=1e-12)


def test_current_equation_is_seed_eq_3_12_within_the_limit(model):
    # seed 001 eq. 3.12 / A.45: La di/dt = Kref Ktacho U - (Ke + Keta Ktacho)(N/rc3) x_dot - Ra i,
    # valid while the demanded current (Kref Ktacho U - (Ke + Keta Ktacho)(N/rc3) x_dot) / Ra
    # is inside the +-8 A limit (here -2.2 A and 1.7 A, computed).
    p = _params(model)
    for U, xd, cur in ((0.05, 0.01, 0.3), (-0.02, -0.005, -1.0)):
        assert abs((KREF * KTACHO * U - KT_LOOP * N / RC3 * xd) / RA) < 2.5
        f = np.array(model.f([0, 0.1, 0.2, xd, 0, 0, cur], [U], p)).ravel()
        expected = (KREF * KTACHO * U - KT_LOOP * N / RC3 * xd - RA * cur) / LA
        assert f[II] == pytest.approx(expected, rel=1e-9)


def test_power_balance(model):
    # d(T + V)/dt + La i di/dt = i u_amp - Ra i^2 - friction power, u_amp = Kref Ktacho U
    # - Keta Ktacho theta_m_dot (eq. 3.8 without the motor's own EMF), Kt = Ke (Table B.4);
    # inside the current limit.  Checks the signs of the motor coupling and of every friction term.
    p = _params(model, Kv1=2e-3, Kv2=3e-3, Kvm=1e-4)
    x = ca.SX.sym("x", 7)
    E = model.energy_function(x, p)
    dE = ca.Function("dE", [x], [ca.gradient(E, x)])
    rng = np.random.default_rng(11)
    gear = N / RC3
    for _ in range(6):
        xs = rng.normal(size=7) * [0.1, 1.5, 1.5, 0.004, 2.0, 2.0, 1.0]
        U = rng.normal() * 0.01
        wm = gear * xs[IXD]
        assert abs((KREF * KTACHO * U - KT_LOOP * wm) / RA) < 5.0  # inside the limit
        f = np.array(model.f(xs, [U], p)).ravel()
        power = float(np.array(dE(xs)).ravel() @ f) + LA * xs[II] * f[II]
        th3d = xs[ITH2D] - xs[ITH1D]
        friction = (
            KDM * _smooth_sign(xs[IXD]) * wm + 1e-4 * wm**2
            + KD1 * _smooth_sign(xs[ITH1D]) * xs[ITH1D] + 2e-3 * xs[ITH1D] ** 2
            + KD2 * _smooth_sign(th3d) * th3d + 3e-3 * th3d**2
        )
        u_amp = KREF * KTACHO * U - KETA * KTACHO * wm
        expected = xs[II] * u_amp - RA * xs[II] ** 2 - friction
        # there the clamp differs from the identity by < exp(-4 (8 - 5)) / 4 = 1.5e-6 A (computed)
        assert power == pytest.approx(expected, rel=1e-6, abs=1e-9)


# ---------------------------------------------------- seed 001 numbers
def test_upright_pendulum_eigenvalues_seed_eq_4_1(model):
    # seed 001 eq. 4.1: the pendulum pole pairs +-6.4 and +-4.1 (1/s), printed to one decimal:
    # tolerance half a unit of the last digit.  Pendulum sub-system with the cart acceleration
    # as input (eq. 3.32); Table B values give +-6.3842, +-4.0833 (computed).
    lin = linearize(model, _no_coulomb(model), at="upright")
    Ap, _ = _pendulum_subsystem(lin)
    eig = np.sort(np.linalg.eigvals(Ap).real)
    assert np.allclose(np.linalg.eigvals(Ap).imag, 0.0, atol=1e-9)
    assert eig == pytest.approx([-6.4, -4.1, 4.1, 6.4], abs=0.05)
    # A_p of eq. 3.33 (mirror-invariant, so the same for G and G_alt) evaluated by hand
    cden = A_ * C_ - B_**2
    expected = np.array(
        [
            [0, 1, 0, 0],
            [H1 * C_ * G / cden, 0, -M2**2 * L2CM**2 * L1 * G / cden, 0],
            [0, 0, 0, 1],
            [-M2 * L1 * L2CM * H1 * G / cden, 0, M2 * L2CM * A_ * G / cden, 0],
        ]
    )
    assert np.allclose(Ap, expected, rtol=1e-10, atol=1e-12)


def test_full_model_eigenvalues_upright(model):
    # seed 001 eq. 4.1 for the full 7-state model: one zero (cart position), the pendulum pairs
    # +-6.4, +-4.1 (rounded as above) and two fast motor poles.
    lin = linearize(model, _no_coulomb(model), at="upright")
    eig = lin.eigenvalues
    assert np.allclose(eig.imag, 0.0, atol=1e-9)
    eig = np.sort(eig.real)
    assert eig[2:] == pytest.approx([-6.4, -4.1, 0.0, 4.1, 6.4], abs=0.05)
    assert abs(eig[4]) < 1e-9
    # The two motor poles sum to trace(A) = -Ra/La less the rest (all other diagonal entries are 0):
    # computed, -7692.3 1/s.  With the Table B values they are -5588.7 and -2103.7 1/s (computed),
    # not eq. 4.1's -7335.6 and -336.8, which would need K_tacho of about 12 instead of 60.
    assert np.sum(eig) == pytest.approx(-RA / LA, rel=1e-9)
    assert eig[:2] == pytest.approx([-5588.7, -2103.7], abs=0.05)


def test_full_linearisation_matches_hand_built_matrix(model):
    # A, B of the full model at upright built by hand from the mass matrix of the module docstring
    # (Lagrange form, eqs. A.19-A.21 with the rotor inertia) and eq. 3.12.
    gear = N / RC3
    Mm = np.array(
        [
            [M0 + M1 + M2 + MOTOR_INERTIA_SEED001 * gear**2, -H1, -H2],
            [-H1, A_, B_],
            [-H2, B_, C_],
        ]
    )
    Minv = np.linalg.inv(Mm)
    A = np.zeros((7, 7))
    A[0:3, 3:6] = np.eye(3)
    A[3:6, 0:3] = Minv @ np.diag([0.0, H1 * G, H2 * G])
    A[3:6, 6] = Minv @ np.array([gear * KT, 0.0, 0.0])
    A[6, 3] = -KT_LOOP * gear / LA
    A[6, 6] = -RA / LA
    B = np.zeros((7, 1))
    B[6, 0] = KREF * KTACHO / LA
    lin = linearize(model, _no_coulomb(model), at="upright")
    assert np.allclose(lin.A, A, rtol=1e-10, atol=1e-9)
    assert np.allclose(lin.B, B, rtol=1e-12)
    assert np.array_equal(lin.C, np.array([[1.0, 0, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0, 0], [0, -1, 1, 0, 0, 0, 0]]))


def test_cart_acceleration_input_matrix_seed_eq_3_51(model):
    # seed 001 eq. 3.51 (G_alt, the Lagrange model that matches the rig): B_2p = [0, 1.9842, 0, -0.1881].
    # Table B gives B_2p = [0, (c h1 - b h2), 0, (a h2 - b h1)] / (a c - b^2) = [0, 2.0114, 0, -0.2328]
    # (computed).  The signs (the convention check of §3.7.1) are asserted; the theta1 entry lies
    # 1.4 % from the printed value and is asserted within 2 %; the theta2 entry is 19 % from the
    # printed -0.1881 (I1 = 0.02868 kg m^2 would give 1.9842 and -0.1882) and is asserted
    # against the hand value only.
    lin = linearize(model, _no_coulomb(model), at="upright")
    _, B2p = _pendulum_subsystem(lin)
    assert B2p[1] > 0 and B2p[3] < 0
    assert B2p[1] == pytest.approx(1.9842, rel=0.02)
    cden = A_ * C_ - B_**2
    assert B2p[1] == pytest.approx((C_ * H1 - B_ * H2) / cden, rel=1e-10)
    assert B2p[3] == pytest.approx((A_ * H2 - B_ * H1) / cden, rel=1e-10)


def test_positive_cart_push_from_upright_seed_3_7_1(model):
    # seed 001 §3.7.1 (Figure 3.6): from rest upright, a positive cart acceleration makes theta1
    # increase and theta2 decrease.  A 0.2 V command for 60 ms pushes the cart to +x.
    p = _params(model)
    n = 61
    res = simulate(model, p, model.equilibrium("upright").x, np.full((n, 1), 0.2), 1e-3, method="collocation")
    x = res.x
    assert np.all(np.diff(x[:, IX]) > 0)
    assert x[5, IXD] > 0
    assert np.all(x[1:, ITH1] > 0)
    assert np.all(x[1:, ITH2] < 0)
    # early on, theta2 / theta1 follows B_2p: (a h2 - b h1) / (c h1 - b h2) = -0.1157 (computed)
    assert x[5, ITH2] / x[5, ITH1] == pytest.approx((A_ * H2 - B_ * H1) / (C_ * H1 - B_ * H2), rel=0.05)


# ----------------------------------------------------------- current limiter
def test_smooth_clamp_properties():
    z = ca.SX.sym("z")
    lim = ca.SX.sym("L")
    sat = smooth_clamp(z, lim, CLAMP_SHARPNESS)
    fun = ca.Function("sat", [z, lim], [sat, ca.jacobian(sat, z)])
    zs = np.concatenate([np.linspace(-700, 700, 281), np.linspace(-12, 12, 241)])
    vals, slopes = (np.array(v).ravel() for v in fun.map(zs.size)(zs, 8.0))
    assert np.all(np.abs(vals) <= 8.0)  # < 8 in exact arithmetic, = 8.0 after rounding deep in
    assert np.all(slopes > -1e-15)
    inside = np.abs(zs) <= 6.0
    # 2 A or more inside the limit: sat(z) - z ~ -exp(-4 (8 - |z|)) / 4 = -8.4e-5 A at most and the
    # slope within exp(-8) = 3.4e-4 of 1 (computed; k = 2 / A)
    assert vals[inside] == pytest.approx(zs[inside], abs=1e-4)
    assert np.all(np.abs(slopes[inside] - 1.0) < 4e-4)
    # knee within ln(2)/4 = 0.173 A of the hard clamp (module docs); deep saturation at 8 A
    assert float(fun(8.0, 8.0)[0]) == pytest.approx(8.0 - math.log(2) / 4, abs=1e-9)
    assert float(fun(600.0, 8.0)[0]) == pytest.approx(8.0, abs=1e-12)
    # amplifier off: zero for every demand
    off = np.array(fun.map(zs.size)(zs, 0.0)[0]).ravel()
    assert np.all(np.abs(off) < 1e-12)


@pytest.mark.parametrize("command", [5.0, -5.0])
def test_current_limiter_caps_motor_current_at_8A(model, command):
    # seed 001 §3.7.2: the amplifier limits the current to +-8 A.  A 5 V command demands
    # Kref Ktacho U / Ra = 600 A at standstill (computed).
    p = _params(model)
    n = 301
    res = simulate(model, p, model.equilibrium("down").x, np.full((n, 1), command), 1e-4)
    cur = res.x[:, II]
    assert np.max(np.abs(cur)) <= 8.0 + 1e-9
    assert np.max(np.abs(cur)) > 7.99
    assert np.sign(cur[10]) == np.sign(command)
    # without the limiter (24 A limit, §4.1's motor stall current) the same command exceeds 8 A
    res24 = simulate(model, _params(model, I_max=24.0), model.equilibrium("down").x, np.full((n, 1), command), 1e-4)
    assert np.max(np.abs(res24.x[:, II])) > 23.9


def test_step_response_final_velocity_and_limiter_slowdown(model):
    # 1 V step (seed 001 §4.1, Figure 4.1) from rest hanging down.  Steady state: Kt i = Kdm
    # and La di/dt = 0, so x_dot = (Kref Ktacho U - Ra Kdm / Kt) / ((Ke + Keta Ktacho) N / rc3)
    # = 0.14291 m/s (computed).  The limiter slows the response down (§4.1); the time constants
    # here are 9.2 ms (8 A) and 0.7 ms (no limit), a ratio of 13 where Figure 4.1 reports
    # "about 6" (its ideal amplifier also had a +-10 V tacho loop range, not modelled).
    v_final = (KREF * KTACHO * 1.0 - RA * KDM / KT) / (KT_LOOP * N / RC3)
    n = 1001
    taus = {}
    for label, i_max in (("limited", 8.0), ("ideal", 1e5)):
        res = simulate(model, _params(model, I_max=i_max), model.equilibrium("down").x, np.ones((n, 1)), 1e-4)
        v = res.x[:, IXD]
        assert v[-1] == pytest.approx(v_final, rel=1e-3), label
        taus[label] = res.t[np.argmax(v >= (1 - math.exp(-1)) * v[-1])]
    assert taus["limited"] > 5 * taus["ideal"]


# ------------------------------------------------------------ energy, integrators
def test_energy_conserved_with_amplifier_off_and_no_friction(model):
    # model.conservative: friction zero and I_max = 0 (drive inhibited, motor open-circuited),
    # zero command; cart, arms and rotor then form a conservative system.  10 s, RK4 with
    # 0.25 ms steps (stable for the -Ra/La = -7692 1/s current pole).
    p = model.parameter_vector("seed001", model.conservative)
    x0 = [0.0, 0.4, -0.3, 0.2, 0.5, -1.0, 0.0]
    n = 10001
    res = simulate(model, p, x0, np.zeros((n, 1)), 1e-3, method="rk4", substeps=4)
    energy = np.array(model.energy_function.map(n)(res.x.T, p)).ravel()
    assert abs(energy[0]) > 1.0
    assert np.max(np.abs(energy - energy[0])) / abs(energy[0]) < 1e-6
    assert np.max(np.abs(res.x[:, II])) < 1e-12
    assert np.ptp(res.x[:, ITH2]) > 1.0  # the arms really moved


def test_speed_loop_off_is_passive(model):
    # K_tacho = 0 (a setting of the amplifier, seed 001 Figure 3.2) and U = 0: the amplifier outputs
    # 0 V, the motor brakes through Ra; with friction zero T + V + La i^2 / 2 never increases
    # (its rate is -Ra i^2, test_power_balance) and decreases overall.
    p = model.parameter_vector("seed001", {**model.conservative, "I_max": 8.0, "Ktacho": 0.0})
    n = 2001
    res = simulate(model, p, [0.0, 2.8, -2.9, 0.0, 1.0, -1.0, 0.0], np.zeros((n, 1)), 1e-3)
    energy = np.array(model.energy_function.map(n)(res.x.T, p)).ravel() + 0.5 * LA * res.x[:, II] ** 2
    assert np.all(np.diff(energy) < 1e-9)
    assert energy[-1] < energy[0] - 0.05


@pytest.mark.parametrize("at, u0", [("upright", 0.0), ("down", 0.002)])
def test_nonlinear_agrees_with_linearisation(model, at, u0):
    # Perturbation of 1e-4 rad (and a 2 mV command at "down", 0.24 A demand) over 0.3 s;
    # deviations grow to 6e-3 rad at most, so the neglected second-order terms are below 1e-4
    # of the response (computed: below 5e-7).  Coulomb terms off as in the seed's linear model.
    # RK4 with 25 us steps, so that the integrator error of the fast current transient
    # (1e-4 relative with 4 Radau elements per ms) does not mask the comparison.
    p = _no_coulomb(model)
    lin = linearize(model, p, at=at)
    dx0 = np.array([0.0, 1e-4, -1e-4, 0.0, 0.0, 0.0, 0.0])
    n, dt = 301, 1e-3
    res = simulate(model, p, lin.x0 + dx0, np.full((n, 1), u0), dt, method="rk4", substeps=40)
    aug = np.zeros((8, 8))
    aug[:7, :7] = lin.A
    aug[:7, 7] = lin.B[:, 0]
    z0 = np.concatenate([dx0, [u0]])
    lin_x = np.array([(scipy.linalg.expm(aug * t) @ z0)[:7] for t in res.t])
    err = np.abs(res.x - lin.x0 - lin_x)
    scale = np.max(np.abs(lin_x), axis=0)
    assert np.all(scale[4:6] > 1e-4)  # the arms move
    assert np.all(err <= 1e-4 * scale + 1e-12)


def test_collocation_is_default_and_agrees_with_rk4(model):
    # Stiff model: the default integrator is Radau collocation (4 elements per 1 ms sample).
    # Against RK4 with 25 us steps (converged: halving its step changes x by 1e-12, x_dot by
    # 2e-9, i by 4e-6 A; computed), under a +-0.5 V square command whose steps drive the
    # current into the limit.  Measured: 1.3e-9 m / rad, 1.8e-6 m/s / rad/s and 1.2e-3 A,
    # the last one Radau's error on the current's 0.1 ms transients at the command steps.
    p = _params(model)
    n = 301
    u = np.where(np.arange(n) < 150, 0.5, -0.5)[:, None]
    x0 = [0.0, math.pi - 0.1, math.pi + 0.05, 0.0, 0.0, 0.0, 0.0]
    default = simulate(model, p, x0, u, 1e-3)
    colloc = simulate(model, p, x0, u, 1e-3, method="collocation")
    ref = simulate(model, p, x0, u, 1e-3, method="rk4", substeps=40)
    assert np.array_equal(default.x, colloc.x)
    assert np.max(np.abs(colloc.x[:, :3] - ref.x[:, :3])) < 1e-8
    assert np.max(np.abs(colloc.x[:, 3:6] - ref.x[:, 3:6])) < 1e-5
    assert np.max(np.abs(colloc.x[:, II] - ref.x[:, II])) < 5e-3
    assert np.max(np.abs(ref.x[:, II])) > 7.9  # the limiter was active
