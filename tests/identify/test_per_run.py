"""Parameters fitted per run (issue 12, ``per_run: true``): an input offset that differs between experiments.

The DFKI simple pendulum (``simple_pendulum``, preset ``dfki``) with the
effect ``input_offset`` is recorded by the virtual lab (:mod:`pendid.record`,
4096-count encoder with 0.002 rad of noise, 100 Hz) four times, each run with
its own torque offset, the value this file plants (:data:`OFFSETS`): three
training runs and one validation run.  Fitted with ``u_offset`` per run, each
run's true offset lies inside its own 95 % interval; fitted with one shared
offset, the same data fit measurably worse (the numbers are in the tests).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from pendid.cli import main
from pendid.config import config_model, load_config
from pendid.data import load_runs
from pendid.errors import ConfigError
from pendid.identify import identify
from tests.diagnose.lab import virtual_experiment

#: the planted torque offset of each run, N m (the DFKI lab identified -0.076 N m on its rig)
OFFSETS = {"a": 0.03, "b": -0.05, "c": 0.08, "v": 0.02}
#: the planted shared parameters (pendulum_spec's truth, near the lab's identification)
TRUTH = {"J": 0.065, "m_cx": 0.1, "Fv": 0.05}
#: each run's torque pulses (times s, amplitudes N m), so that the runs differ beyond their offsets
PULSES = {"a": ([0.5, 2.0], [0.5, -0.6]), "b": ([0.8, 2.5], [-0.5, 0.7]), "c": ([0.4, 1.8], [0.6, 0.4]),
          "v": ([0.8], [0.7])}
#: a run the result never saw (for --params): its offset is not in the result
UNSEEN = ("w", -0.03)


def _run_entry(name: str, role: str) -> dict:
    return {"name": name, "file": f"{name}/{name}.csv", "role": role, "initial_state": {"q_dot": 0.0},
            "inputs": {"tau": "tau"}, "outputs": {"q": "q"}}


def _record_run(directory: Path, name: str, offset: float, pulses) -> None:
    """One run of the true plant with torque offset ``offset``, recorded into ``directory/name/name.csv``."""
    times, amplitudes = pulses
    spec = {
        "model": "simple_pendulum", "preset": "dfki", "extensions": ["input_offset"],
        "runs": [{**_run_entry(name, "train"), "file": f"{name}.csv"}],
        "record": {
            "seed": 12, "dt": 0.01,
            "truth": {"parameters": dict(TRUTH),
                      "effects": [{"name": "input_offset", "values": {"u_offset": offset}}]},
            "integration": {"method": "rk4", "substeps": 10},
            "sensors": {"q": {"counts_per_rev": 4096, "noise_std": 0.002}},
            "runs": {name: {"duration": 4.0, "initial_state": {"q": 0.3}, "inputs": {"tau": [
                {"type": "pulses", "times": times, "amplitudes": amplitudes, "width": 0.3},
                {"type": "prbs", "amplitude": 0.1, "clock": 0.05, "order": 6}]}}},
        },
    }
    virtual_experiment(directory / name, spec)


def identify_config(per_run: bool = True, runs=("a", "b", "c", "v"), **offset_spec) -> dict:
    """The identification config: J, m_cx, Fv shared, ``u_offset`` per run (or shared), started at 0."""
    return {
        "model": "simple_pendulum", "preset": "dfki", "extensions": ["input_offset"],
        "parameters": {"J": {"free": True}, "m_cx": {"free": True}, "Fv": {"free": True},
                       "u_offset": {"free": True, "per_run": per_run, **offset_spec}},
        "simulation": {"integrator": "rk4", "substeps": 2},
        "identify": {"max_iterations": 40, "estimate_initial_state": ["q"]},
        "runs": [_run_entry(n, "validation" if n == "v" else "train") for n in runs],
    }


def write_config(directory: Path, spec: dict, name: str = "identify.yaml") -> Path:
    path = directory / name
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def lab(tmp_path_factory) -> Path:
    """The four recorded runs (and an unseen fifth), each with its own offset, in one folder."""
    directory = tmp_path_factory.mktemp("per_run")
    for name, offset in OFFSETS.items():
        _record_run(directory, name, offset, PULSES[name])
    _record_run(directory, UNSEEN[0], UNSEEN[1], ([1.0, 2.2], [0.6, -0.5]))
    return directory


@pytest.fixture(scope="module")
def fitted(lab):
    """``pendid identify`` of the per-run config: its result.json."""
    path = write_config(lab, identify_config(per_run=True))
    assert main(["identify", str(path), "--out", str(lab / "fit")]) == 0
    return json.loads((lab / "fit" / "result.json").read_text())


def _fit(lab: Path, per_run: bool):
    cfg = load_config(write_config(lab, identify_config(per_run=per_run), f"identify_{per_run}.yaml"))
    model = config_model(cfg)
    runs = load_runs(cfg, model)
    return identify(cfg, config_model(cfg, runs), runs)


def test_each_run_recovers_its_own_offset_inside_its_interval(fitted):
    entry = fitted["parameters"]["u_offset"]
    per = entry["per_run"]
    assert set(per) == set(OFFSETS)
    for name, truth in OFFSETS.items():
        low, high = per[name]["ci95"]
        assert low <= truth <= high, (name, truth, low, high)
        assert per[name]["role"] == ("validation" if name == "v" else "train")
        assert len(per[name]["sha256"]) == 64 and per[name]["file"].endswith(f"{name}.csv")
        # each interval is far narrower than the spread of the planted offsets (0.13 N m)
        assert high - low < 0.01
    # the parameter's one value is the mean of the training runs' values
    train = [per[n]["value"] for n in ("a", "b", "c")]
    assert entry["value"] == pytest.approx(np.mean(train), rel=1e-12)
    assert entry["value_is"] == "mean over the training runs"
    for name, truth in TRUTH.items():
        low, high = fitted["parameters"][name]["ci95"]
        assert low <= truth <= high, (name, truth, low, high)
    assert fitted["correlation"]["parameters"] == ["J", "m_cx", "Fv", "u_offset[a]", "u_offset[b]", "u_offset[c]"]


def test_a_shared_offset_fits_the_same_runs_measurably_worse(lab, fitted):
    """Computed on these recordings: per run, a, b, c and v fit at 99.2, 99.4, 99.1 and 99.4 %; with one
    shared offset (0.0166 N m) at 94.0, 77.7, 73.8 and 97.5 %, and J comes out 4 % low (0.0621 kg m^2)."""
    shared = _fit(lab, per_run=False)
    per_run = fitted["fit"]
    for role, runs in (("train", "abc"), ("validation", "v")):
        for name in runs:
            assert per_run[role][name]["q"] > 99.0, (name, per_run[role][name])
            assert shared.fit[role][name]["q"] < per_run[role][name]["q"] - 1.0, (name, shared.fit[role][name])
    assert max(shared.fit["train"][n]["q"] for n in "bc") < 80.0
    assert shared.per_run == {}
    low, high = shared.ci95[shared.parameter_names.index("u_offset")]
    assert not all(low <= OFFSETS[n] <= high for n in "abc")  # one value cannot hold three offsets


def test_python_result_gives_each_runs_value(lab):
    result = _fit(lab, per_run=True)
    for name, truth in OFFSETS.items():
        assert result.value("u_offset", run=name) == pytest.approx(truth, abs=0.005)
        i = result.parameter_names.index("u_offset")
        assert result.run(name).parameters[i] == result.value("u_offset", run=name)
    table = result.per_run_dataframe()
    assert list(table.loc["u_offset"].index) == ["a", "b", "c", "v"]
    assert (table["role"] == ["train", "train", "train", "validation"]).all()
    assert "[b]" in result.summary()


def test_report_shows_each_runs_value(lab, fitted):
    report = (lab / "fit" / "report.md").read_text()
    for name in OFFSETS:
        assert f"| u_offset [{name}] |" in report
    assert main(["report", str(lab / "fit")]) == 0  # re-rendered from result.json


def test_simulate_with_params_uses_the_runs_own_value_or_the_mean(lab, fitted, capsys):
    """A seen run (same data file, another name) takes its own value; an unseen run the mean.

    Computed: ``pendid simulate`` of run b (renamed) from the data's initial state fits at 99.4 % with its
    own offset (from its estimated initial state and the mean offset it fits at 76.4 %); the unseen run w
    (planted -0.03 N m) with the mean, 0.0200 N m, at 87.4 %.
    """
    spec = identify_config(per_run=False, runs=("b", UNSEEN[0]))
    spec["runs"][0]["name"] = "b_again"  # the same recording under another name
    path = write_config(lab, spec, "simulate.yaml")
    assert main(["simulate", str(path), "--out", str(lab / "sim"), "--params", str(lab / "fit" / "result.json")]) == 0
    summary = json.loads((lab / "sim" / "simulate.json").read_text())
    per = fitted["parameters"]["u_offset"]
    seen = summary["runs"]["b_again"]["per_run_parameters"]["u_offset"]
    assert seen["value"] == per["per_run"]["b"]["value"] and "run b" in seen["from"]
    unseen = summary["runs"][UNSEEN[0]]["per_run_parameters"]["u_offset"]
    assert unseen["value"] == per["value"] and "mean" in unseen["from"]
    assert summary["runs"][UNSEEN[0]]["fit_percent"]["q"] < 95.0
    assert summary["runs"]["b_again"]["fit_percent"]["q"] > 99.0
    assert summary["parameters"]["u_offset"] == per["value"]


@pytest.mark.parametrize(
    "spec, message",
    [
        ({"per_run": True}, "parameters.u_offset.per_run: a fixed parameter has one value for every run"),
        ({"per_run": True, "free": False, "tie": "J"}, "parameters.u_offset.per_run: a tied parameter follows 'J'"),
    ],
)
def test_per_run_on_a_fixed_or_tied_parameter_is_one_line(lab, capsys, spec, message):
    cfg = identify_config()
    cfg["parameters"]["u_offset"] = spec
    path = write_config(lab, cfg, "bad.yaml")
    assert main(["identify", str(path), "--out", str(lab / "bad")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err
    assert not (lab / "bad").exists()


def test_per_run_with_one_training_run_is_one_line(lab, capsys):
    path = write_config(lab, identify_config(runs=("a", "v")), "one.yaml")
    assert main(["identify", str(path), "--out", str(lab / "one")]) == 2
    err = capsys.readouterr().err.strip()
    assert "parameters.u_offset.per_run: one value per training run needs at least two training runs, found 1 (a)" in err
    assert "\n" not in err
    assert not (lab / "one").exists()


def test_python_api_refuses_the_same(lab):
    """The API path (no config file): the same checks in :class:`ParameterSet` and :class:`Problem`."""
    import pendid

    cfg = load_config(write_config(lab, identify_config(per_run=False), "api.yaml"))
    model = config_model(cfg)
    runs = load_runs(cfg, model)
    free = {"J": {"free": True}}
    with pytest.raises(ConfigError, match=r"parameters.u_offset.per_run: a fixed parameter"):
        pendid.identify(model, runs, parameters={**free, "u_offset": {"per_run": True}})
    with pytest.raises(ConfigError, match=r"at least two training runs, found 1 \(a\)"):
        pendid.identify(model, [r for r in runs if r.name in ("a", "v")],
                        parameters={**free, "u_offset": {"free": True, "per_run": True}})
    with pytest.raises(ConfigError, match=r"initial states are estimated per run with identify.estimate_initial_state"):
        pendid.identify(model, runs, parameters={"q": {"free": True, "per_run": True}})
    assert math.isfinite(pendid.identify(model, runs, free=["u_offset"], parameters={
        "u_offset": {"per_run": True}}).value("u_offset", run="c"))


def _problem(lab: Path, **options):
    """The per-run problem of these runs (:class:`pendid.identify.Problem`) and its estimate."""
    from pendid.identify import Identifier

    spec = identify_config(per_run=True)
    spec["identify"].update(options)
    cfg = load_config(write_config(lab, spec, "problem.yaml"))
    model = config_model(cfg)
    runs = load_runs(cfg, model)
    est = Identifier(config_model(cfg, runs), parameters=cfg.parameters, preset=cfg.preset, effects=cfg.extensions,
                     options=cfg.identify, simulation=cfg.simulation)
    return est.fit(runs)


def _central_difference(prob, z, k: int, step: float = 1e-6):
    dz = np.zeros(prob.n_z)
    dz[k] = step
    hi, lo = prob.evaluate(z + dz), prob.evaluate(z - dz)
    return (hi.r - lo.r) / (2 * step), (hi.defects - lo.defects) / (2 * step)


def test_a_copys_jacobian_column_is_its_runs_alone(lab):
    """Each copy of ``u_offset`` moves only its own run's residuals: the AD column is zero on the other
    runs' rows, and it equals a central difference of the residuals (step 1e-6, scaled units)."""
    est = _problem(lab)
    prob = est.problem_
    z = est.outcome_.z
    J = prob.dense_jacobian(prob.evaluate(z, jacobian=True))
    runs, _ = prob.row_samples()
    assert prob.q_names == ("J", "m_cx", "Fv", "u_offset[a]", "u_offset[b]", "u_offset[c]")
    for k, name in enumerate("abc"):
        col = J[:, 3 + k]
        assert np.all(col[runs != k] == 0.0) and np.abs(col[runs == k]).max() > 0, name
        fd, _ = _central_difference(prob, z, 3 + k)
        assert np.allclose(col, fd, rtol=1e-4, atol=1e-6 * np.abs(col).max()), name
    # the shared parameters' columns reach every run
    assert all(np.abs(J[runs == k, 0]).max() > 0 for k in range(3))


def test_multiple_shooting_scatters_the_copies_into_residuals_and_continuity(lab):
    """Multiple shooting (1 s segments): a copy's columns of the sparse residual and continuity Jacobians
    are its run's alone, and equal central differences of the residuals and defects."""
    est = _problem(lab, shooting="multiple", segment_length=1.0)
    prob = est.problem_
    z = est.outcome_.z
    J, G = prob.sparse_system(prob.evaluate(z, jacobian=True))
    J, G = J.toarray(), G.toarray()
    runs, _ = prob.row_samples()
    defect_runs = np.repeat(np.arange(3), [(len(s.segments) - 1) * prob.n_loop_states for s in prob.runs])
    for k, name in enumerate("abc"):
        fd_r, fd_d = _central_difference(prob, z, 3 + k)
        assert np.all(J[runs != k, 3 + k] == 0.0) and np.all(G[defect_runs != k, 3 + k] == 0.0), name
        assert np.allclose(J[:, 3 + k], fd_r, rtol=1e-4, atol=1e-6 * np.abs(J[:, 3 + k]).max()), name
        assert np.allclose(G[:, 3 + k], fd_d, rtol=1e-4, atol=1e-6 * np.abs(G[:, 3 + k]).max()), name


@pytest.mark.parametrize("options", [{"solver": "sqp"}, {"shooting": "multiple", "segment_length": 1.0}])
def test_sqp_and_multiple_shooting_find_the_same_per_run_values(lab, fitted, options):
    """nlpsol's MX expressions (each run's copy taken from ``w``) and the constrained Gauss-Newton steps of
    multiple shooting reach the single-shooting Gauss-Newton solution."""
    spec = identify_config(per_run=True)
    spec["identify"].update(options)
    cfg = load_config(write_config(lab, spec, "options.yaml"))
    model = config_model(cfg)
    runs = load_runs(cfg, model)
    result = identify(cfg, config_model(cfg, runs), runs)
    assert result.status == "converged", result.status
    for name, entry in fitted["parameters"]["u_offset"]["per_run"].items():
        assert abs(result.value("u_offset", run=name) - entry["value"]) < 0.1 * entry["std"], name


def test_a_split_runs_pieces_share_one_value(lab):
    """``split``: the pieces of one recording are one experiment, so they share its per-run value."""
    spec = identify_config(per_run=True)
    spec["runs"][0]["split"] = 1.0
    spec["runs"][0]["initial_state"] = {}  # each piece starts moving: its velocity is estimated
    spec["identify"]["estimate_initial_state"] = ["q", "q_dot"]
    cfg = load_config(write_config(lab, spec, "split.yaml"))
    model = config_model(cfg)
    runs = load_runs(cfg, model)
    result = identify(cfg, config_model(cfg, runs), runs)
    pieces = [r.name for r in runs if r.series == "a"]
    assert len(pieces) == 4
    assert result.entry_names[3:] == ["u_offset[a]", "u_offset[b]", "u_offset[c]"]
    assert {result.value("u_offset", run=p) for p in pieces} == {result.per_run["u_offset"]["a"]["value"]}
    low, high = result.per_run["u_offset"]["a"]["ci95"]
    assert low <= OFFSETS["a"] <= high
