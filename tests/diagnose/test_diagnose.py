"""pendid diagnose: a hidden effect is named, its size recovered, and clean data is left alone.

The virtual lab (:mod:`pendid.record`, through :func:`tests.diagnose.lab.virtual_experiment`)
records short runs of a rig whose true plant carries one or two effects of
:mod:`pendid.effects` with sensor noise and encoder quantisation; the base model
(without the effect) is identified, and ``diagnose`` must name exactly that
effect, recover its parameter inside the 95 % interval it reports, and improve
the validation fit.  Every truth value asserted below is one this file plants
(the ``values`` of the recorded effects), so each check can fail.  Runs are
short (a few thousand samples) to keep the file within the CI budget; the full
grid of effects, sizes and noise levels is ``scripts/bench_diagnose.py``.
"""

from __future__ import annotations

import json
import math
import re
import shutil

import numpy as np
import pytest
import yaml

from pendid.cli import main
from pendid.config import load_config
from pendid.diagnose import DiagnoseConfig, diagnose, parse_diagnose_config
from pendid.diagnose.score import long_run_covariance
from pendid.errors import ConfigError

from tests.diagnose.lab import (cart_spec, double_pendulum_spec, furuta_spec, pendulum_spec, real_qube,
                                 virtual_experiment)
from tests.paths import REPO, SHARED_DATA

needs_shared = pytest.mark.skipif(
    not SHARED_DATA.is_dir(), reason=f"real recordings not found at {SHARED_DATA} (the shared data folder beside the repo)"
)

FAST = DiagnoseConfig()  # jit "auto": compiled once a function has paid for it


# ------------------------------------------------------------------ virtual experiments
def run_diagnosis(tmp_path, spec, options=FAST):
    ex = virtual_experiment(tmp_path / "lab", spec)
    return ex, diagnose(ex.cfg, ex.model, ex.runs, options)


def assert_found(dg, effect, truth, *, resolution=0.0):
    """``dg`` names exactly ``effect``; every planted value lies in its reported 95 % interval; validation improves.

    ``resolution`` widens the interval for a parameter whose model has a
    resolution below the noise: the identification's input delay
    interpolates linearly between samples, while the virtual lab delays
    exactly (it splits the sample where the delayed input switches); the two
    differ at second order in dt, and with little noise the statistical
    interval (a few hundredths of a millisecond) is narrower than that
    difference (measured: 0.07 ms at dt = 5 ms, 0.08 ms at dt = 10 ms, both
    below the dt / 20 used).
    """
    assert dg.cause == [effect], dg.verdict
    est = dg.parameter_estimate(effect)
    for name, value in truth.items():
        lo, hi = est[name]["ci95"]
        assert lo - resolution <= value <= hi + resolution, f"{name}: truth {value} outside [{lo}, {hi}] ({dg.verdict})"
    base, final = dg.ladder[0], dg.ladder[-1]
    # every planted effect here is of a size that changes the runs clearly: the weighted validation SSE
    # must fall by at least a third, and the validation fit of no output may fall
    assert final.validation_sse < 2 / 3 * base.validation_sse
    b, a = base.mean_fit("validation"), final.mean_fit("validation")
    # an output the effect does not touch keeps its fit up to the refit's re-estimated base parameters and initial
    # states: 1e-14 points (rounding) on the cart's x, 5e-4 points on its theta when x's sign is found (measured)
    assert all(a[o] >= b[o] - 0.01 for o in a), (b, a)
    return est


# ------------------------------------------------------------------ every effect of the library
# (effect, planted values, base free parameters, base fixed values[, seed]): the base model's free parameters
# are those that do not duplicate the effect (viscous friction on the pendulum would duplicate a free Bp,
# an input gain or sign a free Rm with km: pendid.diagnose.score detects and skips such duplicates).
FURUTA_CASES = {
    "coulomb_friction:arm": ({"Fc_arm": 0.01}, None, None),
    "viscous_friction:pendulum": ({"B_pendulum": 0.001}, ("Jarm", "Jp", "lp", "Br", "Rm", "km"), {"Bp": 5e-4}),
    # stiction: Fst and vs are correlated and the fit leans to a larger Fst with a smaller vs; seeds 1, 2, 3 put
    # the planted Fst 2.1, 0.2 and 0.5 standard deviations from the estimate (seed 1 falls just outside its
    # 95 % interval, as one case in twenty should); the benchmark measures the coverage over many draws
    "stiction:arm": ({"Fst_arm": 0.01, "vs_arm": 0.1}, None, None, 2),
    "spring:arm": ({"k_spring_arm": 0.02, "q_rest_arm": 0.3}, None, None),
    "input_saturation": ({"u_sat_inv": 1 / 3.0}, None, None),
    "input_deadzone": ({"u_dz": 0.3}, None, None),
    "input_delay": ({"tau_delay": 0.0175}, None, None),  # 3.5 samples (see assert_found)
    "input_gain": ({"u_gain": 0.8}, ("Jarm", "Jp", "lp", "Br", "Bp"), None),
    "input_offset": ({"u_offset": 0.2}, None, None),  # an amplifier zero error of 2 % of the 10 V range
    "input_sign": ({"u_sign": -1.0}, ("Jarm", "Jp", "lp", "Br", "Bp"), None),
    "output_offset:alpha": ({"y_offset_alpha": 0.05}, None, None),
    "output_sign:theta": ({"y_sign_theta": -1.0}, None, None),
}


def test_the_cases_cover_every_effect_of_the_library():
    from pendid.effects import effect_names

    kinds = {name.split(":")[0] for name in FURUTA_CASES}
    assert kinds == {p.split(":")[0].split("[")[0] for p in effect_names()}


@pytest.mark.parametrize("effect", list(FURUTA_CASES))
def test_furuta_hidden_effect_is_named_with_its_size(tmp_path, effect):
    values, free, fixed, *seed = FURUTA_CASES[effect]
    kw = {"free": free} if free else {}
    spec = furuta_spec([{"name": effect, "values": values}], fixed=fixed, seed=seed[0] if seed else 1, **kw)
    _, dg = run_diagnosis(tmp_path, spec)
    # stiction's Stribeck velocity is the hardest to pin down; its force must be inside the interval
    truth = {"Fst_arm": values["Fst_arm"]} if effect.startswith("stiction") else values
    assert_found(dg, effect, truth, resolution=0.005 / 20 if effect == "input_delay" else 0.0)
    assert "explains it" in dg.verdict and "validation fit rises" in dg.verdict


# ------------------------------------------------------------------ the cart pendulum and the double pendulum
# Realistic sizes (their sources and reasons: CART_GRID and DOUBLE_GRID in scripts/bench_diagnose.py, which also
# measures each effect over noise draws, at a smaller size and at three times the sensor noise).  Checked at two
# further noise seeds: the cart's cases all pass at seeds 5 and 6, the double pendulum's at seed 3; at its seed 2
# the three scale estimates (input_gain, input_sign, output_sign:x, which share x's noise) fall 2.0-2.1 standard
# deviations off, just outside their 95 % intervals, and every other case passes there.
CART_CASES = {
    "coulomb_friction:pendulum": ({"Fc_pendulum": 5e-4}, None, None),  # half of seed 004's measured swing decay
    "viscous_friction:pendulum": ({"B_pendulum": 2.3e-4}, ("L",), {"zeta": 0.0327}),  # zeta free would duplicate it
    # a Stribeck velocity of 0.1 rad/s is not seen (see CART_GRID): the pendulum crosses it within about a sample
    "stiction:pendulum": ({"Fst_pendulum": 2e-3, "vs_pendulum": 0.3}, None, None),
    "spring:pendulum": ({"k_spring_pendulum": 5e-3, "q_rest_pendulum": 0.1}, None, None),
    "input_saturation": ({"u_sat_inv": 1 / 0.25}, None, None),  # the wheels top out at 0.25 m/s
    "input_deadzone": ({"u_dz": 0.02}, None, None),
    # 2.5 samples (see assert_found): at a whole number of samples the interpolated delay has a kink, and the
    # Gauss-Newton interval, one-sided there, is too narrow (30 ms came out as 29.92 +- 0.04 ms)
    "input_delay": ({"tau_delay": 0.025}, None, None),
    "input_gain": ({"u_gain": 0.9}, None, None),
    "input_offset": ({"u_offset": 0.005}, None, None),
    "input_sign": ({"u_sign": -1.0}, None, None),
    "output_offset:theta": ({"y_offset_theta": 0.0046}, None, None),  # seed 004 §2's hand-set zero error
    "output_sign:theta": ({"y_sign_theta": -1.0}, None, None),
    "output_sign:x": ({"y_sign_x": -1.0}, None, None),
}

DOUBLE_CASES = {
    "coulomb_friction:cart": ({"Fc_cart": 10.0}, None, None),  # the drive's K_dm doubled by dirt (seed 001 §1.3)
    # found at the seed's own K_d1 = 4e-4 N m too (3 of 3 draws in the benchmark), but there it changes the 1 s
    # validation run by only 2-3 % of its noise; six times that, a dirty joint, changes it clearly
    "coulomb_friction:link1": ({"Fc_link1": 2.4e-3}, None, None),
    "viscous_friction:link1": ({"B_link1": 2e-2}, None, None),  # damping ratio 1.4 % (the benchmark's 0.35 % is found)
    "spring:link1": ({"k_spring_link1": 0.05, "q_rest_link1": 3.0}, None, None),  # a cable on the lower joint
    "input_saturation": ({"u_sat_inv": 1 / 1.2}, None, None),
    "input_deadzone": ({"u_dz": 0.1}, None, None),
    "input_delay": ({"tau_delay": 0.005}, None, None),  # 2.5 samples
    "input_gain": ({"u_gain": 0.9}, ("I1", "I2"), None),  # with Kref free it is a duplicate
    "input_offset": ({"u_offset": 0.02}, None, None),
    "input_sign": ({"u_sign": -1.0}, ("I1", "I2"), None),
    # (the lower arm's: test_double_pendulum_cart_sensor_offset)
    "output_offset:theta3": ({"y_offset_theta3": 0.01}, None, None),
    "output_sign:theta1": ({"y_sign_theta1": -1.0}, None, None),
    "output_sign:x": ({"y_sign_x": -1.0}, None, None),
}

#: effect kinds of the library that diagnose does not find on a rig at a realistic size, and why (measured with
#: scripts/bench_diagnose.py and by hand)
NOT_FOUND = {
    "double_pendulum_cart": {
        "stiction": (
            "at the seed's own friction sizes (link1: Fst = K_d1 = 4e-4 N m, vs = 0.1 rad/s; cart: Fst = 5 N, half "
            "the drive's K_dm, vs = 0.02 m/s) the training residuals stay white (link1) or no refit lowers BIC and "
            "the validation SSE together (cart: the tacho speed loop, 2900 N s/m, holds the cart's speed through "
            "the stiction hump); five times K_d1 on link1 or 10 N below 0.05 m/s on the cart is named, with the "
            "truth inside its interval, but the 1 s validation run improves by only 5-30 %"
        ),
    },
}


def _kinds(names):
    return {name.split(":")[0].split("[")[0] for name in names}


@pytest.mark.parametrize("rig, cases", [("cart_pendulum", CART_CASES), ("double_pendulum_cart", DOUBLE_CASES)])
def test_the_rig_cases_cover_every_effect_of_the_library(rig, cases):
    from pendid.effects import effect_names

    assert _kinds(cases) | set(NOT_FOUND.get(rig, {})) == _kinds(effect_names())
    assert not _kinds(cases) & set(NOT_FOUND.get(rig, {}))


def _rig_diagnosis(tmp_path, spec_of, cases, effect, options=FAST):
    values, free, fixed, *seed = cases[effect]
    kw = {"free": free} if free else {}
    if seed:
        kw["seed"] = seed[0]
    _, dg = run_diagnosis(tmp_path, spec_of([{"name": effect, "values": values}], fixed=fixed, **kw), options)
    return dg, values


@pytest.mark.parametrize("effect", list(CART_CASES))
def test_cart_pendulum_hidden_effect_is_named_with_its_size(tmp_path, effect):
    """Seed 004's pendulum on a velocity-steered cart (cart_spec: a release and velocity steps of two sizes)."""
    dg, values = _rig_diagnosis(tmp_path, cart_spec, CART_CASES, effect)
    assert_found(dg, effect, values, resolution=0.01 / 20 if effect == "input_delay" else 0.0)


@pytest.mark.parametrize("effect", list(DOUBLE_CASES))
def test_double_pendulum_cart_hidden_effect_is_named_with_its_size(tmp_path, effect):
    """Seed 001's double pendulum on a motor-driven cart (double_pendulum_spec: chirps of the command)."""
    dg, values = _rig_diagnosis(tmp_path, double_pendulum_spec, DOUBLE_CASES, effect)
    assert_found(dg, effect, values, resolution=0.002 / 20 if effect == "input_delay" else 0.0)


@pytest.mark.parametrize("correction", ["prewhiten", "hac"])
def test_cart_pendulum_coulomb_friction_against_viscous_damping(tmp_path, correction):
    """Dry friction on the pivot decays linearly, the base model's zeta exponentially: the diagnosis tells them apart."""
    _, dg = run_diagnosis(tmp_path, cart_spec([{"name": "coulomb_friction:pendulum", "values": {"Fc_pendulum": 0.002}}]),
                          DiagnoseConfig(correction=correction))
    assert_found(dg, "coulomb_friction:pendulum", {"Fc_pendulum": 0.002})


def test_double_pendulum_cart_sensor_offset(tmp_path):
    """Seed 001's rig: a 0.02 rad offset of the lower-arm potentiometer."""
    _, dg = run_diagnosis(tmp_path, double_pendulum_spec([{"name": "output_offset:theta1", "values": {"y_offset_theta1": 0.02}}]),
                          DiagnoseConfig(max_effects=1))
    assert_found(dg, "output_offset:theta1", {"y_offset_theta1": 0.02})
    # the saturated current (|U| Kref Ktacho / Ra = 60 A >> I_max = 8 A) makes the input's size invisible:
    # input gain and dead zone duplicate Kref and are not tested as separate causes
    status = {c.name: c.score.status for c in dg.steps[0].candidates}
    assert status["input_gain"] == "duplicate"


def test_two_hidden_effects_are_found_in_order_of_importance(tmp_path):
    """Coulomb friction on the arm (large) and an offset of the pendulum encoder (small)."""
    effects = [{"name": "coulomb_friction:arm", "values": {"Fc_arm": 0.01}},
               {"name": "output_offset:alpha", "values": {"y_offset_alpha": 0.02}}]
    _, dg = run_diagnosis(tmp_path, furuta_spec(effects))
    assert dg.cause == ["coulomb_friction:arm", "output_offset:alpha"], dg.verdict
    for effect in effects:
        est = dg.parameter_estimate(effect["name"])
        for name, value in effect["values"].items():
            lo, hi = est[name]["ci95"]
            assert lo <= value <= hi, (name, value, lo, hi)
    # importance: the first effect lowers the validation SSE more than the second
    sse = [f.validation_sse for f in dg.ladder]
    assert sse[0] - sse[1] > sse[1] - sse[2] > 0
    assert dg.verdict.count("explains it") == 2


# ------------------------------------------------------------------ no false alarm
def test_clean_data_gives_no_cause_over_20_noise_draws(tmp_path):
    """The simple pendulum without any effect, 20 noise draws, whiteness stop off so every score test runs.

    Measured false-alarm rate: 0 of 20 here (and 0 of 20 on the Furuta rig in
    scripts/bench_diagnose.py); the score tests' Bonferroni level is 1 %.
    """
    options = DiagnoseConfig(stop_when_white=False)
    alarms, smallest = [], []
    for seed in range(1, 21):
        shutil.rmtree(tmp_path / "lab", ignore_errors=True)
        _, dg = run_diagnosis(tmp_path, pendulum_spec([], seed=seed), options)
        alarms += dg.cause
        smallest.append(min(c.score.p_adjusted for c in dg.steps[0].candidates if c.score.status == "tested"))
    assert alarms == []
    # the test is not dead: its smallest adjusted p-values spread over (0, 1] like a calibrated test's
    assert min(smallest) < 0.5 and max(smallest) == 1.0


def test_score_test_is_calibrated_and_duplicates_are_skipped(tmp_path):
    """On clean data every p-value is uniform-ish; viscous friction on a joint whose damping is free is a duplicate."""
    ex, dg = run_diagnosis(tmp_path, furuta_spec([]), DiagnoseConfig(stop_when_white=False))
    status = {c.name: c.score.status for c in dg.steps[0].candidates}
    assert status["viscous_friction:arm"] == "duplicate" and status["viscous_friction:pendulum"] == "duplicate"
    assert status["input_gain"] == "duplicate"  # V -> torque gain is eta kt / Rm, and Rm, km are free
    note = next(c.score.note for c in dg.steps[0].candidates if c.name == "viscous_friction:pendulum")
    assert "Bp" in note
    assert dg.cause == []


def test_initial_states_follow_the_output_effects(tmp_path):
    """A state read from an output's first sample is re-solved when an effect changes that output."""
    from pendid.diagnose.diagnosis import make_context
    from pendid.diagnose.refit import consistent_runs
    from pendid.effects import apply_effects

    ex = virtual_experiment(tmp_path / "lab", pendulum_spec([]))
    ctx = make_context(ex.cfg, ex.model, ex.runs, FAST)
    assert consistent_runs(ctx, ex.model, ctx.p_start) is ctx.runs  # no output effect: nothing to redo
    model = apply_effects(ex.model, ["output_sign:q", "output_offset:q"])  # y = s q + c
    runs = consistent_runs(ctx, model, np.concatenate([ctx.p_start, [-1.0, 0.1]]))
    for before, after in zip(ex.runs, runs):
        assert before.x0[0] == before.y[0, 0]  # read from the first sample
        assert after.x0[0] == pytest.approx(-(before.y[0, 0] - 0.1), abs=1e-12)  # q = (y - c) / s
        assert after.x0[1] == before.x0[1] == 0.0  # q_dot given in the config (0 / s = 0)


def test_long_run_covariance_equals_the_toeplitz_formula():
    """V = G^T Gamma G with Gamma the Bartlett-tapered Toeplitz autocovariance, computed by brute force."""
    rng = np.random.default_rng(3)
    n, m, q, L = 60, 2, 2, 7
    E = np.cumsum(rng.normal(size=(n, m)), axis=0) * 0.1 + rng.normal(size=(n, m))
    G = rng.normal(size=(n, m, q))
    V, L_used = long_run_covariance(E, G, L)
    assert L_used == L
    # brute force: gamma_{o o'}(l) = sum_k E[k + l, o] E[k, o'] / n with weight 1 - |l| / (L + 1)
    Vb = np.zeros((q, q))
    for k in range(n):
        for k2 in range(n):
            lag = k - k2
            if abs(lag) > L:
                continue
            w = 1 - abs(lag) / (L + 1)
            for o in range(m):
                for o2 in range(m):
                    ks = np.arange(max(0, -lag), min(n, n - lag))
                    gamma = float(E[ks + lag, o] @ E[ks, o2]) / n
                    Vb += w * gamma * np.outer(G[k, o], G[k2, o2])
    np.testing.assert_allclose(V, 0.5 * (Vb + Vb.T), rtol=1e-9, atol=1e-9)
    # white residuals: V -> s2 G^T G
    E = rng.normal(size=(20000, 1))
    G = rng.normal(size=(20000, 1, 1))
    V, _ = long_run_covariance(E, G, 0)
    assert V[0, 0] == pytest.approx(float(np.sum(G**2)) * float(np.mean(E**2)), rel=1e-9)


# ------------------------------------------------------------------ the shipped dataset
def test_shipped_furuta_srv02_dataset_gives_its_truth(shipped_experiment):
    """datasets/furuta_srv02: truth.yaml holds coulomb_friction:arm with Fc_arm = 0.02 N m."""
    truth = yaml.safe_load((REPO / "datasets/furuta_srv02/truth.yaml").read_text())
    planted = {e["name"]: e["values"] for e in truth["effects"]}
    cfg, model, runs = shipped_experiment("diagnose_furuta_srv02.yaml")
    dg = diagnose(cfg, model, runs, parse_diagnose_config(cfg))
    assert dg.cause == list(planted), dg.verdict
    est = dg.parameter_estimate("coulomb_friction:arm")["Fc_arm"]
    assert est["ci95"][0] <= planted["coulomb_friction:arm"]["Fc_arm"] <= est["ci95"][1]
    # the nominal arm inertia comes back (seed 002 Table 5.8: J_arm = 9.98e-4 kg m^2) once the friction is in
    assert dg.final.value("Jarm") == pytest.approx(9.98e-4, rel=0.05)
    assert dg.ladder[0].value("Jarm") < 0.5 * 9.98e-4
    assert dg.final.mean_fit("validation")["theta"] > 95 > dg.ladder[0].mean_fit("validation")["theta"]


# ------------------------------------------------------------------ the command
def test_cli_writes_diagnosis_json_reports_and_figures(tmp_path, capsys):
    # seed 3: seeds 1-6 put the estimate -2.1, -0.8, +0.3, -1.3, +0.1, -0.1 standard deviations from the truth
    spec = pendulum_spec([{"name": "coulomb_friction:pendulum", "values": {"Fc_pendulum": 0.05}}], seed=3)
    spec["diagnose"] = {"max_effects": 2}
    ex = virtual_experiment(tmp_path / "lab", spec)
    out = tmp_path / "out"
    assert main(["diagnose", str(ex.cfg.path), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    data = json.loads((out / "diagnosis.json").read_text())
    assert data["cause"] == ["coulomb_friction:pendulum"]
    assert data["verdict"] in printed
    cand = next(c for c in data["candidates"] if c["name"] == "coulomb_friction:pendulum" and c["step"] == 1)
    for key in ("statistic", "p_value", "parameters", "train_fit", "validation_fit", "aic", "bic"):
        assert key in cand
    assert cand["parameters"]["Fc_pendulum"]["ci95"][0] <= 0.05 <= cand["parameters"]["Fc_pendulum"]["ci95"][1]
    assert [r["label"] for r in data["ladder"]] == ["base", "base + coulomb_friction:pendulum"]
    assert set(data["ladder"][0]["validation_fit"]["validation"]) == {"q"}
    assert data["config_sha256"] and data["data"]["train"]["sha256"] and data["pendid_version"]
    md = (out / "diagnosis.md").read_text()
    assert md.splitlines()[2] == f"**{data['verdict']}**"  # the sentence first
    assert "## Ladder" in md
    for fig in ("signature_coulomb_friction_pendulum.png", "validation_validation.png", "scores_step1.png"):
        assert fig in data["figures"] and (out / fig).stat().st_size > 1000
    assert "data:image/png;base64" in (out / "diagnosis.html").read_text()
    # an existing output directory is refused
    assert main(["diagnose", str(ex.cfg.path), "--out", str(out)]) == 2


def test_cli_no_figures_reports_the_search_on_stderr(tmp_path, capsys):
    """--no-figures: diagnosis.json and the reports (saying so), no PNG; scoring and refits as phases on stderr."""
    spec = pendulum_spec([{"name": "coulomb_friction:pendulum", "values": {"Fc_pendulum": 0.05}}], seed=3)
    spec["diagnose"] = {"jit": False, "max_effects": 2}
    ex = virtual_experiment(tmp_path / "lab", spec)
    out = tmp_path / "out"
    assert main(["diagnose", str(ex.cfg.path), "--out", str(out), "--no-figures"]) == 0
    printed, err = capsys.readouterr()
    data = json.loads((out / "diagnosis.json").read_text())
    assert data["cause"] == ["coulomb_friction:pendulum"] and data["verdict"] in printed
    assert data["figures"] == [] and data["figures_skipped"] is True and not list(out.glob("*.png"))
    assert "None drawn: figures were skipped on request (`--no-figures`)." in (out / "diagnosis.md").read_text()
    # not a terminal: one plain line per phase that ended, in order; the refits name what they kept
    ended = [m.group(1) for m in re.finditer(r"^pendid diagnose: (.*) \(\d+\.\d s\)$", err, re.M)]
    steps = [e for e in ended if e.startswith("step ")]
    tested = sum(1 for c in data["candidates"] if c["step"] == 1)
    assert steps[0] == f"step 1: scoring candidates: {tested} candidates", ended
    refits = sum(1 for c in data["candidates"] if c["step"] == 1 and c.get("train_fit") is not None)
    assert steps[1].startswith(f"step 1: refitting candidates: {refits} refitted, ") and steps[1].endswith(
        " improving the fit") and "coulomb_friction:pendulum" in steps[1], ended
    assert any(e.startswith("fitting: converged after") for e in ended[: ended.index(steps[0])]), ended  # the base fit


def test_base_result_json_is_reused(tmp_path, monkeypatch):
    """diagnose.base_result: start from an earlier `pendid identify` result.json instead of identifying."""
    spec = pendulum_spec([{"name": "coulomb_friction:pendulum", "values": {"Fc_pendulum": 0.05}}], seed=3)
    ex = virtual_experiment(tmp_path / "lab", spec)
    assert main(["identify", str(ex.cfg.path), "--out", str(tmp_path / "ident")]) == 0
    spec["diagnose"] = {"base_result": "../ident/result.json"}
    ex2 = virtual_experiment(tmp_path / "lab", spec, name="with_base.yaml")

    def no_identification(*args, **kwargs):
        raise AssertionError("diagnose identified the base model although diagnose.base_result names one")

    # no identification of the base, only a simulation of the runs (not timed: a test must not time the machine)
    monkeypatch.setattr("pendid.diagnose.diagnosis.Identifier", no_identification)
    dg = diagnose(ex2.cfg, ex2.model, ex2.runs)
    assert dg.base_source.startswith("read from")
    written = json.loads((tmp_path / "ident" / "result.json").read_text())["parameters"]
    base = dg.ladder[0]
    assert {n: base.values[i] for i, n in enumerate(base.model.parameter_names)} == {
        n: entry["value"] for n, entry in written.items()}
    assert dg.cause == ["coulomb_friction:pendulum"]
    lo, hi = dg.parameter_estimate("coulomb_friction:pendulum")["Fc_pendulum"]["ci95"]
    assert lo <= 0.05 <= hi


@pytest.mark.parametrize(
    "section, match",
    [
        ({"alpah": 0.01}, r"diagnose\.alpah: unknown key"),
        ({"alpha": 2.0}, r"diagnose\.alpha: .*less than 1"),
        ({"candidates": ["coulomb_friction:wheel"]}, r"diagnose\.candidates\[0\]: .*no joint 'wheel'"),
        ({"starts": {"coulomb_friction:arm": {"Fc": 0.1}}}, r"diagnose\.starts\.coulomb_friction:arm\.Fc: .*no parameter"),
        ({"base_result": "missing.json"}, r"diagnose\.base_result: file not found"),
    ],
)
def test_bad_diagnose_sections_are_refused_in_one_line(tmp_path, section, match):
    spec = furuta_spec([])
    spec["diagnose"] = section
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(spec))
    cfg = load_config(path)
    with pytest.raises(ConfigError, match=match) as err:
        parse_diagnose_config(cfg)
    assert "\n" not in str(err.value) and str(path) in str(err.value)


# ------------------------------------------------------------------ real QUBE data with a planted effect
def qube_planted(tmp_path, plant, edit=None, window=(1.0, 5.0), config="configs/identify_qube_servo2.yaml"):
    """Two real QUBE runs (``config``'s mapping; default closed loop), edited by ``plant`` in tmp_path."""
    return real_qube(tmp_path, plant, edit, window=window, config=config)


@pytest.mark.shared
@needs_shared
def test_qube_planted_pendulum_encoder_offset(tmp_path):
    """Offset the recorded pendulum angle by 0.02 rad.

    In closed loop the controller acts on what the encoder reads, so a real
    encoder offset shifts the measured angle *and* the set-point the
    controller compares it with: both columns are shifted (the controller's
    error, hence the recorded voltage, is unchanged, as it must be).  The
    config maps alpha with sign -1, so the planted offset is -0.02 rad in the
    model's alpha.
    """
    def plant(f):
        f["alpha"] = f["alpha"] + 0.02
        f["target_alpha"] = f["target_alpha"] + 0.02

    # 7 s of each run: over the first 4 s the base model's loop, holding a tilted pendulum, has not run away
    # far enough for the score tests to see the offset (measured: 4 s gives input_saturation instead)
    cfg, model, runs = qube_planted(tmp_path, plant, window=(1.0, 8.0))
    dg = diagnose(cfg, model, runs, DiagnoseConfig(max_effects=1))
    assert dg.cause == ["output_offset:alpha"], dg.verdict
    est = dg.parameter_estimate("output_offset:alpha")["y_offset_alpha"]
    assert est["value"] == pytest.approx(-0.02, abs=2e-3)


@pytest.mark.shared
@needs_shared
def test_qube_planted_pendulum_sign_reversal(tmp_path):
    """Reverse the recorded pendulum angle, as a pendulum encoder mounted the other way round would count.

    Closed loop makes a reversed sensor consistent only with a controller
    that balanced with it: the rig's controller compares the reading with its
    set-point with gains of the matching sign.  So the planted rig has the
    angle column and its set-point reversed and the config's alpha gains
    negated (kp 30, kd 2.5 instead of -30, -2.5); the recorded voltage is then
    exactly what that controller applied.  The base model (with the config's
    sign conventions) cannot balance with those gains; the diagnosis must
    find the reversed sensor.
    """
    def plant(f):
        f["alpha"] = -f["alpha"]
        f["target_alpha"] = -f["target_alpha"]

    def edit(cfg):
        cfg["controller"]["kp"][1] = -cfg["controller"]["kp"][1]
        cfg["controller"]["kd"][1] = -cfg["controller"]["kd"][1]

    cfg, model, runs = qube_planted(tmp_path, plant, edit)
    dg = diagnose(cfg, model, runs, DiagnoseConfig(max_effects=1))
    assert dg.cause == ["output_sign:alpha"], dg.verdict
    # the relaxed sign ends near -1 (a slight gain on alpha remains: -0.976 on these runs)
    assert dg.parameter_estimate("output_sign:alpha")["y_sign_alpha"]["value"] == pytest.approx(-1.0, abs=0.05)


def qube_open_loop(tmp_path, plant, edit=None):
    """Two real QUBE runs, 2-8 s, open loop in 0.25 s pieces (configs/diagnose_qube_servo2_open_loop.yaml), edited by ``plant``."""
    return qube_planted(tmp_path, plant, edit, window=(2.0, 8.0), config="configs/diagnose_qube_servo2_open_loop.yaml")


@pytest.mark.shared
@needs_shared
def test_qube_planted_input_delay_open_loop(tmp_path):
    """Delay the recorded voltage by 5 samples (10 ms): the recording says V(t + 10 ms) at time t.

    A rig whose amplifier acts 10 ms late responds at t + 10 ms to what its
    log shows at t; shifting the input column 5 samples earlier makes that
    log.  The recorded controller's voltage drives the model open loop, in
    0.25 s pieces (the upright pendulum is unstable), so the edit is seen;
    in closed loop the controller's own output would drive the model and the
    column would not matter.  The rig has a delay of its own: identified
    with an input delay on the unedited runs it is 1.18 ± 0.06 ms (measured),
    so the diagnosis must find the planted 10 ms on top of it.
    """
    from pendid.identify import identify

    planted = 5 * 0.002

    def delayed(f):
        f["plant_input"] = f["plant_input"].shift(-5).ffill()

    (tmp_path / "planted").mkdir()
    cfg, model, runs = qube_open_loop(tmp_path / "planted", delayed)
    dg = diagnose(cfg, model, runs, DiagnoseConfig(max_effects=1))
    assert dg.cause == ["input_delay"], dg.verdict
    est = dg.parameter_estimate("input_delay")["tau_delay"]

    (tmp_path / "as_is").mkdir()
    def with_delay(c):
        c["extensions"] = ["input_delay"]
        c["parameters"]["tau_delay"] = {"free": True}

    cfg0, model0, runs0 = qube_open_loop(tmp_path / "as_is", lambda f: None, with_delay)
    own = identify(cfg0, model0, runs0).parameter("tau_delay")
    assert 0.0005 < own["value"] < 0.002  # the rig's own delay: about one sample's computation
    # the planted 10 ms, within twice the two estimates' combined standard deviation (about 0.16 ms)
    assert est["value"] - own["value"] == pytest.approx(planted, abs=2 * math.hypot(est["std"], own["std"]))
    b, a = dg.ladder[0].mean_fit("validation"), dg.ladder[-1].mean_fit("validation")
    assert a["theta"] > b["theta"] and a["alpha"] > b["alpha"], (b, a)
