"""identify.starts: space-filling starts, the best kept, the optima reported; the same bits on every backend.

The fits are of the shipped Furuta virtual-lab training run
(datasets/furuta_srv02/train_pulses.csv), cut to its first 1.5 s (750
samples) and with three free parameters and a few iterations, so that
each start costs little; what is asserted is computed here (the best of
the starts' costs, bit equality between backends), not published.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import yaml

from pendid.config import config_model, load_config
from pendid.data import load_runs
from pendid.errors import ConfigError
from pendid.executor import Executor
from pendid.identify import identify
from pendid.identify.multistart import COST_RTOL, optima, start_points
from pendid.identify.parameters import ParameterSet

from tests.paths import CONFIGS, DATASETS

FREE = {"Jp": {"free": True, "lower": 1.0e-5, "upper": 1.7e-3},
        "lp": {"free": True, "lower": 0.01, "upper": 0.337},
        "Bp": {"free": True, "lower": 1.0e-4, "upper": 3.0e-3}}


@pytest.fixture(scope="module")
def config_path(tmp_path_factory):
    """A 3-start config of the Furuta training run's first 750 samples."""
    folder = tmp_path_factory.mktemp("multistart")
    lines = (DATASETS / "furuta_srv02" / "train_pulses.csv").read_text().splitlines()
    (folder / "train.csv").write_text("\n".join(lines[:751]) + "\n")
    doc = yaml.safe_load((CONFIGS / "identify_furuta_srv02.yaml").read_text())
    doc["parameters"] = FREE
    doc["runs"] = [dict(doc["runs"][0], file="train.csv")]
    doc["identify"].update(starts=3, seed=4, max_iterations=6)
    path = folder / "ms.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def _fit(path, executor):
    cfg = load_config(path)
    model = config_model(cfg)
    runs = load_runs(cfg, model)
    return identify(cfg, config_model(cfg, runs), runs, executor=executor)


@pytest.fixture(scope="module")
def serial(config_path):
    return _fit(config_path, Executor())


def test_starts_are_the_config_start_then_a_hypercube_inside_the_bounds(config_path):
    cfg = load_config(config_path)
    params = ParameterSet.build(config_model(cfg), parameters=cfg.parameters, preset=cfg.preset)
    pts = start_points(params, 5, seed=4)
    idx = params.free_index
    assert np.array_equal(pts[0], params.values[idx])
    lo, hi = params.lower[idx], params.upper[idx]
    assert np.all((pts[1:] > lo) & (pts[1:] < hi))
    # Latin hypercube: each parameter's 4 points fall in 4 different quarters of its range
    strata = np.floor((pts[1:] - lo) / (hi - lo) * 4).astype(int)
    assert all(sorted(col) == [0, 1, 2, 3] for col in strata.T)
    assert np.array_equal(pts, start_points(params, 5, seed=4))
    assert not np.array_equal(pts[1:], start_points(params, 5, seed=5)[1:])


def test_a_start_needs_finite_bounds(config_path):
    cfg = load_config(config_path)
    params = ParameterSet.build(config_model(cfg), parameters=cfg.parameters, preset=cfg.preset)
    upper = params.upper.copy()
    upper[params.free_index[0]] = np.inf  # a model bound may be open (a config's may not)
    params = dataclasses.replace(params, upper=upper)
    with pytest.raises(ConfigError, match=f"identify.starts: parameters.{params.free[0]}: multi-start needs finite lower and upper"):
        start_points(params, 3, seed=0)


def test_optima_group_starts_by_cost_and_parameters():
    idx, scale = np.array([0, 1]), np.array([1.0, 2.0])
    fits = [{"start": 0, "cost": 2.0, "values": np.array([1.0, 2.0])},
            {"start": 1, "cost": 1.0, "values": np.array([3.0, 2.0])},
            {"start": 2, "cost": 2.0 * (1 + COST_RTOL / 2), "values": np.array([1.0, 2.0 + 1e-4])},
            {"start": 3, "cost": 2.0, "values": np.array([1.5, 2.0])},  # same cost, other parameters
            {"start": 4, "cost": float("nan"), "values": None}]
    groups = optima(fits, idx, scale)
    assert [g["starts"] for g in groups] == [[1], [0, 2], [3]]


def test_the_best_start_is_kept_and_the_spread_reported(serial):
    ms = serial.multistart
    costs = [f["cost"] for f in ms["fits"]]
    assert ms["starts"] == 3 and len(costs) == 3
    best = min(range(3), key=lambda k: (costs[k], k))
    assert ms["best_start"] == best and serial.cost == costs[best] == ms["best_cost"]
    assert ms["reached_best"] == sum(abs(c - costs[best]) <= COST_RTOL * costs[best] for c in costs)
    assert sorted(s for o in ms["optima"] for s in o["starts"]) == [0, 1, 2]
    assert set(ms["optima"][0]["parameters"]) == set(FREE)
    assert json.loads(serial.to_json())["multistart"]["best_start"] == best


def test_start_0_is_the_single_fit(config_path, serial):
    cfg = load_config(config_path)
    single_cfg = cfg.model_copy(update={"identify": cfg.identify.model_copy(update={"starts": 1})})
    model = config_model(cfg)
    runs = load_runs(cfg, model)
    single = identify(single_cfg, config_model(cfg, runs), runs)
    assert single.multistart is None
    first = serial.multistart["fits"][0]
    assert first["initial"] == {n: float(v) for n, v in zip(single.parameter_names, single.initial) if n in FREE}
    assert first["cost"] == single.cost


def test_two_workers_give_the_same_bits(config_path, serial):
    pooled = _fit(config_path, Executor(workers=2))
    assert np.array_equal(pooled.values, serial.values)
    assert [f["cost"] for f in pooled.multistart["fits"]] == [f["cost"] for f in serial.multistart["fits"]]
    assert pooled.multistart["optima"] == serial.multistart["optima"]


@pytest.mark.slow
def test_a_dask_local_cluster_gives_the_same_bits(config_path, serial):
    pytest.importorskip("distributed")
    clustered = _fit(config_path, Executor(workers=2, scheduler="local"))
    assert np.array_equal(clustered.values, serial.values)
    assert [f["cost"] for f in clustered.multistart["fits"]] == [f["cost"] for f in serial.multistart["fits"]]
