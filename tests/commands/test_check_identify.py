"""pendid as a check in CI: ``identify --fail-under`` / ``checks:``, the Markdown and JUnit reports, ``compare``.

Two identifications of the shipped cart-pendulum runs (datasets/cart_pendulum,
recorded by configs/record_cart_pendulum.yaml) stand for two recording days:
day A fits the free swing (release_small) and validates on the large swing,
day B fits the cart-velocity steps and validates on the second steps run.
Day B's config holds ``checks:`` that cannot all hold (a fit of 100 % on noisy
data, residuals with no correlated lag, a drift limit from day A); day A
passes ``--fail-under`` at a fit its validation run reaches.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET

import pytest

from pendid.checks import drift, half_width
from pendid.cli import main

from tests.paths import DATASETS

DAY = """\
name: cart_{day}
model: cart_pendulum
preset: seed004
parameters:
  L: {{value: 0.151, free: true}}
  zeta: {{value: 0.0, free: true}}
simulation: {{integrator: rk4, substeps: 4}}
identify: {{max_iterations: 50}}
runs:
  - {{name: {train}, file: {data}/{train}.csv, role: train, initial_state: {{v_tan: 0.0}},
     inputs: {{v_c: v_c}}, outputs: {{x: x, theta: theta}}}}
  - {{name: {validation}, file: {data}/{validation}.csv, role: validation, initial_state: {{v_tan: 0.0}},
     inputs: {{v_c: v_c}}, outputs: {{x: x, theta: theta}}}}
{checks}"""

DATA = DATASETS / "cart_pendulum"


def write_day(folder, day, train, validation, checks=""):
    path = folder / f"{day}.yaml"
    path.write_text(DAY.format(day=day, train=train, validation=validation, data=DATA, checks=checks))
    return path


@pytest.fixture(scope="module")
def days(tmp_path_factory):
    """Day A (passes --fail-under 90) and day B (fails its checks): exit codes, outputs, result directories."""
    folder = tmp_path_factory.mktemp("days")
    out = {"folder": folder}
    cfg_a = write_day(folder, "a", "release_small", "release_large")
    out["a_code"] = main(["identify", str(cfg_a), "--out", str(folder / "a"), "--fail-under", "90",
                          "--summary", str(folder / "a.md"), "--junit", str(folder / "a.xml")])
    checks = f"""checks:
  min_fit: 100
  max_lags_outside: 0.0
  reference: {folder / 'a'}
  max_drift: 1.0
"""
    cfg_b = write_day(folder, "b", "velocity_steps", "velocity_steps_validation", checks)
    out["b_code"] = main(["identify", str(cfg_b), "--out", str(folder / "b"),
                          "--summary", str(folder / "b.md"), "--junit", str(folder / "b.xml")])
    for day in "ab":
        out[day] = json.loads((folder / day / "result.json").read_text())
    return out


@pytest.mark.xdist_group("cart_days")
def test_fail_under_a_fit_the_validation_run_reaches_passes(days):
    a = days["a"]
    assert days["a_code"] == 0
    checks = a["checks"]
    assert checks["passed"] is True
    fits = a["fit"]["validation"]["release_large"]
    # x stays 0 on a free swing: its fit is undefined and noted, theta is checked against 90 %
    assert fits["x"] is None and fits["theta"] >= 90
    assert [c["name"] for c in checks["items"]] == ["fit validation release_large theta"]
    assert checks["items"][0]["value"] == pytest.approx(fits["theta"])
    assert any("constant" in n and "release_large x" in n for n in checks["notes"])
    suite = ET.parse(days["folder"] / "a.xml").getroot().find("testsuite")
    assert suite.get("tests") == "1" and suite.get("failures") == "0"
    assert "PASSED" in (days["folder"] / "a.md").read_text()


@pytest.mark.xdist_group("cart_days")
def test_checks_that_cannot_hold_exit_1_and_land_in_result_json_and_junit(days, capsys):
    b, a = days["b"], days["a"]
    assert days["b_code"] == 1
    items = {c["name"]: c for c in b["checks"]["items"]}
    assert b["checks"]["passed"] is False
    # fit: 100 % on noisy data cannot be reached; each value is the fit result.json reports
    fits = b["fit"]["validation"]["velocity_steps_validation"]
    for output in ("x", "theta"):
        item = items[f"fit validation velocity_steps_validation {output}"]
        assert item["passed"] is False and item["value"] == pytest.approx(fits[output]) and item["value"] < 100
    # whiteness: the share of lags outside the band, as result.json's residual tests give it
    tests = b["residual_tests"]["velocity_steps_validation"]["theta"]
    item = items["whiteness validation velocity_steps_validation theta"]
    assert item["value"] == pytest.approx(max(tests["auto_outside"], tests["cross_outside"]))
    assert item["passed"] is (item["value"] == 0.0)
    # drift from day A, recomputed from the two result files
    for name in ("L", "zeta"):
        k = (b["parameters"][name]["value"] - a["parameters"][name]["value"]) / math.hypot(
            half_width(a["parameters"][name]), half_width(b["parameters"][name]))
        assert items[f"drift {name}"]["value"] == pytest.approx(k)
        assert items[f"drift {name}"]["passed"] is (abs(k) <= 1.0)
    # JUnit: one testcase per check, a failure element exactly on the failed ones
    suite = ET.parse(days["folder"] / "b.xml").getroot().find("testsuite")
    cases = suite.findall("testcase")
    assert [c.get("name") for c in cases] == list(items)
    assert [c.find("failure") is not None for c in cases] == [not i["passed"] for i in items.values()]
    assert int(suite.get("failures")) == sum(not i["passed"] for i in items.values())
    md = (days["folder"] / "b.md").read_text()
    assert "FAILED" in md and md.count("**FAIL**") == int(suite.get("failures"))


@pytest.mark.xdist_group("cart_days")
def test_the_failure_is_one_line_on_stderr_and_appended_to_the_github_step_summary(days, tmp_path, monkeypatch,
                                                                                    capsys):
    """`pendid compare` prints the same check report: here the drift check of day B from day A."""
    step = tmp_path / "step.md"
    step.write_text("earlier step\n")
    monkeypatch.setenv("GITHUB_STEP_SUMMARY", str(step))
    folder = days["folder"]
    ks = [abs(drift(days["a"]["parameters"][n], days["b"]["parameters"][n])) for n in ("L", "zeta")]
    limit = min(ks) / 2  # below both drifts: both checks fail
    assert main(["compare", str(folder / "a"), str(folder / "b"), "--fail-drift", str(limit)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "check failed: 2 of 2 checks failed" in err[0]
    text = step.read_text()
    assert text.startswith("earlier step\n") and "FAILED" in text and "| L |" in text


@pytest.mark.xdist_group("cart_days")
def test_compare_two_days_drift_fit_change_and_overlaid_figures(days, tmp_path, capsys):
    folder = days["folder"]
    a, b = days["a"], days["b"]
    ks = {n: drift(a["parameters"][n], b["parameters"][n]) for n in ("L", "zeta")}
    limit = 2 * max(abs(k) for k in ks.values())  # above both drifts: the check holds
    junit = tmp_path / "compare.xml"
    code = main(["compare", str(folder / "a"), str(folder / "b"), "--json", "--fail-drift", str(limit),
                 "--junit", str(junit), "--out", str(tmp_path / "cmp")])
    assert code == 0
    cmp = json.loads(capsys.readouterr().out)
    for name, k in ks.items():
        assert cmp["parameters"][name]["drift"] == pytest.approx(k)
        assert cmp["parameters"][name]["a"] == a["parameters"][name]["value"]
    # the runs differ between the days: each run's fit is in one result only; the mean per role in both
    assert cmp["fit"]["validation"]["release_large"]["theta"]["b"] is None
    mean = cmp["mean_fit"]["validation"]["theta"]
    assert mean["a"] == pytest.approx(a["fit"]["validation"]["release_large"]["theta"])
    assert mean["change"] == pytest.approx(b["fit"]["validation"]["velocity_steps_validation"]["theta"] - mean["a"])
    cases = ET.parse(junit).getroot().find("testsuite").findall("testcase")
    assert sorted(c.get("name") for c in cases) == ["drift L", "drift zeta"]
    # figures: B's runs, measured against A's and B's parameters
    assert sorted(cmp["figures"]) == ["fit_velocity_steps.png", "fit_velocity_steps_validation.png"]
    assert all((tmp_path / "cmp" / f).stat().st_size > 0 for f in cmp["figures"])


def test_bad_checks_are_refused_before_the_fit(tmp_path, capsys):
    cfg = write_day(tmp_path, "bad", "release_small", "release_large", "checks:\n  min_fit: {thta: 80}\n")
    assert main(["identify", str(cfg), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("checks.min_fit.thta: model cart_pendulum has no output 'thta' (did you mean 'theta'?)") \
        or "checks.min_fit.thta: model cart_pendulum has no output 'thta'" in err
    assert len(err.splitlines()) == 1 and not (tmp_path / "out").exists()
    cfg = write_day(tmp_path, "bad2", "release_small", "release_large", "checks:\n  max_drift: 1\n")
    assert main(["identify", str(cfg), "--out", str(tmp_path / "out")]) == 2
    assert "checks.max_drift: the drift check needs both reference and max_drift, reference is missing" \
        in capsys.readouterr().err
    (tmp_path / "taken.md").write_text("keep me")
    assert main(["identify", str(cfg), "--out", str(tmp_path / "out"), "--summary", str(tmp_path / "taken.md")]) == 2
    assert "--summary: " in capsys.readouterr().err and (tmp_path / "taken.md").read_text() == "keep me"
    assert main(["identify", str(cfg), "--out", str(tmp_path / "out"), "--fail-under", "120"]) == 2


def test_a_reference_of_another_rig_is_refused_before_the_fit(tmp_path, capsys):
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "result.json").write_text('{"model": "furuta", "parameters": {}}')
    cfg = write_day(tmp_path, "ref", "release_small", "release_large",
                    "checks:\n  reference: other\n  max_drift: 1\n")
    assert main(["check", str(cfg)]) == 2
    assert main(["identify", str(cfg), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.endswith("checks.reference: expected a result of model cart_pendulum, "
                                               "found one of furuta") for line in err)
    assert not (tmp_path / "out").exists()
