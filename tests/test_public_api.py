"""The public Python API: ``import pendid`` is enough, and the documented examples run.

Every ```python block of docs/python_api.md and README.md runs here, in order, in
one namespace per file, in a temporary folder: the assertions inside them
(identified values within their 95 % intervals around the values the data
were simulated with, a stable discrete LQR) hold or the test fails.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest

import pendid
from pendid.errors import ConfigError, DataError

ROOT = Path(__file__).resolve().parents[1]
_BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def python_blocks(path: Path) -> list[str]:
    return _BLOCK.findall(path.read_text(encoding="utf-8"))


def test_the_api_page_has_examples():
    assert len(python_blocks(ROOT / "docs" / "python_api.md")) >= 3


@pytest.mark.parametrize("doc", ["docs/python_api.md", "README.md"])
def test_documented_python_examples_run(doc, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": "__doc_example__"}
    for k, block in enumerate(python_blocks(ROOT / doc)):
        exec(compile(block, f"{doc} python block {k + 1}", "exec"), namespace)


def test_public_face_is_exported():
    for name in pendid.__all__:
        assert hasattr(pendid, name), name
    for name in ("ModelBuilder", "PlantModel", "Run", "Identifier", "IdentifyConfig", "apply_effects",
                 "resolve_model", "identify", "write_report"):
        assert name in pendid.__all__
    # pendid.identify, .diagnose and .estimate are both the subpackages and the functions of pendid.api
    assert callable(pendid.identify) and callable(pendid.diagnose) and callable(pendid.estimate)
    assert pendid.identify.Identifier is pendid.Identifier
    from pendid.diagnose.diagnosis import Diagnosis

    assert pendid.diagnose.Diagnosis is Diagnosis


def test_estimate_and_identify_options_are_checked_in_one_line():
    model = pendid.get_model("simple_pendulum")
    t = np.arange(0, 1, 0.01)
    run = pendid.Run.from_arrays(t, u=np.zeros(t.size), y=np.zeros(t.size), model=model, name="a")
    with pytest.raises(ConfigError, match=r"estimate.measurement_noise: missing output\(s\) q that run 'a' measures"):
        pendid.estimate(model, run, measurement_noise={"theta": {"noise_std": 1e-3}})
    with pytest.raises(ConfigError, match="identify: max_iterations"):
        pendid.identify(model, [run], free=["J"], max_iterations=0)


def test_nominal_is_a_value_linearize_takes_it():
    model = pendid.get_model("simple_pendulum")
    assert np.array_equal(model.nominal, [q.nominal for q in model.parameters])
    lin = pendid.linearize(model, model.nominal, at="down")
    assert lin.A.shape == (model.nx, model.nx)


def test_run_from_arrays_bad_input_is_one_line():
    model = pendid.get_model("simple_pendulum")
    t = np.arange(0, 1, 0.01)
    with pytest.raises(DataError, match=r"run 'a': y: q: expected 100 samples \(as t\), found 99"):
        pendid.Run.from_arrays(t, u=np.zeros(t.size), y={"q": np.zeros(99)}, model=model, name="a")
    with pytest.raises(ConfigError, match="run 'a': y: no signal 'theta'"):
        pendid.Run.from_arrays(t, u=np.zeros(t.size), y={"theta": np.zeros(100)}, model=model, name="a")
    with pytest.raises(DataError, match="strictly increasing"):
        pendid.Run.from_arrays(t[::-1], u=np.zeros(t.size), y=np.zeros(t.size), model=model, name="a")


def test_discrete_lqr_matches_the_riccati_recursion():
    """K from solve_discrete_are equals the limit of the finite-horizon Riccati recursion on (Ad, Bd)."""
    model = pendid.get_model("cartpole")
    lin = pendid.linearize(model, model.nominal, at="upright")
    Q, R = np.diag([1.0, 1.0, 1.0, 1.0]), np.array([[1.0]])
    K = pendid.lqr(lin, np.diag(Q), 1.0, dt=0.01)
    Ad, Bd = lin.discretize(0.01)
    P = Q.copy()
    for _ in range(20000):
        Kk = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
        P = Q + Ad.T @ P @ (Ad - Bd @ Kk)
    np.testing.assert_allclose(K, Kk, rtol=1e-6)
    assert np.all(np.abs(np.linalg.eigvals(Ad - Bd @ K)) < 1)
    with pytest.raises(ConfigError, match="dt: expected a sampling period > 0 s"):
        pendid.lqr(lin, np.diag(Q), 1.0, dt=0.0)


def test_to_control_gives_the_same_system_or_one_line():
    model = pendid.get_model("cartpole")
    lin = pendid.linearize(model, model.nominal, at="upright")
    try:
        import control
    except ImportError:
        with pytest.raises(ImportError, match=r"pip install 'pendid\[control\]'"):
            lin.to_control()
        return
    sys_c = lin.to_control()
    np.testing.assert_array_equal(sys_c.A, lin.A)
    sys_d = lin.to_control(0.01)
    K, _, _ = control.dlqr(sys_d, np.eye(model.nx), np.eye(1))
    np.testing.assert_allclose(K, pendid.lqr(lin, np.ones(model.nx), 1.0, dt=0.01), rtol=1e-6)


def test_to_control_without_python_control(monkeypatch):
    lin = pendid.linearize(pendid.get_model("cartpole"), pendid.get_model("cartpole").nominal, at="upright")
    monkeypatch.setitem(sys.modules, "control", None)
    with pytest.raises(ImportError, match=r"pip install 'pendid\[control\]'"):
        lin.to_control()


def test_swingup_function_gives_what_the_command_gives(tmp_path):
    """pendid.swingup on objects and `pendid swingup` on the same config (the shipped SRV02 one, energy
    controller only): the same closed-loop metrics, solver timings aside."""
    import json

    import yaml

    from pendid.cli import main

    raw = yaml.safe_load((ROOT / "configs" / "swingup_furuta_srv02.yaml").read_text())
    raw["runs"] = [r for r in raw["runs"] if r["name"] == "energy"]
    raw["swingup"]["controllers"] = {"energy": raw["swingup"]["controllers"]["energy"]}
    (tmp_path / "energy.yaml").write_text(yaml.safe_dump(raw))
    assert main(["swingup", str(tmp_path / "energy.yaml"), "--out", str(tmp_path / "out")]) == 0
    expected = json.loads((tmp_path / "out" / "swingup.json").read_text())["controllers"]["energy"]["metrics"]
    out = pendid.swingup(pendid.get_model(raw["model"]), extensions=raw.get("extensions", []),
                         preset=raw["preset"], **raw["swingup"])
    result, metrics = out["energy"]
    metrics = json.loads(json.dumps(metrics, default=float))
    for key in ("solver", "planner"):
        expected.pop(key, None)
        metrics.pop(key, None)
    assert metrics == expected


def _fresh(code: str) -> str:
    """Run ``code`` in a new interpreter (this one has imported everything already); its standard output."""
    import subprocess

    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    return res.stdout.strip()


def test_import_pendid_loads_neither_plotting_nor_scipy_signal():
    """``import pendid`` (and the command line) is lazy: matplotlib and scipy.signal only where used (issue 16)."""
    heavy = ("matplotlib", "scipy.signal", "pendid.plotting")
    for statement in ("import pendid", "import pendid.cli", "import pendid.commands.identify"):
        loaded = _fresh(f"import sys; {statement}; print(sorted(m for m in sys.modules if m in {heavy!r}))")
        assert loaded == "[]", (statement, loaded)
    # nor CasADi, pandas or the models: the package itself is the version and the errors
    assert _fresh("import sys, pendid; print(sorted(m for m in sys.modules if m.startswith(('casadi', 'pandas', "
                  "'pendid.models'))))") == "[]"


def test_public_names_resolve_whoever_imports_their_module_first():
    """``pendid.identify`` / ``.simulate`` stay callable when a submodule import bound the module first."""
    code = ("import pendid.simulate, pendid.identify.problem, pendid\n"
            "import pendid.diagnose.engine, pendid.estimate.ekf\n"
            "assert all(callable(m) for m in (pendid.simulate, pendid.identify, pendid.diagnose, pendid.estimate))\n"
            "assert pendid.simulate.simulate_closed_loop is pendid.simulate_closed_loop\n"
            "from pendid import Identifier, IdentificationResult, get_model, linearize, plotting\n"
            "assert pendid.identify.Identifier is Identifier\n"
            "missing = [n for n in pendid.__all__ if not hasattr(pendid, n)]\n"
            "assert not missing, missing\n"
            "try:\n    pendid.no_such_name\nexcept AttributeError as e:\n    print(e)\n")
    assert _fresh(code) == "module 'pendid' has no attribute 'no_such_name'"
