"""A sensor's dead zone, masked (:mod:`pendid.masks`): the fit recovers the truth; unmasked it is biased.

The DFKI simple pendulum (``simple_pendulum``, preset ``dfki``) is recorded
by the virtual lab (4096-count encoder, 0.002 rad of noise, 100 Hz, seed 15)
on two runs of torque pulses and a PRBS.  The test then plants a dead zone
in the recorded files, as the physical cart-pole's angle sensor has one near
1.15 rad: every reading inside [0.10, 0.25] rad is replaced by 0.25 rad (the
sensor sticks at the zone's edge; 24 % and 15 % of the two runs' samples).
J, m_cx and Fv are fitted from the preset's values.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from pendid.cli import main
from pendid.config import config_model, load_config
from pendid.data import load_runs
from pendid.identify import identify
from tests.diagnose.lab import virtual_experiment

#: the planted parameters (those of tests/identify/test_per_run.py, near the DFKI lab's identification)
TRUTH = {"J": 0.065, "m_cx": 0.1, "Fv": 0.05}
#: each run's torque pulses (times s, amplitudes N m)
PULSES = {"a": ([0.5, 2.0], [0.5, -0.6]), "b": ([0.8, 2.5], [-0.5, 0.7])}
#: the planted dead zone of the angle sensor, rad
ZONE = (0.10, 0.25)


def _record(directory: Path, name: str) -> None:
    times, amplitudes = PULSES[name]
    spec = {
        "model": "simple_pendulum", "preset": "dfki",
        "runs": [{"name": name, "file": f"{name}.csv", "initial_state": {"q_dot": 0.0}, "inputs": {"tau": "tau"},
                  "outputs": {"q": "q"}}],
        "record": {
            "seed": 15, "dt": 0.01, "truth": {"parameters": dict(TRUTH)},
            "integration": {"method": "rk4", "substeps": 10},
            "sensors": {"q": {"counts_per_rev": 4096, "noise_std": 0.002}},
            "runs": {name: {"duration": 4.0, "initial_state": {"q": 0.3}, "inputs": {"tau": [
                {"type": "pulses", "times": times, "amplitudes": amplitudes, "width": 0.3},
                {"type": "prbs", "amplitude": 0.1, "clock": 0.05, "order": 6}]}}},
        },
    }
    virtual_experiment(directory / name, spec)
    # the dead zone: readings inside ZONE stick at its upper edge
    frame = pd.read_csv(directory / name / f"{name}.csv", comment="#", skipinitialspace=True)
    q = frame["q"].to_numpy()
    frame["q"] = np.where((q >= ZONE[0]) & (q <= ZONE[1]), ZONE[1], q)
    frame.to_csv(directory / name / "dead_zone.csv", index=False)


@pytest.fixture(scope="module")
def lab(tmp_path_factory) -> Path:
    directory = tmp_path_factory.mktemp("dead_zone")
    for name in PULSES:
        _record(directory, name)
    return directory


def _fit(lab: Path, masked: bool):
    q = {"column": "q", "mask": {"exclude": [list(ZONE)]}} if masked else "q"
    spec = {
        "model": "simple_pendulum", "preset": "dfki",
        "parameters": {name: {"free": True} for name in TRUTH},
        "simulation": {"integrator": "rk4", "substeps": 2},
        "identify": {"max_iterations": 40, "estimate_initial_state": ["q"]},
        "runs": [{"name": name, "file": f"{name}/dead_zone.csv", "role": "train", "initial_state": {"q_dot": 0.0},
                  "inputs": {"tau": "tau"}, "outputs": {"q": q}} for name in PULSES],
    }
    path = lab / f"identify_{'masked' if masked else 'unmasked'}.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    cfg = load_config(path)
    runs = load_runs(cfg, config_model(cfg))
    return identify(cfg, config_model(cfg, runs), runs)


def test_the_planted_dead_zone_covers_a_share_of_each_run(lab):
    for name, share in (("a", 0.244), ("b", 0.152)):  # counted on these recordings
        q = pd.read_csv(lab / name / "dead_zone.csv")["q"].to_numpy()
        assert np.mean(q == ZONE[1]) == pytest.approx(share, abs=0.005)


def test_masked_fit_recovers_the_truth_inside_its_intervals(lab):
    res = _fit(lab, masked=True)
    assert res.status == "converged"
    for name, truth in TRUTH.items():
        low, high = res.ci95[res.parameter_names.index(name)]
        assert low <= truth <= high, (name, truth, low, high)
    # computed: 99.25 % and 99.44 % on the measured samples (the masked ones left out of fit %)
    for name in PULSES:
        assert res.fit["train"][name]["q"] > 99.0


def test_unmasked_fit_is_biased_by_the_dead_zone(lab):
    """Computed on these recordings: J 0.06356 (-2.2 %), m_cx 0.09737 (-2.6 %, its interval
    [0.0950, 0.0997] misses 0.1), Fv 0.0493; fits 86.6 % and 90.1 %; the masked fit's J and m_cx are
    0.06497 and 0.09998, with intervals 30 times narrower."""
    res = _fit(lab, masked=False)
    masked = _fit(lab, masked=True)
    i = res.parameter_names.index("m_cx")
    low, high = res.ci95[i]
    assert not low <= TRUTH["m_cx"] <= high
    assert res.values[i] < 0.985 * TRUTH["m_cx"]
    j = res.parameter_names.index("J")
    assert abs(res.values[j] - TRUTH["J"]) > 4 * abs(masked.values[j] - TRUTH["J"])
    for name in PULSES:
        assert res.fit["train"][name]["q"] < 92.0


def test_identify_writes_its_residual_tests_and_figures_with_masked_samples(lab):
    """The residual correlations take a masked sample as 0 (metrics.measured_residual), so pendid
    identify writes them (before, a NaN residual stopped the command at its residual tests)."""
    _fit(lab, masked=True)  # writes the config
    out = lab / "result_masked"
    assert main(["identify", str(lab / "identify_masked.yaml"), "--out", str(out)]) == 0
    data = json.loads((out / "result.json").read_text())
    for name in PULSES:
        tests = data["residual_tests"][name]["q"]
        assert 0.0 <= tests["auto_outside"] <= 1.0
    assert (out / "correlation_a.png").is_file() and (out / "residuals_a.png").is_file()
    # the masked samples are named in the report
    assert "samples masked as not measured (exclude" in (out / "report.md").read_text()
