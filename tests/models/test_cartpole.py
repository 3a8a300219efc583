"""Tests of the force-driven cart-pole model (pendid.models.cartpole).

Published numbers come from the lab's CartPole_config_savefile.yml stored with
the recordings (../shared/data/cartpole_physical/, SensorsINI/CartPoleSimulation
commit 29631817d1887ec46c4006a2ef144f35c2792d5d); every other number is
computed here, as each comment says.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
import scipy.linalg

from pendid import get_model
from pendid.errors import ConfigError
from pendid.linear import linearize
from pendid.models.cartpole import GRAVITY
from pendid.simulate import simulate

from tests.paths import SHARED_DATA

CARTPOLE_DATA = SHARED_DATA / "cartpole_physical"

# The lab's nominal values (CartPole_config_savefile.yml: M: 0.23, m: 0.087,
# L: 0.395/2.0, k: 1.0/3.0, M_fric: 6.34, J_fric: 0.00025, u_max: 6.21, g: 9.81).
LAB = {"M": 0.23, "m": 0.087, "L": 0.395 / 2.0, "k": 1.0 / 3.0, "M_fric": 6.34, "J_fric": 2.5e-4, "u_max": 6.21}


@pytest.fixture(scope="module")
def model():
    return get_model("cartpole")


@pytest.fixture(scope="module")
def p_lab(model):
    return model.parameter_vector("physical_cartpole")


@pytest.fixture(scope="module")
def p_cons(model):
    return model.parameter_vector("physical_cartpole", model.conservative)


def _reference_accelerations(state, Q, par, tau=(0.0, 0.0)):
    """Accelerations from the Lagrange mass-matrix form, solved with numpy.

    Independent of the module's closed form: with c = cos(theta), s = sin(theta),
    [[M+m, -m L c], [-m L c, (1+k) m L^2]] [x'', theta''] =
    [F - m L theta_dot^2 s, m g L s + T], F = u_max Q - M_fric x_dot + tau_cart,
    T = -J_fric theta_dot + tau_pole (module docstring).
    """
    _, th, xd, thd = state
    M, m, L, k = par["M"], par["m"], par["L"], par["k"]
    c, s = math.cos(th), math.sin(th)
    F = par["u_max"] * Q - par["M_fric"] * xd + tau[0]
    T = -par["J_fric"] * thd + tau[1]
    mass = np.array([[M + m, -m * L * c], [-m * L * c, (1 + k) * m * L**2]])
    rhs = np.array([F - m * L * thd**2 * s, m * GRAVITY * L * s + T])
    return np.linalg.solve(mass, rhs)


# ----------------------------------------------------------------- structure
def test_signals_joints_and_equilibria(model):
    assert model.state_names == ["x", "theta", "x_dot", "theta_dot"]
    assert model.input_names == ["Q"]
    assert model.output_names == ["x", "theta"]
    assert [(j.name, j.position, j.velocity, j.unit) for j in model.joints] == [
        ("cart", "x", "x_dot", "N"),
        ("pole", "theta", "theta_dot", "N m"),
    ]
    assert set(model.equilibria) == {"down", "upright"}
    assert model.default_preset == "physical_cartpole"
    assert dict(model.conservative) == {"M_fric": 0.0, "J_fric": 0.0}


def test_preset_holds_the_lab_values(model, p_lab):
    for name, value in LAB.items():
        assert p_lab[model.parameter_index(name)] == pytest.approx(value, rel=1e-15), name


def test_bounds_contain_nominal_and_are_physical(model):
    for q in model.parameters:
        assert q.lower <= q.nominal <= q.upper, q.name
    for name in ("M", "m", "L", "u_max"):
        assert model.parameter(name).lower > 0, name
    for name in ("k", "M_fric", "J_fric"):
        assert model.parameter(name).lower >= 0, name


def test_unknown_preset_is_refused(model):
    with pytest.raises(ConfigError, match="physical_cartpole"):
        model.parameter_vector("cartpole_sim")


def test_each_preset_gives_finite_f(model):
    rng = np.random.default_rng(1)
    for name in model.presets:
        p = model.parameter_vector(name)
        for _ in range(5):
            x = rng.uniform([-0.2, -4.0, -1.0, -10.0], [0.2, 4.0, 1.0, 10.0])
            xdot = np.array(model.f(x, [rng.uniform(-1, 1)], p)).ravel()
            assert np.all(np.isfinite(xdot)), name


@pytest.mark.shared
def test_preset_matches_the_config_file(model, p_lab):
    path = CARTPOLE_DATA / "CartPole_config_savefile.yml"
    if not path.exists():
        pytest.skip(f"shared data absent: {path} not found")
    yaml = pytest.importorskip("yaml")
    cfg = yaml.safe_load(path.read_text())["cartpole"]

    def number(value):
        # the file writes fractions as text ("0.395/2.0", "1.0/3.0")
        if isinstance(value, str):
            num, den = value.split("/")
            return float(num) / float(den)
        return float(value)

    for name in LAB:
        assert p_lab[model.parameter_index(name)] == pytest.approx(number(cfg[name]), rel=1e-12), name
    assert GRAVITY == number(cfg["g"])


# ---------------------------------------------------------------- equations
def test_matches_lagrange_mass_matrix_form(model, p_lab):
    """The closed form equals the mass-matrix solve at random states, inputs and joint forces."""
    par = {q.name: p_lab[i] for i, q in enumerate(model.parameters)}
    rng = np.random.default_rng(2)
    for _ in range(20):
        x = rng.uniform([-0.2, -4.0, -1.0, -10.0], [0.2, 4.0, 1.0, 10.0])
        Q = rng.uniform(-1, 1)
        tau = rng.uniform([-1.0, -0.05], [1.0, 0.05])
        xdot = np.array(model.f_tau(x, [Q], p_lab, tau)).ravel()
        np.testing.assert_allclose(xdot[:2], x[2:], rtol=0, atol=0)
        np.testing.assert_allclose(xdot[2:], _reference_accelerations(x, Q, par, tau), rtol=1e-12, atol=1e-12)


def test_positive_command_pushes_cart_right_and_tilts_pole_positive(model, p_lab):
    # At the upright rest state with Q = 1: A = (k+1)(M+m) - m = 4/3*0.317 - 0.087
    # = 0.335667 kg, x'' = (k+1) u_max / A = 24.6673 m/s^2 and
    # theta'' = x'' / ((k+1) L) = u_max / (A L) = 93.6734 rad/s^2 (hand computed).
    xdot = np.array(model.f([0, 0, 0, 0], [1.0], p_lab)).ravel()
    assert xdot[2] == pytest.approx(24.6673287, rel=1e-7)
    assert xdot[3] == pytest.approx(93.6734001, rel=1e-7)


def test_power_balance(model, p_lab):
    """dE/dt = (u_max Q + tau_cart) x_dot + tau_pole theta_dot - M_fric x_dot^2 - J_fric theta_dot^2."""
    par = {q.name: p_lab[i] for i, q in enumerate(model.parameters)}
    dE = ca.Function("dE", [model.x, model.u, model.p, model.tau],
                     [ca.jtimes(model.energy, model.x, model.xdot)])
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = rng.uniform([-0.2, -4.0, -1.0, -10.0], [0.2, 4.0, 1.0, 10.0])
        Q = rng.uniform(-1, 1)
        tau = rng.uniform([-1.0, -0.05], [1.0, 0.05])
        power = (
            (par["u_max"] * Q + tau[0]) * x[2]
            + tau[1] * x[3]
            - par["M_fric"] * x[2] ** 2
            - par["J_fric"] * x[3] ** 2
        )
        assert float(dE(x, [Q], p_lab, tau)) == pytest.approx(power, rel=1e-10, abs=1e-12)


def test_energy_is_conserved_without_friction_and_input(model, p_cons):
    # 10 s from a large swing, RK4 with h = 1e-3/4 s.
    x0 = [0.0, 0.5, 0.1, 1.0]
    res = simulate(model, p_cons, x0, np.zeros(10_001), 1e-3, method="rk4", substeps=4)
    assert not res.diverged
    E = np.array(model.energy_function.map(res.x.shape[0])(res.x.T, p_cons)).ravel()
    assert np.ptp(res.x[:, 1]) > 2.0  # the pole really swings through the bottom
    assert np.max(np.abs(E - E[0])) / abs(E[0]) < 1e-6


# ------------------------------------------------------------ linearisation
@pytest.mark.parametrize("at, horizon", [("upright", 0.3), ("down", 1.0)])
def test_nonlinear_agrees_with_linearisation(model, p_lab, at, horizon):
    lin = linearize(model, p_lab, at=at)
    dx0 = np.array([1e-4, 1e-4, -1e-4, 2e-4])
    dt = 1e-3
    n = int(round(horizon / dt)) + 1
    res = simulate(model, p_lab, lin.x0 + dx0, np.zeros(n), dt, method="rk4", substeps=2)
    dev = res.x - lin.x0
    lin_dev = np.array([scipy.linalg.expm(lin.A * t) @ dx0 for t in res.t])
    # The nonlinear remainder is O(|dx|^2), i.e. about 1e-4 relative to the deviation.
    assert np.max(np.abs(dev - lin_dev)) < 1e-2 * np.max(np.abs(lin_dev))


def _upright_rate_frictionless(M, m, L, k, g):
    """Unstable eigenvalue at upright without friction.

    Linearised at theta = 0 (c = 1, s = theta), zero input and friction:
      (M+m) x'' - m L theta'' = 0            ->  x'' = m L theta'' / (M+m)
      (1+k) m L^2 theta'' - m L x'' = m g L theta
      => theta'' [ (1+k) L - m L / (M+m) ] = g theta
      => lambda^2 = g (M+m) / (L [ (1+k)(M+m) - m ]).
    With the lab's values: (1+k)(M+m) - m = 0.335667 kg,
    lambda^2 = 9.81*0.317 / (0.1975*0.335667) = 46.908 1/s^2, lambda = 6.84899 1/s.
    At the down equilibrium (c = -1) the same algebra gives theta'' = -lambda^2 (theta - pi).
    """
    return math.sqrt(g * (M + m) / (L * ((1 + k) * (M + m) - m)))


def _upright_cubic(M, m, L, k, g, Mf, Jf):
    """Characteristic cubic of (theta, x_dot, theta_dot) at upright with friction.

    Linearised (c = 1, s = theta), with D = (1+k)(M+m) - m:
      D x''     = m g theta - Jf theta_dot / L - (1+k) Mf x_dot
      D L theta'' = (M+m)(g theta - Jf theta_dot / (m L)) - Mf x_dot
    The x-row does not depend on x, so one eigenvalue is 0.  For the others,
    eliminating x_dot = theta (m g - Jf s / L) / (D s + (1+k) Mf) from the
    second row gives
      (D L s^2 - (M+m) g + (M+m) Jf s / (m L)) (D s + (1+k) Mf) + Mf (m g - Jf s / L) = 0.
    """
    D = (1 + k) * (M + m) - m
    a = np.poly1d([D * L, (M + m) * Jf / (m * L), -(M + m) * g])
    b = np.poly1d([D, (1 + k) * Mf])
    return a * b + np.poly1d([-Mf * Jf / L, Mf * m * g])


def test_upright_frictionless_eigenvalues_match_formula(model, p_cons):
    lam = _upright_rate_frictionless(LAB["M"], LAB["m"], LAB["L"], LAB["k"], GRAVITY)
    assert lam == pytest.approx(6.84899, rel=1e-5)  # hand value in the helper's docstring
    eig = np.sort_complex(linearize(model, p_cons, at="upright").eigenvalues)
    np.testing.assert_allclose(eig, [-lam, 0, 0, lam], atol=1e-7)
    eig_down = linearize(model, p_cons, at="down").eigenvalues
    np.testing.assert_allclose(np.sort(eig_down.imag), [-lam, 0, 0, lam], atol=1e-7)
    np.testing.assert_allclose(eig_down.real, 0, atol=1e-7)


def test_upright_has_exactly_one_unstable_eigenvalue_matching_the_cubic(model, p_lab):
    eig = linearize(model, p_lab, at="upright").eigenvalues
    unstable = eig[eig.real > 1e-9]
    assert unstable.size == 1
    roots = _upright_cubic(*(LAB[n] for n in ("M", "m", "L", "k")), GRAVITY, LAB["M_fric"], LAB["J_fric"]).roots
    expected = roots[roots.real > 0]
    assert expected.size == 1
    assert unstable[0].real == pytest.approx(expected[0].real, rel=1e-9)
    assert abs(unstable[0].imag) < 1e-12
    # Computed from the cubic with numpy: 6.229449 1/s, below the frictionless 6.84899 1/s.
    assert unstable[0].real == pytest.approx(6.229449, rel=1e-6)
    # and the down equilibrium is stable apart from the free cart position (eigenvalue 0)
    eig_down = linearize(model, p_lab, at="down").eigenvalues
    assert np.sum(np.abs(eig_down) < 1e-9) == 1
    assert np.all(eig_down.real < 1e-9)


# ------------------------------------------------------------ real data
def _second_difference(t, y):
    """Second derivative at the interior samples of a non-uniform grid (exact for quadratics)."""
    h1 = t[1:-1] - t[:-2]
    h2 = t[2:] - t[1:-1]
    return 2 * (h1 * y[2:] - (h1 + h2) * y[1:-1] + h2 * y[:-2]) / (h1 * h2 * (h1 + h2))


def _measured_and_model_accelerations(model, p, run, *, mirror=False):
    """Finite-difference and model accelerations on a recorded run.

    Returns (x''_fd, theta''_fd, x''_model, theta''_model, theta''_model given x''_fd),
    all at the interior samples.  ``mirror`` flips the angle direction (a check that
    the data's convention, not its mirror image, is the model's).
    """
    sign = -1.0 if mirror else 1.0
    t = run["time"].to_numpy()
    theta = sign * np.unwrap(run["angle"].to_numpy())
    x = run["position"].to_numpy()
    Q = run["Q"].to_numpy()
    x_dd = _second_difference(t, x)
    theta_dd = _second_difference(t, theta)
    states = np.column_stack(
        [x[1:-1], theta[1:-1], run["positionD"].to_numpy()[1:-1], sign * run["angleD"].to_numpy()[1:-1]]
    )
    # A central second difference at t_k is the mean acceleration over
    # [t_{k-1}, t_{k+1}], where (zero-order hold) Q[k-1] then Q[k] acted.
    Q_mid = 0.5 * (Q[:-2] + Q[1:-1])
    n = states.shape[0]
    f_tau = model.f_tau.map(n)
    zero = np.zeros((2, n))
    unit_cart = np.vstack([np.ones(n), np.zeros(n)])
    P = np.tile(np.asarray(p)[:, None], (1, n))
    acc0 = np.array(f_tau(states.T, Q_mid[None, :], P, zero))[2:]
    acc1 = np.array(f_tau(states.T, Q_mid[None, :], P, unit_cart))[2:]
    # x'' is affine in the cart force: choose, per sample, the cart force that
    # makes the model's x'' equal the measured one; the model's theta'' under that
    # force tests the pole equation alone (whatever the motor did).
    tau_cart = (x_dd - acc0[0]) / (acc1[0] - acc0[0])
    acc_given = np.array(f_tau(states.T, Q_mid[None, :], P, np.vstack([tau_cart, np.zeros(n)])))[2:]
    return x_dd, theta_dd, acc0[0], acc0[1], acc_given[1]


@pytest.fixture(scope="module")
def recorded_run():
    path = CARTPOLE_DATA / "train" / "Experiment-0.csv"
    if not path.exists():
        pytest.skip(f"shared data absent: {path} not found (expected ../shared/data/cartpole_physical)")
    pd = pytest.importorskip("pandas")
    return pd.read_csv(path, comment="#")


@pytest.mark.shared
def test_data_convention_hangs_at_pi_and_balances_at_zero(recorded_run):
    angle = recorded_run["angle"].to_numpy()
    # The swing-up starts near hanging (|angle| close to pi) and ends balanced near 0.
    assert abs(abs(angle[0]) - math.pi) < 0.2
    assert np.max(np.abs(angle[-25:])) < 0.1
    np.testing.assert_allclose(recorded_run["angle_cos"], np.cos(angle), atol=1e-12)
    np.testing.assert_allclose(recorded_run["angle_sin"], np.sin(angle), atol=1e-12)


# Smooth stretch: samples 25..100 (t = 0.5 .. 2.0 s) of train/Experiment-0.csv, the
# pumping phase of the swing-up around hanging: |angleD| < 8 rad/s, Q saturated on
# 1 of 75 samples, and away from the angle sensor's dead zone near 1.15 rad (where
# the reading sticks at 1.1548 rad).
STRETCH = slice(25, 100)


@pytest.mark.shared
def test_model_accelerations_correlate_with_recorded_ones(model, p_lab, recorded_run):
    x_dd, theta_dd, x_dd_m, theta_dd_m, theta_dd_given = _measured_and_model_accelerations(
        model, p_lab, recorded_run
    )
    s = STRETCH
    assert np.max(np.abs(recorded_run["angleD"].to_numpy()[1:-1][s])) < 8.0
    assert np.all(np.abs(recorded_run["angle"].to_numpy()[1:-1][s] - 1.15) > 0.2)
    # Measured with the lab's nominal values on this stretch (computed when writing
    # the test): corr(x'') = 0.91, corr(theta'') = 0.71, corr(theta'' | x'') = 0.88
    # with slope 1.04.  The cart's gain is about 3x too large with the nominal
    # u_max and M_fric, which correlation ignores; positive correlation fixes the
    # sign of Q.
    assert np.corrcoef(x_dd_m[s], x_dd[s])[0, 1] > 0.8
    assert np.corrcoef(theta_dd_m[s], theta_dd[s])[0, 1] > 0.5
    assert np.corrcoef(theta_dd_given[s], theta_dd[s])[0, 1] > 0.8
    # The slope also tells the inertia factor apart (computed: 0.78 for k = 0,
    # 1.04 for the lab's k = 1/3, 1.83 for the older code's k = 4/3).
    slope = np.polyfit(theta_dd_given[s], theta_dd[s], 1)[0]
    assert 0.85 < slope < 1.2


@pytest.mark.shared
def test_mirrored_angle_convention_fits_worse(model, p_lab, recorded_run):
    # With the angle direction flipped the pole equation fits clearly worse
    # (computed: corr(theta'' | x'') 0.66 and slope 0.72, against 0.88 and 1.04).
    _, theta_dd, _, _, theta_dd_given = _measured_and_model_accelerations(model, p_lab, recorded_run)
    _, theta_dd_mir, _, _, theta_dd_given_mir = _measured_and_model_accelerations(
        model, p_lab, recorded_run, mirror=True
    )
    s = STRETCH
    corr_ok = np.corrcoef(theta_dd_given[s], theta_dd[s])[0, 1]
    corr_mir = np.corrcoef(theta_dd_given_mir[s], theta_dd_mir[s])[0, 1]
    assert corr_ok > corr_mir + 0.1
