"""A rig from outside the package: a Python file, module:function or entry point named in ``model:``.

The rig is ``examples/gantry_crane/rig.py`` (a 100 kg trolley with a hanging
load, written with the public ``ModelBuilder`` only), copied with its configs
into a temporary folder: it is no built-in.  Every truth value asserted below
is one the copied configs plant in the virtual lab (``record.truth``): ``M =
118 kg``, ``l = 1.05 m``, ``B = 240 N s/m``, ``Bp = 2 N m s/rad`` and, in
``crane_friction.yaml``, 60 N of Coulomb friction on the trolley, three times
the bench-top bound (20 N) the effect library had before its bounds followed
the rig's scale.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import textwrap
from importlib import metadata
from pathlib import Path

import pandas as pd
import pytest
import yaml

from pendid.cli import main
from pendid.config import config_model, load_config
from pendid.data import load_runs
from pendid.effects import effect_info
from pendid.errors import ConfigError
from pendid.models import resolve_model
from tests.paths import REPO

EXAMPLE = REPO / "examples" / "gantry_crane"
TRUTH = {"M": 118.0, "l": 1.05, "B": 240.0, "Bp": 2.0}  # crane.yaml's record.truth.parameters
FC_TRUE = 60.0  # crane_friction.yaml's planted Coulomb friction, N
OLD_PRISMATIC_FC_UPPER = 20.0  # the library's absolute bound before the scale existed, N


@pytest.fixture()
def crane(tmp_path):
    for name in ("rig.py", "crane.yaml", "crane_friction.yaml"):
        shutil.copy(EXAMPLE / name, tmp_path / name)
    cfg = yaml.safe_load((tmp_path / "crane.yaml").read_text())
    assert cfg["record"]["truth"]["parameters"] == TRUTH and cfg["model"] == "rig.py"
    return tmp_path


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_user_rig_recorded_identified_and_its_friction_diagnosed(crane, capsys):
    sha = _sha(crane / "rig.py")
    assert main(["record", str(crane / "crane.yaml"), "--out", str(crane / "data")]) == 0
    assert main(["identify", str(crane / "crane.yaml"), "--out", str(crane / "ident")]) == 0
    result = json.loads((crane / "ident" / "result.json").read_text())
    assert result["model"] == "gantry_crane"
    assert result["model_source"] == {"spec": "rig.py", "kind": "file", "target": str((crane / "rig.py").resolve()),
                                      "file": str((crane / "rig.py").resolve()), "sha256": sha}
    for name, truth in TRUTH.items():
        lo, hi = result["parameters"][name]["ci95"]
        assert lo <= truth <= hi, f"{name}: truth {truth} outside [{lo}, {hi}]"
        assert result["parameters"][name]["initial"] != truth  # started from the datasheet, off the truth

    # simulate and estimate run on the same rig file and say where it came from
    assert main(["simulate", str(crane / "crane.yaml"), "--out", str(crane / "sim")]) == 0
    sim = json.loads((crane / "sim" / "simulate.json").read_text())
    assert sim["model_source"]["sha256"] == sha
    est_cfg = yaml.safe_load((crane / "crane.yaml").read_text())
    est_cfg["estimate"] = {"parameters_from": "ident/result.json",
                           "measurement_noise": {"x": {"noise_std": 2e-5}, "phi": {"counts_per_rev": 4096}}}
    (crane / "estimate.yaml").write_text(yaml.safe_dump(est_cfg))
    assert main(["estimate", str(crane / "estimate.yaml"), "--out", str(crane / "est")]) == 0
    assert json.loads((crane / "est" / "estimate.json").read_text())["model_source"]["kind"] == "file"

    # 60 N of dry friction on the trolley: named, and recovered inside its interval
    assert main(["record", str(crane / "crane_friction.yaml"), "--out", str(crane / "friction")]) == 0
    # the data's scale reaches the bounds: the training run's largest |u|, and the trolley's viscous bound
    # 2 F / v from its recorded speed v (1 m/s is assumed without data)
    cfg = load_config(crane / "crane_friction.yaml")
    scaled = config_model(cfg, load_runs(cfg, config_model(cfg)))
    u_max = float(pd.read_csv(crane / "friction" / "train.csv", skipinitialspace=True)["u"].abs().max())
    assert scaled.scale.from_data and scaled.scale.inputs["u"] == pytest.approx(u_max)
    v = scaled.scale.joints["trolley"].velocity
    assert v > 0.1 and v != 1.0
    assert effect_info("viscous_friction:trolley", scaled).parameters[0].upper == pytest.approx(2 * 100 * 9.81 / v)
    assert main(["diagnose", str(crane / "crane_friction.yaml"), "--out", str(crane / "diag")]) == 0
    dg = json.loads((crane / "diag" / "diagnosis.json").read_text())
    assert dg["cause"] == ["coulomb_friction:trolley"], dg["verdict"]
    assert dg["model_source"]["sha256"] == sha
    chosen = next(c for c in dg["candidates"] if c["name"] == "coulomb_friction:trolley" and c["chosen"])
    fc = chosen["parameters"]["Fc_trolley"]
    assert fc["ci95"][0] <= FC_TRUE <= fc["ci95"][1] and not fc["at_bound"]
    assert fc["upper"] > FC_TRUE > OLD_PRISMATIC_FC_UPPER
    truth = yaml.safe_load((crane / "friction" / "truth.yaml").read_text())
    assert truth["model_source"]["sha256"] == sha


def test_swingup_runs_on_the_user_rig(crane):
    # anti_sway.yaml: the load released at 0.3 rad is brought back to rest within 0.05 rad by the NMPC
    shutil.copy(EXAMPLE / "anti_sway.yaml", crane / "anti_sway.yaml")
    assert main(["swingup", str(crane / "anti_sway.yaml"), "--out", str(crane / "sway")]) == 0
    summary = json.loads((crane / "sway" / "swingup.json").read_text())
    assert summary["model"] == "gantry_crane" and summary["model_source"]["sha256"] == _sha(crane / "rig.py")
    assert summary["controllers"]["nmpc"]["metrics"]["success"]


def test_effect_bounds_follow_the_rig_and_a_config_overrides_them(crane):
    model = resolve_model(str(crane / "rig.py"))
    # datasheet preset M = 100 kg, m = 20 kg, l = 0.9 m.  The trolley's inertia from AD at rest is M (the hanging
    # load does not load the rail's direction), so the Coulomb bound is twice its weight, 2 M g.  The rope's inertia
    # with the trolley free is m l^2 M / (M + m), and a quarter turn from rest gravity accelerates it by g / l, so its
    # bound is 2 m g l M / (M + m)
    M, m, l, g = 100.0, 20.0, 0.9, 9.81
    fc = effect_info("coulomb_friction:trolley", model).parameters[0]
    assert fc.upper == pytest.approx(2 * M * g)
    assert effect_info("coulomb_friction:rope", model).parameters[0].upper == pytest.approx(2 * m * g * l * M / (M + m))
    # a value beyond the derived bound is refused ... unless the config's parameters widen it
    spec = yaml.safe_load((crane / "crane.yaml").read_text())
    spec["extensions"] = ["coulomb_friction:trolley"]
    spec["parameters"]["Fc_trolley"] = {"value": 3000.0, "free": True}
    (crane / "wide.yaml").write_text(yaml.safe_dump(spec))
    with pytest.raises(ConfigError, match=r"parameters\.Fc_trolley\.value: expected within \[0, 1962\]"):
        load_config(crane / "wide.yaml")
    spec["parameters"]["Fc_trolley"]["upper"] = 5000.0
    (crane / "wide.yaml").write_text(yaml.safe_dump(spec))
    assert "Fc_trolley" in config_model(load_config(crane / "wide.yaml")).parameter_names


def test_models_lists_files_modules_and_entry_points(crane, monkeypatch, capsys):
    pkg = crane / "mylab"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    shutil.copy(crane / "rig.py", pkg / "rigs.py")
    monkeypatch.syspath_prepend(str(crane))
    ep = metadata.EntryPoint(name="crane", value="mylab.rigs:build", group="pendid.models")
    monkeypatch.setattr(metadata, "entry_points", lambda group=None: [ep] if group == "pendid.models" else [])
    assert main(["models", "--json"]) == 0
    listed = {m["name"]: m["source"] for m in json.loads(capsys.readouterr().out)}
    assert listed["furuta"]["kind"] == "built-in"
    assert listed["gantry_crane"]["kind"] == "entry point" and listed["gantry_crane"]["target"] == "mylab.rigs:build"
    assert listed["gantry_crane"]["sha256"] == _sha(pkg / "rigs.py")
    assert main(["models", str(crane / "rig.py"), "mylab.rigs:build"]) == 0
    out = capsys.readouterr().out
    assert f"source:     file {crane / 'rig.py'}" in out and "source:     module mylab.rigs:build" in out
    # linearize takes the file and module:function too, with the same A
    assert main(["linearize", str(crane / "rig.py"), "--at", "rest", "--json"]) == 0
    a = json.loads(capsys.readouterr().out)
    assert main(["linearize", "mylab.rigs:build", "--at", "rest", "--json"]) == 0
    b = json.loads(capsys.readouterr().out)
    assert a["A"] == b["A"] and a["model_source"]["sha256"] == _sha(crane / "rig.py")
    # the linearisation is the crane's: x'' = (m g / M) phi at rest, 20 * 9.81 / 100
    assert a["A"][2][1] == pytest.approx(20 * 9.81 / 100)


GOOD = textwrap.dedent("""
    from pendid.models import ModelBuilder

    def build():
        b = ModelBuilder("bad", "a broken rig")
        q = b.state("q", "rad"); w = b.state("w", "rad/s")
        T = b.input("T", "N m")
        J = b.parameter("J", 1.0, 0.1, 10.0, "kg m^2", "test")
        f = b.joint("pivot", position="q", velocity="w", unit="N m")
        b.ode(q=w, w=(T + f) / J)
        b.output("q", q, "rad")
        return b.build()
""")

BROKEN = {
    "syntax": (GOOD.replace("def build():", "def build(:"), r"rig file does not import: SyntaxError"),
    "import": ("import no_such_module_here\n" + GOOD, r"does not import: ModuleNotFoundError: No module named"),
    "no_build": (GOOD.replace("def build():", "def make():"), r"defines no build\(\) function"),
    "raises": (GOOD.replace("return b.build()", 'raise RuntimeError("no")'),
               r"build\(\) raised RuntimeError: no"),
    "returns": (GOOD.replace("return b.build()", "return 42"), r"build\(\) returned int, expected a pendid PlantModel"),
    "duplicate": (GOOD.replace('b.output("q", q, "rad")', 'b.output("q", q, "rad"); b.output("q", w, "rad/s")'),
                  r"model bad: output 'q' declared twice"),
    "output_size": (GOOD.replace('b.output("q", q, "rad")', 'import casadi as ca; b.output("q", ca.vertcat(q, w), "rad")'),
                    r"the output expressions have 2 entries for 1 declared outputs \(q\)"),
    "joint_state": (GOOD.replace('position="q"', 'position="z"'), r"joint pivot position state 'z' unknown"),
    "stray_symbol": (GOOD.replace("(T + f) / J", "(T + f) / J + __import__('casadi').SX.sym('k')"),
                     r"the dynamics use 'k', which is no declared state"),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_a_broken_rig_file_is_one_line_naming_the_file(tmp_path, capsys, case):
    text, message = BROKEN[case]
    rig = tmp_path / f"{case}.py"
    rig.write_text(text)
    assert main(["models", str(rig)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"pendid models: error: {rig}: ") and __import__("re").search(message, err), err
    # through a config the same line comes after the config's name, and no result is written
    cfg = {"model": rig.name, "runs": [{"file": "run.csv", "inputs": {"T": "T"}, "outputs": {"q": "q"}}]}
    (tmp_path / "exp.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["simulate", str(tmp_path / "exp.yaml"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"exp.yaml: {rig}: " in err and __import__("re").search(message, err), err
    assert not (tmp_path / "out").exists()


def test_a_good_rig_file_and_missing_ones(tmp_path, capsys):
    (tmp_path / "good.py").write_text(GOOD)
    assert resolve_model(str(tmp_path / "good.py")).name == "bad"
    assert main(["models", str(tmp_path / "missing.py")]) == 2
    assert f"rig file {tmp_path / 'missing.py'} not found" in capsys.readouterr().err
    assert main(["linearize", "no_such_pkg.rigs:build", "--at", "rest"]) == 2
    assert "module no_such_pkg.rigs does not import: ModuleNotFoundError" in capsys.readouterr().err
