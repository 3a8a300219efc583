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


# ------------------------------------------------------------------ the order tests run in (pytest -n 2 --dist loadgroup)
#: test packages whose every test is expensive (a diagnosis: a base fit and refits), run first
EXPENSIVE_PACKAGES = ("tests/diagnose/",)
#: of those, the longest start first: the real QUBE closed-loop diagnoses, the double pendulum's and the shipped
#: Furuta dataset's (per-test CPU, 2026-12-18 at 8bee904: 12-23 s for the QUBE and Furuta ones, 4-24 s each for
#: the double pendulum's, 185 s in all; the other diagnosis tests 0-14 s, the 19 s QUBE runs of
#: test_diverging_base 29 s), so that no worker is left alone with one of them at the end
LONGEST_FIRST = ("::test_qube_planted", "double_pendulum", "::test_shipped_furuta_srv02")


def pytest_configure(config):
    """With ``--dist loadgroup`` keep the collection order below (xdist would put the largest groups first)."""
    if hasattr(config.option, "loadscopereorder"):
        config.option.loadscopereorder = False


def _module_fixture_group(item) -> str | None:
    """The test's module when it uses a module- or class-scoped fixture of its own module or package, else None."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return None
    for defs in info.name2fixturedefs.values():
        d = defs[-1]
        if d.scope in ("module", "class") and d.baseid and item.nodeid.startswith(d.baseid.split("::")[0]):
            return item.nodeid.split("::")[0]
    return None


def pytest_collection_modifyitems(config, items):
    """The expensive tests first, so that the two workers end together; a module's fixtures built on one worker.

    Tests that share a module- (or class-) scoped fixture are put in one
    ``xdist_group`` (their module), so that ``--dist loadgroup`` sends them to
    one worker and the fixture is built once, not on both.  Then the order:
    the diagnosis tests (the :data:`LONGEST_FIRST` of them first), then the
    grouped and ``slow`` tests, then the rest, each in collection order (a
    worker left with the last long test while the other idles is what makes
    a run long).
    """
    for item in items:
        group = _module_fixture_group(item)
        if group is not None and item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(group))

    def tier(item) -> tuple[int, int]:
        if item.nodeid.startswith(EXPENSIVE_PACKAGES):
            first = [k for k, key in enumerate(LONGEST_FIRST) if key in item.nodeid]
            return (0, first[0]) if first else (1, 0)
        if item.get_closest_marker("xdist_group") is not None or item.get_closest_marker("slow") is not None:
            return 2, 0
        return 3, 0

    items.sort(key=tier)  # stable: collection order within a tier
