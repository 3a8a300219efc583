"""The candidate refits as executor jobs (:mod:`pendid.diagnose.jobs`): the same diagnosis on 1 and N workers."""

from __future__ import annotations

import json

import numpy as np

from pendid.diagnose import DiagnoseConfig, diagnose
from pendid.diagnose.jobs import job_source
from pendid.executor import Executor

from tests.diagnose.lab import pendulum_spec, virtual_experiment


def _without_timing(data: dict) -> dict:
    """diagnosis.json's fields without the wall times (seconds of each refit, step and the whole)."""
    text = json.dumps(data, default=str, sort_keys=True)

    def strip(node):
        if isinstance(node, dict):
            return {k: strip(v) for k, v in node.items() if k not in ("seconds", "timing", "total_s", "base_s")}
        if isinstance(node, list):
            return [strip(v) for v in node]
        return node

    return strip(json.loads(text))


def test_refits_on_two_workers_give_the_diagnosis_of_one_to_the_last_bit(tmp_path):
    """Coulomb friction hidden on the simple pendulum: Coulomb friction and stiction are refitted in one round.

    On two worker processes every candidate of a round is refitted at once
    (a spare refit is dropped), in this process one after the other; every
    number of the diagnosis, each refit's parameters and simulated outputs
    included, must be the same bits.
    """
    spec = pendulum_spec([{"name": "coulomb_friction:pendulum", "values": {"Fc_pendulum": 0.05}}], seed=3)
    ex = virtual_experiment(tmp_path / "lab", spec)
    options = DiagnoseConfig(max_effects=1)
    one = diagnose(ex.cfg, ex.model, ex.runs, options, executor=Executor(workers=1))
    two = diagnose(ex.cfg, ex.model, ex.runs, options, executor=Executor(workers=2))
    assert job_source(two.context) is not None  # the refits went to the workers (not kept in this process)
    assert one.cause == two.cause == ["coulomb_friction:pendulum"], one.verdict
    refitted = [(a, b) for a, b in zip(one.steps[0].candidates, two.steps[0].candidates) if a.fit is not None]
    assert len(refitted) >= 2  # a round of more than one refit: the workers had something to share
    for a, b in refitted:
        assert a.name == b.name and a.fit.model is b.fit.model  # the candidate's model object is this process's
        assert np.array_equal(a.fit.values, b.fit.values), a.name
        for run in a.fit.y_sim:
            assert np.array_equal(a.fit.y_sim[run], b.fit.y_sim[run], equal_nan=True), (a.name, run)
    assert _without_timing(one.to_dict()) == _without_timing(two.to_dict())
