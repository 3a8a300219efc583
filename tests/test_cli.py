"""The command line: models, help, one-line usage errors, -q / -v, a closed standard output.

``pendid linearize`` is tested in tests/commands/test_linearize.py.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from pendid.cli import main
from pendid.models import model_names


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
