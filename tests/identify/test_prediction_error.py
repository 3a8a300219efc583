"""Prediction-error identification (``identify.objective: prediction_error``): known truth first.

Runs are recorded with the virtual lab (``pendid record``, :func:`tests.identify.test_robust_intervals.record`)
from parameters this file plants; the tests check that maximum likelihood of the
extended Kalman filter's innovations brings them back inside its 95 % intervals,
that it fits an unstable plant from an open-loop run that a simulation cannot
follow, that its options are checked, and that it gives the same numbers twice.
The virtual lab adds measurement noise only, so the estimated process noise
goes to its floor (a test below says so).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pendid.cli import main
from pendid.config import config_model, load_config
from pendid.data import load_runs
from pendid.errors import ConfigError
from pendid.identify import identify, simulate_runs
from tests.diagnose.lab import pendulum_spec
from tests.identify.test_robust_intervals import record

#: the DFKI pendulum's planted truth (tests.diagnose.lab.pendulum_spec)
PENDULUM_TRUTH = {"J": 0.065, "m_cx": 0.1, "Fv": 0.05}


def pendulum_config(seed: int = 1, **identify) -> dict:
    """The DFKI simple pendulum (4 s + 3 s at 100 Hz, 0.002 rad of noise) fitted by prediction error."""
    spec = pendulum_spec([], seed=seed)
    for run in spec["runs"]:
        run["file"] = f"data/{run['name']}.csv"
    spec["identify"] = {"objective": "prediction_error", "max_iterations": 200, **identify}
    return spec


def fit(path):
    cfg = load_config(path)
    model = config_model(cfg)
    return identify(cfg, model, load_runs(cfg, model))


def test_truth_inside_the_likelihood_intervals_and_result_files(tmp_path):
    path = record(tmp_path / "lab", pendulum_config())
    out = tmp_path / "fit"
    assert main(["identify", str(path), "--out", str(out)]) == 0
    doc = json.loads((out / "result.json").read_text())
    assert doc["objective"] == "prediction_error" and doc["solver"] == "ipopt" and doc["status"] == "converged"
    assert doc["intervals"]["lead"] == "likelihood"
    for name, truth in PENDULUM_TRUTH.items():
        p = doc["parameters"][name]
        # measured (seed 1): J 0.065055 [0.06496, 0.06515], m_cx 0.100063 [0.09994, 0.1002], Fv 0.049911 [0.04977, 0.05005]
        assert p["ci95"][0] <= truth <= p["ci95"][1], (name, p["value"], p["ci95"])
        assert p["ci95"][1] - p["ci95"][0] < 0.02 * truth  # an interval that says something (measured: < 0.6 %)
        # the sandwich beside it: on the right model it is the Fisher interval (measured: std ratio 0.97-1.005)
        assert p["ci95_robust"][0] <= truth <= p["ci95_robust"][1], (name, p["ci95_robust"])
        assert 0.85 < p["std_robust"] / p["std"] < 1.15
    assert "ci95_robust" in doc["intervals"] and doc["intervals"]["lead"] == "likelihood"
    # no process noise in the virtual lab: the diffusion goes to its floor, and the result says so
    # (measured: both diffusions at 1.0e-6 and 1.1e-6, four decades below their start 0.01; q's at its floor)
    assert all(doc["noise"][f"process:{x}"]["value"] < 1e-5 for x in ("q", "q_dot"))
    assert any("process:q is at its floor" in w for w in doc["warnings"])
    # the fit % is the simulation fit; the one-step prediction fit is beside it
    assert set(doc["fit_prediction"]) == {"train", "validation"}
    for role in ("train", "validation"):  # measured: simulation 99.2 and 99.2 %, one-step 99.2 and 99.2 %
        assert doc["fit"][role][role]["q"] > 98.0 and doc["fit_prediction"][role]["q"] > 98.0
    report = (out / "report.md").read_text()
    assert "| 95 % interval (likelihood) |" in report and "(one-step " in report and "| process:q_dot |" in report


def _likelihood_problem(directory):
    """The recorded pendulum's training runs and their LikelihoodProblem (VM, no JIT)."""
    from pendid.identify.parameters import ParameterSet
    from pendid.identify.prediction_error import LikelihoodProblem
    from pendid.identify.run_simulation import output_weights

    cfg = load_config(record(directory, pendulum_config()))
    model = config_model(cfg)
    train = [r for r in load_runs(cfg, model) if r.role == "train"]
    params = ParameterSet.build(model, parameters=cfg.parameters, preset=cfg.preset)
    return train, LikelihoodProblem.build(model, params, train, weights=output_weights(model, train, "auto"),
                                          options=cfg.identify, jit=False)


def test_the_likelihood_is_that_of_the_filters_own_innovations(tmp_path):
    """One EKF: the objective at the start equals the Gaussian likelihood of ``pendid estimate``'s filter's innovations."""
    train, problem = _likelihood_problem(tmp_path / "lab")
    z = problem.initial_z()
    run = train[0]
    res = problem.filters(z, train)[run.name].filter(run.y, run.u, x0=run.x0)
    e, S = res.innovation[:, 0], res.innovation_std[:, 0] ** 2  # one output: S is the innovation variance
    nll = 0.5 * float(np.sum(e**2 / S + np.log(S) + math.log(2 * math.pi)))
    assert problem.evaluate(z).cost / 2 == pytest.approx(nll, rel=1e-10)


def test_masked_samples_leave_the_likelihood(tmp_path):
    """A sample its sensor did not measure (NaN: a mask) adds no innovation term; the others are the filter's own."""
    import dataclasses

    from pendid.identify.parameters import ParameterSet
    from pendid.identify.prediction_error import LikelihoodProblem
    from pendid.identify.run_simulation import output_weights

    cfg = load_config(record(tmp_path / "lab", pendulum_config()))
    model = config_model(cfg)
    run = next(r for r in load_runs(cfg, model) if r.role == "train")
    y = run.y.copy()
    y[100:140] = np.nan  # 0.4 s unmeasured
    run = dataclasses.replace(run, y=y)
    params = ParameterSet.build(model, parameters=cfg.parameters, preset=cfg.preset)
    problem = LikelihoodProblem.build(model, params, [run], weights=output_weights(model, [run], "auto"),
                                      options=cfg.identify, jit=False)
    z = problem.initial_z()
    res = problem.filters(z, [run])[run.name].filter(run.y, run.u, x0=run.x0)
    e, S = res.innovation[:, 0], res.innovation_std[:, 0] ** 2
    assert np.isnan(e[100:140]).all() and np.isfinite(e[:100]).all() and np.isfinite(e[140:]).all()
    nll = 0.5 * float(np.nansum(e**2 / S + np.log(S) + math.log(2 * math.pi)))
    assert problem.evaluate(z).cost / 2 == pytest.approx(nll, rel=1e-10)


def test_score_parts_sum_to_the_reverse_mode_gradient(tmp_path):
    """The per-sample gradients the LM test sums are the NLL's gradient (CasADi reverse-mode AD of the same roll)."""
    import casadi as ca

    train, problem = _likelihood_problem(tmp_path / "lab")
    z = problem.initial_z() * 1.01  # off the optimum: a gradient that is not zero
    grads, info = problem.score_parts(z)
    w = ca.MX.sym("w", problem.n_z)
    f, _, _ = problem.nlp_objective(w)
    exact = np.array(ca.Function("g", [w], [ca.gradient(f, w)])(z), dtype=float).ravel()
    assert grads.shape == (train[0].n_samples, problem.n_z)
    np.testing.assert_allclose(grads.sum(axis=0), exact, rtol=1e-8, atol=1e-8 * np.abs(exact).max())
    assert np.all(np.linalg.eigvalsh(info) > -1e-9 * np.abs(info).max())  # the information: positive semi-definite


def test_robust_interval_holds_when_the_noise_model_is_wrong(tmp_path):
    """The measurement noise fixed at 0.006 rad, three times the recorded 0.002: the Fisher interval is as wide
    as that noise says (measured: 2.9 times the right model's), the sandwich keeps the width of the right noise
    model (measured: 0.97 times the right model's Fisher std on J, m_cx and Fv) and the truth."""
    right = fit(record(tmp_path / "right", pendulum_config()))
    wrong_cfg = pendulum_config(measurement_noise={"initial": {"q": 0.006}, "free": False})
    wrong = fit(record(tmp_path / "wrong", wrong_cfg))
    assert wrong.noise["measurement:q"]["value"] == pytest.approx(0.006)
    for name, truth in PENDULUM_TRUTH.items():
        i = wrong.parameter_names.index(name)
        assert wrong.ci95_robust[i, 0] <= truth <= wrong.ci95_robust[i, 1], (name, wrong.ci95_robust[i])
        assert wrong.std[i] > 2.0 * right.std[i]  # the Fisher interval believes the wrong noise
        assert 0.8 < wrong.std_robust[i] / right.std[i] < 1.25  # the sandwich does not


def test_same_numbers_twice(tmp_path):
    path = record(tmp_path / "lab", pendulum_config(seed=2))
    a, b = fit(path), fit(path)
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.ci95, b.ci95)
    assert a.cost == b.cost and a.noise == b.noise


# ------------------------------------------------------------------- unstable plant
#: the QUBE-Servo 2 balanced upright by its PD controller in the virtual lab (as tests/lab/test_record.py
#: records it), the plant input recorded; identified open loop from that input
QUBE_TRUTH = {"Jp": 3.3282e-05, "Bp": 0.0005, "Rm": 8.4}  # the qube_servo2 preset's values (the truth)


def qube_config() -> dict:
    start = {"Jp": 1.2, "Bp": 0.6, "Rm": 1.15}  # start values: the truth times these factors
    return {
        "model": "furuta", "preset": "qube_servo2",
        "parameters": {n: {"free": True, "value": QUBE_TRUTH[n] * f} for n, f in start.items()},
        "controller": {"type": "filtered_pd", "outputs": ["theta", "alpha"], "kp": [6.0, -30.0], "kd": [1.8, -2.5],
                       "tau": 50.0, "sign": -1.0, "u_limit": 10.0},
        "simulation": {"integrator": "rk4", "substeps": 2, "closed_loop": False},
        "identify": {"objective": "prediction_error", "max_iterations": 200},
        "runs": [{"name": "balance", "file": "data/balance.csv", "inputs": {"V": "plant_input"},
                  "outputs": {"theta": "theta", "alpha": "alpha"},
                  "reference": {"theta": "target_theta", "alpha": "target_alpha"}, "feedforward": {"V": "feedforward"},
                  "initial_state": {"theta_dot": 0.0, "alpha_dot": 0.0}}],
        "record": {
            "seed": 7, "dt": 0.002,
            "sensors": {"theta": {"counts_per_rev": 2048}, "alpha": {"counts_per_rev": 2048}},
            "runs": {"balance": {
                "duration": 3.0, "initial_state": {"alpha": 0.05}, "closed_loop": True,
                "reference": {"theta": {"type": "steps", "times": [1.0, 2.0], "levels": [0.1, 0.0]}},
                "feedforward": {"V": {"type": "random_levels", "levels": [-0.5, -0.25, 0.25, 0.5], "hold": 0.2,
                                      "time_constant": 0.006, "start": 0.5}}}},
        },
    }


@pytest.mark.slow
def test_unstable_plant_fitted_open_loop_where_its_simulation_falls(tmp_path):
    path = record(tmp_path / "lab", qube_config())
    cfg = load_config(path)
    model = config_model(cfg)
    runs = load_runs(cfg, model)
    # open loop, even the true parameters' simulation of the recorded input leaves the upright (it falls)
    p_true = np.array([model.parameter(n).nominal for n in model.parameter_names])
    p_true = np.array([dict(model.presets["qube_servo2"].values).get(n, v) for n, v in zip(model.parameter_names, p_true)])
    sim = simulate_runs(model, p_true, runs)["balance"]
    alpha = model.output_index("alpha")
    falls = ~np.isfinite(sim.y[:, alpha]) | (np.abs(sim.y[:, alpha]) > 0.5)
    # measured: the simulation passes 0.5 rad at 0.64 s; the recorded alpha stays within 0.175 rad
    assert falls.any() and np.max(np.abs(runs[0].y[:, alpha])) < 0.2
    res = identify(cfg, model, runs)
    assert res.status == "converged"
    # measured: Jp 3.318e-5 [3.303e-5, 3.333e-5], Bp 5.015e-4 [4.996e-4, 5.034e-4], Rm 8.3991 [8.3961, 8.4021]
    for name, truth in QUBE_TRUTH.items():
        i = res.parameter_names.index(name)
        assert res.ci95[i, 0] <= truth <= res.ci95[i, 1], (name, res.values[i], res.ci95[i])
    # the one-step predictions follow the balanced pendulum (measured: alpha 98.7 %); the simulation with the
    # identified values falls as the true one does (measured: alpha -3722 %)
    assert res.run("balance").fit_prediction["alpha"] > 90.0
    assert any("diverges" in w for w in res.warnings) or res.run("balance").fit["alpha"] < 0.0


# ----------------------------------------------------------------------- refused
@pytest.mark.parametrize("identify_section, match", [
    ({"objective": "prediction_error", "process_noise": {"intial": 0.1}},
     r"identify\.process_noise\.intial: unknown key \(did you mean 'initial'\?\)"),
    ({"objective": "prediction_error", "solver": "gauss_newton"}, r"identify\.solver: gauss_newton is not available"),
    ({"objective": "prediction_error", "process_noise": {"initial": -0.1}},
     r"identify\.process_noise\.initial: expected a standard deviation > 0"),
    ({"objective": "predicton_error"}, r"identify\.objective: Input should be 'simulation_error' or 'prediction_error'"),
])
def test_bad_keys_refused_on_load(tmp_path, identify_section, match):
    spec = pendulum_config()
    spec["identify"] = identify_section
    (tmp_path / "c.yaml").write_text(json.dumps(spec))
    with pytest.raises(ConfigError, match=match):
        load_config(tmp_path / "c.yaml")


@pytest.mark.parametrize("extra, match", [
    ({"estimate_initial_state": ["q"]}, r"identify\.estimate_initial_state: objective prediction_error estimates"),
    ({"process_noise": {"initial": {"q_dto": 0.1}}}, r"identify\.process_noise\.initial\.q_dto: model simple_pendulum "
                                                       r"has no state 'q_dto' \(have: q, q_dot\)"),
    ({"shooting": "multiple"}, r"identify\.shooting: objective prediction_error filters every run whole"),
])
def test_options_the_objective_does_not_take_refused(tmp_path, extra, match):
    path = record(tmp_path / "lab", pendulum_config(**extra))
    with pytest.raises(ConfigError, match=match):
        fit(path)
    assert main(["identify", str(path), "--out", str(tmp_path / "fit")]) == 2
    assert not (tmp_path / "fit").exists()


def test_measurement_noise_estimated_comes_back_near_the_planted_one(tmp_path):
    """With ``measurement_noise.free`` the encoder noise is estimated: 0.002 rad planted, plus the 4096-count
    quantisation (step 1.53e-3 rad, variance step^2 / 12): sqrt(0.002^2 + 1.53e-3^2 / 12) = 2.04e-3 rad."""
    path = record(tmp_path / "lab", pendulum_config(measurement_noise={"free": True}))
    res = fit(path)
    e = res.noise["measurement:q"]
    expected = math.sqrt(0.002**2 + (2 * math.pi / 4096) ** 2 / 12)
    assert e["free"] and e["ci95"][0] <= expected <= e["ci95"][1], (e, expected)


def test_fisher_information_matches_the_exact_hessian_at_the_optimum(tmp_path):
    """The Hessian IPOPT is given and the intervals invert (Fisher information, first derivatives only) against
    the exact Hessian of the NLL by CasADi's AD (second derivatives), at the estimate on the clean pendulum:
    for a right model they agree (measured: the parameter diagonal within 1.1e-4, the standard deviations of the
    inverses within 7e-5)."""
    import casadi as ca

    from pendid.identify import Identifier

    cfg = load_config(record(tmp_path / "lab", pendulum_config(process_noise={"initial": {"q_dot": 0.01}})))
    model = config_model(cfg)
    est = Identifier(model, parameters=cfg.parameters, preset=cfg.preset, options=cfg.identify,
                     simulation=cfg.simulation, jit=False).fit(load_runs(cfg, model))
    problem, z = est.problem_, est.outcome_.z
    w = ca.MX.sym("w", problem.n_z)
    H = np.array(ca.Function("hessian", [w], [ca.hessian(problem.nlp_objective(w)[0], w)[0]])(z))
    F = problem.fisher_information(z)
    nq = problem.n_q
    np.testing.assert_allclose(np.diag(F)[:nq], np.diag(H)[:nq], rtol=1e-3)
    sd_h, sd_f = (np.sqrt(np.diag(np.linalg.inv(M[:nq, :nq]))) for M in (H, F))
    np.testing.assert_allclose(sd_f, sd_h, rtol=1e-3)
