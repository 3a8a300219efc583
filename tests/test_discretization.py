"""One discretisation (pendid.discretization) and one input-delay definition (pendid.delay).

Every number compared here is computed in the test: an RK4 step written out in
numpy, the interpolation formula of the delay's docstring, the exact delayed
pieces of the virtual lab, or another pendid simulator of the same run.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import pendid
from pendid.config import ParameterConfig
from pendid.controllers import StateFeedback
from pendid.data import Run
from pendid.delay import buffered_delayed_input, delay_window, delayed_input_and_derivative, delayed_inputs
from pendid.delay import delayed_pieces
from pendid.discretization import Discretization, default_method, fixed_step, step_function
from pendid.effects import apply_effects
from pendid.errors import ConfigError
from pendid.identify import Identifier
from pendid.models.base import ModelBuilder
from pendid.simulate import discretize, simulate, simulate_closed_loop


def pendulum():
    """Upright pendulum ``J w' = tau - c w + mgl sin q`` (unstable at rest), angle measured."""
    b = ModelBuilder("disc_pendulum", "upright pendulum driven by a torque")
    q = b.state("q", "rad")
    w = b.state("w", "rad/s")
    tau = b.input("tau", "N m")
    J = b.parameter("J", 0.012, 1e-4, 1.0, "kg m^2", "test")
    c = b.parameter("c", 0.003, 1e-6, 0.1, "N m s/rad", "test")
    mgl = b.parameter("mgl", 0.25, 0.01, 2.0, "N m", "test")
    t_ext = b.joint("pivot", position="q", velocity="w", unit="N m")
    b.ode(q=w, w=(tau + t_ext - c * w + mgl * ca.sin(q)) / J)
    b.output("q", q, "rad")
    b.equilibrium("rest", [0.0, 0.0], [0.0])
    return b.build()


PENDULUM = pendulum()
DELAYED = apply_effects(PENDULUM, ["input_delay"])


# ------------------------------------------------------------------ discretisation
def test_a_discretization_is_a_checked_frozen_value():
    d = Discretization("rk4", 3)
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.substeps = 4
    with pytest.raises(ConfigError, match="integrator"):
        Discretization("euler")
    with pytest.raises(ConfigError, match="substeps"):
        Discretization("rk4", 0)
    with pytest.raises(ConfigError, match="substeps"):
        Discretization("rk4", 2.5)


def test_the_stiff_default_is_decided_once():
    furuta = pendid.get_model("furuta")
    stiff = pendid.get_model("double_pendulum_cart")
    assert stiff.stiff and not furuta.stiff
    assert default_method(furuta) == "rk4" and default_method(furuta, reference=True) == "rk4"
    assert default_method(stiff) == "collocation"
    assert default_method(stiff, reference=True) == "cvodes"
    # the virtual lab's true plant (reference) integrates with tighter tolerances than a fit
    fit = Discretization("cvodes").resolved(stiff)
    lab = Discretization("cvodes").resolved(stiff, reference=True)
    assert dict(lab.options)["reltol"] < dict(fit.options)["reltol"]
    assert Discretization(None, 5).resolved(stiff).method == "collocation"


def test_rk4_step_is_the_textbook_formula():
    """One RK4 sample of furuta with 3 sub-steps against the formula written out in numpy."""
    model = pendid.get_model("furuta")
    p = model.nominal
    x = np.array([0.1, 3.0, -0.4, 0.7])
    u = np.array([1.5])
    dt, m = 0.004, 3
    f = lambda xx: np.array(model.f(xx, u, p)).ravel()
    h = dt / m
    xk = x.copy()
    for _ in range(m):
        k1 = f(xk)
        k2 = f(xk + h / 2 * k1)
        k3 = f(xk + h / 2 * k2)
        k4 = f(xk + h * k3)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    fixed = np.array(discretize(model, dt, method="rk4", substeps=m)(x, u, p)).ravel()
    variable = np.array(step_function(model, Discretization("rk4", m))(x, u, p, dt)).ravel()
    np.testing.assert_allclose(fixed, xk, rtol=0, atol=1e-13)
    np.testing.assert_allclose(variable, xk, rtol=0, atol=1e-13)


@pytest.mark.parametrize("method", ["collocation", "cvodes"])
def test_implicit_steps_scale_time_and_agree_with_fine_rk4(method):
    """``F(x, u, p, h)`` integrates ``h f`` over [0, 1]: for any h it agrees with RK4 at 50 sub-steps."""
    model = pendid.get_model("furuta")
    p = model.nominal
    x = np.array([0.1, 3.0, -0.4, 0.7])
    u = np.array([1.5])
    ref = step_function(model, Discretization("rk4", 50))
    G = step_function(model, Discretization(method, 6))
    for h in (0.002, 0.0037, 0.01):
        want = np.array(ref(x, u, p, h)).ravel()
        np.testing.assert_allclose(np.array(G(x, u, p, h)).ravel(), want, atol=1e-7)
    np.testing.assert_allclose(
        np.array(fixed_step(model, Discretization(method, 6), 0.0037)(x, u, p)).ravel(),
        np.array(G(x, u, p, 0.0037)).ravel(), atol=1e-12,
    )


def test_record_and_nmpc_prediction_step_with_the_one_discretisation():
    from pendid.nmpc.ocp import ReducedDynamics
    from pendid.record import _step_function

    model = pendid.get_model("furuta")
    p = model.nominal
    x, u = np.array([0.2, 2.9, 0.3, -0.5]), np.array([-2.0])
    G = _step_function(model, "rk4", 20)
    want = np.array(step_function(model, Discretization("rk4", 20))(x, u, p, 0.003)).ravel()
    np.testing.assert_array_equal(np.array(G(x, u, p, 0.003)).ravel(), want)
    dyn = ReducedDynamics(model)
    if dyn.nx == model.nx:  # furuta has no fast state to eliminate
        F = dyn.step(0.003, 20)
        np.testing.assert_allclose(np.array(F(x, u, p)).ravel(), want, atol=1e-14)


# ------------------------------------------------------------------ the delay
def test_uniform_delay_is_linear_interpolation_between_samples():
    """``u_d[k] = (1 - f) u[k - j] + f u[k - j - 1]``, the first input held before the start."""
    rng = np.random.default_rng(3)
    U = rng.normal(size=(40, 2))
    dt = 0.002
    for delay in (0.0, 0.0007, 0.002, 0.0053, 0.006):
        s = delay / dt
        j, f = int(math.floor(s + 1e-9)), s - math.floor(s + 1e-9)
        idx = np.arange(40)
        want = (1 - f) * U[np.clip(idx - j, 0, None)] + f * U[np.clip(idx - j - 1, 0, None)]
        got = np.array(ca.evalf(delayed_inputs(ca.DM(U.T), delay, dt, 0.01))).T
        val, _ = delayed_input_and_derivative(U, delay, dt, 0.01)
        np.testing.assert_allclose(got, want, atol=1e-13)
        np.testing.assert_allclose(val, want, atol=1e-13)


def test_delay_derivative_is_the_right_derivative_also_at_whole_samples():
    rng = np.random.default_rng(4)
    U = rng.normal(size=(50, 1))
    t = np.cumsum(np.r_[0.0, 0.002 + rng.uniform(-4e-4, 4e-4, 49)])  # jittered instants
    d = ca.MX.sym("d")
    sym = delayed_inputs(ca.DM(U.T), d, t, 0.01)
    ad = ca.Function("ad", [d], [ca.jacobian(ca.vec(sym), d)])
    for timing in (0.002, t):
        for delay in (0.0, 0.002, 0.004, 0.0031):
            val, der = delayed_input_and_derivative(U, delay, timing, 0.01)
            ahead, _ = delayed_input_and_derivative(U, delay + 1e-8, timing, 0.01)
            np.testing.assert_allclose(der, (ahead - val) / 1e-8, atol=1e-5)
    for delay in (0.0, 0.0031):
        _, der = delayed_input_and_derivative(U, delay, t, 0.01)
        np.testing.assert_allclose(np.array(ad(delay)).ravel(), der.ravel(), atol=1e-9)
    # a delay of 0 has a gradient (the first difference of the input), not zero
    assert np.max(np.abs(delayed_input_and_derivative(U, 0.0, 0.002, 0.01)[1])) > 0


def test_exact_delayed_pieces_average_to_the_interpolated_input():
    """The virtual lab's exact delay (pieces within each interval) has the simulators' input as its mean."""
    rng = np.random.default_rng(5)
    n = 80
    U = rng.normal(size=(n, 1))
    t = np.cumsum(np.r_[0.0, 0.004 + rng.uniform(-1e-3, 1e-3, n - 1)])
    for delay in (0.0, 0.0013, 0.004, 0.0092):
        val, _ = delayed_input_and_derivative(U, delay, t, 0.02)
        for k in range(n - 1):
            pieces = delayed_pieces(t, U, k, delay)
            mean = sum(span * u for span, u in pieces) / (t[k + 1] - t[k])
            np.testing.assert_allclose(val[k], mean, atol=1e-12)
    # a whole number of samples on a uniform grid: one piece per interval, the same input
    tu = np.arange(n) * 0.004
    val, _ = delayed_input_and_derivative(U, 0.012, 0.004, 0.02)
    for k in range(n - 1):
        pieces = delayed_pieces(tu, U, k, 0.012)
        assert len(pieces) == 1
        np.testing.assert_allclose(val[k], pieces[0][1], atol=1e-14)


def test_buffered_closed_loop_delay_equals_the_whole_run_one():
    rng = np.random.default_rng(6)
    n = 30
    U = rng.normal(size=(n, 2))
    t = np.cumsum(np.r_[0.0, 0.01 + rng.uniform(-2e-3, 2e-3, n - 1)])
    h = np.append(np.diff(t), np.diff(t)[-1])
    W = delay_window(0.05, float(np.min(h)))
    for delay in (0.0, 0.013, 0.03):
        want, _ = delayed_input_and_derivative(U, delay, t, 0.05)
        for k in range(n):
            ub = np.column_stack([U[max(k - j, 0)] for j in range(W)])
            hb = np.array([h[k - 1 - j] if k - 1 - j >= 0 else h[0] for j in range(W - 1)])
            got = np.array(ca.evalf(buffered_delayed_input(ca.DM(ub), ca.DM(hb), float(h[k]), delay))).ravel()
            np.testing.assert_allclose(got, want[k], atol=1e-13)


def test_closed_loop_delay_on_recorded_intervals_equals_open_loop_replay():
    """Closed loop with a fractional delay and jittered intervals = open loop driven by the loop's input."""
    p = DELAYED.parameter_vector(overrides={"J": 0.012, "c": 0.003, "mgl": 0.25, "tau_delay": 0.0137})
    ctrl = StateFeedback(K=np.array([[1.2, 0.12]]), x_ref=np.zeros(2), u_ref=np.zeros(1))
    rng = np.random.default_rng(7)
    n = 300
    h = 0.005 + rng.uniform(-2.5e-4, 2.5e-4, n - 1)
    cl = simulate_closed_loop(DELAYED, ctrl, p, [0.1, 0.0], 0.005, n, intervals=h)
    assert np.max(np.abs(cl.y)) < 0.2  # balanced
    ol = simulate(DELAYED, p, [0.1, 0.0], cl.u, 0.005, intervals=h)
    np.testing.assert_allclose(ol.x, cl.x, atol=1e-11)
    np.testing.assert_allclose(cl.t[1:], np.cumsum(h))


def test_nmpc_true_plant_applies_the_same_delay():
    from pendid.nmpc.plant import TruePlant
    from pendid.simulate import plant_step

    p = DELAYED.parameter_vector(overrides={"tau_delay": 0.0123})
    dt = 0.005
    W = delay_window(0.0123, dt)
    plant = TruePlant(model=DELAYED, p=p, dt=dt, step=plant_step(DELAYED, Discretization("rk4", 4), W),
                      steps=[None], noise_std=np.zeros(1), window=W, delay=0.0123)
    U = np.r_[np.zeros(3), np.sin(np.arange(97) * 0.2)][:, None]  # the rig at rest before: zero input first
    x = np.array([0.05, 0.0])
    X = [x]
    for k in range(99):
        x = plant.advance(x, U[k])
        X.append(x)
    ol = simulate(DELAYED, p, [0.05, 0.0], U, dt)
    np.testing.assert_allclose(np.array(X), ol.x, atol=1e-12)
    assert plant.delay_samples == pytest.approx(2.46)


def test_a_free_delay_is_identified_in_closed_loop():
    """The balanced upright pendulum with a 13.7 ms delay (2.74 samples): delay and inertia recovered."""
    p = DELAYED.parameter_vector(overrides={"J": 0.012, "c": 0.003, "mgl": 0.25, "tau_delay": 0.0137})
    ctrl = StateFeedback(K=np.array([[1.2, 0.12]]), x_ref=np.zeros(2), u_ref=np.zeros(1), u_limit=1.0)
    n, dt = 1200, 0.005
    rng = np.random.default_rng(8)
    uff = np.repeat(rng.uniform(-0.1, 0.1, (n // 40 + 1, 1)), 40, axis=0)[:n]
    sim = simulate_closed_loop(DELAYED, ctrl, p, [0.05, 0.0], dt, n, feedforward=uff)
    assert np.max(np.abs(sim.y)) < 0.6
    enc = 2 * math.pi / 4096
    y = np.round((sim.y + 0.001 * rng.standard_normal(sim.y.shape)) / enc) * enc
    run = Run(name="r", role="train", file=Path("r.csv"), sha256="0" * 64, dt=dt, t=np.arange(n) * dt,
              u=sim.u, y=y, measured=("q",), x0=np.array([0.05, 0.0]), feedforward=uff)
    params = {"J": ParameterConfig(value=0.010, free=True), "tau_delay": ParameterConfig(value=0.005, free=True)}
    res = Identifier(DELAYED, parameters=params, controller=ctrl, jit=False).fit([run]).result_
    assert res.closed_loop and res.status == "converged"
    for name in ("J", "tau_delay"):
        i = DELAYED.parameter_index(name)
        lo, hi = res.ci95[i]
        assert lo <= p[i] <= hi, (name, res.values[i], lo, hi)
    assert res.values[DELAYED.parameter_index("tau_delay")] == pytest.approx(0.0137, abs=1e-3)
