"""`pendid identify` and `pendid report` end to end on a small simulated run."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from pendid.cli import main
from pendid.models import get_model
from pendid.simulate import simulate

TRUE_J = 0.07  # kg m^2, vs the dfki preset's 0.06259: the fit must move J


def record(path: Path, seed: int = 0) -> None:
    """A 4 s run of the simple pendulum with a multisine torque, 2*pi/4096 quantisation."""
    model = get_model("simple_pendulum")
    p = model.parameter_vector("dfki", {"J": TRUE_J})
    dt = 0.005
    t = np.arange(800) * dt
    tau = 0.3 * np.sin(2 * np.pi * 0.7 * t) + 0.2 * np.sin(2 * np.pi * 1.9 * t + 1.0)
    q = simulate(model, p, [0.0, 0.0], tau, dt).y[:, 0]
    step = 2 * np.pi / 4096
    rng = np.random.default_rng(seed)
    q = np.round((q + 1e-4 * rng.standard_normal(q.size)) / step) * step
    lines = ["t,tau,q"] + [f"{a:.17g},{b:.17g},{c:.17g}" for a, b, c in zip(t, tau, q)]
    path.write_text("\n".join(lines) + "\n")


CONFIG = """\
name: small
model: simple_pendulum
preset: dfki
parameters:
  J: {free: true}
  Fv: {free: true}
runs:
  - {file: a.csv, role: train, inputs: {tau: tau}, outputs: {q: q}, initial_state: {q_dot: 0.0}}
  - {file: b.csv, role: validation, inputs: {tau: tau}, outputs: {q: q}, initial_state: {q_dot: 0.0}}
"""


def write_experiment(folder: Path) -> Path:
    """The two runs (train a, validation b) and the config, written into ``folder``; returns the config."""
    record(folder / "a.csv", 0)
    record(folder / "b.csv", 1)
    cfg = folder / "exp.yaml"
    cfg.write_text(CONFIG)
    return cfg


@pytest.fixture()
def experiment(tmp_path):
    return write_experiment(tmp_path)


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    """One `pendid identify` of the experiment, run once for the tests that read it: (config, result directory)."""
    folder = tmp_path_factory.mktemp("identified")
    cfg = write_experiment(folder)
    assert main(["identify", str(cfg), "--out", str(folder / "out")]) == 0
    return cfg, folder / "out"


@pytest.mark.xdist_group("identified")
def test_identify_writes_result_report_and_figures(identified, tmp_path, capsys):
    out = tmp_path / "out"
    shutil.copytree(identified[1], out)  # a copy: this test deletes and re-renders the report
    data = json.loads((out / "result.json").read_text())
    J = data["parameters"]["J"]
    assert J["free"] and J["ci95"][0] <= TRUE_J <= J["ci95"][1]
    assert data["parameters"]["m_cx"]["free"] is False
    assert data["fit"]["validation"]["b"]["q"] > 95.0
    assert data["pendid_version"] and len(data["config_sha256"]) == 64
    assert set(data["data"]) == {"a", "b"} and all(len(v["sha256"]) == 64 for v in data["data"].values())
    for fig in data["figures"]:
        assert (out / fig).stat().st_size > 0
    assert {"fit_a.png", "fit_b.png", "residuals_a.png", "correlation_a.png", "parameter_correlation.png"} <= set(data["figures"])
    md = (out / "report.md").read_text()
    assert "| J |" in md and "validation runs" in md
    assert "data:image/png;base64," in (out / "report.html").read_text()
    # re-render from result.json alone
    (out / "report.md").unlink()
    assert main(["report", str(out)]) == 0
    assert (out / "report.md").read_text() == md


@pytest.mark.xdist_group("identified")
def test_identify_same_config_same_numbers(identified, tmp_path, capsys):
    """Reproducible: the same config and data give the same numbers; -q prints nothing, not even progress."""
    experiment, first = identified
    assert main(["identify", str(experiment), "--out", str(tmp_path / "r2"), "-q"]) == 0
    assert capsys.readouterr() == ("", "")
    a = json.loads((first / "result.json").read_text())
    b = json.loads((tmp_path / "r2" / "result.json").read_text())
    for key in ("parameters", "fit", "cost", "iterations", "status"):
        assert a[key] == b[key], key


PHASE_END = re.compile(r"^pendid identify: ([^:]+): (.*) \((\d+\.\d) s\)$")


@pytest.mark.xdist_group("identified")
def test_no_figures_writes_result_and_report_and_the_phases_on_stderr(identified, tmp_path, capsys):
    """--no-figures: no PNG, result.json and the reports all the same (saying so); the phases in order on stderr."""
    experiment, first = identified
    out = tmp_path / "nofig"
    assert main(["identify", str(experiment), "--out", str(out), "--no-figures"]) == 0
    printed, err = capsys.readouterr()
    data = json.loads((out / "result.json").read_text())
    assert data["figures"] == [] and data["figures_skipped"] is True and not list(out.glob("*.png"))
    assert data["parameters"] == json.loads((first / "result.json").read_text())["parameters"]
    md = (out / "report.md").read_text()
    assert "None drawn: figures were skipped on request (`--no-figures`)." in md
    assert "<img" not in (out / "report.html").read_text()
    # stderr is not a terminal here: plain lines, no carriage return, one per phase that ended (no figures phase)
    assert "\r" not in err and "trial" not in printed
    ended = [m.groups() for m in map(PHASE_END.match, err.splitlines()) if m]
    assert [name for name, _, _ in ended] == ["building and compiling", "fitting", "intervals and validation"], err
    assert ended[1][1] == f"{data['status']} after {data['iterations']} iterations, cost {data['cost']:.6g}"
    # pendid report re-renders the same note from result.json
    (out / "report.md").unlink()
    assert main(["report", str(out)]) == 0
    assert (out / "report.md").read_text() == md


def test_identify_refuses_no_free_parameter_and_existing_dir(experiment, tmp_path, capsys):
    cfg = tmp_path / "fixed.yaml"
    cfg.write_text(CONFIG.replace("  J: {free: true}\n  Fv: {free: true}\n", "  J: {value: 0.06}\n"))
    assert main(["identify", str(cfg), "--out", str(tmp_path / "o")]) == 2
    assert "no parameter is free" in capsys.readouterr().err
    (tmp_path / "taken").mkdir()
    assert main(["identify", str(experiment), "--out", str(tmp_path / "taken")]) == 2
    assert "exists; pass --overwrite" in capsys.readouterr().err


def test_report_on_a_directory_without_result(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    assert "no result.json" in capsys.readouterr().err


def test_identify_split_run_reports_and_draws_each_run_once(experiment, tmp_path):
    """``split``: the pieces are fitted from their own states; fits and figures are per recorded run."""
    text = CONFIG.replace("outputs: {q: q}, initial_state: {q_dot: 0.0}}", "outputs: {q: q}, split: 1.0}")
    experiment.write_text(text + "identify: {estimate_initial_state: [q, q_dot]}\n")
    out = tmp_path / "split"
    assert main(["identify", str(experiment), "--out", str(out)]) == 0
    data = json.loads((out / "result.json").read_text())
    # 4 s runs in 1 s pieces: 8 pieces, reported as the two runs
    assert sorted(data["runs"]) == sorted(f"{r}@{t:g}" for r in "ab" for t in (0, 1, 2, 3))
    assert set(data["fit"]["train"]) == {"a"} and set(data["fit"]["validation"]) == {"b"}
    assert data["fit"]["validation"]["b"]["q"] > 95.0
    figs = set(data["figures"])
    assert {"fit_a.png", "fit_b.png", "residuals_a.png", "correlation_b.png"} <= figs
    assert not any("@" in f for f in figs)
    J = data["parameters"]["J"]
    assert J["ci95"][0] <= TRUE_J <= J["ci95"][1]
