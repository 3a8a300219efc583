"""A base model whose simulation leaves the runs names nothing, and a sign refitted near 0 is no reversal (issue 14).

Four real QUBE-Servo 2 runs simulated closed loop over 19 s (training
windows 1-20 s) gave a base fit that stayed at the maker's values with a
validation fit of -35 432 % on theta; the diagnosis then named "a reversed
alpha sensor (y_sign_alpha = +0.00)", a sign refitted to zero, and a spring
fitted to what was left.  Here one real run to train and one to validate
(``../shared/data/qube_servo2_closed_loop``, read in place; skipped when
absent), each 19 s, and the sign candidates only (a reversed sensor is what
makes a base fail that badly; the others would cost more and show nothing new).
"""

from __future__ import annotations

import json
from types import SimpleNamespace

import pytest

import pendid
from pendid.diagnose import DiagnoseConfig, diagnose
from pendid.diagnose.keep import REVERSED_SIGN, not_reversed
from pendid.diagnose.plausibility import FOLLOW_FIT, unfollowed
from pendid.effects import apply_effects

from tests.diagnose.lab import real_qube
from tests.paths import SHARED_DATA

SIGNS = ["output_sign:alpha", "output_sign:theta", "input_sign"]


def _fit(value=None, train=None, validation=None, objective="simulation_error", model=None):
    fits = {"train": train or {}, "validation": validation or {}}
    return SimpleNamespace(model=model, objective=objective, value=lambda name: value,
                           mean_fit=lambda role: fits[role])


def test_a_sign_refitted_near_zero_is_a_model_that_stops_predicting_not_a_reversal():
    model = apply_effects(pendid.get_model("furuta"), ["output_sign:alpha"])
    # the value the 19 s closed-loop diagnosis named "a reversed alpha sensor"
    stops = not_reversed(_fit(0.0008474, model=model), "output_sign:alpha")
    assert "not reversed" in stops and "stops predicting alpha" in stops and "not a reversed sensor" in stops
    assert not_reversed(_fit(-0.3, model=model), "output_sign:alpha").startswith("the sign is not reversed")
    assert "a gain, not a sign" in not_reversed(_fit(0.98, model=model), "output_sign:alpha")
    assert not_reversed(_fit(-0.999, model=model), "output_sign:alpha") == ""
    assert not_reversed(_fit(REVERSED_SIGN, model=model), "output_sign:alpha") == ""
    inp = apply_effects(pendid.get_model("furuta"), ["input_sign"])
    assert "stops driving the plant" in not_reversed(_fit(0.01, model=inp), "input_sign")


def test_unfollowed_names_each_role_and_output_at_or_below_the_mean():
    lost = unfollowed(_fit(train={"theta": 85.0, "alpha": FOLLOW_FIT},
                           validation={"theta": -35431.6, "alpha": float("nan")}))
    assert lost == ["training fit alpha 0 %", "validation fit theta -35432 %, alpha diverges"]
    assert unfollowed(_fit(train={"theta": 85.0, "alpha": 0.1}, validation={"theta": 60.0})) == []
    # one-step predictions follow the runs by construction: nothing is said by prediction error
    assert unfollowed(_fit(train={"theta": -50.0}, objective="prediction_error")) == []


@pytest.mark.shared
@pytest.mark.skipif(not SHARED_DATA.is_dir(),
                    reason=f"real recordings not found at {SHARED_DATA} (the shared data folder beside the repo)")
def test_a_base_that_does_not_follow_19_s_closed_loop_runs_names_no_effect(tmp_path):
    cfg, model, runs = real_qube(tmp_path, window=(1.0, 20.0), config="configs/diagnose_qube_servo2.yaml")
    dg = diagnose(cfg, model, runs, DiagnoseConfig(max_effects=1, candidates=SIGNS))
    step = dg.steps[0]
    # measured: training fit theta -32 270 %, validation -81 867 % (the base fit stops where it started)
    assert dg.cause == [] and step.restart is None
    assert step.unfollowed and step.unfollowed[0].startswith("training fit theta")
    assert dg.verdict.startswith("The base model does not follow these runs")
    assert "no effect is named" in dg.verdict and "prediction_error" in dg.verdict and "runs[].split" in dg.verdict
    # no search beyond the library runs on a lost simulation, and a refit that does not follow is not kept
    assert dg.discovery is None
    for c in step.candidates:
        if c.fit is not None:
            assert not c.kept and ("does not follow" in c.reason or "not reversed" in c.reason)
    data = json.loads(json.dumps(dg.to_dict()))
    assert data["base_unfollowed"] == step.unfollowed and data["base_restart"] is None
    assert "does not follow" in data["steps"][0]["stop_reason"]


def test_a_stuck_base_is_restarted_from_the_refit_that_follows_best_and_only_if_it_then_follows(monkeypatch):
    """The logic of :func:`pendid.diagnose.engine._restarted_base`, with the base refit stubbed.

    The end-to-end case (four real 19 s QUBE runs closed loop, 730 s) was run
    by hand: restarted from the spring:pendulum refit, the base followed
    them at 92 / 91 % and the diagnosis named what the shipped 6 s windows
    name (README, the diagnosis section).
    """
    from pendid.diagnose import engine, refit

    lost = {"theta": -27147.1}
    follows = {"theta": 92.0}

    def fit(label, validation, sse):
        return SimpleNamespace(label=label, objective="simulation_error", validation_sse=sse,
                               mean_fit=lambda role: validation)

    cands = [SimpleNamespace(name="spring:arm", fit=fit("base + spring:arm", follows, 3.0)),
             SimpleNamespace(name="spring:pendulum", fit=fit("base + spring:pendulum", follows, 2.0)),
             SimpleNamespace(name="input_sign", fit=fit("base + input_sign", lost, 1.0)),
             SimpleNamespace(name="stiction:arm", fit=None)]
    step = SimpleNamespace(candidates=cands, start=fit("base", lost, 9.0), index=1)
    seen = []

    def rebase(ctx, base, donor, result):
        seen.append(donor.label)
        return fit("base", result, 2.5)

    monkeypatch.setattr(refit, "refit_base_from", lambda ctx, base, donor: rebase(ctx, base, donor, follows))
    got = engine._restarted_base(None, step, lambda m: None)
    # the donor is the following refit with the lowest validation SSE; the lost one (input_sign) is not
    assert got is not None and got[1].name == "spring:pendulum" and seen == ["base + spring:pendulum"]
    # a base that still does not follow from there (a sensor really reversed): no restart, the step stands
    monkeypatch.setattr(refit, "refit_base_from", lambda ctx, base, donor: rebase(ctx, base, donor, lost))
    assert engine._restarted_base(None, step, lambda m: None) is None
