"""What ``pendid identify`` writes, on the README's quickstart (the shipped Furuta SRV02 virtual-lab runs).

The quickstart's true plant has Coulomb friction on the arm that the model
lacks (``datasets/furuta_srv02/README.md``): fitted without it, Jarm goes to
its lower bound and the residuals stay correlated.  The report has to say so
and point to ``pendid diagnose``; the result folder has to hold everything
the report needs, the config's copy included.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil

import pytest

from pendid import plotting
from pendid.cli import main

from tests.paths import CONFIGS

QUICKSTART = CONFIGS / "identify_furuta_srv02.yaml"


@pytest.fixture(scope="module")
def quickstart(tmp_path_factory):
    """One `pendid identify` of the quickstart config: (result directory, result.json, the correlation figure's data).

    The figures are drawn in this process (``PENDID_FIGURE_WORKERS=0``), where the recording functions see them;
    ``drawn["chirp_checks"]`` counts the chirp spectra computed.
    """
    import pendid.metrics

    out = tmp_path_factory.mktemp("quickstart") / "out"
    drawn = {"chirp_checks": 0}
    real, real_check = plotting.plot_correlation_matrix, pendid.metrics.chirp_check

    def recording(corr, names, **kwargs):
        drawn.update(names=list(names), **kwargs)
        return real(corr, names, **kwargs)

    def counting(*args, **kwargs):
        drawn["chirp_checks"] += 1
        return real_check(*args, **kwargs)

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PENDID_FIGURE_WORKERS", "0")  # an idle machine would otherwise start workers that draw
        mp.setattr(plotting, "plot_correlation_matrix", recording)
        mp.setattr(pendid.metrics, "chirp_check", counting)
        assert main(["identify", str(QUICKSTART), "--out", str(out)]) == 0
    return out, json.loads((out / "result.json").read_text()), drawn


@pytest.mark.xdist_group("quickstart")
def test_the_terminal_summary_merges_the_warnings_per_parameter_as_the_report_does(quickstart):
    """pendid identify's stdout ends with the verdict: one line per parameter with findings, not every warning."""
    from pendid.report.verdict import summary_lines

    _, data, _ = quickstart
    lines = summary_lines(data)
    assert lines[0].startswith("Poor fit on the validation runs")  # chirp: theta -21.9 %, alpha 4.3 % (measured)
    br = [line for line in lines if line.startswith("Br:")]
    assert len(br) == 1 and "upper bound" in br[0] and "not identifiable" in br[0]
    assert not any("Br" in line for line in lines if line.startswith("warning:"))  # restated, so not repeated
    assert any(line.startswith("next: Run pendid diagnose") for line in lines)
    assert len(lines) < len(data["warnings"]) + 2  # 16 warnings became a headline, 7 parameter lines and 2 steps


def _verdict(md: str) -> str:
    return md[md.index("## Verdict"):md.index("## Data")]


@pytest.mark.xdist_group("quickstart")
def test_the_starting_fit_is_recorded_and_lower_than_the_identified_on_the_training_run(quickstart):
    _, data, _ = quickstart
    start, fit = data["initial_fit"]["train"]["train_pulses"], data["fit"]["train"]["train_pulses"]
    # measured here: theta 57.7 % -> 83.3 %, alpha 41.3 % -> 78.7 %
    assert set(start) == set(fit) == {"theta", "alpha"}
    assert all(start[o] < fit[o] for o in fit)
    assert set(data["initial_fit"]["validation"]) == {"validation_pulse", "chirp"}


@pytest.mark.xdist_group("quickstart")
def test_the_verdict_names_the_parameters_at_a_bound_and_sends_to_diagnose(quickstart):
    out, data, _ = quickstart
    verdict = _verdict((out / "report.md").read_text())
    at_bound = [n for n, p in data["parameters"].items() if p["free"] and p["at_bound"]]
    assert "Jarm" in at_bound  # the friction the model lacks pulls the arm's inertia to its floor
    assert f"{len(at_bound)} of 7 free parameters are at a bound ({', '.join(at_bound)})" in verdict
    assert "the model most likely lacks an effect" in verdict
    assert f"- Run `pendid diagnose {QUICKSTART} --out identify_furuta_srv02_diagnosis`" in verdict
    assert "The residuals are not white on 6 of 6 run outputs" in verdict


@pytest.mark.xdist_group("quickstart")
def test_warnings_merge_into_one_line_per_parameter(quickstart):
    out, data, _ = quickstart
    md = (out / "report.md").read_text()
    findings = md[md.index("### Findings per parameter"):md.index("## Residual tests")]
    lines = [line for line in findings.splitlines() if line.startswith("- **")]
    free = [n for n, p in data["parameters"].items() if p["free"]]
    assert len(data["warnings"]) > len(lines) == len(free)  # 16 warnings, 7 lines: one per free parameter
    br = next(line for line in lines if line.startswith("- **Br**"))
    assert br.startswith("- **Br**: at its upper bound (0.003 N m s/rad) and not identifiable")
    assert "Other warnings" not in md  # every warning is restated by a parameter's line
    assert not any(w in md for w in data["warnings"])


@pytest.mark.xdist_group("quickstart")
def test_the_correlation_figure_greys_the_parameter_without_an_interval(quickstart):
    _, data, drawn = quickstart
    names = drawn["names"]
    assert names == data["correlation"]["parameters"]
    no_interval = [data["parameters"][n]["std_gn"] is None for n in names]
    assert drawn["undetermined"] == no_interval and no_interval == [n == "Br" for n in names]
    assert drawn["notes"][names.index("Br")] == "not identifiable"
    assert drawn["notes"][names.index("Jarm")] == "at bound" and drawn["notes"][names.index("lp")] == ""


@pytest.mark.xdist_group("quickstart")
def test_the_chirp_spectrum_is_computed_once_for_result_json_and_its_figure(quickstart):
    out, data, drawn = quickstart
    assert list(data["frequency_mismatch_db"]) == ["chirp"] and (out / "frequency_chirp.png").is_file()
    assert drawn["chirp_checks"] == 1  # the one chirp run; the figure draws the check result.json summarises


@pytest.mark.xdist_group("quickstart")
def test_the_config_copy_is_byte_identical_and_matches_the_recorded_hash(quickstart):
    out, data, _ = quickstart
    assert data["config_copy"] == "config.yaml"
    copy = (out / "config.yaml").read_bytes()
    assert copy == QUICKSTART.read_bytes()
    assert hashlib.sha256(copy).hexdigest() == data["config_sha256"]
    assert not list(out.glob(".*.tmp"))  # written through a temporary file, none left


@pytest.mark.xdist_group("quickstart")
def test_report_renders_from_the_folder_alone(quickstart, tmp_path, capsys):
    out, data, _ = quickstart
    moved = tmp_path / "elsewhere"
    shutil.copytree(out, moved)
    md = (out / "report.md").read_text()
    (moved / "report.md").unlink()
    (moved / "report.html").unlink()
    assert main(["report", str(moved)]) == 0
    assert (moved / "report.md").read_text() == md
    page = (moved / "report.html").read_text()
    assert page.count("data:image/png;base64,") == len(data["figures"])
    assert "<h2>Verdict</h2>" in page and "<h3>Findings per parameter</h3>" in page
    (moved / "config.yaml").unlink()
    assert main(["report", str(moved)]) == 0
    assert "- the copy of the config, `config.yaml`, is missing from this folder" in (moved / "report.md").read_text()


@pytest.mark.xdist_group("quickstart")
def test_report_on_an_older_result_without_the_new_keys(quickstart, tmp_path):
    out, data, _ = quickstart
    old = tmp_path / "old"
    shutil.copytree(out, old)
    for key in ("initial_fit", "config_copy", "description"):
        data.pop(key, None)
    data["runs"] = {name: {"role": r["role"], "file": r["file"], "samples": r["samples"], "dt": r["dt"],
                           "notes": r["notes"]} for name, r in data["runs"].items()}
    (old / "result.json").write_text(json.dumps(data))
    assert main(["report", str(old)]) == 0
    md = (old / "report.md").read_text()
    assert "its fit is not in this `result.json`" in md and "no copy of the config in this folder" in md
    assert "| chirp | validation | `chirp.csv` | 10501 | 21 s | 500 Hz |  |" in md  # (samples - 1) dt


def test_a_config_changed_during_the_run_is_refused_and_nothing_is_written(tmp_path, capsys, monkeypatch):
    """The copy must be the file result.json hashes: a config edited mid-run gives one line, exit 2, no folder."""
    from pendid.identify.result import IdentificationResult
    from tests.commands.test_identify import write_experiment

    cfg = write_experiment(tmp_path)
    real = IdentificationResult.simulate_start

    def edit_then_simulate(self, model, runs):
        cfg.write_text(cfg.read_text() + "# edited while pendid ran\n")
        return real(self, model, runs)

    monkeypatch.setattr(IdentificationResult, "simulate_start", edit_then_simulate)
    from tests.test_trust_inputs import assert_refused

    rc = main(["identify", str(cfg), "--out", str(tmp_path / "out")])
    assert_refused(rc, capsys.readouterr().err, rf"^pendid identify: error: {re.escape(str(cfg))}: changed while pendid ran \(sha256 ")
    assert not (tmp_path / "out").exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_python_identification_writes_the_starting_fit_and_no_config_copy(tmp_path):
    """pendid.write_report (no config): the starting model is simulated with the fit's own settings."""
    import pendid
    from tests.commands.test_identify import write_experiment

    exp = pendid.load_experiment(write_experiment(tmp_path))
    result = pendid.identify(exp.model, exp.runs, free=["J", "Fv"], preset="dfki", simulation={"substeps": 2})
    assert result.simulation.substeps == 2 and result.initial_fit is None  # not simulated until written
    pendid.write_report(result, tmp_path / "py")
    data = json.loads((tmp_path / "py" / "result.json").read_text())
    start, fit = data["initial_fit"], data["fit"]
    assert start["train"]["a"]["q"] < fit["train"]["a"]["q"] and start["validation"]["b"]["q"] < fit["validation"]["b"]["q"]
    assert "config_copy" not in data and not (tmp_path / "py" / "config.yaml").exists()
    md = (tmp_path / "py" / "report.md").read_text()
    assert "copy of the config" not in md and " → " in md[md.index("## Fit"):]
