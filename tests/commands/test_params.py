"""``--params result.json`` and the config key ``parameters_from``: one way to reuse identified values.

The values a command uses with ``--params`` are those of the file: the same
run simulated with ``parameters: {J: {value: ...}}`` in the config gives the
same simulated outputs, bit for bit (both go through one parameter vector).
"""

from __future__ import annotations

import json

import numpy as np
import yaml

import pendid
from pendid.cli import main

VALUES = {"J": 0.07, "m_cx": 0.09, "Fv": 0.03}  # inside the simple pendulum's bounds, away from its preset


def _setup(tmp_path, extra: dict | None = None):
    tmp_path.mkdir(exist_ok=True)
    model = pendid.get_model("simple_pendulum")
    dt, n = 0.01, 150
    t = np.arange(n) * dt
    u = 0.05 * np.sin(2 * np.pi * t)
    y = pendid.simulate(model, model.nominal, [0.2, 0.0], u, dt).y
    (tmp_path / "run.csv").write_text("t,tau,q\n" + "\n".join(f"{a:.6f},{b:.8g},{c:.8g}" for a, b, c in zip(t, u, y[:, 0])))
    cfg = {"model": "simple_pendulum", "runs": [{"file": "run.csv", "inputs": {"tau": "tau"}, "outputs": {"q": "q"},
                                                  "initial_state": {"q_dot": 0.0}}], **(extra or {})}
    (tmp_path / "exp.yaml").write_text(yaml.safe_dump(cfg))
    (tmp_path / "result.json").write_text(json.dumps({"parameters": {k: {"value": v} for k, v in VALUES.items()}}))
    return tmp_path / "exp.yaml"


def _simulated(out):
    return (out / "run.csv").read_text()


def test_simulate_params_equals_the_values_in_the_config(tmp_path, capsys):
    cfg = _setup(tmp_path)
    assert main(["simulate", str(cfg), "--out", str(tmp_path / "a"), "--params", str(tmp_path / "result.json")]) == 0
    same = _setup(tmp_path / "b_cfg", {"parameters": {k: {"value": v} for k, v in VALUES.items()}})
    assert main(["simulate", str(same), "--out", str(tmp_path / "b")]) == 0
    assert _simulated(tmp_path / "a") == _simulated(tmp_path / "b")
    used = json.loads((tmp_path / "a" / "simulate.json").read_text())["parameters"]
    assert used == VALUES
    # the config key does the same as the option
    key = _setup(tmp_path / "c_cfg", {"parameters_from": "result.json"})
    assert main(["simulate", str(key), "--out", str(tmp_path / "c")]) == 0
    assert _simulated(tmp_path / "c") == _simulated(tmp_path / "a")


def test_linearize_params(tmp_path, capsys):
    _setup(tmp_path)
    assert main(["linearize", "simple_pendulum", "--at", "down", "--json", "--params", str(tmp_path / "result.json")]) == 0
    out = json.loads(capsys.readouterr().out)
    model = pendid.get_model("simple_pendulum")
    expected = pendid.linearize(model, model.parameter_vector(overrides=VALUES), at="down")
    np.testing.assert_array_equal(np.array(out["A"]), expected.A)
    assert not np.allclose(expected.A, pendid.linearize(model, model.nominal, at="down").A)


def test_bad_params_file_is_one_line(tmp_path, capsys):
    cfg = _setup(tmp_path)
    (tmp_path / "bad.json").write_text(json.dumps({"parameters": {"Jp": {"value": 1.0}}}))
    for command in (["simulate", str(cfg), "--out", str(tmp_path / "o")], ["linearize", "simple_pendulum", "--at", "down"]):
        assert main(command + ["--params", str(tmp_path / "bad.json")]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1
        assert "parameters.Jp: model simple_pendulum has no such parameter" in err, err
    assert main(["simulate", str(cfg), "--out", str(tmp_path / "o"), "--params", str(tmp_path / "missing.json")]) == 2
    assert "--params: file not found" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_every_command_but_identify_takes_params():
    from pendid.cli import build_parser

    parser = build_parser()
    for command in ("simulate", "linearize", "estimate", "swingup", "record", "diagnose"):
        args = ["linearize", "m", "--at", "down"] if command == "linearize" else [command, "c.yaml", "--out", "o"]
        assert parser.parse_args(args + ["--params", "r.json"]).params == "r.json"
