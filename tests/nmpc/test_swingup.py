"""NMPC swing-up, seed 002's energy baseline, the closed-loop harness and its metrics.

The closed-loop tests run the shipped configs (shortened) on the true plant; the robustness
grids and the other rigs are in ``scripts/bench_swingup.py``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from pendid.cli import main
from pendid.config import load_config
from pendid.errors import ConfigError
from pendid.linear import linearize
from pendid.models import get_model
from pendid.nmpc import (
    EncoderObserver,
    ReducedDynamics,
    parse_swingup_config,
    run_controller,
    setup_swingup,
    swingup_metrics,
    swingup_time,
)
from pendid.nmpc.experiment import seed002_row
from pendid.nmpc.policies import SolveRecord

from tests.paths import CONFIGS, SCRIPTS

SEED002_K_LQ = [-20.66, 66.53, -7.84, 9.77]  # seed 002 eq. 4.7


def _config(tmp_path: Path, name: str, *, swingup: dict | None = None, top: dict | None = None) -> Path:
    """A copy of ``configs/<name>`` in ``tmp_path`` with ``swingup`` and top-level keys replaced."""
    raw = yaml.safe_load((CONFIGS / name).read_text())
    raw.update(top or {})
    for key, value in (swingup or {}).items():
        raw["swingup"][key] = value
    path = tmp_path / name
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def _run(path: Path, controller: str):
    cfg = load_config(path)
    sw = parse_swingup_config(cfg)
    return run_controller(setup_swingup(cfg, sw), controller)


@pytest.fixture(scope="module")
def qube_online(tmp_path_factory):
    """The shipped QUBE config shortened to 2 s (no animation) and its NMPC closed loop, planned at run time.

    Run once for the tests that read it: the swing-up on the identified plant and the offline plan that
    must reproduce it.  Returns ``(config path, result, metrics)``.
    """
    path = _config(tmp_path_factory.mktemp("qube"), "swingup_furuta_qube.yaml",
                   swingup={"duration": 2.0, "animation": False})
    res, m = _run(path, "nmpc")
    return path, res, m


# ------------------------------------------------------------------ metrics
def test_metrics_on_a_synthetic_trajectory():
    """Every metric against values worked out by hand for a made-up run (dt = 2 ms, 3 s)."""
    dt = 0.002
    t = np.arange(1501) * dt
    # alpha: hanging until 0.5 s, then 0.35 rad off upright (beyond 2 pi: wrapped) until 1.234 s, then 0.05 off
    alpha = np.full(t.size, np.pi)
    alpha[(t >= 0.5 - 1e-9)] = 2 * np.pi + 0.35
    alpha[(t >= 1.234 - 1e-9)] = 2 * np.pi - 0.05
    theta = 0.5 * np.sin(2 * np.pi * t)
    theta[100:103] = 1.06  # three samples 0.01 rad beyond the bound 1.05
    x = np.stack([theta, alpha, np.zeros_like(t), np.zeros_like(t)], axis=1)
    u = np.zeros((t.size, 1))
    u[200:225, 0] = 10.0  # 25 samples at the limit: 0.05 s
    u[300, 0] = -9.995  # within 0.1 % of the limit: counts, 0.002 s
    u[301, 0] = -9.98  # 0.2 % below: does not count
    solves = [SolveRecord(0.03 * k, s, 3, True, "Solve_Succeeded", False, k == 0)
              for k, s in enumerate([0.05, 0.004, 0.006, 0.005, 0.007])]
    m = swingup_metrics(
        t, x, u, state_names=["theta", "alpha", "theta_dot", "alpha_dot"], input_names=["V"], angles=["alpha"],
        target=[0, 0, 0, 0], tolerance=0.1, hold=1.0, u_limits=[10.0], state_bounds={"theta": (-1.05, 1.05)},
        positions=["theta"], solves=solves, period=0.03, switch_times=[0.5],
    )
    assert m["swingup_time"] == pytest.approx(1.234)
    assert m["swung_up"] and not m["constraints_respected"] and not m["success"]
    assert m["catch_time"] == pytest.approx(1.234)  # 0.35 rad is outside the 0.3 rad catch angle
    assert m["time_at_input_limit"]["V"] == pytest.approx(0.052)
    assert m["limit_time_spec_met"] is True  # 0.052 s <= 0.1 s
    assert m["peak_input"]["V"] == 10.0 and m["input_min"]["V"] == -9.995
    v = m["constraint_violations"]["theta"]
    assert v["samples"] == 3 and v["time"] == pytest.approx(0.006) and v["max_excess"] == pytest.approx(0.01)
    assert m["peak_positions"]["theta"] == pytest.approx(1.06)
    assert m["final_angle_error"] == pytest.approx(0.05)
    assert m["switch_time"] == 0.5
    s = m["solver"]
    # numpy on the five times: median 0.006, max 0.05, first 0.05, warm median of the last four 0.0055
    assert s["median"] == pytest.approx(0.006) and s["max"] == pytest.approx(0.05) and s["first"] == 0.05
    assert s["median_warm"] == pytest.approx(0.0055) and s["over_period"] == 1 and s["median_under_period"]
    assert s["p95"] == pytest.approx(np.percentile([0.05, 0.004, 0.006, 0.005, 0.007], 95))


def test_catch_time_uses_the_catch_angle():
    t = np.arange(11) * 0.1
    alpha = np.linspace(np.pi, 0.0, 11)  # error pi .. 0 in steps of pi/10 = 0.314 rad
    x = np.stack([np.zeros(11), alpha, np.zeros(11), np.zeros(11)], axis=1)
    m = swingup_metrics(t, x, np.zeros((11, 1)), state_names=["theta", "alpha", "theta_dot", "alpha_dot"],
                        input_names=["V"], angles=["alpha"], target=[0] * 4, tolerance=0.1, hold=0.0,
                        u_limits=[10.0], catch_angle=0.35)
    assert m["catch_time"] == pytest.approx(0.9)  # first error <= 0.35: 0.314 at t = 0.9
    assert m["swingup_time"] == pytest.approx(1.0)  # error 0 (<= 0.1) only at the last sample


def test_swingup_time_needs_the_whole_hold_inside_the_run():
    t = np.arange(101) * 0.01  # 1 s
    err = np.where(t >= 0.5, 0.05, 1.0)
    assert swingup_time(t, err, 0.1, 0.5) == pytest.approx(0.5)  # [0.5, 1.0] inside
    assert swingup_time(t, err, 0.1, 0.51) is None  # would need samples past the end
    excursion = err.copy()
    excursion[70] = 0.2  # one sample outside restarts the clock: [0.5, 0.69] is 0.19 s
    assert swingup_time(t, excursion, 0.1, 0.2) == pytest.approx(0.71)
    diverged = err.copy()
    diverged[60] = np.nan  # a diverged sample counts as outside
    assert swingup_time(t, diverged, 0.1, 0.3) == pytest.approx(0.61)


# ------------------------------------------------------------- the pieces
def test_seed002_lq_gain_from_its_weights_on_our_model():
    """seed 002 eqs. 4.5-4.7: Q, R with a prescribed convergence rate 5 rad/s give K_LQ,alpha.

    The LQR of A + 5 I (prescribed degree of stability) on srv02_seed002_identified gives
    K = [-21.11, 70.29, -8.08, 10.62] (computed): 2.2 %, 5.6 %, 3.1 %, 8.7 % from the published gain: the model's
    conventions are seed 002's, so its gain can serve as the catch, with V = -K x.
    """
    import scipy.linalg

    model = get_model("furuta")
    lin = linearize(model, model.parameter_vector("srv02_seed002_identified"), at="upright")
    Q = np.diag([0.1 / (np.pi**2 / 2), 1 / 0.44**2, 0.001 / 5**2, 0.001 / 5**2])
    R = np.array([[50 / 10**2]])
    P = scipy.linalg.solve_continuous_are(lin.A + 5 * np.eye(4), lin.B, Q, R)
    K = np.linalg.solve(R, lin.B.T @ P).ravel()
    assert np.allclose(K, SEED002_K_LQ, rtol=0.09)
    closed = np.linalg.eigvals(lin.A - lin.B @ np.array([SEED002_K_LQ]))
    assert np.all(closed.real < -5.0)  # stable with V = -K x ...
    opened = np.linalg.eigvals(lin.A + lin.B @ np.array([SEED002_K_LQ]))
    assert np.any(opened.real > 0)  # ... and unstable with eq. 5.6's printed sign


def test_quasi_steady_current_zeroes_its_derivative():
    """The reduced double-pendulum model holds the motor current where d i/dt = 0."""
    model = get_model("double_pendulum_cart")
    p = model.parameter_vector("seed001")
    dyn = ReducedDynamics(model, ["i"])
    assert dyn.names == ["x", "theta1", "theta2", "x_dot", "theta1_dot", "theta2_dot"]
    rng = np.random.default_rng(1)
    for _ in range(5):
        xs = rng.normal(size=6) * [0.2, 1, 1, 0.5, 2, 2]
        u = rng.uniform(-10, 10, size=1)
        i_star = float(dyn.fast_value(xs, u, p))
        full = np.insert(xs, model.state_index("i"), i_star)
        xdot = np.array(model.f(full, u, p)).ravel()
        assert abs(xdot[model.state_index("i")]) < 1e-6 * 7692  # Ra / La = 7692 1/s
        assert abs(i_star) <= 8.0  # within the current limit (the smooth clamp reaches it to rounding)
        assert np.allclose(np.array(dyn.f(xs, u, p)).ravel(), np.delete(xdot, model.state_index("i")))


def test_encoder_observer_differentiates_a_ramp():
    """Quantised ramp q = 2 t: the filtered derivative s / (1 + s / 125) settles at 2 rad/s."""
    model = get_model("simple_pendulum")
    obs = EncoderObserver(model, model.nominal, 0.002, 125.0)
    step = 2 * np.pi / 4096
    t = np.arange(500) * 0.002
    q = step * np.floor(2.0 * t / step + 0.5)
    v = [obs.reset(q[:1], np.zeros(2))[1]]
    for k in range(1, t.size):
        x = obs.update(q[k : k + 1], np.zeros(1), np.zeros(2))
        v.append(x[1])
    assert x[0] == q[-1]
    # one count (1.53 mrad) more or less in a 2 ms sample moves v by 125 * 1.53e-3 / 1.25 = 0.15 rad/s:
    # each sample within one count's effect (0.15 rad/s) of 2, the mean of the last 100 within 1 %
    assert np.all(np.abs(np.array(v[-100:]) - 2.0) < 0.15)
    assert np.mean(v[-100:]) == pytest.approx(2.0, rel=0.01)


# ------------------------------------------------------------ closed loop
def test_energy_baseline_reproduces_seed002_simulation(tmp_path):
    """seed 002 Tables 5.1-5.3 (simulation): switch after 1.74 s, V in [-10, 6.58] V, theta in
    [-0.95, 0.99] rad, alpha_dot in [-13.36, 12.98] rad/s.  Ours on the same model: 1.77 s,
    [-10, 7.85] V, [-1.03, 1.04] rad, [-12.8, 12.6] rad/s; we allow 0.1 s, 0.1 rad, 1 rad/s."""
    path = _config(tmp_path, "swingup_furuta_srv02_seedsim.yaml", swingup={"duration": 3.2},
                   top={"runs": [{"name": "energy", "file": "energy.csv", "inputs": {"V": "V"},
                                  "outputs": {"theta": "theta_measured", "alpha": "alpha_measured"}}]})
    cfg = load_config(path)
    raw = dict(cfg.swingup)
    raw["controllers"] = {"energy": raw["controllers"]["energy"]}
    cfg = cfg.model_copy(update={"swingup": raw})
    sw = parse_swingup_config(cfg)
    _, m = run_controller(setup_swingup(cfg, sw), "energy")
    row = seed002_row(m)
    assert m["success"], m
    assert row["t_switch"] == pytest.approx(1.74, abs=0.1)
    assert row["V_min"] == pytest.approx(-10.0)
    assert row["theta_min"] == pytest.approx(-0.95, abs=0.1) and row["theta_max"] == pytest.approx(0.99, abs=0.1)
    assert row["alpha_dot_min"] == pytest.approx(-13.36, abs=1.0)
    assert row["alpha_dot_max"] == pytest.approx(12.98, abs=1.0)


def test_nmpc_swings_up_srv02_on_the_true_plant(tmp_path):
    """True plant: identified parameters + arm dry friction, 4096-count encoders, EKF in the loop.

    Seed 002 §4 spec: at most 0.1 s at the 10 V limit; arm within +-pi/3 (§5.2).  How fast the
    NMPC solves against its 30 ms period is the machine's, not the controller's: scripts/bench_swingup.py
    reports it (median, p95, maximum), no test times the machine.
    """
    res, m = _run(_config(tmp_path, "swingup_furuta_srv02.yaml", swingup={"duration": 2.5}), "nmpc")
    assert m["success"], m
    assert m["swingup_time"] < 1.05  # faster than seed 002's experiment switched to its LQ (1.05 s)
    assert m["constraints_respected"] and m["peak_positions"]["theta"] <= 1.0472
    assert m["limit_time_spec_met"]
    assert m["solver"]["fallbacks"] <= 2
    assert np.all(np.abs(res.u) <= 10.0)


def test_energy_baseline_swings_up_srv02_on_a_sensed_plant(tmp_path):
    """The baseline on the same model sensed like the rig: 4096-count encoders, EKF (seed 002 §5.2.2).

    The baseline is fragile: with the arm's dry friction of the default true plant, or with the
    NMPC's looser filter tuning (more velocity noise), it swings up but the arm leaves +-pi/3 for
    a few samples (scripts/bench_swingup.py reports it); here the filter trusts the model
    (input noise 0.1 V)."""
    plant = {"preset": "srv02_seed002_identified", "integration": {"method": "rk4", "substeps": 4},
             "sensors": {"theta": {"counts_per_rev": 4096}, "alpha": {"counts_per_rev": 4096}}}
    observer = {"type": "ekf", "ekf": {"input_std": {"V": 0.1}}}
    path = _config(tmp_path, "swingup_furuta_srv02.yaml",
                   swingup={"duration": 3.5, "plant": plant, "observer": observer})
    _, m = _run(path, "energy")
    assert m["success"], m
    assert m["switch_time"] == pytest.approx(1.74, abs=0.25)


def test_cli_writes_trajectories_metrics_figures_and_animation(tmp_path, capsys):
    path = _config(tmp_path, "swingup_furuta_srv02_seedsim.yaml", swingup={"duration": 2.2})
    out = tmp_path / "out"
    assert main(["swingup", str(path), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "nmpc: success" in printed
    for name in ("swingup.json", "nmpc.csv", "energy.csv", "nmpc_solves.csv", "states.png", "input.png",
                 "solve_time.png", "nmpc.gif", "energy.gif"):
        assert (out / name).stat().st_size > 0, name
    doc = json.loads((out / "swingup.json").read_text())
    assert set(doc["controllers"]) == {"nmpc", "energy"}
    assert doc["seed002"]["experiment"]["t_switch"] == 1.05 and doc["seed002"]["simulation"]["t_switch"] == 1.74
    header = (out / "nmpc.csv").read_text().splitlines()[0].split(", ")
    assert header[:5] == ["t", "theta", "alpha", "theta_dot", "alpha_dot"] and "V" in header
    table = np.loadtxt(out / "nmpc.csv", delimiter=",", skiprows=1)
    assert table.shape[0] == 1101 and np.max(np.abs(table[:, header.index("V")])) <= 10.0
    # an existing directory is refused
    assert main(["swingup", str(path), "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err


def test_cli_no_animation_and_no_figures(tmp_path, capsys):
    """--no-animation: the PNGs without the GIFs; --no-figures: neither, swingup.json says so; steps on stderr."""
    path = _config(tmp_path, "swingup_furuta_srv02_seedsim.yaml", swingup={"duration": 1.0})
    assert main(["swingup", str(path), "--out", str(tmp_path / "a"), "--no-animation"]) == 0
    _, err = capsys.readouterr()
    assert (tmp_path / "a" / "states.png").is_file() and not list((tmp_path / "a").glob("*.gif"))
    # not a terminal: a plain line per controller's run, all its steps (1 s at 2 ms: 501 samples), and the figures
    ended = [m.group(1) for m in re.finditer(r"^pendid swingup: (.*) \(\d+\.\d s\)$", err, re.M)]
    assert "swing-up nmpc: 501/501 steps" in ended and "swing-up energy: 501/501 steps" in ended, err
    assert ended[-1] == "figures: 3 figures", err
    assert main(["swingup", str(path), "--out", str(tmp_path / "b"), "--no-figures", "-q"]) == 0
    assert capsys.readouterr() == ("", "")
    assert not list((tmp_path / "b").glob("*.png")) and not list((tmp_path / "b").glob("*.gif"))
    doc = json.loads((tmp_path / "b" / "swingup.json").read_text())
    assert doc["figures_skipped"] is True and set(doc["controllers"]) == {"nmpc", "energy"}
    assert (tmp_path / "b" / "nmpc.csv").is_file()


def test_gauss_newton_residuals_are_the_cost():
    """|r(w)|^2 is the NMPC's cost, angle terms (2 sin(e/2))^2 and the LQR terminal cost included."""
    import casadi as ca

    from pendid.nmpc import NMPC

    model = get_model("furuta")
    p = model.parameter_vector("srv02_seed002_identified")
    nmpc = NMPC(model, p, dt=0.03, horizon=6, weights={"theta": 5, "alpha": 50, "theta_dot": 0.1, "alpha_dot": 0.05,
                                                        "V": 2}, x_ref=[0] * 4, u_ref=[0], angles=["alpha"],
                u_limits=[10], hessian="gauss-newton", solver="rti")
    cost = ca.Function("J", [nmpc._nlp["x"], nmpc._nlp["p"]], [nmpc._nlp["f"]])
    rng = np.random.default_rng(0)
    for _ in range(3):
        w = 2 * rng.normal(size=nmpc._nw)
        params = np.concatenate([p, rng.normal(size=(nmpc.N + 1) * 4), rng.normal(size=nmpc.N)])
        r = np.array(nmpc._residual(w, params)).ravel()
        assert r @ r == pytest.approx(float(cost(w, params)), rel=1e-12)


def test_rti_swings_up_the_double_pendulum_in_real_time(tmp_path):
    """The shipped double-pendulum config: RTI tracking the offline plan on the full stiff plant (CVODES).

    Measured on the 2-core machine (this session): success, swing-up time 4.01 s, peak |x| 0.407 m,
    current at the +-8 A limit but not beyond.  Its solve times against the 50 ms period (measured
    then: median 6-9 ms, p95 9-12 ms, max 12-16 ms) are scripts/bench_swingup.py's to report: no test
    times the machine.
    """
    raw = yaml.safe_load((CONFIGS / "swingup_double_pendulum_cart.yaml").read_text())
    plan = raw["swingup"]["controllers"]["nmpc"]["plan"]
    for key in ("guess", "reference"):
        plan[key] = str(CONFIGS / plan[key])
    raw["swingup"]["animation"] = False
    path = tmp_path / "dp.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    res, m = _run(path, "nmpc")
    assert m["success"], m
    assert m["swingup_time"] == pytest.approx(4.01, abs=0.1)
    assert m["constraints_respected"] and m["peak_positions"]["x"] == pytest.approx(0.407, abs=0.03)
    current = res.x[:, get_model("double_pendulum_cart").state_index("i")]
    assert np.max(np.abs(current)) == pytest.approx(8.0, abs=1e-6)  # the limit is used, and kept
    assert m["plan_reference"]["max_gap"] < 1e-6  # the offline plan is consistent with the controller model
    sv = m["solver"]
    assert sv["statuses"] == {"RTI_Step": sv["solves"]} and sv["fallbacks"] == 0


@pytest.mark.xdist_group("qube_online")
def test_qube_identified_swings_up_inside_the_limit_time_spec(qube_online):
    """QUBE-Servo 2 with the values identified on the real rig: at most 0.1 s at 10 V (seed 002's spec).

    Measured (this session): swing-up time 0.75 s, caught (0.3 rad) after 0.39 s, 0 s at the limit,
    peak 9.64 V, |theta| 1.67 rad (the solve times against the 24 ms period: scripts/bench_swingup.py).
    On the maker's preset (qube_servo2, Dp nine times the identified Bp) the same NMPC needed 2.2 s at
    the limit.
    """
    _, _, m = qube_online
    assert m["success"], m
    assert m["swingup_time"] == pytest.approx(0.75, abs=0.15)
    assert m["limit_time_spec_met"] and m["time_at_input_limit"]["V"] <= 0.1
    assert m["peak_input"]["V"] < 10.0 and m["peak_positions"]["theta"] < 2.0


@pytest.mark.xdist_group("qube_online")
def test_offline_plan_tracked_as_the_plan_solved_at_run_time(tmp_path, qube_online):
    """scripts/plan_swingup.py writes the plan a config would solve at the start; tracking that file
    (plan.reference) gives the same closed loop as planning at run time."""
    import subprocess
    import sys

    script = SCRIPTS / "plan_swingup.py"
    online, res_on, m_on = qube_online
    csv = tmp_path / "plan.csv"
    done = subprocess.run([sys.executable, str(script), str(online), "--out", str(csv)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "Solve_Succeeded" in csv.read_text().splitlines()[3]
    raw = yaml.safe_load(online.read_text())
    raw["swingup"]["controllers"]["nmpc"]["plan"]["reference"] = str(csv)
    offline = tmp_path / "offline.yaml"
    offline.write_text(yaml.safe_dump(raw, sort_keys=False))
    res_off, m_off = _run(offline, "nmpc")
    assert m_on["planner"]["plans"] == 1 and "planner" not in m_off
    assert m_off["plan_reference"]["max_gap"] < 1e-6
    assert np.array_equal(res_off.u, res_on.u)  # the file holds the plan to the last bit (17 digits)
    assert m_off["swingup_time"] == m_on["swingup_time"] is not None


def test_plan_reference_shorter_than_the_plan_is_refused(tmp_path):
    raw = yaml.safe_load((CONFIGS / "swingup_furuta_qube.yaml").read_text())
    short = tmp_path / "short.csv"
    short.write_text("t, theta, alpha, theta_dot, alpha_dot, V\n0, 0, 3.14, 0, 0, 0\n0.5, 0, 3.14, 0, 0, 0\n")
    raw["swingup"]["controllers"]["nmpc"]["plan"]["reference"] = str(short)
    path = tmp_path / "q.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    cfg = load_config(path)
    sw = parse_swingup_config(cfg)
    with pytest.raises(ConfigError, match=r"plan\.reference: .*ends at 0\.5 s, before the plan's duration 1\.2 s"):
        run_controller(setup_swingup(cfg, sw), "nmpc")


# ------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "change, match",
    [
        ({"swingup": {"horizn": 3}}, r"swingup\.horizn: unknown key"),
        ({"nmpc": {"horizn": 30}}, r"swingup\.controllers\.nmpc\.horizn: unknown key"),
        ({"swingup": {"state_bounds": {"phi": [-1, 1]}}}, r"swingup\.state_bounds\.phi: model furuta has no state 'phi'"),
        ({"swingup": {"state_bounds": {"theta": [1, -1]}}}, r"expected lower < upper"),
        ({"nmpc": {"dt": 0.031}}, r"controllers\.nmpc\.dt: expected a multiple of the plant's dt"),
        ({"nmpc": {"weights": {"thetta": 1.0}}}, r"swingup\.controllers\.nmpc\.weights\.thetta: not a state or input"),
        ({"swingup": {"angles": ["beta"]}}, r"swingup\.angles\.beta: model furuta has no state 'beta'"),
        ({"swingup": {"target": "sideways"}}, r"swingup\.target: model furuta has no equilibrium 'sideways'"),
        ({"swingup": {"observer": {"type": "kalman"}}}, r"swingup\.observer\.type"),
        ({"swingup": {"plant": {"effects": ["coulomb_friction:wheel"]}}}, r"swingup\.plant\.effects: .*no joint 'wheel'"),
        ({"swingup": {"plant": {"sensors": {"beta": {"counts_per_rev": 10}}}}}, r"plant\.sensors\.beta: model furuta has no output"),
        ({"runs": [{"name": "mpc", "file": "a.csv", "inputs": {"V": "V"}, "outputs": {"alpha": "a"}}]},
         r"runs: run 'mpc' names no controller"),
        ({"energy_balance": {"type": "lqr"}}, r"an lqr balance needs K or lqr_q"),
        ({"nmpc": {"solver": {"type": "rti"}}}, r"solver: .*type rti needs hessian gauss-newton"),
        ({"nmpc": {"plan": {"duration": 1.2, "reference": "plan.csv", "replan": 0.3}}},
         r"plan: .*a reference planned offline cannot be re-planned"),
        ({"nmpc": {"plan": {"duration": 1.2, "input_limit": 12.0}}},
         r"controllers\.nmpc\.plan\.input_limit: expected positive bounds within input_limit"),
    ],
)
def test_bad_swingup_keys_are_refused(tmp_path, change, match):
    raw = yaml.safe_load((CONFIGS / "swingup_furuta_srv02.yaml").read_text())
    raw["swingup"].update(change.get("swingup", {}))
    raw["swingup"]["controllers"]["nmpc"].update(change.get("nmpc", {}))
    if "energy_balance" in change:
        raw["swingup"]["controllers"]["energy"]["balance"] = change["energy_balance"]
    if "runs" in change:
        raw["runs"] = change["runs"]
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    with pytest.raises(ConfigError, match=match) as info:
        parse_swingup_config(load_config(path))
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_energy_baseline_refused_on_another_rig(tmp_path):
    raw = yaml.safe_load((CONFIGS / "swingup_cartpole.yaml").read_text())
    raw["swingup"]["controllers"]["energy"] = {}
    path = tmp_path / "cp.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    with pytest.raises(ConfigError, match=r"controllers\.energy: seed 002's energy swing-up is for the furuta model"):
        parse_swingup_config(load_config(path))


def test_cli_bad_key_is_one_line_exit_2(tmp_path, capsys):
    raw = yaml.safe_load((CONFIGS / "swingup_furuta_srv02.yaml").read_text())
    raw["swingup"]["controllers"]["nmpc"]["solver"]["type"] = "snopt"
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    assert main(["swingup", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "swingup.controllers.nmpc.solver.type" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("swingup_*.yaml")), ids=lambda p: p.stem)
def test_every_shipped_swingup_config_is_valid(path):
    """Each shipped swing-up config loads and its swingup: section validates against its model."""
    from pendid.config import load_config
    from pendid.nmpc.config import parse_swingup_config

    cfg = load_config(path)
    assert parse_swingup_config(cfg) is not None
