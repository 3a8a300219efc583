"""Honest intervals (issue 13): beside the Gauss-Newton interval, a HAC sandwich one that holds when the model is wrong.

The true plant here is the SRV02 Furuta pendulum with Coulomb friction on the
arm *and* a Stribeck hump (``stiction:arm``): the friction has another shape
at low speed than the fitted model's, which has Coulomb friction only.  The
fitted ``Fc_arm`` then comes out close to the true Coulomb level, 0.01 N m,
but not at it (0.01006-0.01014 N m over ten noise draws), and the
Gauss-Newton interval, which assumes white residuals and a right model, is
too narrow.  Runs are recorded with ``pendid record`` and fitted with
``pendid identify``; every truth value below is one this file plants.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from pendid.cli import main
from pendid.config import config_model, load_config
from pendid.data import load_runs
from pendid.identify import identify
from pendid.report import render_markdown
from tests.diagnose.lab import furuta_spec

TRUE_FC = 0.01  # N m, the planted Coulomb level of the arm
HUMP = {"Fst_arm": 0.003, "vs_arm": 0.1}  # the planted Stribeck excess (30 % of Fc) and velocity


def furuta_config(seed: int, hump: dict | None = HUMP) -> dict:
    """SRV02 at 200 Hz: a 5 s training run (pulses and a PRBS) and a 4 s validation run, 4096-count encoders.

    The diagnosis tests' virtual experiment (:func:`tests.diagnose.lab.furuta_spec`):
    seed 002's nominal preset with ``Bp = 5e-4`` and the arm's friction; the fit
    frees the base parameters and ``Fc_arm`` (started at half its truth) and
    estimates each run's first angles.
    """
    effects = [{"name": "coulomb_friction:arm", "values": {"Fc_arm": TRUE_FC}}]
    if hump:
        effects.append({"name": "stiction:arm", "values": dict(hump)})
    spec = furuta_spec(effects, seed=seed, noise=0.001)
    for run in spec["runs"]:
        run["file"] = f"data/{run['name']}.csv"
    spec["extensions"] = ["coulomb_friction:arm"]
    spec["parameters"]["Fc_arm"] = {"free": True, "value": 0.5 * TRUE_FC}
    return spec


def record(directory: Path, cfg: dict) -> Path:
    """Write the config into ``directory`` and record its runs into ``directory/data`` with ``pendid record``."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "experiment.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    assert main(["record", str(path), "--out", str(directory / "data")]) == 0
    return path


def covers(ci, value) -> bool:
    return ci[0] <= value <= ci[1]


@pytest.mark.slow
def test_misspecified_friction_result_json_and_report_carry_both_intervals(tmp_path, capsys):
    path = record(tmp_path / "lab", furuta_config(seed=1))
    out = tmp_path / "fit"
    assert main(["identify", str(path), "--out", str(out)]) == 0
    doc = json.loads((out / "result.json").read_text())
    assert doc["intervals"]["lead"] == "robust"
    assert set(doc["intervals"]["bandwidth"]) == {"train"}
    for name, p in doc["parameters"].items():
        if p["free"] and p["std"] is not None:
            assert p["ci95"] == p["ci95_robust"] and p["std"] == p["std_robust"], name
    fc = doc["parameters"]["Fc_arm"]
    # measured at this seed: Fc 0.010096, Gauss-Newton [0.010037, 0.010155] (misses 0.01), robust
    # [0.010003, 0.010189] (just misses too: a bias of the wrong shape, not noise), bandwidth 8 samples
    assert abs(fc["value"] - TRUE_FC) < 0.02 * TRUE_FC  # close ...
    assert not covers(fc["ci95_gn"], TRUE_FC)  # ... but outside the Gauss-Newton interval
    assert fc["std_robust"] > 1.2 * fc["std_gn"]  # 1.59 times wider (measured)
    assert fc["ci95_robust"][0] < fc["ci95_gn"][0]
    white = [t["white"] for per in doc["residual_tests"].values() for t in per.values()]
    report = (out / "report.md").read_text()
    assert "| 95 % interval (robust) | 95 % interval (Gauss-Newton) |" in report
    assert ("Intervals flagged" in report) == (not all(white))


@pytest.mark.slow
def test_robust_interval_covers_the_truth_more_often_over_ten_draws(tmp_path):
    """Ten noise draws of the misspecified plant: Gauss-Newton covered Fc = 0.01 once, the robust interval 6 times.

    (Measured with seeds 1-10: robust/Gauss-Newton width 1.3-1.6, bandwidths 5-8 samples.)  The HAC sandwich
    is the variance about the best fit the wrong model can reach: it does not remove the bias of the wrong
    shape (draws 1, 2, 9, 10 lie up to 1.2 robust standard deviations beyond it), it only stops the interval
    from claiming the white-noise precision the residuals do not have.
    """
    gn = robust = 0
    for seed in range(1, 11):
        path = record(tmp_path / f"lab{seed}", furuta_config(seed))
        cfg = load_config(path)
        model = config_model(cfg)
        res = identify(cfg, model, load_runs(cfg, model), jit=False)
        i = res.parameter_names.index("Fc_arm")
        assert res.status == "converged"
        gn += covers(res.ci95_gn[i], TRUE_FC)
        robust += covers(res.ci95_robust[i], TRUE_FC)
    assert gn <= 2 and robust >= 5, (gn, robust)


@pytest.mark.slow
def test_right_model_gives_the_gauss_newton_interval_back(tmp_path):
    """Without the hump the model is right: both intervals cover the truth and agree within 10 % (measured: 1.00)."""
    path = record(tmp_path / "lab", furuta_config(seed=1, hump=None))
    cfg = load_config(path)
    model = config_model(cfg)
    res = identify(cfg, model, load_runs(cfg, model), jit=False)
    i = res.parameter_names.index("Fc_arm")
    assert covers(res.ci95_gn[i], TRUE_FC) and covers(res.ci95_robust[i], TRUE_FC)
    assert res.std_robust[i] == pytest.approx(res.std_gn[i], rel=0.1)
    assert res.interval_lead == "robust" and np.array_equal(res.ci95[i], res.ci95_robust[i])


def test_report_flags_intervals_when_the_residuals_are_not_white():
    """The parameter table puts the lead interval first and marks the Gauss-Newton one when a residual test fails."""
    doc = {
        "model": "furuta", "intervals": {"lead": "robust"},
        "parameters": {"Fc_arm": {"value": 0.0101, "std": 4e-5, "ci95": [0.01002, 0.01018], "ci95_gn": [0.01004, 0.01016],
                                  "ci95_robust": [0.01002, 0.01018], "free": True, "unit": "N m"}},
        "residual_tests": {"train": {"theta": {"white": False}, "alpha": {"white": True}}},
    }
    text = render_markdown(doc, figures=[])
    row = next(line for line in text.splitlines() if line.startswith("| Fc_arm"))
    assert row.index("[0.01002, 0.01018]") < row.index("[0.01004, 0.01016] ⚠")
    assert "Intervals flagged" in text and "train:theta" in text and "train:alpha" not in text
    doc["residual_tests"]["train"]["theta"]["white"] = True
    assert "Intervals flagged" not in render_markdown(doc, figures=[])
