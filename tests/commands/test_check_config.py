"""``pendid check CONFIG``, ``pendid schema [KIND]`` and the example at the end of every ``--help``."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from pendid.cli import build_parser, main
from pendid.config import ExperimentConfig

from tests.paths import CONFIGS, SHARED_DATA


@pytest.mark.shared
@pytest.mark.skipif(not SHARED_DATA.is_dir(), reason="../shared/data not present (fresh clone without the shared "
                    "data): the configs of real recordings name files there")
def test_every_shipped_config_checks_ok(capsys):
    configs = sorted(CONFIGS.glob("*.yaml"))
    assert main(["check", *map(str, configs)]) == 0
    out = capsys.readouterr().out
    assert out.count(": OK: ") == len(configs)
    # the runs a swing-up config names are written by pendid swingup: noted, not a problem
    assert "not recorded yet (pendid swingup writes it)" in out


def _csv(path, t, tau, q):
    path.write_text("t,tau,q\n" + "\n".join(f"{a:.6g},{b:.6g},{c}" for a, b, c in zip(t, tau, q)) + "\n")


def test_check_lists_each_problem_once_in_one_line_and_exits_2(tmp_path, capsys):
    t = np.arange(50) * 0.01
    q = [f"{v:.6g}" for v in 0.1 * np.cos(t)]
    _csv(tmp_path / "good.csv", t, np.sin(t), q)
    _csv(tmp_path / "nan.csv", t, np.sin(t), q[:7] + ["nan"] + q[8:])
    _csv(tmp_path / "back.csv", np.r_[t[:10], t[9], t[11:]], np.sin(t), q)
    (tmp_path / "exp.yaml").write_text("""\
model: simple_pendulum
preset: dfki
parameters: {J: {free: true}}
diagnose: {alhpa: 0.01}
runs:
  - {file: good.csv, inputs: {tau: tau}, outputs: {q: q}}
  - {file: nan.csv, inputs: {tau: tau}, outputs: {q: q}}
  - {file: back.csv, inputs: {tau: tau}, outputs: {q: q}}
""")
    assert main(["check", str(tmp_path / "exp.yaml")]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert captured.out == "" and len(err) == 3, err
    assert "diagnose.alhpa: unknown key (did you mean 'alpha'?)" in err[0]
    assert "nan.csv: runs[1].outputs.q: column 'q' has 1 non-numeric or NaN value(s), first at data row 8" in err[1]
    assert "back.csv: runs[2].time: column 't' is not increasing at data row 11" in err[2]


def test_a_config_that_does_not_load_is_one_line(tmp_path, capsys):
    (tmp_path / "exp.yaml").write_text("model: simple_pendulm\nruns: []\n")
    assert main(["check", str(tmp_path / "exp.yaml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pendid check: error: ") and "runs" in err[0]


def test_schema_of_the_whole_config_types_every_section(capsys):
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    fields = set(ExperimentConfig.model_fields) - {"path", "sha256"}
    assert set(schema["properties"]) == fields and schema["additionalProperties"] is False
    defs = schema["$defs"]
    # a command section is its own model, not a free mapping: an editor completes and checks its keys
    for section, model in (("checks", "ChecksConfig"), ("diagnose", "DiagnoseConfig"), ("record", "RecordConfig"),
                           ("estimate", "EstimateConfig"), ("swingup", "SwingupConfig")):
        refs = [alt.get("$ref") for alt in schema["properties"][section]["anyOf"]]
        assert f"#/$defs/{model}" in refs and defs[model]["additionalProperties"] is False
    column = defs["Column"]["properties"]
    assert "deg" in column["unit"]["anyOf"][0]["enum"]
    assert main(["schema", "checks"]) == 0
    checks = json.loads(capsys.readouterr().out)
    assert {"min_fit", "reference", "max_drift", "parameters", "max_lags_outside"} == set(checks["properties"])
    assert main(["schema", "--all"]) == 0
    assert set(json.loads(capsys.readouterr().out)) == {"config", "identify", "checks", "record", "diagnose",
                                                         "estimate", "swingup"}


def test_schema_of_an_unknown_kind_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["schema", "chekcs"])
    assert exc.value.code == 2 and "did you mean 'checks'?" in capsys.readouterr().err


def _commands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


@pytest.mark.parametrize("name", sorted(_commands()))
def test_every_help_ends_with_an_example_of_that_command(name):
    text = _commands()[name].format_help().rstrip()
    tail = text[text.rindex("\nexample"):]
    lines = [line.strip() for line in tail.strip().splitlines()[1:]]
    assert lines and all(line.startswith(f"pendid {name} ") or line.startswith("--") for line in lines), tail
