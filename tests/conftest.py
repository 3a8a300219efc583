"""Fixtures every test package shares, built once per test run (per xdist worker with ``-n``).

The base models are shared already: :func:`pendid.models.get_model` builds each rig once and
the functions compiled from a model (discrete step, rollout, identification problem,
sensitivities) are kept on that model object, so every test that uses ``get_model(name)``
reuses them.  What a test must not change is handed out here read-only.
"""

from __future__ import annotations

import pytest

from pendid.config import config_model, load_config
from pendid.data import load_runs

from tests.paths import CONFIGS


@pytest.fixture(scope="session")
def shipped_experiment():
    """``load(name)`` -> ``(cfg, model, runs)`` of ``configs/<name>``, loaded once per test run.

    The runs are shared between tests: read them, do not change them.
    """
    loaded: dict[str, tuple] = {}

    def load(name: str):
        if name not in loaded:
            cfg = load_config(CONFIGS / name)
            model = config_model(cfg)
            loaded[name] = (cfg, model, load_runs(cfg, model))
        return loaded[name]

    return load
