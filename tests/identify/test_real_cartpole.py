"""The physical cart-pole (../shared/data/cartpole_physical), identified by the shipped config.

``configs/identify_cartpole_physical.yaml``: six swing-ups train, three
validate; the angle sensor's dead zone and its held readings are masked, and
every run is fitted in 0.5 s pieces from estimated initial states (the config's
header says why).  Skipped when ../shared/data is absent (a fresh clone
without the shared data).
"""

from __future__ import annotations

import numpy as np
import pytest

from pendid.config import config_model, load_config
from pendid.data import load_runs
from pendid.identify import identify

from tests.paths import CONFIGS, SHARED_DATA

SHARED = SHARED_DATA / "cartpole_physical"
CONFIG = CONFIGS / "identify_cartpole_physical.yaml"

pytestmark = [
    pytest.mark.shared,
    pytest.mark.skipif(not SHARED.is_dir(),
                       reason="../shared/data/cartpole_physical not present (fresh clone without the shared data)"),
]


def _experiment():
    cfg = load_config(CONFIG)
    runs = load_runs(cfg, config_model(cfg))
    return cfg, config_model(cfg, runs), runs


@pytest.fixture(scope="module")
def result():
    cfg, model, runs = _experiment()
    return identify(cfg, model, runs)


def test_the_dead_zone_and_held_readings_are_masked():
    _, model, runs = _experiment()
    theta = model.output_index("theta")
    masked = sum(int(np.isnan(r.y[:, theta]).sum()) for r in runs)
    # no reading inside [1.10, 1.20] rad (the dead zone near 1.15 rad) is left, on any branch of the unwrapped angle
    for run in runs:
        wrapped = np.angle(np.exp(1j * run.y[:, theta]))
        kept = np.isfinite(wrapped)
        assert not np.any((wrapped[kept] >= 1.10) & (wrapped[kept] <= 1.20)), run.name
    # counted on these files: 85 file samples masked, 108 samples of the 20 ms grid (one interpolated
    # from a masked sample is not measured either); the cart position is never masked
    assert masked == 108
    assert all(np.all(np.isfinite(r.y[:, model.output_index("x")])) for r in runs)


def test_the_fit_converges_and_validates(result):
    """Measured with this config (README, "Real recordings"): Gauss-Newton converges in 7 iterations;
    validation fits over the 0.5 s pieces x 90.3-91.2 %, theta 98.0-98.4 %; u_max 4.54 +- 0.15 N,
    M_fric 7.91 +- 0.27 N s/m.  From the lab's nominal values (u_max 6.21 N, M_fric 6.34 N s/m) the
    same validation pieces fit x at 8-34 % and theta at 79-86 % (result.json, initial_fit)."""
    assert result.status == "converged"
    for run, fits in result.fit["validation"].items():
        assert fits["x"] > 89.0, (run, fits)
        assert fits["theta"] > 97.0, (run, fits)
    u_max = result.values[result.parameter_names.index("u_max")]
    M_fric = result.values[result.parameter_names.index("M_fric")]
    # the steady cart speed per unit command, u_max / M_fric, is what the runs fix best (computed: 0.573 m/s)
    assert 0.55 < u_max / M_fric < 0.60
    assert 4.0 < u_max < 5.2


def test_whole_runs_cannot_be_joined_by_multiple_shooting_and_the_solver_says_why():
    """The same runs unsplit, by multiple shooting over 0.5 s segments: every step diverges from the
    first iteration on, because the balanced pole's linearised continuity multiplies a state error by
    about 23 per segment (computed: 1.2e7 over train_0)."""
    cfg = load_config(CONFIG)
    options = cfg.identify.model_copy(update={"shooting": "multiple", "segment_length": 0.5, "max_iterations": 5,
                                              "estimate_initial_state": []})
    cfg_whole = cfg.model_copy(update={"identify": options,
                                       "runs": [r.model_copy(update={"split": None}) for r in cfg.runs[:2]]})
    runs = load_runs(cfg_whole, config_model(cfg_whole))
    res = identify(cfg_whole, config_model(cfg_whole, runs), runs)
    assert res.status != "converged"
    assert "the linearised continuity multiplies a state error by" in res.message
    assert "split" in res.message
    factor = float(res.message.split("state error by ")[1].split()[0])
    assert factor > 1e5
