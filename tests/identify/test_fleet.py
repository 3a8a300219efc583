"""Fleets (``identify.fleet``): every run refitted alone for its own parameters, and the population reported.

Known truth: the DFKI simple pendulum with a torque offset (``input_offset``)
recorded by the virtual lab seven times (the recording of
``tests/identify/test_per_run.py``), each run with the offset this file
plants (:data:`OFFSETS`): 0.01 N m more per run in run order (a drift), except
run 3, which is 0.20 N m (an outlier).  Runs 0-2 train the shared ``J``,
``m_cx``, ``Fv`` with ``u_offset`` per run; runs 3-6 are validation runs; the
fleet refits ``u_offset`` on all seven.  What is asserted comes from the
planted values (each offset inside its run's interval, the outlier found,
the drift's interval holding 0.01 N m per run) or is computed here (bit
equality between backends, the statistics on hand-made numbers).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from pendid.cli import main
from pendid.config import config_model, expand_run_files, load_config
from pendid.data import load_runs
from pendid.errors import ConfigError
from pendid.executor import Executor
from pendid.identify import identify
from pendid.identify.fleet import MAD_SCALE, MEAN_AD_SCALE, Z95, population
from tests.identify.test_per_run import _record_run

#: the planted torque offset of each run, N m: 0.01 N m per run, and run 3 an outlier
OFFSETS = [0.00, 0.01, 0.02, 0.20, 0.04, 0.05, 0.06]
#: the planted drift, N m per run
DRIFT = 0.01
#: each run's torque pulses (times s, amplitudes N m), so that the runs differ beyond their offsets
PULSES = [([0.5 + 0.05 * k, 2.0 + 0.1 * k], [0.5 + 0.02 * k, -0.6 + 0.03 * k]) for k in range(len(OFFSETS))]
NAMES = [f"r{k}" for k in range(len(OFFSETS))]


def fleet_config(**fleet) -> dict:
    """J, m_cx, Fv shared and u_offset per run on r0-r2 (a glob), r3-r6 validation (a glob); the fleet refits u_offset."""
    common = {"initial_state": {"q_dot": 0.0}, "inputs": {"tau": "tau"}, "outputs": {"q": "q"}}
    return {
        "model": "simple_pendulum", "preset": "dfki", "extensions": ["input_offset"],
        "parameters": {"J": {"free": True}, "m_cx": {"free": True}, "Fv": {"free": True},
                       "u_offset": {"free": True, "per_run": True}},
        "simulation": {"integrator": "rk4", "substeps": 2},
        "identify": {"max_iterations": 40, "estimate_initial_state": ["q"],
                     "fleet": {"parameters": ["u_offset"], **fleet}},
        "runs": [{"files": "r[0-2]/r*.csv", "role": "train", **common},
                 {"files": "r[3-6]/r*.csv", "role": "validation", **common}],
    }


def write_config(directory: Path, spec: dict, name: str) -> Path:
    path = directory / name
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def lab(tmp_path_factory) -> Path:
    directory = tmp_path_factory.mktemp("fleet")
    for name, offset, pulses in zip(NAMES, OFFSETS, PULSES):
        _record_run(directory, name, offset, pulses)
    return directory


@pytest.fixture(scope="module")
def fitted(lab):
    """``pendid identify`` of the fleet config (one worker): its result.json."""
    path = write_config(lab, fleet_config(), "fleet.yaml")
    assert main(["identify", str(path), "--out", str(lab / "fit")]) == 0
    return json.loads((lab / "fit" / "result.json").read_text())


def _fit(path: Path, executor: Executor):
    cfg = load_config(path)
    model = config_model(cfg)
    runs = load_runs(cfg, model)
    return identify(cfg, config_model(cfg, runs), runs, executor=executor)


def test_every_run_recovers_its_own_offset_inside_its_interval(fitted):
    fleet = fitted["fleet"]
    assert [m["run"] for m in fleet["members"]] == NAMES
    assert [m["role"] for m in fleet["members"]] == ["train"] * 3 + ["validation"] * 4
    assert fleet["stage1"]["runs"] == NAMES[:3] and set(fleet["stage1"]["shared"]) == {"J", "m_cx", "Fv"}
    for m, truth in zip(fleet["members"], OFFSETS):
        low, high = m["ci95"]["u_offset"]
        assert m["status"] == "converged" and m["used"], m
        assert low <= truth <= high, (m["run"], truth, low, high)
        assert high - low < 0.01  # far narrower than the planted spread
        assert len(m["sha256"]) == 64 and m["file"].endswith(f"{m['run']}.csv")
    assert fleet["not_converged"] == []
    # stage 1 is fitted on the training runs and validated on the others, as any identification
    assert set(fitted["fit"]["train"]) == set(NAMES[:3]) and set(fitted["fit"]["validation"]) == set(NAMES[3:])


def test_a_training_runs_refit_is_its_joint_fit(fitted):
    """With the shared parameters fixed at the joint optimum, a training run's own optimum is its joint-fit value."""
    joint = fitted["parameters"]["u_offset"]["per_run"]
    for m in fitted["fleet"]["members"][:3]:
        assert m["values"]["u_offset"] == pytest.approx(joint[m["run"]]["value"], abs=0.01 * m["std"]["u_offset"])


def test_the_outlier_is_found_and_the_drift_measured(fitted):
    pop = fitted["fleet"]["population"]["u_offset"]
    assert pop["runs"] == 7 and pop["outlying"] == ["r3"]
    z = {m["run"]: m["robust_z"]["u_offset"] for m in fitted["fleet"]["members"]}
    assert z["r3"] > 3.5 and all(abs(v) < 3.5 for k, v in z.items() if k != "r3")
    assert [m["outlying"] for m in fitted["fleet"]["members"]] == [[], [], [], ["u_offset"], [], [], []]
    drift = pop["drift"]
    assert drift["runs"] == 6 and drift["significant"] is True
    assert drift["ci95"][0] <= DRIFT <= drift["ci95"][1], drift
    # the outlier makes the runs differ by far more than their intervals allow
    assert pop["heterogeneity"]["dof"] == 6 and pop["heterogeneity"]["p_value"] < 1e-6


def test_the_report_and_the_figure_show_the_fleet(lab, fitted):
    report = (lab / "fit" / "report.md").read_text()
    section = report.split("## Fleet", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| ") and line.split("|")[2].strip() in NAMES]
    assert len(rows) == 7 and "| u_offset [N m] | 7 |" in section and "| r3 |" in section
    assert "7 of 7 refits converged" in section and "significant" in section
    assert "| 3 | r3 | validation | converged | 0.2" in section
    assert "fleet.png" in fitted["figures"] and (lab / "fit" / "fleet.png").stat().st_size > 10_000
    assert main(["report", str(lab / "fit")]) == 0  # re-rendered from result.json
    from pendid.identify.fleet import fleet_summary_lines

    head, line = fleet_summary_lines(fitted)
    assert head == "fleet: 7 runs refitted alone, 7 converged"
    assert "outlying: r3;" in line and line.endswith("(significant)")


def test_two_workers_give_the_same_bits(lab, fitted):
    path = lab / "fleet.yaml"
    serial, pooled = _fit(path, Executor()), _fit(path, Executor(workers=2))
    assert np.array_equal(serial.values, pooled.values)
    assert serial.fleet["members"] == pooled.fleet["members"]
    assert serial.fleet["population"] == pooled.fleet["population"]
    assert [m["values"] for m in serial.fleet["members"]] == [m["values"] for m in fitted["fleet"]["members"]]
    assert "2 worker processes" in pooled.fleet["executor"]


def test_the_python_api_runs_the_same_fleet_in_this_process(lab, fitted):
    import pendid

    cfg = load_config(lab / "fleet.yaml")
    model = config_model(cfg)
    runs = load_runs(cfg, model)
    result = pendid.identify(config_model(cfg, runs), runs, parameters=fleet_config()["parameters"], preset="dfki",
                             simulation=cfg.simulation, **cfg.identify.model_dump(exclude={"executor"}))
    assert [m["values"] for m in result.fleet["members"]] == [m["values"] for m in fitted["fleet"]["members"]]
    with pytest.raises(ConfigError, match="^identify.fleet.parameters: 'J' is refitted on each run, which needs"):
        pendid.identify(config_model(cfg, runs), runs, parameters={"m_cx": {"free": True}}, preset="dfki",
                        fleet={"parameters": ["J"]})


@pytest.mark.slow
def test_a_dask_local_cluster_gives_the_same_bits(lab, fitted):
    pytest.importorskip("distributed")
    clustered = _fit(lab / "fleet.yaml", Executor(workers=2, scheduler="local"))
    assert [m["values"] for m in clustered.fleet["members"]] == [m["values"] for m in fitted["fleet"]["members"]]
    assert [m["ci95"] for m in clustered.fleet["members"]] == [m["ci95"] for m in fitted["fleet"]["members"]]


def test_a_run_whose_refit_fails_is_named_and_left_out(lab):
    """One iteration cannot converge: every refit stops at its limit; the fleet reports each and goes on."""
    spec = fleet_config()
    spec["identify"]["max_iterations"] = 1
    result = _fit(write_config(lab, spec, "one_iteration.yaml"), Executor())
    fleet = result.fleet
    assert fleet["not_converged"] == NAMES and all(not m["used"] for m in fleet["members"])
    assert fleet["population"]["u_offset"]["runs"] == 0 and fleet["population"]["u_offset"]["mean"] is None
    assert sum("fleet: run r" in w and "left out of the population" in w for w in result.warnings) == 7


def test_a_split_runs_pieces_are_one_member(lab, fitted):
    """``split: 2.0`` cuts each 4 s run in two pieces, each from its own initial state: still one member per run."""
    spec = fleet_config()
    spec["identify"]["estimate_initial_state"] = ["q", "q_dot"]  # each piece starts from its own estimated state
    for entry in spec["runs"]:
        entry["split"] = 2.0
    result = _fit(write_config(lab, spec, "split.yaml"), Executor())
    members = result.fleet["members"]
    assert [m["run"] for m in members] == NAMES
    assert [m["samples"] for m in members] == [m["samples"] for m in fitted["fleet"]["members"]]
    for m, truth in zip(members, OFFSETS):
        low, high = m["ci95"]["u_offset"]
        assert m["used"] and low <= truth <= high, (m["run"], truth, low, high)
    assert result.fleet["population"]["u_offset"]["outlying"] == ["r3"]


# ------------------------------------------------------------------------------- the statistics alone
def test_population_statistics_on_hand_made_numbers():
    x = [1.0, 2.0, 3.0, 4.0, 100.0]
    pop = population(range(5), x, [0.5] * 5, 3.5)
    assert pop["median"] == 3.0 and pop["mean"] == 22.0 and pop["std"] == pytest.approx(np.std(x, ddof=1))
    assert pop["robust_spread"] == pytest.approx(MAD_SCALE * 1.0)  # |x - 3| = 2, 1, 0, 1, 97: MAD 1
    assert pop["outlying"] == [4] and pop["robust_z"][4] == pytest.approx(97 / MAD_SCALE)
    # the drift of the four others: exactly 1 per run, no residual
    assert pop["drift"]["slope"] == pytest.approx(1.0) and pop["drift"]["ci95"] == pytest.approx([1.0, 1.0])
    w = 1 / (0.5 / Z95) ** 2
    q = w * sum((v - np.mean(x)) ** 2 for v in x)
    assert pop["heterogeneity"]["q"] == pytest.approx(q) and pop["heterogeneity"]["dof"] == 4


def test_a_zero_mad_falls_back_to_the_mean_absolute_deviation():
    pop = population(range(5), [2.0, 2.0, 2.0, 2.0, 3.0], [None] * 5, 3.5)
    assert pop["robust_spread"] == pytest.approx(MEAN_AD_SCALE * 0.2)
    assert pop["outlying"] == [4] and pop["heterogeneity"] is None  # no intervals: no Q


def test_drift_needs_three_runs_and_a_flat_fleet_has_none():
    assert population([0, 1], [1.0, 2.0], [0.1, 0.1], 3.5)["drift"]["slope"] is None
    flat = population(range(6), [1.0, 1.2, 0.9, 1.1, 1.0, 0.95], [0.2] * 6, 3.5)["drift"]
    assert flat["significant"] is False and flat["ci95"][0] < 0 < flat["ci95"][1]
    assert population([], [], [], 3.5)["mean"] is None


# ------------------------------------------------------------------------------- runs from a glob; bad input
def test_a_glob_gives_one_run_per_file_in_natural_order(tmp_path):
    from pendid.config import RunConfig

    for k in (10, 2, 1):
        (tmp_path / f"Experiment-{k}.csv").write_text("t,u\n")
    rc = RunConfig(files="Experiment-*.csv", inputs={"tau": "u"}, outputs={"q": "q"})
    runs = expand_run_files([rc], tmp_path, "x.yaml")
    assert [r.file for r in runs] == ["Experiment-1.csv", "Experiment-2.csv", "Experiment-10.csv"]
    assert [r.display_name for r in runs] == ["Experiment-1", "Experiment-2", "Experiment-10"]
    assert all(r.files is None for r in runs)


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda s: s["runs"][0].update(files="nothing/*.csv"),
         "runs[0].files: 'nothing/*.csv' matches no file in"),
        (lambda s: s["runs"][0].update(file="r0/r0.csv"), "runs[0]: expected file (one CSV) or files (a glob "
                                                          "pattern), found both"),
        (lambda s: s["runs"][0].update(name="x"), "runs[0]: the runs of files: are named by their file stems"),
        (lambda s: s["identify"]["fleet"].update(parameters=["Jp"]),
         "identify.fleet.parameters: model has no parameter 'Jp'"),
        (lambda s: s["identify"]["fleet"].update(parameters=["m_cx", "m_cx"]),
         "identify.fleet.parameters: a parameter is named twice"),
        (lambda s: s["parameters"].pop("Fv") and s["identify"]["fleet"].update(parameters=["Fv"]),
         "identify.fleet.parameters: 'Fv' is refitted on each run, which needs parameters.Fv.free: true (found fixed)"),
        (lambda s: s["identify"]["fleet"].update(outlier_z=0), "identify.fleet.outlier_z: Input should be greater"),
        (lambda s: s["identify"]["fleet"].pop("parameters"), "identify.fleet.parameters: required key missing"),
    ],
)
def test_bad_fleet_input_is_one_line(lab, capsys, change, message):
    spec = fleet_config()
    change(spec)
    path = write_config(lab, spec, "bad.yaml")
    assert main(["identify", str(path), "--out", str(lab / "bad")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err, err
    assert not (lab / "bad").exists()


def test_the_statistics_constants_are_the_normal_ones():
    from scipy import stats

    assert MAD_SCALE == pytest.approx(1 / stats.norm.ppf(0.75), rel=1e-12)
    assert MEAN_AD_SCALE == pytest.approx(math.sqrt(math.pi / 2), rel=1e-12)
    assert Z95 == pytest.approx(stats.norm.ppf(0.975), rel=1e-12)
