"""Discretisation, rollout and closed loop: numerical facts against theory."""

from __future__ import annotations


import casadi as ca
import numpy as np
import pandas as pd
import pytest

from pendid.controllers import FilteredPD, StateFeedback
from pendid.linear import linearize, lqr
from pendid.models.base import ModelBuilder
from pendid.simulate import delayed_inputs, discretize, simulate, simulate_closed_loop

from tests.paths import SHARED_DATA



def pendulum(damping: float = 0.0):
    """A torque-driven pendulum m l^2 q'' = tau - m g l sin q - b q' (q = 0 hanging)."""
    b = ModelBuilder("test_pendulum", "test pendulum")
    q = b.state("q", "rad")
    w = b.state("w", "rad/s")
    tau = b.input("tau", "N m")
    m = b.parameter("m", 0.5, 0.1, 2.0, "kg", "test")
    length = b.parameter("l", 0.3, 0.1, 1.0, "m", "test")
    damp = b.parameter("b", damping, 0.0, 1.0, "N m s", "test")
    t_ext = b.joint("pivot", position="q", velocity="w", unit="N m")
    b.ode(q=w, w=(tau + t_ext - damp * w - m * 9.81 * length * ca.sin(q)) / (m * length**2))
    b.output("q", q, "rad")
    b.equilibrium("down", [0, 0], [0])
    b.equilibrium("upright", [np.pi, 0], [0])
    b.energy(0.5 * m * length**2 * w**2 + m * 9.81 * length * (1 - ca.cos(q)), conservative={"b": 0.0})
    return b.build()


def test_rk4_measured_order_is_four():
    """Halving dt divides the global error (max over the run) by 2^4 = 16 (classical RK4).

    Measured: orders 3.92, 3.96 (dt = 0.04, 0.02, 0.01 s; reference with 32 sub-steps).
    """
    model = pendulum()
    p = model.nominal
    x0 = [1.0, 0.0]
    T = 2.0
    ref = simulate(model, p, x0, np.zeros(801), T / 800, substeps=32).x
    errors = []
    for n in (50, 100, 200):
        x = simulate(model, p, x0, np.zeros(n + 1), T / n, substeps=1).x
        errors.append(np.max(np.abs(x - ref[:: 800 // n])))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(orders - 4.0) < 0.15), orders


def test_substeps_equal_finer_sampling():
    model = pendulum(0.05)
    p = model.nominal
    u = np.sin(np.arange(100) * 0.1)
    a = simulate(model, p, [0.3, 0], np.repeat(u, 4), 0.005, substeps=1).x[::4]
    b = simulate(model, p, [0.3, 0], u, 0.02, substeps=4).x
    assert np.max(np.abs(a - b)) < 1e-12


def test_rollout_equals_step_by_step():
    """mapaccum over the run gives the same states as calling the step map in a loop."""
    model = pendulum(0.05)
    p = model.nominal
    u = np.cos(np.arange(50) * 0.3)
    res = simulate(model, p, [0.1, 0.2], u, 0.01)
    F = discretize(model, 0.01)
    x = np.array([0.1, 0.2])
    for k in range(49):
        x = np.array(F(x, u[k], p)).ravel()
    assert np.allclose(res.x[-1], x, atol=1e-14)


def test_rollouts_built_in_blocks_give_the_numbers_of_one_long_mapaccum(monkeypatch):
    """Open and closed loop, with an input delay: runs longer than a block (here 7 steps) chain blocks of
    ``mapaccum`` (:func:`pendid.simulate._accumulate`); every state is the one mapaccum of all steps gives."""
    import pendid.simulate as sim
    from pendid.effects import apply_effects

    def runs():
        model = apply_effects(pendulum(0.05), ["input_delay"])  # a fresh model: nothing built yet
        p = model.parameter_vector(overrides={"tau_delay": 0.013})  # between samples: a window of inputs
        u = np.cos(np.arange(40) * 0.3)
        ctrl = StateFeedback(K=np.array([[2.0, 0.3]]), x_ref=np.zeros(2), u_ref=np.zeros(1), u_limit=0.5)
        ol = simulate(model, p, [0.1, 0.2], u, 0.01)
        cl = simulate_closed_loop(model, ctrl, p, [0.3, 0.0], 0.01, 40)
        return ol.x, ol.y, cl.x, cl.y, cl.u

    whole = runs()  # 39 steps: one block
    monkeypatch.setattr(sim, "ACCUMULATE_BLOCK", 7)
    blocks = runs()  # 5 blocks of 7 and one of 4
    for a, b in zip(whole, blocks):
        np.testing.assert_array_equal(a, b)


def test_energy_conserved_and_damping_dissipates():
    model = pendulum()
    E = model.energy_function
    p = model.nominal
    res = simulate(model, p, [1.0, 0.0], np.zeros(10001), 0.001, substeps=2)
    e = np.array([float(E(x, p)) for x in res.x[::100]])
    assert np.max(np.abs(e - e[0])) / e[0] < 1e-6
    p_damped = model.parameter_vector(overrides={"b": 0.01})
    e_end = float(E(simulate(model, p_damped, [1.0, 0.0], np.zeros(1001), 0.01).x[-1], p_damped))
    assert e_end < 0.5 * e[0]


def test_implicit_integrators_agree_with_rk4():
    model = pendulum(0.05)
    p = model.nominal
    u = 0.05 * np.sin(np.arange(200) * 0.05)
    ref = simulate(model, p, [0.5, 0], u, 0.01, substeps=10).x
    # Radau collocation is 5th order per element; CVODES runs at reltol 1e-8
    for method, tol in (("collocation", 1e-8), ("cvodes", 2e-5)):
        x = simulate(model, p, [0.5, 0], u, 0.01, method=method, substeps=4).x
        assert np.max(np.abs(x - ref)) < tol, method


def test_nonlinear_matches_linearisation_near_down():
    model = pendulum(0.02)
    p = model.nominal
    lin = linearize(model, p, at="down")
    from scipy.linalg import expm

    x0 = np.array([1e-3, 0.0])
    res = simulate(model, p, x0, np.zeros(101), 0.01)
    x_lin = expm(lin.A * 1.0) @ x0
    assert np.allclose(res.x[-1], x_lin, atol=1e-8)


def test_delayed_inputs_fractional_shift():
    U = ca.DM(np.arange(10, dtype=float)).T
    out = np.array(ca.evalf(delayed_inputs(U, 0.025, 0.01, 0.05))).ravel()
    # ramp delayed by 2.5 samples, first value held before the start
    expected = np.maximum(np.arange(10) - 2.5, 0.0)
    assert np.allclose(out[3:], expected[3:])
    assert np.allclose(out[:2], 0.0)


def test_lqr_state_feedback_balances_upright_and_saturates():
    model = pendulum(0.0)
    p = model.nominal
    lin = linearize(model, p, at="upright")
    K = lqr(lin, [10.0, 1.0], 1.0)
    ctrl = StateFeedback(K=K, x_ref=np.array([np.pi, 0.0]), u_ref=np.zeros(1), u_limit=0.5)
    res = simulate_closed_loop(model, ctrl, p, [np.pi - 0.2, 0.0], 0.01, 300)
    assert abs(res.x[-1, 0] - np.pi) < 1e-3
    assert np.max(np.abs(res.u)) <= 0.5 + 1e-12
    assert np.any(np.isclose(np.abs(res.u[:, 0]), 0.5))  # the limit was reached
    # open loop from the same state falls over
    res_ol = simulate(model, p, [np.pi - 0.2, 0.0], np.zeros(300), 0.01)
    assert abs(res_ol.x[-1, 0] - np.pi) > 0.5


@pytest.mark.shared
@pytest.mark.skipif(not (SHARED_DATA / "qube_servo2_closed_loop").is_dir(), reason="../shared/data/qube_servo2_closed_loop not present (fresh clone without the shared data)")
def test_filtered_pd_reproduces_recorded_qube_controller():
    """shared/data/README.md: the PD with filtered derivative reproduces control_output to machine precision."""
    f = sorted((SHARED_DATA / "qube_servo2_closed_loop").glob("*.csv"))[0]
    d = pd.read_csv(f, skipinitialspace=True)
    b = ModelBuilder("qube_io", "outputs only")
    th = b.state("theta", "rad")
    al = b.state("alpha", "rad")
    v = b.input("V", "V")
    b.ode(theta=0 * th + 0 * v, alpha=0 * al)
    b.output("theta", th, "rad")
    b.output("alpha", al, "rad")
    model = b.build()
    ctrl = FilteredPD(outputs=["theta", "alpha"], kp=[6.0, 30.0], kd=[1.8, 2.5], tau=50.0, sign=-1.0)
    step = ctrl.step_function(model, 0.002)
    mapped = step.mapaccum("acc", len(d), [0], [0])
    Y = np.vstack([d.theta, d.alpha])
    R = np.vstack([d.target_theta, d.target_alpha])
    _, U = mapped(np.zeros(4), Y, np.zeros((2, len(d))), R, np.zeros((1, len(d))))
    assert np.max(np.abs(np.array(U).ravel() - d.control_output.to_numpy())) < 1e-9


def test_closed_loop_applies_input_delay():
    """A delayed plant in closed loop equals the undelayed one driven by the delayed input record."""
    from pendid.effects import apply_effects

    base = pendulum(0.05)
    model = apply_effects(base, ["input_delay"])
    p = model.parameter_vector(overrides={"tau_delay": 0.03})  # 3 samples at dt = 0.01
    ctrl = StateFeedback(K=np.array([[0.5, 0.1]]), x_ref=np.zeros(2), u_ref=np.zeros(1))
    res = simulate_closed_loop(model, ctrl, p, [0.3, 0.0], 0.01, 200)
    u_delayed = np.concatenate([np.full(3, res.u[0, 0]), res.u[:-3, 0]])
    open_loop = simulate(base, base.nominal, [0.3, 0.0], u_delayed, 0.01)
    assert np.max(np.abs(open_loop.x - res.x)) < 1e-12
    # and the delay changed the response
    undelayed = simulate_closed_loop(model, ctrl, model.parameter_vector(), [0.3, 0.0], 0.01, 200)
    assert np.max(np.abs(undelayed.x - res.x)) > 1e-3
