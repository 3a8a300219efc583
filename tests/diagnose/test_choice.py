"""pendid diagnose: how the winner among the kept candidates is chosen, what the verdict says about it.

The validation runs choose among the kept candidates (:mod:`pendid.diagnose.choice`);
a disagreement with the training criterion and a near tie are said; a kept
friction is refitted with its tanh width free when the runs determine it; the
ladder of diagnosis.json shows the config's preset and bounds.  Virtual-lab
cases are built as in test_diagnose.py (tests.diagnose.lab); every planted
value is this file's, every measured number says where it came from.
"""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from pendid.diagnose import DiagnoseConfig, diagnose
from pendid.diagnose.choice import GENERIC_EXPERIMENT, choose, separating_experiment
from pendid.diagnose.engine import Candidate
from pendid.diagnose.report import render_markdown
from pendid.diagnose.score import ScoreTest

from tests.diagnose.lab import double_pendulum_spec, furuta_spec, virtual_experiment

FAST = DiagnoseConfig()  # jit "auto": compiled once a function has paid for it
#: seed 002 Table 5.8's arm inertia, the srv02_seed002_nominal preset's, kg m^2 (the virtual lab's truth)
JARM = 9.98e-4


def run_diagnosis(tmp_path, spec, options=FAST):
    ex = virtual_experiment(tmp_path / "lab", spec)
    return ex, diagnose(ex.cfg, ex.model, ex.runs, options)


# ------------------------------------------------------------------ the rule, on stand-in refits
def _kept(name, bic, validation_sse, base_sse=100.0):
    """A kept candidate whose refit has this BIC and validation SSE (the base's validation SSE: ``base_sse``)."""
    fit = SimpleNamespace(bic=bic, aic=bic, validation_sse=validation_sse)
    return Candidate(step=1, name=name, score=ScoreTest(name), fit=fit, kept=True,
                     validation_gain=1.0 - validation_sse / base_sse)


def test_the_validation_runs_choose_and_a_disagreement_is_said():
    """Stiction fits the training runs better (BIC 12 lower, beyond the 10 of a tie) but validates 3x worse."""
    coulomb, stiction = _kept("coulomb_friction:pendulum", 100.0, 10.0), _kept("stiction:pendulum", 88.0, 30.0)
    ctx = SimpleNamespace(validation=["a validation run"])
    choice = choose(ctx, [stiction, coulomb], FAST)
    assert (choice.chosen, choice.basis, choice.by_criterion, choice.agree) == (
        "coulomb_friction:pendulum", "validation", "stiction:pendulum", False)
    assert coulomb.chosen and not stiction.chosen
    assert choice.ties == []  # 12 apart
    # validation gains 1 - 10/100 = 90 % and 1 - 30/100 = 70 %; BIC 100 - 88 = 12
    assert "-90.0 %" in choice.note and "-70.0 %" in choice.note and "by 12.0" in choice.note


def test_validation_runs_that_do_not_separate_the_kept_leave_the_choice_to_the_criterion():
    """Validation SSEs 10.0 and 10.05: 0.5 % apart, within the default validation_margin of 1 %."""
    coulomb, stiction = _kept("coulomb_friction:pendulum", 100.0, 10.0), _kept("stiction:pendulum", 88.0, 10.05)
    choice = choose(SimpleNamespace(validation=["v"]), [coulomb, stiction], FAST)
    assert (choice.chosen, choice.basis, choice.by_validation, choice.agree) == (
        "stiction:pendulum", "criterion", "coulomb_friction:pendulum", False)
    assert "do not separate" in choice.note
    # a margin of 0.1 % lets the validation runs decide
    assert choose(SimpleNamespace(validation=["v"]), [_kept("coulomb_friction:pendulum", 100.0, 10.0),
                                                      _kept("stiction:pendulum", 88.0, 10.05)],
                  DiagnoseConfig(validation_margin=0.001)).chosen == "coulomb_friction:pendulum"


def test_without_validation_runs_the_choice_is_said_to_rest_on_training_data():
    coulomb, stiction = _kept("coulomb_friction:pendulum", 100.0, 10.0), _kept("stiction:pendulum", 88.0, 30.0)
    choice = choose(SimpleNamespace(validation=[]), [coulomb, stiction], FAST)
    assert (choice.chosen, choice.basis) == ("stiction:pendulum", "training")
    assert "training data only" in choice.note and "no validation runs" in choice.note


def test_a_near_tie_names_both_and_the_experiment_that_separates_them():
    """BIC 4 apart (below the default tie_margin, 10): a tie; the table's entry for Coulomb against stiction."""
    coulomb, stiction = _kept("coulomb_friction:arm", 100.0, 10.0), _kept("stiction:arm", 96.0, 12.0)
    choice = choose(SimpleNamespace(validation=["v"]), [coulomb, stiction], FAST)
    assert choice.chosen == "coulomb_friction:arm" and not choice.agree
    assert [(t.name, t.delta) for t in choice.ties] == [("stiction:arm", -4.0)]
    assert "slow sweep of the arm through zero velocity" in choice.ties[0].experiment
    assert choose(SimpleNamespace(validation=["v"]), [_kept("coulomb_friction:arm", 100.0, 10.0),
                                                      _kept("stiction:arm", 96.0, 12.0)],
                  DiagnoseConfig(tie_margin=3.0)).ties == []
    # pairs the table does not hold get the generic advice; the order of the pair does not matter
    assert separating_experiment("input_gain", "spring:arm") == GENERIC_EXPERIMENT
    assert separating_experiment("input_offset", "coulomb_friction:arm") == separating_experiment(
        "coulomb_friction:arm", "input_offset")


# ------------------------------------------------------------------ a friction's width
def test_coulomb_friction_over_a_wider_band_frees_its_width_and_the_geometry_comes_back(tmp_path):
    """The arm's Coulomb friction changes sign over v_eps = 0.05 rad/s, five times pendid's default 0.01."""
    planted = {"Fc_arm": 0.01, "v_eps_Fc_arm": 0.05}
    _, dg = run_diagnosis(tmp_path, furuta_spec([{"name": "coulomb_friction:arm", "values": planted}]))
    assert dg.cause == ["coulomb_friction:arm"], dg.verdict
    step = dg.steps[0]
    assert step.width is not None and step.width.accepted, step.width
    est = dg.parameter_estimate("coulomb_friction:arm")
    for name, value in planted.items():
        lo, hi = est[name]["ci95"]
        assert lo <= value <= hi, (name, value, lo, hi)
    final, fixed = dg.final, step.chosen.fit
    # with the width free the arm inertia comes back to the preset's (measured: 0.000987, 1.1 % low); the fit
    # with the width fixed at 0.01 (the candidate's refit) puts it further off and its Fc interval misses the truth
    assert final.value("Jarm") == pytest.approx(JARM, rel=0.03)
    assert abs(fixed.value("Jarm") - JARM) > abs(final.value("Jarm") - JARM)
    lo, hi = fixed.parameter("Fc_arm")["ci95"]
    assert not lo <= planted["Fc_arm"] <= hi, (lo, hi)
    assert final.validation_sse < fixed.validation_sse
    assert "v_eps_Fc_arm" in dg.verdict and "speed band" in dg.verdict
    data = dg.to_dict()
    assert data["steps"][0]["width_refit"]["accepted"] is True


# ------------------------------------------------------------------ a base held off its truth
@pytest.fixture(scope="module")
def held_off(tmp_path_factory):
    """Coulomb friction on the arm (0.01 N m), identified with config bounds that hold the pendulum's damping off its truth.

    The lab's Bp is 5e-4 (furuta_spec); ``parameters.Bp.lower: 1e-3`` holds every
    fit at twice that, so no candidate explains the runs exactly (as on runs of
    a simulator whose friction is not pendid's).  Rm and Jarm get config
    bounds and a start value too, for the ladder test.
    """
    spec = furuta_spec([{"name": "coulomb_friction:arm", "values": {"Fc_arm": 0.01}}])
    spec["parameters"]["Rm"].update(lower=1.0, upper=10.0)
    spec["parameters"]["Jarm"].update(value=0.0011, lower=5e-4, upper=2e-3)
    spec["parameters"]["Bp"].update(lower=1e-3)
    return run_diagnosis(tmp_path_factory.mktemp("held_off"), spec)[1]


def test_validation_names_the_planted_friction_where_the_training_criterion_prefers_stiction(held_off):
    """Measured at this seed: stiction's BIC is 177.7 below Coulomb's, its validation SSE -87.6 % against -88.3 %."""
    dg = held_off
    step = dg.steps[0]
    by_name = {c.name: c for c in step.candidates}
    coulomb, stiction = by_name["coulomb_friction:arm"], by_name["stiction:arm"]
    assert coulomb.kept and stiction.kept
    # the old rule, min(kept, key=BIC), would have named stiction
    assert stiction.fit.bic < coulomb.fit.bic - 10
    assert coulomb.validation_gain > stiction.validation_gain
    assert step.chosen is coulomb and dg.cause[0] == "coulomb_friction:arm", dg.verdict
    assert (step.choice.basis, step.choice.by_criterion, step.choice.agree) == ("validation", "stiction:arm", False)
    assert "The validation runs chose it over stiction on the arm joint" in dg.verdict
    lo, hi = coulomb.fit.parameter("Fc_arm")["ci95"]
    assert lo <= 0.01 <= hi, (lo, hi)
    data = dg.to_dict()
    choice = data["steps"][0]["choice"]
    assert choice["by_criterion"] == "stiction:arm" and choice["agree"] is False
    md = render_markdown(data, [])
    assert "Chosen by the validation runs (largest fall of the validation SSE): the validation runs chose" in md


def test_ladder_entries_carry_the_configs_preset_and_bounds(held_off):
    """Config bounds on Rm, Jarm and Bp (the model's: 0.1-50 ohm, 1e-6-0.05 kg m^2; its Jarm default is 0.002)."""
    dg = held_off
    data = dg.to_dict()
    base = data["ladder"][0]["parameters"]
    assert (base["Rm"]["nominal"], base["Rm"]["lower"], base["Rm"]["upper"]) == (2.6, 1.0, 10.0)
    # nominal: the preset's value (seed 002 Table 5.8, not the model's default 0.002); start: the config's value
    assert (base["Jarm"]["nominal"], base["Jarm"]["start"], base["Jarm"]["lower"], base["Jarm"]["upper"]) == (
        JARM, 0.0011, 5e-4, 2e-3)
    assert dg.ladder[0].parameter("Jarm")["upper"] == 0.05  # what the entry showed before: the model's
    # at_bound (judged against the config's bounds) now agrees with the bounds shown
    assert base["Bp"]["at_bound"] and base["Bp"]["lower"] == 1e-3 and base["Bp"]["value"] == pytest.approx(1e-3)
    # an effect's parameters carry the effect's bounds (the config gives none), its fixed width the default 0.01
    top = data["ladder"][1]["parameters"]
    assert top["Fc_arm"]["lower"] == 0.0 and top["Fc_arm"]["upper"] == dg.final.model.parameter("Fc_arm").upper
    assert "v_eps_Fc_arm" not in top  # fixed: not a free parameter of the rung
    found = data["effects_found"]["coulomb_friction:arm"]["v_eps_Fc_arm"]
    assert (found["value"], found["nominal"], found["lower"], found["upper"], found["free"]) == (0.01, 0.01, 0.002, 1.0, False)


# ------------------------------------------------------------------ a near tie on the double pendulum's cart
def test_a_near_tie_on_the_cart_names_the_planted_friction_beside_the_chosen_dead_zone(tmp_path):
    """A small Coulomb friction on the cart (2 N, the benchmark's small size; seed 1, nominal noise).

    Measured: Coulomb friction, a dead zone of the command and stiction are all
    kept; the dead zone's BIC is 1.0 below Coulomb's, stiction's 5.7 above
    Coulomb's, all within the tie margin of 10; their validation SSEs fall by
    5.24 % (Coulomb), 5.17 % and 3.58 %, so Coulomb's and the dead zone's are
    0.07 % apart, within the 1 % validation margin: the validation runs cannot
    separate them either, the BIC chooses the dead zone (the benchmark's
    misattribution), and the verdict must say that Coulomb friction explains
    the runs as well and which experiment would tell them apart.
    """
    _, dg = run_diagnosis(tmp_path, double_pendulum_spec([{"name": "coulomb_friction:cart", "values": {"Fc_cart": 2.0}}],
                                                         seed=1, noise=1.0))
    step = dg.steps[0]
    assert dg.cause[0] == "input_deadzone", dg.verdict
    choice = step.choice
    assert (choice.basis, choice.by_criterion, choice.by_validation) == (
        "criterion", "input_deadzone", "coulomb_friction:cart")
    assert {t.name for t in choice.ties} == {"coulomb_friction:cart", "stiction:cart"}
    assert all(abs(t.delta) < 10 for t in choice.ties)
    # the verdict names the planted friction beside the dead zone, says the runs cannot separate them, and how to
    assert "The validation runs do not separate it from Coulomb friction on the cart joint" in dg.verdict
    assert "Coulomb friction on the cart joint explains these runs nearly as well" in dg.verdict
    assert dg.verdict.count("the data cannot separate the two") == 2
    assert "a slow input ramp from zero while the cart already moves" in dg.verdict
    coulomb = next(c for c in step.candidates if c.name == "coulomb_friction:cart")
    lo, hi = coulomb.fit.parameter("Fc_cart")["ci95"]
    assert lo <= 2.0 <= hi, (lo, hi)
    data = dg.to_dict()
    assert {t["name"] for t in data["steps"][0]["choice"]["ties"]} == {"coulomb_friction:cart", "stiction:cart"}
    md = render_markdown(data, [])
    assert "Near tie: `coulomb_friction:cart`" in md and "Chosen by the training criterion" in md
