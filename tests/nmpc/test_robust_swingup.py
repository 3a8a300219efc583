"""Seed 001's double swing-up on a plant that is not the model (issue #18).

The robustness grid itself (the true plant's m1 ... Kref off by +-10 %) is
``scripts/bench_swingup.py --parts double``; these tests check its pieces.
"""

from __future__ import annotations

import numpy as np
import pytest

from pendid.config import load_config
from pendid.nmpc import parse_swingup_config, setup_swingup

from tests.paths import CONFIGS


@pytest.fixture(scope="module")
def double_config():
    cfg = load_config(CONFIGS / "swingup_double_pendulum_cart.yaml")
    return cfg, parse_swingup_config(cfg)


def test_plant_scale_changes_the_true_plant_and_not_the_controller(double_config):
    """plant_scale multiplies the true plant's values; the controller keeps the preset's (m2 = 0.21 kg, seed 001)."""
    cfg, sw = double_config
    nominal = setup_swingup(cfg, sw)
    off = setup_swingup(cfg, sw, plant_scale={"m2": 1.1, "Kdm": 0.9})
    for name, factor in (("m2", 1.1), ("Kdm", 0.9), ("m1", 1.0)):
        i = off.plant.model.parameter_index(name)
        assert off.plant.p[i] == pytest.approx(factor * nominal.plant.p[i], rel=1e-12)
    np.testing.assert_array_equal(off.p, nominal.p)
    assert nominal.p[nominal.model.parameter_index("m2")] == pytest.approx(0.21)


def _pendulum_problem(**kw):
    """A 2 s swing-up of the DFKI pendulum (preset dfki) inside 0.6 N m: 50 intervals of 40 ms."""
    from pendid.models import get_model
    from pendid.nmpc.ocp import NMPC
    from pendid.parameters import parameter_values

    model = get_model("simple_pendulum")
    p = parameter_values(model, preset="dfki")
    up, down = model.equilibrium("upright"), model.equilibrium("down")
    nmpc = NMPC(model, p, dt=0.04, horizon=50, substeps=4, weights={"q": 10.0, "q_dot": 0.1, "tau": 1.0},
                x_ref=up.x, u_ref=up.u, angles=["q"], u_limits=[0.6], terminal="lqr", terminal_scale=10.0,
                guess="energy", guess_amplitude=1.0, first_max_iter=500, **kw)
    return nmpc, np.array(down.x, dtype=float)


def test_gauss_newton_planner_reaches_ipopts_optimum_from_a_disturbed_start():
    """The structured (MX) Gauss-Newton SQP, iterated to convergence, finds the plan IPOPT finds (exact Hessian).

    Both solve the same NLP; started from IPOPT's plan with its inputs moved by 0.05 N m and its
    states by 0.05 rad (continuity gaps of that size) the Gauss-Newton steps with their
    line search must come back to it: inputs within 1e-4 N m, gaps below the 1e-8 tolerance.
    """
    ipopt, x0 = _pendulum_problem(solver="ipopt")
    ref = ipopt.solve(x0)
    assert ref.success
    gn, _ = _pendulum_problem(solver="rti", hessian="gauss-newton", structured=True, converge=True,
                              max_iter=100, tol=1e-8)
    rng = np.random.default_rng(3)
    X = ref.X + 0.05 * rng.standard_normal(ref.X.shape)
    X[0] = x0
    U = np.clip(ref.U + 0.05 * rng.standard_normal(ref.U.shape), -0.6, 0.6)
    step = gn.solve(x0, guess=(X, U))
    assert step.success, step.status
    assert 1 < step.iterations < 100
    np.testing.assert_allclose(step.U, ref.U, atol=1e-4)
    gaps = [np.max(np.abs(np.array(gn.F(step.X[k], step.U[k], gn.p)).ravel() - step.X[k + 1])) for k in range(50)]
    assert max(gaps) < 1e-8


def test_plan_parameters_change_the_plan_model_only(double_config, tmp_path):
    """plan.parameters (the robust config's I_max 7 A) reach the planner; the tracking NMPC keeps 8 A."""
    import yaml

    from pendid.errors import ConfigError
    from pendid.nmpc.plans import build_planner

    raw = yaml.safe_load((CONFIGS / "swingup_double_pendulum_cart_robust.yaml").read_text())
    cfg = load_config(CONFIGS / "swingup_double_pendulum_cart_robust.yaml")
    sw = parse_swingup_config(cfg)
    s = setup_swingup(cfg, sw)
    i = s.model.parameter_index("I_max")
    assert raw["swingup"]["controllers"]["nmpc"]["plan"]["parameters"] == {"I_max": 7.0}
    planner = build_planner(s)
    assert planner.p[i] == 7.0 and s.p[i] == 8.0  # seed 001 §3.7.2: the amplifier's 8 A
    assert planner.solver_name == "rti" and planner.N == 80
    raw["swingup"]["controllers"]["nmpc"]["plan"]["parameters"] = {"I_maxx": 7.0}
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(raw))
    cfg = load_config(bad)
    with pytest.raises(ConfigError, match="plan.parameters.I_maxx"):
        build_planner(setup_swingup(cfg, parse_swingup_config(cfg)))


def test_ekf_observer_takes_the_configured_integrator(tmp_path):
    """observer.ekf.method reaches the filter: RK4 with 8 substeps (0.25 ms, inside the current's 7700 1/s pole).

    The filter's default for this stiff model (Radau collocation) fails at the current clamp.
    """
    import yaml

    from pendid.nmpc.plant import make_observer

    raw = yaml.safe_load((CONFIGS / "swingup_double_pendulum_cart.yaml").read_text())
    raw["swingup"]["observer"] = {"type": "ekf", "ekf": {"method": "rk4", "substeps": 8}}
    path = tmp_path / "ekf.yaml"
    path.write_text(yaml.safe_dump(raw))
    cfg = load_config(path)
    sw = parse_swingup_config(cfg)
    s = setup_swingup(cfg, sw)
    obs = make_observer(sw, s.model, s.p)
    assert (obs.kf.method, obs.kf.substeps) == ("rk4", 8)


def test_robust_plan_swings_up_a_plant_with_m1_ten_percent_light():
    """The 7 A plan tracked by the RTI swings up the m1 -10 % plant, which today's 8 A plan does not.

    scripts/bench_swingup.py --parts double (2026-12-18): swing-up after 4.27 s, |x| 0.425 m,
    peak current 8.00 A (the tracker uses the rig's limit); today's config on the same plant runs
    the cart to |x| 1.99 m.
    """
    from pendid.nmpc import run_controller

    cfg = load_config(CONFIGS / "swingup_double_pendulum_cart_robust.yaml")
    sw = parse_swingup_config(cfg)
    s = setup_swingup(cfg, sw, plant_scale={"m1": 0.9})
    res, m = run_controller(s, "nmpc")
    assert m["success"], m["final_angle_error"]
    assert m["swingup_time"] == pytest.approx(4.27, abs=0.1)
    assert np.max(np.abs(res.x[:, s.model.state_index("i")])) <= 8.0 + 1e-6


def test_plan_script_refuses_to_overwrite_and_bad_continuation(tmp_path):
    """plan_swingup.py keeps an earlier plan unless --force, and a bad --continuation is one line, exit 2."""
    import shutil
    import subprocess
    import sys

    from tests.paths import SCRIPTS

    for name in ("swingup_double_pendulum_cart_robust.yaml", "swingup_double_pendulum_cart_reference.csv",
                 "swingup_double_pendulum_cart_robust_reference.csv"):
        shutil.copy(CONFIGS / name, tmp_path / name)
    config = tmp_path / "swingup_double_pendulum_cart_robust.yaml"
    script = str(SCRIPTS / "plan_swingup.py")
    before = (tmp_path / "swingup_double_pendulum_cart_robust_reference.csv").read_text()
    done = subprocess.run([sys.executable, script, str(config)], capture_output=True, text=True)
    assert done.returncode == 2 and "exists (an earlier plan)" in done.stderr
    assert (tmp_path / "swingup_double_pendulum_cart_robust_reference.csv").read_text() == before
    done = subprocess.run([sys.executable, script, str(config), "--out", str(tmp_path / "new.csv"),
                           "--continuation", "I_maxx=7.5"], capture_output=True, text=True)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.count("\n") == 1 and "--continuation" in done.stderr and "I_maxx" in done.stderr
    assert not (tmp_path / "new.csv").exists()


def test_delay_trajectory_holds_the_start_at_rest_then_follows_the_plan():
    """delay_trajectory (plan_swingup.py --delay): n nodes of the start at rest, then the plan, same length."""
    from pendid.errors import ConfigError
    from pendid.nmpc.plans import delay_trajectory

    X = np.arange(6 * 2, dtype=float).reshape(6, 2)  # 5 intervals, 2 states
    U = 10.0 + np.arange(5, dtype=float)[:, None]
    Xd, Ud = delay_trajectory(X, U, 2, [0.0])
    assert Xd.shape == X.shape and Ud.shape == U.shape
    np.testing.assert_array_equal(Xd[:3], np.repeat(X[:1], 3, axis=0))  # nodes 0-2: the start
    np.testing.assert_array_equal(Xd[2:], X[:4])  # the plan from node 2 on
    np.testing.assert_array_equal(Ud[:, 0], [0.0, 0.0, 10.0, 11.0, 12.0])
    np.testing.assert_array_equal(delay_trajectory(X, U, 0, [0.0])[0], X)
    with pytest.raises(ConfigError, match="0 to 5 intervals, found 6"):
        delay_trajectory(X, U, 6, [0.0])



def test_margin_plan_is_the_configs_5_s_plan_inside_6_a():
    """The shipped plan of swingup_double_pendulum_cart_margin.yaml is a 5 s plan of its planner's 6 A model.

    Under the planner's own RK4 step (I_max 6 A, plan.parameters) its continuity gaps are below 1e-5
    (scripts/plan_swingup.py wrote it with 2.2e-7); under the rig's 8 A model the same inputs drive
    the cart elsewhere (gaps above 1e-2), so the plan does lean on the lower limit.  It starts
    hanging, stays inside the planner's |x| <= 0.40 m, and ends within 0.1 rad of upright.
    """
    from pendid.nmpc.plans import build_planner, read_plan_reference, reference_gap
    from pendid.nmpc.ocp import wrap_angle

    cfg = load_config(CONFIGS / "swingup_double_pendulum_cart_margin.yaml")
    s = setup_swingup(cfg, parse_swingup_config(cfg))
    planner = build_planner(s)
    X, U = read_plan_reference(s)
    assert planner.N == 100 and X.shape == (101, 6)
    assert reference_gap(planner, X, U) < 1e-5
    planner.p[s.model.parameter_index("I_max")] = 8.0
    assert reference_gap(planner, X, U) > 1e-2
    names = planner.dyn.names
    np.testing.assert_allclose(X[0], planner.reduce(s.x0), atol=1e-12)
    assert np.max(np.abs(X[:, names.index("x")])) <= 0.40 + 1e-6
    angles = [names.index(a) for a in ("theta1", "theta2")]
    assert np.max(np.abs(wrap_angle(X[-1, angles]))) < 0.1
