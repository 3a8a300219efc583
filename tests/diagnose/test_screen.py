"""The refit screen (pendid.diagnose.screen): a candidate that cannot reach the kept one's criterion is not refitted.

The rule on stand-in candidates (every number below is computed from the
rule's formula in the test), and the linearised gain it rests on checked
against a refit's on a virtual-lab diagnosis (tests.diagnose.lab).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from pendid.diagnose import DiagnoseConfig
from pendid.diagnose.engine import Candidate
from pendid.diagnose.score import ScoreTest, linearised_lr
from pendid.diagnose.screen import MARGIN, optimistic_drop, screen_reason

OPTS = DiagnoseConfig()
#: a rung with 8000 residuals: BIC's price of a parameter is log(8000) = 8.987
RUNG = SimpleNamespace(n_residuals=8000, status="converged")


def _scored(name, lr, dof=1):
    return Candidate(step=1, name=name, score=ScoreTest(name, lr_linear=lr, dof=dof))


def _kept(name, drop):
    cand = _scored(name, drop)
    cand.kept, cand.delta_criterion = True, -drop
    return cand


def test_a_candidate_below_the_window_is_screened_and_one_inside_is_refitted():
    kept = [_kept("coulomb_friction:arm", 3000.0)]
    log_n = math.log(8000)
    # the window's edge: MARGIN * lr - log n = 3000 - 10
    edge = (3000.0 - OPTS.tie_margin + log_n) / MARGIN
    below, inside = _scored("input_deadzone", edge - 1.0), _scored("stiction:arm", edge + 1.0)
    assert optimistic_drop(below, RUNG, OPTS) == pytest.approx(MARGIN * (edge - 1.0) - log_n)
    reason = screen_reason(below, kept, RUNG, OPTS)
    assert reason.startswith("not refitted: it cannot come within 10 of the kept coulomb_friction:arm's BIC")
    assert screen_reason(inside, kept, RUNG, OPTS) == ""


def test_nothing_is_screened_before_a_kept_candidate_or_without_a_finite_gain():
    assert screen_reason(_scored("input_deadzone", 1.0), [], RUNG, OPTS) == ""
    kept = [_kept("coulomb_friction:arm", 3000.0)]
    assert screen_reason(_scored("input_gain", float("nan")), kept, RUNG, OPTS) == ""
    assert screen_reason(_scored("input_gain", float("inf")), kept, RUNG, OPTS) == ""


def test_the_best_kept_sets_the_window_and_aic_prices_a_parameter_at_two():
    kept = [_kept("coulomb_friction:arm", 100.0), _kept("stiction:arm", 400.0)]
    aic = DiagnoseConfig(criterion="aic")
    # the window's edge under AIC against the stiction's 400: MARGIN * lr - 2 * 2 = 400 - 10
    edge = (390.0 + 4.0) / MARGIN
    assert optimistic_drop(_scored("spring:pendulum", edge, dof=2), RUNG, aic) == pytest.approx(390.0)
    assert "kept stiction:arm's AIC" in screen_reason(_scored("spring:pendulum", edge - 1.0, dof=2), kept, RUNG, aic)
    assert screen_reason(_scored("spring:pendulum", edge + 1.0, dof=2), kept, RUNG, aic) == ""


def test_a_rival_of_a_kept_candidate_is_always_refitted():
    """The same joint, the input, or the same output as a kept one: the alternatives the choice weighs (a 60 N
    Coulomb friction screened after a stiction on the gantry crane would have named the stiction first)."""
    far_below = 1.0  # a linearised fall far below any window
    assert screen_reason(_scored("coulomb_friction:trolley", far_below), [_kept("stiction:trolley", 3000.0)],
                         RUNG, OPTS) == ""
    assert screen_reason(_scored("input_deadzone", far_below), [_kept("input_saturation", 3000.0)], RUNG, OPTS) == ""
    assert screen_reason(_scored("output_offset:alpha", far_below), [_kept("output_offset:alpha", 3000.0)],
                         RUNG, OPTS) == ""
    # another joint, or an input effect after a joint's: screened as before
    assert screen_reason(_scored("coulomb_friction:pendulum", far_below), [_kept("stiction:trolley", 3000.0)],
                         RUNG, OPTS) != ""
    assert screen_reason(_scored("input_deadzone", far_below), [_kept("stiction:trolley", 3000.0)], RUNG, OPTS) != ""


def test_a_sign_and_a_gain_that_is_not_positive_are_always_refitted():
    """A reversed sign is a jump the tangent does not see; a linearised fall <= 0 says nothing about the refit."""
    kept = [_kept("coulomb_friction:arm", 3000.0)]
    assert screen_reason(_scored("output_sign:theta", 1.0), kept, RUNG, OPTS) == ""
    assert screen_reason(_scored("input_sign", 1.0), kept, RUNG, OPTS) == ""
    assert screen_reason(_scored("input_saturation", -50.0), kept, RUNG, OPTS) == ""
    assert screen_reason(_scored("input_saturation", 0.0), kept, RUNG, OPTS) == ""
    assert screen_reason(_scored("input_saturation", 1.0), kept, RUNG, OPTS) != ""


def test_a_rung_that_did_not_converge_screens_nothing():
    """The linearisation assumes the rung at its optimum: from a fit stopped early a refit can gain far more."""
    kept = [_kept("coulomb_friction:arm", 3000.0)]
    stopped = SimpleNamespace(n_residuals=8000, status="iteration limit")
    assert screen_reason(_scored("input_saturation", 1.0), kept, RUNG, OPTS) != ""
    assert screen_reason(_scored("input_saturation", 1.0), kept, stopped, OPTS) == ""


def test_linearised_lr_sums_each_groups_log_ratio():
    """Two runs, two outputs: n_g log(RSS_g / RSS'_g) summed over the four groups, by hand."""
    r = [np.array([1.0, 2.0, 3.0, 4.0]), np.array([1.0, -1.0])]
    index = [np.array([[0, 0], [0, 1], [1, 0], [1, 1]]), np.array([[0, 0], [1, 0]])]
    base = SimpleNamespace(r=r, index=index)
    step = np.array([0.5, 0.0, 1.0, 2.0, 1.0, 0.0])
    # run 1: output 0 rows 1, 3 -> 0.5, 2; output 1 rows 2, 4 -> 2, 2; run 2: output 0 rows 1, -1 -> 0, -1
    want = 2 * math.log(10 / 4.25) + 2 * math.log(20 / 8) + 2 * math.log(2 / 1)
    assert linearised_lr(base, step) == pytest.approx(want, rel=1e-12)
    assert linearised_lr(base, np.concatenate([r[0], [0.0, 0.0]])) == math.inf
