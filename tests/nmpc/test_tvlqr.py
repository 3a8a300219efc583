"""The time-varying LQR along a plan (pendid.nmpc.tvlqr) and the NMPC's ``riccati`` terminal cost (issue #18)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from pendid.nmpc.tvlqr import PlanFeedback, TVLQRCatch, TVLQRPolicy, riccati_recursion, step_jacobians


def _ltv_system(N=6, nx=3, nu=2, seed=0):
    """A random linear time-varying system with SPD weights (no physical meaning)."""
    rng = np.random.default_rng(seed)
    A = rng.normal(scale=0.6, size=(N, nx, nx)) + np.eye(nx)
    B = rng.normal(size=(N, nx, nu))
    M = rng.normal(size=(nx, nx))
    Q = M @ M.T + 0.1 * np.eye(nx)
    R = np.diag(rng.uniform(0.5, 2.0, nu))
    M = rng.normal(size=(nx, nx))
    P_end = M @ M.T
    return A, B, Q, R, P_end


def test_riccati_recursion_matches_the_dense_least_squares_solution():
    """P_0 and K_0 of the recursion equal the optimum of the whole N-step problem solved as one dense QP.

    With ``e = Phi e_0 + Gamma v`` stacked over the horizon, the cost is a quadratic in ``v``;
    its minimiser's first input is ``-K_0 e_0`` and its value ``e_0' P_0 e_0`` for every ``e_0``
    (checked on the unit vectors, which fixes the whole matrix ``P_0``).
    """
    A, B, Q, R, P_end = _ltv_system()
    N, nx, nu = B.shape
    P, K = riccati_recursion(A, B, Q, R, P_end)
    # dense: e_k = Phi_k e_0 + sum_j G_kj v_j
    Phi = [np.eye(nx)]
    G = np.zeros((N + 1, nx, N * nu))
    for k in range(N):
        Phi.append(A[k] @ Phi[-1])
        G[k + 1] = A[k] @ G[k]
        G[k + 1][:, k * nu:(k + 1) * nu] = B[k]
    W = [Q] * N + [P_end]
    H = np.kron(np.eye(N), R) + sum(G[k].T @ W[k] @ G[k] for k in range(N + 1))
    for i in range(nx):
        e0 = np.eye(nx)[i]
        g = sum(G[k].T @ W[k] @ Phi[k] @ e0 for k in range(N + 1))
        v = -np.linalg.solve(H, g)
        cost = v @ H @ v + 2 * g @ v + sum(e0 @ Phi[k].T @ W[k] @ Phi[k] @ e0 for k in range(N + 1))
        np.testing.assert_allclose(v[:nu], -K[0] @ e0, rtol=1e-9, atol=1e-12)
        assert cost == pytest.approx(e0 @ P[0] @ e0, rel=1e-9)
    np.testing.assert_allclose(P[N], P_end)
    for Pk in P:  # Joseph form: symmetric positive semidefinite
        np.testing.assert_allclose(Pk, Pk.T)
        assert np.min(np.linalg.eigvalsh(Pk)) > -1e-10


def test_step_jacobians_are_the_exact_derivatives_of_a_linear_step():
    """On the step ``x+ = M(p) x + b u`` (affine in x, u), the AD Jacobians at any node are ``M``, ``b``."""
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    p = ca.SX.sym("p", 1)
    M = ca.vertcat(ca.horzcat(1, p), ca.horzcat(-p, 1))
    F = ca.Function("F", [x, u, p], [ca.mtimes(M, x) + ca.vertcat(0, 2) * u])
    X = np.array([[0.0, 0.0], [1.0, -2.0], [3.0, 0.5]])
    U = np.array([[0.0], [1.0]])
    A, B = step_jacobians(F, X, U, [0.1])
    assert A.shape == (2, 2, 2) and B.shape == (2, 2, 1)
    for k in range(2):
        np.testing.assert_allclose(A[k], [[1.0, 0.1], [-0.1, 1.0]])
        np.testing.assert_allclose(B[k], [[0.0], [2.0]])


def _feedback():
    """A two-node plan of a 2-state system with distinct gains per node and a target gain past its end."""
    return PlanFeedback(
        X=np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]), U=np.array([[0.5], [0.25]]),
        K=np.array([[[1.0, 0.0]], [[2.0, 0.0]]]), P=np.stack([np.eye(2) * k for k in (3.0, 2.0, 1.0)]),
        K_inf=np.array([[10.0, 0.0]]), P_inf=np.eye(2) * 7.0, x_ref=np.zeros(2), u_ref=np.zeros(1), dt=0.01)


def test_tvlqr_policy_holds_each_nodes_law_over_the_period_and_uses_the_target_lqr_past_the_plan():
    """u = U_j - K_j (x - X_j) computed once per period (5 plant samples here), the target's LQR after node N - 1."""
    pol = TVLQRPolicy(_feedback(), slow=[0, 1], is_angle=[False, True], u_limits=[100.0], plant_dt=0.002)
    x = np.array([1.5, 0.0])
    assert pol.step(0, 0.0, None, x)[0] == pytest.approx(0.5 - 1.0 * 0.5)
    assert pol.step(3, 0.006, None, x + 5.0)[0] == pytest.approx(0.0)  # held: no new law mid-period
    assert pol.step(5, 0.01, None, x)[0] == pytest.approx(0.25 - 2.0 * (1.5 - 2.0))
    assert pol.step(10, 0.02, None, x)[0] == pytest.approx(-10.0 * 1.5)  # past the plan: K_inf at the target
    # an angle error is wrapped: 2 pi off is no error
    assert pol.law(0, np.array([1.0, 2 * np.pi]))[0] == pytest.approx(0.5)
    assert "__call__" not in vars(TVLQRPolicy)  # one policy protocol (tests/lab/test_lab.py)
    # the catch: on the run's clock, engaged mid-plan, one input per period
    catch = TVLQRCatch(_feedback(), slow=[0, 1], is_angle=[False, True], u_limits=[100.0])
    catch.engage(x)
    assert catch(x, 0.013)[0] == pytest.approx(0.25 - 2.0 * (1.5 - 2.0))
    assert catch(x + 5.0, 0.017)[0] == pytest.approx(0.25 - 2.0 * (1.5 - 2.0))  # held to the period's end
    assert catch(x, 0.021)[0] == pytest.approx(-10.0 * 1.5)
    fb = _feedback()
    np.testing.assert_array_equal(fb.cost_to_go(1), np.eye(2) * 2.0)
    np.testing.assert_array_equal(fb.cost_to_go(5), np.eye(2) * 7.0)


def _pendulum_nmpc(terminal):
    """The DFKI pendulum (preset dfki) at upright, 5 intervals of 40 ms (a cheap SX transcription)."""
    from pendid.models import get_model
    from pendid.nmpc.ocp import NMPC
    from pendid.parameters import parameter_values

    model = get_model("simple_pendulum")
    p = parameter_values(model, preset="dfki")
    up = model.equilibrium("upright")
    return NMPC(model, p, dt=0.04, horizon=5, substeps=2, weights={"q": 10.0, "q_dot": 0.1, "tau": 1.0},
                x_ref=up.x, u_ref=up.u, angles=["q"], u_limits=[0.6], terminal=terminal, solver="rti",
                hessian="gauss-newton")


def test_riccati_terminal_cost_is_the_given_cost_to_go_and_the_lqr_one_by_default():
    """The NLP's cost with terminal ``riccati``: ``e' P e`` (angles periodic) of the ``P_end`` given.

    Without ``P_end`` it is the upright LQR's, term for term the ``lqr`` terminal's cost; with another
    ``P_end`` the terminal term changes by exactly ``e_s' (P_end - P) e_s + sum (P_end - P)_ii (1 - cos e_i)^2``.
    """
    from pendid.nmpc.transcription import terminal_root

    lqr, ric = _pendulum_nmpc("lqr"), _pendulum_nmpc("riccati")
    np.testing.assert_allclose(ric.P_terminal, lqr.P_terminal)
    rng = np.random.default_rng(1)
    X = np.array(ric.x_ref) + 0.3 * rng.standard_normal((6, 2))
    U = 0.1 * rng.standard_normal((5, 1))
    w = ric._pack(X, U)
    Xr, Ur = ric.references()
    base = np.concatenate([ric.p, Xr.ravel(), Ur.ravel()])
    f_lqr = ca.Function("f", [lqr._nlp["x"], lqr._nlp["p"]], [lqr._nlp["f"]])
    f_ric = ca.Function("f", [ric._nlp["x"], ric._nlp["p"]], [ric._nlp["f"]])
    J_lqr = float(f_lqr(w, base))
    assert float(f_ric(w, np.concatenate([base, terminal_root(ric.P_terminal)]))) == pytest.approx(J_lqr, rel=1e-12)
    P_end = np.array([[40.0, 3.0], [3.0, 2.0]])
    e = X[-1] - ric.x_ref
    es = np.array([np.sin(e[0]), e[1]])
    D = P_end - ric.P_terminal
    expected = J_lqr + es @ D @ es + D[0, 0] * (1 - np.cos(e[0])) ** 2
    assert float(f_ric(w, np.concatenate([base, terminal_root(P_end)]))) == pytest.approx(expected, rel=1e-10)


def test_riccati_terminal_without_an_offline_plan_is_one_config_error(tmp_path):
    """terminal riccati and balance tvlqr need plan.reference: one ConfigError line naming the key."""
    import yaml

    from pendid.config import load_config
    from pendid.errors import ConfigError
    from pendid.nmpc import parse_swingup_config

    from tests.paths import CONFIGS

    doc = yaml.safe_load((CONFIGS / "swingup_double_pendulum_cart_margin_riccati.yaml").read_text())
    doc["swingup"]["controllers"]["nmpc"]["plan"].pop("reference")
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(ConfigError) as err:
        parse_swingup_config(load_config(path))
    msg = str(err.value)
    assert "\n" not in msg and "riccati" in msg and "plan.reference" in msg and "bad.yaml" in msg


@pytest.fixture(scope="module")
def funnel_controller():
    """swingup_double_pendulum_cart_margin_funnel.yaml's setup and controller (the 6 A plan, the 2 ms funnel)."""
    from pendid.config import load_config
    from pendid.nmpc import parse_swingup_config, setup_swingup
    from pendid.nmpc.experiment import build_controller

    from tests.paths import CONFIGS

    cfg = load_config(CONFIGS / "swingup_double_pendulum_cart_margin_funnel.yaml")
    sw = parse_swingup_config(cfg)
    s = setup_swingup(cfg, sw)
    return s, build_controller(s, "nmpc")


def test_funnel_catch_refines_the_plan_to_the_plant_sample(funnel_controller):
    """balance tvlqr: the catch is the plan's TVLQR at the plant's 2 ms, its nodes joining the 50 ms plan's.

    Every 50 ms interval of swingup_double_pendulum_cart_margin_funnel.yaml's plan, rolled out in 25 steps
    of 2 ms (RK4 x 2) under the plan's model (I_max 6 A), ends within 1e-3 of the plan's next node (measured
    7.6e-4: RK4 at 1 ms against the plan's 1.25 ms; the plan's own gaps are 2e-7); past the plan the catch
    is the upright LQR of the same 2 ms step and weights.
    """
    import scipy.linalg

    from pendid.nmpc.plans import plan_values, read_plan_reference

    s, controller = funnel_controller
    sw = s.sw
    catch = controller.catch
    assert isinstance(catch, TVLQRCatch) and catch.period == pytest.approx(0.002)
    fb = catch.fb
    X, U = read_plan_reference(s, sw.controllers.nmpc)
    assert fb.dt == pytest.approx(0.002) and fb.X.shape == (2501, 6) and fb.U.shape == (2500, 1)
    np.testing.assert_array_equal(fb.U[25 * 7: 25 * 8], np.repeat(U[7:8], 25, axis=0))
    nmpc = controller.swing.nmpc
    fine = nmpc.dyn.step(0.002, 2)
    p_plan = plan_values(s, sw.controllers.nmpc)
    ends = np.array([np.array(fine(fb.X[25 * k + 24], fb.U[25 * k + 24], p_plan)).ravel() for k in range(100)])
    assert np.max(np.abs(ends - X[1:])) < 1e-3
    # past the plan: the discrete LQR of the 2 ms step at upright with the tracker's weights x 2 ms
    A, B = step_jacobians(fine, fb.x_ref[None, :], fb.u_ref[None, :], nmpc.p)
    Q, R = np.diag(0.002 * nmpc.q), np.diag(0.002 * nmpc.r)
    P = scipy.linalg.solve_discrete_are(A[0], B[0], Q, R)
    np.testing.assert_allclose(fb.P_inf, P, rtol=1e-8)
    np.testing.assert_array_equal(fb.node(2500)[2], fb.K_inf)


def test_plan_feedback_runs_the_recursion_on_the_nmpcs_step_with_its_or_the_given_weights():
    """plan_feedback = riccati_recursion on the AD Jacobians of the NMPC's step along the plan, from the upright P.

    The weights are the NMPC's stage weights times its dt, or the ones given (a catch's lqr_q, lqr_r).
    """
    import scipy.linalg

    from pendid.nmpc.tvlqr import plan_feedback

    nmpc = _pendulum_nmpc("lqr")
    U = 0.2 * np.sin(np.arange(8) / 3.0)[:, None]
    X = nmpc.rollout(np.array([np.pi - 0.3, 0.0]), U)
    for q, r in ((None, None), (np.array([3.0, 0.5]), np.array([0.2]))):
        fb = plan_feedback(nmpc, X, U, q=q, r=r)
        qq, rr = (nmpc.q, nmpc.r) if q is None else (q, r)
        A, B = step_jacobians(nmpc.F, X, U, nmpc.p)
        A_up, B_up = step_jacobians(nmpc.F, nmpc.x_ref[None, :], nmpc.u_ref[None, :], nmpc.p)
        Q, R = np.diag(0.04 * qq), np.diag(0.04 * rr)
        P_inf = scipy.linalg.solve_discrete_are(A_up[0], B_up[0], Q, R)
        P, K = riccati_recursion(A, B, Q, R, P_inf)
        np.testing.assert_allclose(fb.P_inf, P_inf, rtol=1e-8)
        np.testing.assert_allclose(fb.P, P, rtol=1e-8)
        np.testing.assert_allclose(fb.K, K, rtol=1e-8)
        assert fb.dt == pytest.approx(0.04)


def test_the_current_limiter_defeats_a_gain_held_for_50_ms_and_not_one_at_the_plant_sample(funnel_controller):
    """Why the TVLQR acts at 2 ms (the pure TVLQR check of issue #18): saturation, not the recursion.

    The tacho loop demands about 120 A per volt of velocity-command error (Kref Ktacho / Ra = 60 / 0.5),
    so the 8 A limiter clamps within 0.07 V.  The upright LQR of the tracker's weights held over the NMPC's
    50 ms lets the controller model fall from 1 mrad off upright (measured: both links more than 10 rad off
    within 5 s) though its linear closed loop is stable; with the limiter at 1000 A the same gain keeps the
    links within 0.22 rad (measured 0.216); at 2 ms the same weights hold 0.1 rad (measured: back within
    1e-3 rad after 3 s).
    """
    import scipy.linalg

    s, controller = funnel_controller
    nmpc = controller.swing.nmpc
    p_open = s.p.copy()
    p_open[s.model.parameter_index("I_max")] = 1000.0

    def run(F, dt, steps, amplitude, p):
        A, B = step_jacobians(F, nmpc.x_ref[None, :], nmpc.u_ref[None, :], nmpc.p)
        Q, R = np.diag(dt * nmpc.q), np.diag(dt * nmpc.r)
        P = scipy.linalg.solve_discrete_are(A[0], B[0], Q, R)
        K = np.linalg.solve(R + B[0].T @ P @ B[0], B[0].T @ P @ A[0])
        assert np.max(np.abs(np.linalg.eigvals(A[0] - B[0] @ K))) < 1.0  # the linear closed loop is stable
        x = np.zeros(nmpc.nx)
        x[1] = amplitude
        worst = 0.0
        for _ in range(steps):
            x = np.array(F(x, np.clip(-K @ x, -10.0, 10.0), p)).ravel()
            worst = max(worst, float(np.max(np.abs(x[1:3]))))
        return worst, float(np.max(np.abs(x[1:3])))

    assert run(nmpc.F, 0.05, 100, 1e-3, s.p)[0] > 10.0
    assert run(nmpc.F, 0.05, 100, 1e-3, p_open)[0] < 0.25
    fine = nmpc.dyn.step(0.002, 2)
    worst, last = run(fine, 0.002, 1500, 0.1, s.p)
    assert worst < 0.11 and last < 1e-3
