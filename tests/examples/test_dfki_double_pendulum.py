"""The DFKI double pendulum example (examples/dfki_double_pendulum/): a user's rig file on real runs.

The rig is not built in: ``rig.py`` is loaded from its file, as the example's
``run.py`` does.  Skipped when ../shared/data/dfki_double_pendulum is absent
(a fresh clone without the shared data).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.paths import REPO, SHARED_DATA

EXAMPLE = REPO / "examples" / "dfki_double_pendulum"
SHARED = SHARED_DATA / "dfki_double_pendulum"

pytestmark = [
    pytest.mark.shared,
    pytest.mark.skipif(
        not SHARED.is_dir(),
        reason="../shared/data/dfki_double_pendulum not present (fresh clone without the shared data)",
    ),
]


def _module(name: str):
    spec = importlib.util.spec_from_file_location(f"_dfki_example_{name}", EXAMPLE / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _config(tmp_path: Path, source: str, runs: dict[str, tuple[str, list[float]]], **changes) -> Path:
    """The example's config ``source`` with only ``runs`` (name -> role, window), data paths absolute.

    Written beside a copy of rig.py, so that ``model: rig.py`` resolves as in the example.
    """
    cfg = yaml.safe_load((EXAMPLE / source).read_text())
    by_name = {r["name"]: r for r in cfg["runs"]}
    cfg["runs"] = []
    for name, (role, window) in runs.items():
        r = dict(by_name[name], role=role, window=window)
        r["file"] = str((SHARED / f"{name}.csv").resolve())
        cfg["runs"].append(r)
    cfg.update(changes)
    (tmp_path / "rig.py").write_text((EXAMPLE / "rig.py").read_text())
    path = tmp_path / source
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def test_rig_hangs_at_rest_and_the_lab_model_follows_a_real_run(tmp_path):
    """The lab's model_2.0 in the rig file: at rest hanging down, and 2 s of a real run in 0.5 s pieces.

    The fits of 2 s of trajectory_01 (four 0.5 s pieces, each from the measured
    state at its start, nothing fitted) were measured at q1 90.3 %, q2 78.1 %;
    the same model without its friction gives 70.7 % and 32.8 %, the lab's
    earlier model_1.0 66.6 % and 55.0 %, so 85 % and 70 % fail if the
    equations, a sign or the friction are wrong.
    """
    rig = _module("rig")
    run = _module("run")
    model = rig.build()
    assert [j.name for j in model.joints] == ["shoulder", "elbow"]
    p = model.parameter_vector("lab_model_2")
    xdot = np.asarray(model.f(np.zeros(4), np.zeros(2), p)).ravel()
    assert np.allclose(xdot, 0.0, atol=1e-12)
    # a small deflection of link 1 accelerates it back towards hanging
    xdot = np.asarray(model.f([0.1, 0.0, 0.0, 0.0], np.zeros(2), p)).ravel()
    assert xdot[2] < 0.0

    path = _config(tmp_path, "lab_model_2.yaml", {"trajectory_01": ("train", [0.0, 2.0])})
    cfg, model, runs = run.load(path)
    assert len(runs) == 4
    fits = run.simulate_fits(cfg, model, runs)["trajectory_01"]
    assert fits["q1"] > 85.0 and fits["q2"] > 70.0, fits


def test_short_identification_finds_the_elbow_friction(tmp_path):
    """From the lab's model_2.0 without friction, fit the four friction parameters to 2 s of one run.

    identify.yaml's runs, shortened: trained on 2 s of trajectory_01, validated
    on 2 s of trajectory_03 (0.5 s pieces, every piece's initial state fitted).
    Measured: only the Coulomb friction of joint 2 is asked for, cf2 = 0.134
    N m (b1, b2, cf1 at 0), between the lab's two published values 0.078
    (model_2.0) and 0.186 (model_1.0); the validation fit of q2_dot rises
    from 73.7 % (frictionless) to 88.9 %, of q2 from 92.0 % to 96.5 %.
    """
    from pendid.identify import identify

    run = _module("run")
    path = _config(
        tmp_path, "identify.yaml",
        {"trajectory_01": ("train", [0.0, 2.0]), "trajectory_03": ("validation", [0.0, 2.0])},
        preset="lab_model_2_frictionless",
        parameters={name: {"free": True} for name in ("b1", "b2", "cf1", "cf2")},
    )
    cfg, model, runs = run.load(path)
    result = identify(cfg, model, runs).to_dict()
    assert result["status"] == "converged"
    cf2 = result["parameters"]["cf2"]
    assert 0.078 < cf2["value"] < 0.186, cf2
    assert cf2["ci95"][0] > 0.0
    fit = result["fit"]["validation"]["trajectory_03"]
    assert fit["q2_dot"] > 85.0 and fit["q2"] > 94.0, fit
