"""The verdict and the per-parameter findings of an identification report, on result.json documents.

The documents are written by hand in the shape ``pendid identify`` writes;
the numbers in them are inputs to the report, not results.
"""

from __future__ import annotations

import copy

from pendid.report import render_markdown
from pendid.report.verdict import parameter_findings, restated


def _section(md: str, title: str) -> str:
    start = md.index(f"## {title}\n")
    end = md.find("\n## ", start + 3)
    return md[start:end if end > 0 else None]


def result(**changes) -> dict:
    """A converged two-parameter fit with a good validation fit and white residuals."""
    doc = {
        "name": "rig", "model": "simple_pendulum", "preset": "dfki", "solver": "gauss_newton", "status": "converged",
        "iterations": 5, "cost": 1.0, "initial_cost": 9.0, "config": "/data/exp.yaml", "warnings": [],
        "parameters": {
            "J": {"value": 0.07, "ci95": [0.069, 0.071], "std": 5e-4, "lower": 0.01, "upper": 1.0, "free": True,
                  "at_bound": False, "unit": "kg m^2"},
            "Fv": {"value": 0.01, "ci95": [0.009, 0.011], "std": 5e-4, "lower": 0.0, "upper": 1.0, "free": True,
                   "at_bound": False, "unit": "N m s/rad"},
            "m": {"value": 0.5, "free": False, "unit": "kg"},
        },
        "correlation": {"parameters": ["J", "Fv"], "matrix": [[1.0, 0.2], [0.2, 1.0]]},
        "runs": {"a": {"role": "train", "file": "/data/a.csv", "samples": 801, "dt": 0.005, "duration_s": 4.0},
                 "b": {"role": "validation", "file": "/data/b.csv", "samples": 401, "dt": 0.005, "duration_s": 2.0}},
        "fit": {"train": {"a": {"q": 99.1}}, "validation": {"b": {"q": 98.2}}},
        "initial_fit": {"train": {"a": {"q": 40.0}}, "validation": {"b": {"q": 35.0}}},
        "residual_tests": {"a": {"q": {"auto_outside": 0.0, "cross_outside": 0.0, "white": True}},
                           "b": {"q": {"auto_outside": 0.0, "cross_outside": 0.0, "white": True}}},
        "config_copy": "config.yaml", "figures": [],
    }
    doc.update(changes)
    return doc


def test_a_good_fit_with_white_residuals_says_nothing_needs_doing():
    md = render_markdown(result())
    verdict = _section(md, "Verdict")
    assert "**Good fit on the validation runs (q 98.2 %): nothing needs doing.**" in verdict
    assert "- Nothing needs doing" in verdict and "pendid diagnose" not in verdict
    assert "the fit rose on every validation run output." in verdict
    assert md.index("## Verdict") < md.index("## Data") < md.index("## Fit") < md.index("## Parameters")


def test_a_parameter_at_its_bound_and_not_identifiable_is_one_line_and_its_warnings_are_not_repeated():
    doc = result(warnings=[
        "Fv is not identifiable from these runs: the fitted outputs do not depend on it; its interval is unbounded (fix it)",
        "Fv is at its upper bound 1 N m s/rad: the data push it past the bound, so its interval is not meaningful",
        "the solver took a detour",  # not about one parameter: shown as it is
    ])
    doc["parameters"]["Fv"].update(value=1.0, ci95=[None, None], std=None, at_bound=True)
    doc["residual_tests"]["b"]["q"]["white"] = False
    md = render_markdown(doc)
    findings = _section(md, "Parameters").split("### Findings per parameter")[1]
    lines = [line for line in findings.splitlines() if line.startswith("- **")]
    assert lines == ["- **Fv**: at its upper bound (1 N m s/rad) and not identifiable (no interval: the fitted outputs "
                     "do not determine it): the bound, not the data, sets its value, and its interval means nothing."]
    assert "### Other warnings\n\n- the solver took a detour" in findings
    assert "is at its upper bound 1" not in md and "is not identifiable from these runs" not in md
    verdict = _section(md, "Verdict")
    assert "1 of 2 free parameters at a bound" in verdict and "(Fv)" in verdict
    # at a bound with correlated residuals: the mark of a missing effect, and diagnose is what to run
    assert "the model most likely lacks an effect" in verdict
    assert "- Run `pendid diagnose /data/exp.yaml --out exp_diagnosis`" in verdict


def test_correlated_pairs_merge_into_each_parameters_line_and_per_run_entries_count_for_their_parameter():
    doc = result()
    doc["parameters"]["u_offset"] = {"value": 0.1, "ci95": [0.09, 0.11], "std": 0.005, "lower": -1, "upper": 1,
                                     "free": True, "at_bound": False, "unit": "N m",
                                     "per_run": {"a": {"value": 0.1, "at_bound": False}}}
    doc["correlation"] = {"parameters": ["J", "Fv", "u_offset[a]"],
                          "matrix": [[1.0, -0.97, 0.1], [-0.97, 1.0, 0.99], [0.1, 0.99, 1.0]]}
    doc["warnings"] = ["J and Fv are strongly correlated (correlation -0.970): these runs cannot tell them apart"]
    found = {f.name: f.correlated for f in parameter_findings(doc)}
    assert found == {"J": [("Fv", -0.97)], "Fv": [("u_offset[a]", 0.99), ("J", -0.97)], "u_offset": [("Fv", 0.99)]}
    assert restated(doc["warnings"][0], parameter_findings(doc))
    md = render_markdown(doc)
    assert "- **J**: correlated with Fv (-0.970): only a combination of it with that one is determined." in md
    assert "Other warnings" not in md


def test_an_interval_wider_than_the_value_is_not_determined():
    doc = result()
    doc["parameters"]["Fv"].update(ci95=[-0.02, 0.04])
    md = render_markdown(doc)
    assert ("- **Fv**: not determined (95 % interval [-0.02, 0.04], wider than the value): these runs do not "
            "determine it.") in md
    verdict = _section(md, "Verdict")
    assert "1 free parameter not determined by these runs" in verdict
    assert "- Fix Fv (`free: false` in `parameters:`) at a value you trust, or add a run that excites it." in verdict


def test_a_poor_validation_fit_below_the_starting_one_is_named_and_sends_to_diagnose():
    doc = result(fit={"train": {"a": {"q": 95.0}}, "validation": {"b": {"q": 40.0}, "c": {"q": None}}})
    doc["runs"]["c"] = {"role": "validation", "samples": 10, "dt": 0.01}
    doc["initial_fit"]["validation"]["b"]["q"] = 60.0
    verdict = _section(render_markdown(doc), "Verdict")
    assert "**The identified model's simulation diverges on c (q diverged at worst)" in verdict
    assert "- q: diverged (diverged on c, 40.0 % on b; training: 95.0 % on a)" in verdict
    assert "it fell on b q (60.0 % → 40.0 %)" in verdict
    assert "- Run `pendid diagnose /data/exp.yaml" in verdict


def test_without_a_validation_run_the_verdict_judges_training_and_asks_for_one():
    doc = result(fit={"train": {"a": {"q": 99.1}}, "validation": {}})
    del doc["runs"]["b"]
    verdict = _section(render_markdown(doc), "Verdict")
    assert "**Good fit on the training runs (there is no validation run) (q 99.1 %)" in verdict
    assert "- Add a run with `role: validation`" in verdict


def test_an_older_result_without_the_new_keys_renders_and_says_what_is_missing():
    doc = result()
    for key in ("initial_fit", "config_copy", "correlation"):
        del doc[key]
    doc["runs"] = {"a": {"role": "train"}, "b": {"role": "validation"}}
    md = render_markdown(copy.deepcopy(doc))
    assert "its fit is not in this `result.json` (written by an earlier pendid)" in _section(md, "Verdict")
    assert "This result.json has no `initial_fit`" in _section(md, "Fit")
    assert "| b | validation | – | – | – | – |" in _section(md, "Data")
    assert "A dash: this result.json does not record it" in _section(md, "Data")
    assert "no copy of the config in this folder" in md
    assert "| b | 98.2 % |" in _section(md, "Fit")  # the identified fit alone


def test_the_data_section_gives_lengths_in_samples_and_seconds_and_the_rate():
    data = _section(render_markdown(result()), "Data")
    assert "| a | training | `a.csv` | 801 | 4 s | 200 Hz |  |" in data
    assert "| b | validation | `b.csv` | 401 | 2 s | 200 Hz |  |" in data


def test_a_missing_config_copy_is_said_when_the_folder_is_known():
    assert "- the copy of the config, `config.yaml`, is missing from this folder" in render_markdown(result(), present=set())
    assert "byte for byte: `config.yaml` in this folder" in render_markdown(result(), present={"config.yaml"})
