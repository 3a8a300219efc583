"""Identify, then swing up in one run (issue #18, :mod:`pendid.nmpc.dual`): the phases and their config keys.

The closed-loop grid is ``scripts/bench_swingup.py --parts double --double <identify config>``; these
tests drive :class:`~pendid.nmpc.dual.IdentifyThenSwing` sample by sample on the DFKI simple pendulum's
setup (no closed loop, no re-plan: a few CPU seconds) and check the config's refusals.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from pendid.config import load_config
from pendid.nmpc import parse_swingup_config, setup_swingup
from pendid.nmpc.dual import IdentifyThenSwing

from tests.paths import CONFIGS


@pytest.fixture(scope="module")
def pendulum_setup(tmp_path_factory):
    """The shipped simple-pendulum swing-up with an EKF that filters the viscous friction Fv."""
    raw = yaml.safe_load((CONFIGS / "swingup_simple_pendulum.yaml").read_text())
    raw["swingup"]["observer"] = {"type": "ekf", "ekf": {"method": "rk4", "substeps": 4, "input_std": {"tau": 0.01},
                                                         "augment_parameters": {"Fv": {"std": 0.005}}}}
    path = tmp_path_factory.mktemp("identify") / "pendulum.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    cfg = load_config(path)
    return setup_swingup(cfg, parse_swingup_config(cfg))


class _Recorder:
    """A controller that records what it is called with and returns 0.25 (the first one's or the re-plan's)."""

    def __init__(self):
        self.calls = []
        self.mode = "swing"
        self.switch_times = [0.5]
        self.release_times = []
        self.swing = self
        self.solves, self.plans, self.adapted = [], [], []
        self.nmpc = object()  # the NMPC whose period the solve statistics are judged against

    def reset(self):
        self.calls.clear()

    def step(self, k, t, y, x):
        self.calls.append((k, t))
        return np.array([0.25])


class _Estimates:
    def __init__(self, p):
        self.p = np.asarray(p, dtype=float)

    def parameter_estimate(self):
        return self.p.copy()


def _policy(s, first, rebuilt, **kw):
    def rebuild(p_hat):
        rebuilt.append(p_hat.copy())
        return second, {"status": "converged", "success": True, "iterations": 7, "gap": 1e-7, "plan_time": 0.1}

    second = _Recorder()
    opts = dict(excite=0.01, rest_q=[10.0, 1.0], rest_r=1.0, rest_tolerance=0.02, max_rest=0.02,
                chirp=(0.1, 1.0, 3.0))
    opts.update(kw)
    return IdentifyThenSwing(s, first, rebuild, **opts), second


def test_phases_excite_rest_replan_once_then_the_new_controller_on_its_own_clock(pendulum_setup):
    """Chirp for 0.01 s (5 samples of 2 ms), LQR back to rest, one re-plan for the EKF's estimate, then the swing.

    At the start the LQR's input is the start's (0 N m), so the excitation is the chirp itself:
    ``0.1 sin(2 pi (t + t^2 / 0.01))`` N m.  The rig is at rest again at the sixth sample after the
    excitation; the re-plan is made there, for the observer's values, and the new controller's clock
    starts at that sample (k 0, t 0 s).
    """
    s = pendulum_setup
    first, rebuilt = _Recorder(), []
    pol, second = _policy(s, first, rebuilt)
    est = s.p * 1.1
    pol.attach(_Estimates(est))
    pol.reset()
    x0 = s.x0.copy()
    away = x0 + np.array([0.2, 0.0])  # 0.2 rad from hanging: not at rest
    dt = s.sw.dt
    u = [pol.step(k, k * dt, None, x0)[0] for k in range(5)]
    t = np.arange(5) * dt
    np.testing.assert_allclose(u, 0.1 * np.sin(2 * np.pi * (t + t * t / 0.01)), atol=1e-12)
    assert first.calls == [] and pol.mode == "excite" and pol.nmpc is first.nmpc
    for k in range(5, 11):
        pol.step(k, k * dt, None, away)
        assert pol.mode == "rest" and rebuilt == []
    assert pol.step(11, 11 * dt, None, x0)[0] == 0.25  # at rest: re-planned, and the new controller acts
    pol.step(12, 12 * dt, None, x0)
    assert len(rebuilt) == 1 and pol.nmpc is second.nmpc
    np.testing.assert_array_equal(rebuilt[0], est)
    assert second.calls == [(0, 0.0), (1, pytest.approx(dt))]
    rep = pol.report(swingup_time=0.5)
    assert rep["rest_start"] == pytest.approx(5 * dt) and rep["swing_start"] == pytest.approx(11 * dt)
    assert rep["swingup_time_from_swing_start"] == pytest.approx(0.5 - 11 * dt)
    assert rep["factors"] == {"Fv": pytest.approx(1.1)} and rep["iterations"] == 7
    assert pol.switch_times == [pytest.approx(11 * dt + 0.5)]  # the catch's hand-over on the run's clock
    assert [p.iterations for p in pol.plans] == [7]
    pol.reset()  # a new run starts with the excitation again, nothing re-planned
    assert pol.mode == "excite" and pol.plans == [] and pol.report(None)["swing_start"] is None


def test_replans_after_max_rest_when_the_rig_does_not_come_to_rest(pendulum_setup):
    s = pendulum_setup
    first, rebuilt = _Recorder(), []
    pol, second = _policy(s, first, rebuilt, chirp=None)
    pol.reset()
    dt = s.sw.dt
    away = s.x0 + np.array([0.5, 0.0])
    for k in range(5):  # the config's controller excites (chirp None)
        assert pol.step(k, k * dt, None, s.x0)[0] == 0.25
    assert [c[0] for c in first.calls] == [0, 1, 2, 3, 4]
    k = 5
    while not rebuilt:
        pol.step(k, k * dt, None, away)
        k += 1
    assert (k - 1) * dt == pytest.approx(0.01 + 0.02)  # max_rest after the excitation's end
    assert pol.report(None)["at_rest"] is False


def _with_identify(change):
    """``change`` applied to the adaptive config's section with an identify section added."""

    def apply(sw):
        sw["controllers"]["nmpc"]["identify"] = {"excite": 2.0, "rest_q": [1.0] * 7}
        change(sw)

    return apply


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda sw: sw["controllers"]["nmpc"]["identify"].update(rest_q=[1.0, 2.0]),
         r"swingup\.controllers\.nmpc\.identify\.rest_q: expected 7 weights, found 2"),
        (lambda sw: sw.update(observer={"type": "true_state"}),
         r"swingup\.controllers\.nmpc\.(adapt|identify): expected observer\.type ekf"),
        (lambda sw: sw["controllers"]["nmpc"]["plan"].update(solver="ipopt"),
         r"identify re-plans by Gauss-Newton from the offline plan"),
        (lambda sw: sw["controllers"]["nmpc"]["identify"].update(signal="square"),
         r"swingup\.controllers\.nmpc\.identify\.signal"),
    ],
)
def test_bad_identify_keys_are_one_config_error(refuses_swingup_change, change, match):
    refuses_swingup_change("swingup_double_pendulum_cart_adaptive.yaml", _with_identify(change), match)
