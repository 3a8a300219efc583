"""pendid diagnose says what the data cannot tell: confounded effects, invisible ones, unusable refits, bad loops.

Real QUBE-Servo 2 runs (``../shared/data/qube_servo2_closed_loop``, read in
place; skipped when absent) are edited as issue 14 lists, each in a way
whose truth is known: a voltage scale x0.8, a theta encoder offset planted
with its reference, the pendulum column reversed with and without its
controller.  Each verdict must say what these runs can and cannot show.
Slices are short (3-4 s of one training and one validation run; open loop
2-5 s: over 2-4 s the base fit ends with Br at its upper bound) and the
candidates few where the test's point allows, to keep the file cheap.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from pendid.cli import main
from pendid.diagnose import DiagnoseConfig, diagnose
from pendid.diagnose.loop_check import MISMATCH, loop_mismatch
from pendid.diagnose.report import render_markdown
from pendid.diagnose.score import CONFOUND_TOLERANCE
from pendid.errors import DataError
from pendid.identify.estimator import config_controller
from pendid.identify.parameters import ParameterSet
from pendid.simulate import departure

from tests.diagnose.lab import QUBE_RUNS, real_qube
from tests.paths import SHARED_DATA

needs_shared = pytest.mark.skipif(
    not SHARED_DATA.is_dir(), reason=f"real recordings not found at {SHARED_DATA} (the shared data folder beside the repo)"
)
shared = [pytest.mark.shared, needs_shared]

CLOSED = "configs/identify_qube_servo2.yaml"
OPEN = "configs/diagnose_qube_servo2_open_loop.yaml"


def qube(tmp_path, plant=lambda f: None, edit=None, *, config=CLOSED, window=(2.0, 5.0)):
    """One training and one validation QUBE run (``config``'s mapping and loop), edited by ``plant`` and ``edit``."""
    return real_qube(tmp_path, plant, edit, window=window, config=config)


def options(*candidates, **kw):
    """One step over ``candidates``, the functions compiled as a user's run does (``jit: auto``, the default:
    this file took 41 s with the VM only, 35 s so)."""
    return DiagnoseConfig(max_effects=1, candidates=list(candidates), **kw)


def candidate(dg, name):
    return next(c for c in dg.steps[0].candidates if c.name == name)


def scale_voltage(f):
    f["plant_input"] = 0.8 * f["plant_input"]


def fix_rm(c):
    c["parameters"]["Rm"] = {"free": False}


# ------------------------------------------------------------------ a voltage scale x0.8, open loop
@pytest.mark.shared
@needs_shared
def test_a_voltage_scale_is_a_wrong_rm_in_these_runs(tmp_path):
    """Recorded voltage x0.8, Rm free: the base fit takes it as a smaller Rm, and the verdict says the two are one.

    The motor torque is ``km (V - km theta_dot) / Rm``: 0.8 V with 0.8 Rm is the
    same torque (the back-EMF damping changes, which Br takes).  The input gain's
    score-test columns lie in the span of Rm's and Br's: a duplicate.
    """
    (tmp_path / "edited").mkdir()
    cfg, model, runs = qube(tmp_path / "edited", scale_voltage, config=OPEN)
    dg = diagnose(cfg, model, runs, options("input_gain"))
    gain = candidate(dg, "input_gain")
    assert gain.score.status == "duplicate" and "Rm" in gain.score.confounded_with, gain.score
    assert dg.cause == []
    assert "a gain error on the motor voltage V or a wrong Rm" in dg.verdict, dg.verdict
    assert "these runs cannot tell them apart; measure one of them on the bench" in dg.verdict
    entry = next(i for i in dg.to_dict()["unseen"] if i["name"] == "input_gain")
    assert "Rm" in entry["why"]
    # the same runs unedited: the base fit took the scale as Rm x 0.8, and Br gave back the back-EMF damping
    # km^2 / Rm that grew with it (by km^2 / (0.8 Rm) - km^2 / Rm = 0.25 km^2 / Rm)
    (tmp_path / "as_is").mkdir()
    cfg0, model0, runs0 = qube(tmp_path / "as_is", config=OPEN)
    from pendid.identify import identify

    base0 = identify(cfg0, model0, runs0)
    rm0, br0, km = base0.parameter("Rm")["value"], base0.parameter("Br")["value"], dg.ladder[0].value("km")
    assert dg.ladder[0].value("Rm") / rm0 == pytest.approx(0.8, rel=1e-4)  # measured 0.80000
    assert br0 - dg.ladder[0].value("Br") == pytest.approx(0.25 * km**2 / rm0, rel=1e-3)


@pytest.mark.shared
@needs_shared
def test_with_rm_fixed_a_voltage_scale_is_the_arm_inertia_and_no_third_effect_is_named(tmp_path):
    """Recorded voltage x0.8 with Rm fixed: the gain is confounded with the arm inertia; a spring is not named for it.

    Measured on these runs: the input gain's score test is significant (p =
    6e-52) but Jarm and Br reproduce its signature to within 0.4 % (below
    CONFOUND_TOLERANCE) and its refit leaves u_gain undetermined; the refits
    keep a spring on the pendulum instead (its own p = 2e-71), which before
    issue 14 was the verdict.
    """
    cfg, model, runs = qube(tmp_path, scale_voltage, fix_rm, config=OPEN)
    dg = diagnose(cfg, model, runs, options("input_gain", "spring:pendulum"))
    gain = candidate(dg, "input_gain")
    assert gain.score.status == "tested" and gain.score.p_adjusted < 0.01
    assert gain.score.independent < CONFOUND_TOLERANCE and "Jarm" in gain.score.confounded_with, gain.score
    assert dg.cause == [], dg.verdict
    assert dg.steps[0].confounded is gain
    assert "spring" not in dg.verdict, dg.verdict
    assert "a gain error on the motor voltage V or a wrong Jarm" in dg.verdict, dg.verdict
    assert "these runs cannot tell them apart" in dg.verdict
    assert dg.to_dict()["steps"][0]["confounded"]["name"] == "input_gain"


# ------------------------------------------------------------------ a theta encoder offset with its reference
def offset_theta(f):
    f["theta"] = f["theta"] + 0.05
    f["target_theta"] = f["target_theta"] + 0.05


@pytest.mark.shared
@needs_shared
def test_a_theta_encoder_offset_with_its_reference_cannot_be_seen_in_closed_loop(tmp_path):
    """Closed loop, the offset shifts the reading and the set-point alike: no output of the model changes.

    The start angle is read from the first sample, so with an offset the model
    starts 0.05 rad lower; the controller sees the same reading, the arm has no
    position-dependent force: the simulated outputs are the same (checked
    here), and the diagnosis must say the candidate cannot be seen.
    """
    from pendid.effects import apply_effects
    from pendid.simulate import simulate_closed_loop

    cfg, model, runs = qube(tmp_path, offset_theta, window=(1.0, 5.0))  # 1-4 s: the base fit stops at its limit
    ext = apply_effects(model, ["output_offset:theta"])
    p = ParameterSet.build(ext, parameters=cfg.parameters, preset=cfg.preset).values
    run = runs[0]
    ys = []
    for c in (0.0, 0.05):
        pc, x0 = p.copy(), run.x0.copy()
        pc[ext.parameter_index("y_offset_theta")], x0[0] = c, x0[0] - c
        ys.append(simulate_closed_loop(ext, config_controller(cfg, ext), pc, x0, run.dt, run.n_samples,
                                       reference=run.reference, feedforward=run.feedforward, substeps=2).y)
    assert np.max(np.abs(ys[1] - ys[0])) < 1e-12  # measured 2e-15

    dg = diagnose(cfg, model, runs, options("output_offset:theta"))
    assert candidate(dg, "output_offset:theta").score.status == "not testable"
    assert "an offset of the theta sensor cannot be seen: the outputs of these runs do not depend on it" in dg.verdict


@pytest.mark.shared
@needs_shared
def test_a_theta_encoder_offset_open_loop_is_the_estimated_start_angle(tmp_path):
    """Open loop in pieces whose start angles are estimated: the offset is each piece's theta(0) again."""
    cfg, model, runs = qube(tmp_path, offset_theta, config=OPEN)
    dg = diagnose(cfg, model, runs, options("output_offset:theta"))
    test = candidate(dg, "output_offset:theta").score
    assert test.status == "duplicate" and all(w.startswith("theta(0) of ") for w in test.confounded_with), test
    assert ("an offset of the theta sensor or a different start value theta(0) (estimated per run): these runs "
            "cannot tell them apart") in dg.verdict, dg.verdict


# ------------------------------------------------------------------ the pendulum column reversed
def reverse_alpha(f):
    f["alpha"] = -f["alpha"]
    f["target_alpha"] = -f["target_alpha"]


def negate_alpha_gains(c):
    c["controller"]["kp"][1] = -c["controller"]["kp"][1]
    c["controller"]["kd"][1] = -c["controller"]["kd"][1]


@pytest.mark.shared
@needs_shared
def test_the_recorded_loop_is_checked_against_the_controller(tmp_path):
    """The controller recomputed from the recorded angles gives the recorded voltage, unless the data contradict it."""
    mismatch = {}
    for name, plant, edit in [("as_is", lambda f: None, None), ("reversed", reverse_alpha, None),
                              ("reversed_with_controller", reverse_alpha, negate_alpha_gains)]:
        (tmp_path / name).mkdir()
        cfg, model, runs = qube(tmp_path / name, plant, edit, window=(1.0, 4.0))
        p = ParameterSet.build(model, parameters=cfg.parameters, preset=cfg.preset).values
        mismatch[name] = [loop_mismatch(model, config_controller(cfg, model), r, p)[0] for r in runs]
    # measured: 2e-8 (the CSV's printed digits), 3.2-3.4, 2e-8
    assert max(mismatch["as_is"]) < 1e-6 and max(mismatch["reversed_with_controller"]) < 1e-6, mismatch
    assert min(mismatch["reversed"]) > 2.0 > MISMATCH, mismatch


@pytest.mark.shared
@needs_shared
def test_a_pendulum_column_reversed_without_its_controller_is_refused_in_one_line(tmp_path, capsys):
    cfg, model, runs = qube(tmp_path, reverse_alpha, window=(1.0, 4.0))
    with pytest.raises(DataError, match=r"cannot come from the config's controller") as err:
        diagnose(cfg, model, runs, options("output_sign:alpha"))
    assert "\n" not in str(err.value) and QUBE_RUNS[0][1] in str(err.value)
    out = tmp_path / "out"
    assert main(["diagnose", str(cfg.path), "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "cannot come from the config's controller" in lines[0], lines
    assert not out.exists()


# ------------------------------------------------------------------ a fit that did not converge
@pytest.mark.shared
@needs_shared
def test_a_refit_at_its_iteration_limit_is_said_in_the_verdict_and_the_report(tmp_path):
    """identify.max_iterations: 2 on real runs: the base fit and the refit stop there, and every output says so."""
    def few_iterations(c):
        c["identify"]["max_iterations"] = 2

    cfg, model, runs = qube(tmp_path, edit=few_iterations, config=OPEN)
    dg = diagnose(cfg, model, runs, options("coulomb_friction:arm"))
    data = json.loads(json.dumps(dg.to_dict()))
    assert dg.ladder[0].status == "iteration limit"
    assert any("iteration limit" in w for w in data["base_warnings"])
    assert "The base fit is not final: the fit stopped at its iteration limit" in dg.verdict, dg.verdict
    fric = candidate(dg, "coulomb_friction:arm")
    assert fric.fit is not None and fric.fit.status == "iteration limit"
    assert any("iteration limit" in w for w in fric.warnings)
    entry = next(c for c in data["candidates"] if c["name"] == "coulomb_friction:arm")
    assert any("iteration limit" in w for w in entry["warnings"])
    md = render_markdown(data)
    assert "## The base fit is not final" in md and "## Refits not to be used as they stand" in md
    if fric.chosen:
        assert "Treat its refit's numbers with care: the fit stopped at its iteration limit" in dg.verdict


# ------------------------------------------------------------------ a simulated pendulum that falls
def test_departure_flags_an_output_that_leaves_the_recorded_range():
    t = np.arange(100) * 0.01
    measured = np.column_stack([0.05 * np.sin(t), 0.2 * np.cos(t)])  # alpha within [0, 0.042], theta [0.108, 0.2]
    fallen = measured.copy()
    fallen[60:, 0] = np.linspace(0.05, 3.0, 40)  # falls from sample 60 on
    assert departure(t, measured + 0.01, measured, ["alpha", "theta"]) == {}  # off, but within the rule
    out = departure(t, fallen, measured, ["alpha", "theta"])
    assert list(out) == ["alpha"] and "at t = 0.61 s" in out["alpha"], out
    nan = measured.copy()
    nan[10, 0] = np.nan
    assert "no longer finite at t = 0.1 s" in departure(t, nan, measured, ["alpha", "theta"])["alpha"]


@pytest.mark.shared
@needs_shared
def test_simulate_json_says_a_fallen_pendulum_diverged(tmp_path):
    """Closed loop with the pendulum gains' sign wrong, the model falls over: diverged is true and says where."""
    cfg, _, _ = qube(tmp_path, edit=negate_alpha_gains, window=(1.0, 3.0))
    out = tmp_path / "sim"
    assert main(["simulate", str(cfg.path), "--out", str(out)]) == 0
    runs = json.loads((out / "simulate.json").read_text())["runs"]
    for name, info in runs.items():
        assert info["diverged"] is True and "alpha" in info["departed"], (name, info)
