"""The diagnosis ladder by prediction error (``identify.objective: prediction_error``, pendid.diagnose.likelihood).

Runs recorded with the virtual lab (tests.diagnose.lab.pendulum_spec: the DFKI
pendulum, 4 s + 3 s at 100 Hz, 0.002 rad of noise), the base model and every
candidate fitted by the likelihood of the EKF's innovations; the JIT is off
(``diagnose.jit: false``: these small filters evaluate faster than they
compile).  The numbers quoted were measured on these recordings.
"""

from __future__ import annotations

import json
import math

import pytest

from pendid.cli import main
from pendid.diagnose import diagnose
from tests.diagnose.lab import pendulum_spec, virtual_experiment

FC_TRUE = 0.05  # N m, the planted Coulomb friction


def pe_spec(effects, seed: int) -> dict:
    spec = pendulum_spec(effects, seed=seed)
    spec["identify"] = {"objective": "prediction_error", "max_iterations": 200}  # no estimate_initial_state: refused
    spec["diagnose"] = {"jit": False}
    return spec


def test_hidden_coulomb_friction_found_by_the_likelihood_ladder(tmp_path, capsys):
    ex = virtual_experiment(tmp_path / "lab", pe_spec(
        [{"name": "coulomb_friction:pendulum", "values": {"Fc_pendulum": FC_TRUE}}], seed=3))
    out = tmp_path / "diag"
    assert main(["diagnose", str(ex.directory / "experiment.yaml"), "--out", str(out), "--no-figures"]) == 0
    doc = json.loads((out / "diagnosis.json").read_text())
    assert doc["objective"] == "prediction_error" and doc["cause"] == ["coulomb_friction:pendulum"]
    fc = doc["effects_found"]["coulomb_friction:pendulum"]["Fc_pendulum"]
    # measured: 0.05007 [0.04969, 0.05044] N m
    assert fc["ci95"][0] <= FC_TRUE <= fc["ci95"][1], fc
    base, final = doc["ladder"]
    # the base model's process noise on q_dot stands in for the friction (measured 0.136 rad/s/sqrt(s));
    # with the friction it falls to its floor (measured 1.0e-6, four decades below its start 0.01)
    assert base["noise"]["process:q_dot"]["value"] > 0.05 > 1e-4 > final["noise"]["process:q_dot"]["value"]
    # the criterion is the likelihood's: BIC = -2 log L + k log N, k free parameters and free noise terms,
    # N the training run's one-step innovations (4 s at 100 Hz: 401 samples of q)
    for rung in (base, final):
        assert rung["bic"] == pytest.approx(rung["neg2loglik"] + rung["n_estimated"] * math.log(401), rel=1e-12)
    assert (base["n_estimated"], final["n_estimated"]) == (5, 6)  # J, m_cx, Fv, two diffusions (+ Fc)
    assert final["bic"] < base["bic"] - 100  # measured: -3676.4 -> -3808.8
    # the score test of the likelihood: measured p = 1.0e-15 for the friction; viscous friction duplicates Fv;
    # the delay cannot be freed by the likelihood, and says so
    step1 = {c["name"]: c for c in doc["candidates"] if c["step"] == 1}
    assert step1["coulomb_friction:pendulum"]["p_value"] < 1e-10
    assert step1["viscous_friction:pendulum"]["status"] == "duplicate"
    assert step1["input_delay"]["status"] == "not testable" and "prediction_error" in step1["input_delay"]["note"]
    # the validation gain is the validation runs' one-step SSE (measured: falls by 22.7 %)
    assert step1["coulomb_friction:pendulum"]["validation_gain"] > 0.1
    assert "one-step prediction error falls by" in doc["verdict"]
    # the residuals are the innovations: white after the friction
    assert doc["steps"][-1]["residuals"]["white"]
    md = (out / "diagnosis.md").read_text()
    assert "Objective: prediction error" in md


def test_clean_run_raises_nothing_and_gives_the_same_numbers_twice(tmp_path):
    ex = virtual_experiment(tmp_path / "lab", pe_spec([], seed=3))
    a = diagnose(ex.cfg, ex.model, ex.runs)
    assert a.cause == [] and "no effect of the library is needed" in a.verdict
    # the process noise at its floor: no alarm, so discover: auto (the default) pays nothing
    assert a.discovery is None and "can hide" not in a.verdict
    # measured: no candidate significant (smallest p = 0.089, output_sign:q, before Bonferroni over 7): no refit
    assert not any(c.fit is not None for s in a.steps for c in s.candidates)
    b = diagnose(ex.cfg, ex.model, ex.runs)
    da, db = a.to_dict(), b.to_dict()
    for d in (da, db):
        d.pop("timing")
        for rung in d["ladder"]:
            rung.pop("seconds")
        for s in d["steps"]:
            s.pop("seconds")
    assert json.dumps(da, sort_keys=True, default=str) == json.dumps(db, sort_keys=True, default=str)


def test_a_simulation_error_result_cannot_start_the_likelihood_ladder(tmp_path, capsys):
    """``--params`` with a result that has no noise estimates is refused in one line (exit 2), nothing written."""
    ex = virtual_experiment(tmp_path / "lab", pe_spec([], seed=3))
    model = ex.model
    result = {"model": model.name, "effects": [], "objective": "simulation_error",
              "parameters": {n: {"value": float(v), "free": n in ("J", "m_cx", "Fv")}
                             for n, v in zip(model.parameter_names, model.parameter_vector("dfki"))}}
    path = tmp_path / "result.json"
    path.write_text(json.dumps(result))
    out = tmp_path / "diag"
    assert main(["diagnose", str(ex.directory / "experiment.yaml"), "--out", str(out), "--params", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "objective: the config fits by prediction_error, the result by simulation_error" in err[-1]
    assert not out.exists()


@pytest.mark.parametrize("edit, match", [
    ({"identify": {"estimate_initial_state": ["q"]}}, "identify.estimate_initial_state: objective prediction_error"),
    ({"extensions": ["input_delay"], "parameters": {"tau_delay": {"free": True}}},
     "parameters.tau_delay.free: objective prediction_error takes the input delay fixed"),
])
def test_what_the_likelihood_cannot_fit_is_still_refused_in_one_line(tmp_path, capsys, edit, match):
    """The prediction-error objective's own refusals hold in the ladder too: one line, exit 2, nothing written."""
    spec = pe_spec([], seed=3)
    for key, value in edit.items():
        spec[key] = {**spec[key], **value} if isinstance(value, dict) and key in spec else value
    ex = virtual_experiment(tmp_path / "lab", spec)
    out = tmp_path / "diag"
    assert main(["diagnose", str(ex.directory / "experiment.yaml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert match in err[-1] and "Traceback" not in "\n".join(err)
    assert not out.exists()


def test_a_force_hidden_in_the_process_noise_is_discovered_by_default(tmp_path):
    """Quadratic drag (not in the library, Cd = 0.1 N m s^2/rad^2): the base model's process noise carries it
    (measured 0.0996 rad/s/sqrt(s) on q_dot, its innovations white, no library candidate significant); that noise
    far above its floor is the alarm that runs ``discover: auto``, whose term is refitted by prediction error
    (measured: v|v| at -0.1011 [-0.1029, -0.0993], BIC -83.1)."""
    ex = virtual_experiment(tmp_path / "lab", pe_spec(
        [{"name": "quadratic_drag:pendulum", "values": {"Cd_pendulum": 0.1}}], seed=1))
    dg = diagnose(ex.cfg, ex.model, ex.runs)
    assert dg.cause == [] and dg.steps[-1].analysis.white
    assert "can hide: process:q_dot = " in dg.verdict
    # white residuals, but the base model does not explain the runs: the verdict does not open by saying it does
    assert dg.verdict.startswith("No effect of the library is needed by the training residuals, which are white; "
                                 "but the base model does not explain the runs"), dg.verdict
    found = dg.discovery
    assert found is not None and found.cause == "discovered_term:pendulum:v_abs_v", dg.verdict
    assert found.chosen.fit.objective == "prediction_error"
    lo, hi = found.coefficient("v_abs_v")["ci95"]
    assert lo <= -0.1 <= hi
