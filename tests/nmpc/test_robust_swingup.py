"""Seed 001's double swing-up on a plant that is not the model (issue #18).

The robustness grid itself (the true plant's m1 ... Kref off by +-10 %) is
``scripts/bench_swingup.py --parts double``; these tests check its pieces.
"""

from __future__ import annotations

import numpy as np
import pytest

from pendid.config import load_config
from pendid.nmpc import parse_swingup_config, setup_swingup

from tests.paths import CONFIGS


@pytest.fixture(scope="module")
def double_config():
    cfg = load_config(CONFIGS / "swingup_double_pendulum_cart.yaml")
    return cfg, parse_swingup_config(cfg)


def test_plant_scale_changes_the_true_plant_and_not_the_controller(double_config):
    """plant_scale multiplies the true plant's values; the controller keeps the preset's (m2 = 0.21 kg, seed 001)."""
    cfg, sw = double_config
    nominal = setup_swingup(cfg, sw)
    off = setup_swingup(cfg, sw, plant_scale={"m2": 1.1, "Kdm": 0.9})
    for name, factor in (("m2", 1.1), ("Kdm", 0.9), ("m1", 1.0)):
        i = off.plant.model.parameter_index(name)
        assert off.plant.p[i] == pytest.approx(factor * nominal.plant.p[i], rel=1e-12)
    np.testing.assert_array_equal(off.p, nominal.p)
    assert nominal.p[nominal.model.parameter_index("m2")] == pytest.approx(0.21)
