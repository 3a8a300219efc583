"""identify.starts and identify.bootstrap: the best of several starts, refits on resamples; the same bits on every backend.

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
from pendid.identify.bootstrap import PIECES, _drawn, resamples
from pendid.identify.multistart import COST_RTOL, optima, start_points
from pendid.identify.parameters import ParameterSet

from tests.paths import CONFIGS, DATASETS

FREE = {"Jp": {"free": True, "lower": 1.0e-5, "upper": 1.7e-3},
        "lp": {"free": True, "lower": 0.01, "upper": 0.337},
        "Bp": {"free": True, "lower": 1.0e-4, "upper": 3.0e-3}}


def _config(folder, name: str, **identify_options):
    """A config of the Furuta training run's first 750 samples, with these identify options."""
    lines = (DATASETS / "furuta_srv02" / "train_pulses.csv").read_text().splitlines()
    (folder / "train.csv").write_text("\n".join(lines[:751]) + "\n")
    doc = yaml.safe_load((CONFIGS / "identify_furuta_srv02.yaml").read_text())
    doc["parameters"] = FREE
    doc["runs"] = [dict(doc["runs"][0], file="train.csv")]
    doc["identify"].update(seed=4, max_iterations=6, **identify_options)
    path = folder / name
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.fixture(scope="module")
def config_path(tmp_path_factory):
    """3 starts."""
    return _config(tmp_path_factory.mktemp("multistart"), "ms.yaml", starts=3)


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


def test_the_report_shows_the_optima(serial):
    from pendid.report.identification import render_markdown

    md = render_markdown(json.loads(serial.to_json()), [])
    section = md.split("## Multi-start", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| ") and not line.startswith("| optimum")]
    assert len(rows) == len(serial.multistart["optima"])
    assert f"start {serial.multistart['best_start']} kept" in section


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


# ----------------------------------------------------------------------------- bootstrap
def test_resamples_are_seeded_draws_with_replacement():
    draws = resamples(3, 50, seed=3)
    assert len(draws) == 50 and all(len(d) == 3 and set(d) <= {0, 1, 2} for d in draws)
    assert any(len(set(d)) < 3 for d in draws)  # with replacement: some draw repeats a run
    assert all(d == sorted(d) for d in draws) and len({tuple(d) for d in draws}) > 1
    assert resamples(3, 50, seed=3) == draws != resamples(3, 50, seed=4)


@pytest.fixture(scope="module")
def bootstrap_path(tmp_path_factory):
    """One start, 3 bootstrap refits over the one run's pieces."""
    return _config(tmp_path_factory.mktemp("bootstrap"), "bs.yaml", bootstrap=3)


def test_bootstrap_intervals_are_the_refits_percentiles_and_the_same_on_two_workers(bootstrap_path):
    serial = _fit(bootstrap_path, Executor())
    bs = serial.bootstrap
    assert serial.multistart is None and bs["resamples"] == 3 and bs["over"].startswith(f"{PIECES} pieces of run")
    assert bs["fitted"] + len(bs["failed"]) == 3 and set(bs["parameters"]) == set(FREE)
    assert set(bs["pieces_fit"]) == set(FREE)
    for name, entry in bs["parameters"].items():
        assert entry["ci95"][0] <= entry["ci95"][1] and entry["std"] >= 0
    from pendid.report.identification import render_markdown

    md = render_markdown(json.loads(serial.to_json()), [])
    section = md.split("## Bootstrap intervals", 1)[1].split("\n## ", 1)[0]
    assert all(f"| {name} |" in section for name in FREE) and "pieces fit" in section
    pooled = _fit(bootstrap_path, Executor(workers=2))
    assert np.array_equal(pooled.values, serial.values)
    assert pooled.bootstrap["parameters"] == bs["parameters"] and pooled.bootstrap["pieces_fit"] == bs["pieces_fit"]


def test_a_resample_draws_runs_and_renames_the_repeats(bootstrap_path):
    cfg = load_config(bootstrap_path)
    model = config_model(cfg)
    runs = load_runs(cfg, model)
    context = (cfg, config_model(cfg, runs), runs, None)
    drawn = _drawn(context, {"over": "segments", "draw": [0, 0, 5]})
    assert [r.name for r in drawn] == ["train_pulses@0#0", "train_pulses@0#1", "train_pulses@0.94#2"]
    assert all(r.role == "train" and r.series == "train_pulses" for r in drawn)
    assert drawn[0].t[0] == drawn[1].t[0] == runs[0].t[0] and drawn[2].t[0] > runs[0].t[0]
    assert sum(r.n_samples for r in _drawn(context, {"over": "segments", "draw": list(range(PIECES))})) \
        == runs[0].n_samples


def test_the_python_api_runs_the_same_starts_in_this_process(config_path, serial):
    import pendid

    cfg = load_config(config_path)
    model = config_model(cfg)
    runs = load_runs(cfg, model)
    result = pendid.identify(config_model(cfg, runs), runs, parameters=FREE, preset=cfg.preset,
                             simulation=cfg.simulation, **cfg.identify.model_dump(exclude={"executor"}))
    assert "in this process" in result.multistart["executor"]
    assert np.array_equal(result.values, serial.values)
    assert result.multistart["optima"] == serial.multistart["optima"]
