"""One-line errors a user meets through the commands: plain numbers, "did you mean", column names as written.

Issue 17: a NaN message ended ``(found np.float64(nan))``; a mistyped key or
name only listed what exists; a column name with spaces or brackets had to be
quoted.  Each test runs ``pendid simulate`` (or ``linearize``) on a small
simple-pendulum run whose CSV header is ``time [s], torque [N m], angle [rad]``.
"""

from __future__ import annotations

import numpy as np
import pytest

import pendid
from pendid.cli import main
from pendid.errors import did_you_mean, have, shown

HEADER = "time [s], torque [N m], angle [rad]"
# block style: YAML ends a plain name at the end of the line, so brackets and spaces need no quotes
CONFIG = """\
model: simple_pendulum
runs:
  - file: run.csv
    time: time [s]
    inputs:
      tau: torque [N m]
    outputs:
      q: angle [rad]
    initial_state: {q_dot: 0.0}
"""


def _setup(tmp_path, config: str = CONFIG, nan_row: int | None = None):
    model = pendid.get_model("simple_pendulum")
    dt, n = 0.01, 120
    t = np.arange(n) * dt
    u = 0.05 * np.sin(2 * np.pi * t)
    y = pendid.simulate(model, model.nominal, [0.2, 0.0], u, dt).y[:, 0]
    rows = [f"{a:.6f},{b:.8g},{c:.8g}" for a, b, c in zip(t, u, y)]
    if nan_row is not None:
        rows[nan_row - 1] = rows[nan_row - 1].rsplit(",", 1)[0] + ",nan"
    (tmp_path / "run.csv").write_text(HEADER + "\n" + "\n".join(rows) + "\n")
    (tmp_path / "exp.yaml").write_text(config)
    return tmp_path / "exp.yaml"


def _error(capsys, argv) -> str:
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1, captured.err
    return captured.err.strip()


def test_columns_with_spaces_and_brackets_as_written(tmp_path, capsys):
    cfg = _setup(tmp_path)
    assert main(["simulate", str(cfg), "--out", str(tmp_path / "out")]) == 0
    assert "fit q 100.0 %" in capsys.readouterr().out  # the run simulated with its own parameters
    # inside {...} too: a bracketed unit after a word is part of the name (pendid's YAML loader)
    flow = CONFIG.replace("    inputs:\n      tau: torque [N m]\n", "    inputs: {tau: torque [N m]}\n")
    (tmp_path / "flow").mkdir()
    assert main(["simulate", str(_setup(tmp_path / "flow", flow)), "--out", str(tmp_path / "out_f")]) == 0
    assert "fit q 100.0 %" in capsys.readouterr().out
    # a name that starts with [ is a list inside {...}: the error says how to write it
    comma = flow.replace("torque [N m]}", "[N m] torque}")
    (tmp_path / "comma").mkdir()
    err = _error(capsys, ["simulate", str(_setup(tmp_path / "comma", comma)), "--out", str(tmp_path / "out_c")])
    assert "not valid YAML at line 5" in err and 'needs quotes ({q: "[rad] angle"})' in err
    assert not (tmp_path / "out_c").exists()


def test_nan_in_a_column_is_shown_as_a_plain_number(tmp_path, capsys):
    cfg = _setup(tmp_path, nan_row=7)
    err = _error(capsys, ["simulate", str(cfg), "--out", str(tmp_path / "out")])
    assert err.endswith("column 'angle [rad]' has 1 non-numeric or NaN value(s), first at data row 7 (found nan)"), err
    assert shown(np.float64("nan")) == "nan" and shown(np.int64(3)) == "3" and shown("x") == "'x'"


@pytest.mark.parametrize(
    "old, new, expected",
    [
        ("    outputs:", "    outptus:", "runs[0].outptus: unknown key (did you mean 'outputs'?)"),
        ("model: simple_pendulum\n", "model: simple_pendulum\nsimulaton: {substeps: 2}\n",
         "simulaton: unknown key (did you mean 'simulation'?)"),
        ("model: simple_pendulum\n", "model: simple_pendulum\nsimulation: {substep: 2}\n",
         "simulation.substep: unknown key (did you mean 'substeps'?)"),
        ("model: simple_pendulum", "model: simple_pendlum", "unknown model 'simple_pendlum' (did you mean 'simple_pendulum'?"),
        ("q: angle [rad]", "q: angle", "column 'angle' not in file (did you mean 'angle [rad]'? have: time [s], "),
        ("time: time [s]", "time: time", "column 'time' not in file (did you mean 'time [s]'?"),
        ("model: simple_pendulum\n", "model: simple_pendulum\nparameters: {Fv: {valeu: 0.1}}\n",
         "parameters.Fv.valeu: unknown key (did you mean 'value'?)"),
        ("model: simple_pendulum\n", "model: simple_pendulum\nparameters: {fv: {value: 0.1}}\n",
         "parameters.fv: model simple_pendulum has no such parameter (did you mean 'Fv'?"),
        ("model: simple_pendulum\n", "model: simple_pendulum\nextensions: [coulomb_friction:pendulm]\n",
         "model simple_pendulum has no joint 'pendulm' (did you mean 'pendulum'? have: pendulum)"),
        ("model: simple_pendulum\n", "model: simple_pendulum\nextensions: [coulomb_fiction:pivot]\n",
         "unknown effect 'coulomb_fiction' (did you mean 'coulomb_friction' or "),
    ],
)
def test_a_mistyped_key_or_name_gets_did_you_mean(tmp_path, capsys, old, new, expected):
    assert old in CONFIG
    cfg = _setup(tmp_path, CONFIG.replace(old, new, 1))
    err = _error(capsys, ["simulate", str(cfg), "--out", str(tmp_path / "out")])
    assert expected in err, err


def test_a_mistyped_name_on_the_command_line_gets_did_you_mean(capsys):
    err = _error(capsys, ["linearize", "furuta", "--at", "uprigth"])
    assert "no equilibrium 'uprigth' (did you mean 'upright'? have: " in err
    err = _error(capsys, ["linearize", "furuta", "--preset", "srv02_seed03", "--at", "upright"])
    assert "no preset 'srv02_seed03' (did you mean 'srv02_seed003'" in err


def test_did_you_mean_only_when_a_name_is_close():
    assert did_you_mean("Jarm", ["Jarm_", "Rm", "Br"]) == "did you mean 'Jarm_'?"
    assert did_you_mean("rm", ["Rm", "Br"]) == "did you mean 'Rm'?"  # a difference of case only
    assert have("zzz", ["Rm", "Br"]) == "(have: Rm, Br)"
