"""The real QUBE-Servo 2 recordings (../shared/data/qube_servo2_closed_loop), identified in closed loop.

Skipped when ../shared/data is absent (a fresh clone without the shared data).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from pendid.cli import main

from tests.paths import CONFIGS, SHARED_DATA

SHARED = SHARED_DATA / "qube_servo2_closed_loop"

pytestmark = [
    pytest.mark.shared,
    pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/data/qube_servo2_closed_loop not present (fresh clone without the shared data)"),
]


def test_closed_loop_identification_validates_on_other_runs(tmp_path):
    """Two training runs (2-6 s), two validation runs over their whole 19 s.

    Measured with the full config (README): validation fits 88-94 %; from the
    maker's nominal values the same validation runs fall over (fit < 0 %), so
    80 % fails if the closed loop, the sign conventions or the fit are wrong.
    """
    cfg = yaml.safe_load((CONFIGS / "identify_qube_servo2.yaml").read_text())
    train = [r for r in cfg["runs"] if r["role"] == "train"][:2]
    val = [r for r in cfg["runs"] if r["role"] == "validation"][:2]
    for r in train:
        r["window"] = [2.0, 6.0]
    for r in train + val:
        r["file"] = str(SHARED / Path(r["file"]).name)
    cfg["runs"] = train + val
    path = tmp_path / "qube.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    out = tmp_path / "out"
    assert main(["identify", str(path), "--out", str(out)]) == 0
    data = json.loads((out / "result.json").read_text())
    assert data["status"] == "converged"
    for run_name, fits in data["fit"]["validation"].items():
        for output, fit in fits.items():
            assert fit > 80.0, (run_name, output, fit)
    # the motor resistance comes back near the maker's 8.4 ohm (measured: 7.8 ohm)
    assert 6.0 < data["parameters"]["Rm"]["value"] < 10.0
