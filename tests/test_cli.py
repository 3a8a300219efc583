"""The command line: models, help, one-line usage errors, -q / -v, a closed standard output.

``pendid linearize`` is tested in tests/commands/test_linearize.py.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from pendid.cli import main
from pendid.models import model_names


def test_models_text_says_each_rigs_angle_convention(capsys):
    """The equilibria carry their angles: furuta's alpha is 0 upright (pendid/models/furuta.py, seed 003 measured it
    from hanging), the simple pendulum's q and the cart pendulum's theta are 0 hanging (seed 004 eq. 6)."""
    assert main(["models", "furuta", "simple_pendulum", "cart_pendulum"]) == 0
    lines = [line.strip() for line in capsys.readouterr().out.splitlines() if "equilibria:" in line]
    assert lines == [
        "equilibria: down (theta = 0 rad, alpha = 3.142 rad), upright (theta = 0 rad, alpha = 0 rad)",
        "equilibria: down (q = 0 rad), upright (q = 3.142 rad)",
        "equilibria: down (theta = 0 rad), upright (theta = 3.142 rad)",
    ]


def test_models_json_lists_every_rig_with_presets(capsys):
    assert main(["models", "--json"]) == 0
    models = {m["name"]: m for m in json.loads(capsys.readouterr().out)}
    assert set(models) == set(model_names())
    expected_presets = {
        "furuta": {"srv02_seed003", "srv02_seed002_nominal", "srv02_seed002_identified", "qube_servo2"},
        "double_pendulum_cart": {"seed001"},
        "cart_pendulum": {"seed004"},
        "cartpole": {"physical_cartpole"},
        "simple_pendulum": {"dfki"},
    }
    for name, presets in expected_presets.items():
        assert presets <= set(models[name]["presets"]), name
        for p in models[name]["parameters"]:
            assert p["lower"] <= p["nominal"] <= p["upper"] and p["unit"] and p["source"]


def test_console_script_help():
    """`pendid --help` and `pendid COMMAND --help` work as installed commands."""
    for args in (["--help"], ["identify", "--help"], ["linearize", "--help"]):
        res = subprocess.run([sys.executable, "-m", "pendid.cli", *args], capture_output=True, text=True)
        assert res.returncode == 0 and "usage: pendid" in res.stdout


# ------------------------------------------------- issue 17: a command line that talks
COMMANDS = ("models", "linearize", "simulate", "identify", "record", "diagnose", "estimate", "swingup", "report")


def _pendulum_config(tmp_path):
    """A one-run simple-pendulum config (the run simulated with the model's nominal values)."""
    import pendid

    model = pendid.get_model("simple_pendulum")
    t = np.arange(100) * 0.01
    u = 0.05 * np.sin(2 * np.pi * t)
    y = pendid.simulate(model, model.nominal, [0.2, 0.0], u, 0.01).y[:, 0]
    (tmp_path / "run.csv").write_text("t,tau,q\n" + "\n".join(f"{a:.6f},{b:.8g},{c:.8g}" for a, b, c in zip(t, u, y)))
    (tmp_path / "exp.yaml").write_text("model: simple_pendulum\nruns:\n  - file: run.csv\n    inputs: {tau: tau}\n"
                                       "    outputs: {q: q}\n    initial_state: {q_dot: 0.0}\n")
    return tmp_path / "exp.yaml"


def _args(command: str) -> list[str]:
    return {"models": ["models"], "linearize": ["linearize", "furuta", "--at", "down"],
            "report": ["report", "dir"]}.get(command, [command, "c.yaml", "--out", "o"])


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_takes_quiet_and_verbose(command):
    from pendid.cli import build_parser

    parser = build_parser()
    assert parser.parse_args(_args(command) + ["-q"]).quiet
    assert parser.parse_args(_args(command) + ["-v"]).verbose
    assert not parser.parse_args(_args(command)).quiet


def test_usage_errors_are_one_line(capsys):
    for argv in (["linearize", "furuta"], ["simulate", "c.yaml", "--out", "o", "-q", "-v"], ["identify", "--nope"]):
        with pytest.raises(SystemExit) as exit_:
            main(argv)
        assert exit_.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith(f"pendid {argv[0]}: error: "), err


def test_quiet_prints_only_errors(tmp_path, capsys):
    cfg = _pendulum_config(tmp_path)
    assert main(["simulate", str(cfg), "--out", str(tmp_path / "out"), "-q"]) == 0
    assert capsys.readouterr() == ("", "")
    assert (tmp_path / "out" / "simulate.json").is_file()  # the result is written all the same
    assert main(["simulate", str(cfg), "--out", str(tmp_path / "out"), "-q"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and "output directory exists" in err


def test_verbose_prints_the_phases(tmp_path, capsys):
    cfg = _pendulum_config(tmp_path)
    assert main(["simulate", str(cfg), "--out", str(tmp_path / "out"), "-v"]) == 0
    out, err = capsys.readouterr()
    phases = [line.split("] ", 1)[1] for line in out.splitlines() if line.startswith("pendid simulate [")]
    assert phases == ["loading pendid.commands.simulate", "running", f"reading the config {cfg}",
                      "read 1 run(s), 100 samples", "figure run.png", f"result complete in {tmp_path / 'out'}",
                      "done"], out
    # the progress (pendid.progress) on stderr: plain lines (not a terminal); -v adds each start and update
    lines = err.splitlines()
    assert lines[:2] == ["pendid simulate: figures ...", "pendid simulate: figures: 1/1 figures, run.png"], err
    assert len(lines) == 3 and re.fullmatch(r"pendid simulate: figures: 1/1 figures \(\d+\.\d s\)", lines[2]), err
    # the default prints the command's own lines, no phases
    assert main(["simulate", str(cfg), "--out", str(tmp_path / "out2")]) == 0
    assert "pendid simulate [" not in capsys.readouterr().out


def test_a_long_command_says_what_it_starts_before_loading(tmp_path, capsys, monkeypatch):
    """The first line is out (flushed) before the command's module, with its heavy imports, is loaded."""
    import importlib

    seen = {}
    real = importlib.import_module

    def import_module(name, *args):
        if name.startswith("pendid.commands."):
            seen[name] = capsys.readouterr().out
        return real(name, *args)

    monkeypatch.setattr(importlib, "import_module", import_module)
    cfg = _pendulum_config(tmp_path)
    assert main(["simulate", str(cfg), "--out", str(tmp_path / "out")]) == 0
    assert seen == {"pendid.commands.simulate": f"pendid simulate: {cfg} -> {tmp_path / 'out'}\n"}
    # and the command line itself loads no figures or command modules
    code = "import sys, pendid.cli; print(sorted(m for m in sys.modules if m.startswith(('matplotlib', 'pendid.commands'))))"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.stdout.strip() == "[]", res.stdout + res.stderr


@pytest.mark.parametrize("kind", ["models", "simulate"])
def test_closed_stdout_exits_quietly_141(tmp_path, kind):
    """`pendid models --json | head`: the reader closed the pipe; no traceback, exit 141 (128 + SIGPIPE)."""
    argv = ["models", "--json"] if kind == "models" else ["simulate", str(_pendulum_config(tmp_path)),
                                                          "--out", str(tmp_path / "out")]
    proc = subprocess.Popen([sys.executable, "-m", "pendid.cli", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader is gone before the first line
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 141
    assert err == ""
    assert not (tmp_path / "out").exists()  # stopped at its first line: nothing half-written


def test_a_mistyped_command_or_option_gets_did_you_mean(capsys):
    for argv, hint in ((["identfy", "c.yaml"], "did you mean 'identify'?"),
                       (["linearize", "furuta", "--at", "upright", "--lqrq", "1"], "did you mean '--lqr-q' or '--lqr-r'?")):
        with pytest.raises(SystemExit):
            main(argv)
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and hint in err, err


def test_verbose_with_json_keeps_stdout_the_answer(capsys):
    assert main(["linearize", "furuta", "--at", "upright", "--json", "-v"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["equilibrium"] == "upright"
    assert "pendid linearize [" in err and "linearising furuta at upright" in err


@pytest.mark.parametrize("command", ["simulate", "identify", "diagnose", "estimate", "swingup"])
def test_every_command_that_draws_takes_no_figures(command):
    from pendid.cli import build_parser

    parser = build_parser()
    assert parser.parse_args(_args(command) + ["--no-figures"]).no_figures
    assert not parser.parse_args(_args(command)).no_figures
    assert parser.parse_args(["swingup", "c.yaml", "--out", "o", "--no-animation"]).no_animation


def test_simulate_no_figures_writes_the_results_and_says_so(tmp_path, capsys):
    cfg = _pendulum_config(tmp_path)
    out = tmp_path / "out"
    assert main(["simulate", str(cfg), "--out", str(out), "--no-figures", "-q"]) == 0
    assert capsys.readouterr() == ("", "")  # -q: nothing on either stream
    assert not list(out.glob("*.png"))
    data = json.loads((out / "simulate.json").read_text())
    assert data["figures_skipped"] is True and data["runs"]["run"]["fit_percent"]["q"] > 99
    assert (out / "run.csv").is_file()
