"""The virtual lab (pendid.lab), the one controller protocol and the one config -> parameters rule."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import pendid
from pendid.controllers import FilteredPD, Policy, StateFeedback
from pendid.effects import apply_effects
from pendid.errors import ConfigError
from pendid.identify.parameters import ParameterSet
from pendid.lab import Sensors, TruePlant, build_true_plant, closed_loop
from pendid.lab.schema import IntegrationConfig, SensorConfig
from pendid.models.base import ModelBuilder
from pendid.parameters import parameter_values, result_values
from pendid.simulate import simulate, simulate_closed_loop

PACKAGE = Path(pendid.__file__).parent


def pendulum():
    """A torque-driven damped pendulum m l^2 q'' = tau - m g l sin q - b q' (q = 0 hanging)."""
    b = ModelBuilder("lab_pendulum", "lab test pendulum")
    q = b.state("q", "rad")
    w = b.state("w", "rad/s")
    tau = b.input("tau", "N m")
    m = b.parameter("m", 0.5, 0.1, 2.0, "kg", "test")
    length = b.parameter("l", 0.3, 0.1, 1.0, "m", "test")
    damp = b.parameter("b", 0.02, 0.0, 1.0, "N m s", "test")
    b.joint("pivot", position="q", velocity="w", unit="N m")
    b.ode(q=w, w=(tau - damp * w - m * 9.81 * length * ca.sin(q)) / (m * length**2))
    b.output("q", q, "rad")
    b.equilibrium("down", [0, 0], [0])
    b.energy(0.5 * m * length**2 * w**2 + m * 9.81 * length * (1 - ca.cos(q)), conservative={"b": 0.0})
    return b.build()


MODEL = pendulum()
RK4 = IntegrationConfig(method="rk4", substeps=4)


def _delayed_plant(delay: float, form: str, dt: float) -> TruePlant:
    effects = [{"name": "input_delay", "values": {"tau_delay": delay}}]
    return build_true_plant(MODEL, preset=None, effects=effects, integration=RK4, dt=dt, delay=form)


class _Replay:
    """A policy replaying a fixed input sequence (open loop through the closed-loop machinery)."""

    name = "replay"

    def __init__(self, U):
        self.U = U

    def reset(self) -> None:
        pass

    def step(self, k, t, y, x):
        return self.U[k]


# ------------------------------------------------------------- protocol
def test_every_controller_implements_the_one_policy_protocol():
    from pendid.nmpc.policies import EnergySwingup, NMPCPolicy, SwingupController

    pd = FilteredPD(outputs=["q"], kp=[2.0], kd=[0.1], tau=50.0)
    sf = StateFeedback(K=np.array([[1.0, 0.2]]), x_ref=np.zeros(2), u_ref=np.zeros(1))
    for ctrl in (pd, sf):
        assert isinstance(ctrl.policy(MODEL, 0.01), Policy)
    for cls in (EnergySwingup, NMPCPolicy, SwingupController):
        assert callable(getattr(cls, "step", None)) and callable(getattr(cls, "reset", None)), cls
        assert "__call__" not in vars(cls), cls  # one protocol: no second calling convention


def test_numeric_loop_equals_the_in_graph_closed_loop():
    """The lab's loop with a controller's policy gives the trajectory of simulate's CasADi loop (no sensors)."""
    dt, n = 0.01, 300
    p = MODEL.nominal
    pd = FilteredPD(outputs=["q"], kp=[3.0], kd=[0.2], tau=40.0, sign=-1.0, u_limit=0.8)
    ref = np.where(np.arange(n) * dt > 0.5, 0.4, 0.0)[:, None]
    uff = 0.05 * np.sin(np.arange(n) * 0.07)[:, None]
    sim = simulate_closed_loop(MODEL, pd, p, [0.1, 0.0], dt, n, reference=ref, feedforward=uff,
                               c0=np.zeros(2), method="rk4", substeps=4)
    plant = build_true_plant(MODEL, preset=None, integration=RK4, dt=dt, delay="sample_mean")
    run = closed_loop(plant, pd.policy(MODEL, dt, reference=ref, feedforward=uff), [0.1, 0.0],
                      np.arange(n) * dt, np.zeros((n, 1)))
    assert not run.diverged
    np.testing.assert_allclose(run.x, sim.x, atol=1e-12)
    np.testing.assert_allclose(run.u, sim.u, atol=1e-12)
    assert np.ptp(run.u) > 0.5  # the loop did act (and saturate: limit 0.8)


# ---------------------------------------------------------------- delay
def test_both_delay_forms_agree_on_a_whole_number_of_samples_and_not_otherwise():
    """Exact (record) and interval-mean (swing-up) delays coincide when d / dt is whole (pendid.delay)."""
    dt, n = 0.005, 120
    U = np.r_[np.zeros(4), np.sin(np.arange(n - 4) * 0.3)][:, None]  # at rest before the run
    t = np.arange(n) * dt

    def run(delay, form):
        return closed_loop(_delayed_plant(delay, form, dt), _Replay(U), [0.05, 0.0], t, np.zeros((n, 1))).x

    np.testing.assert_allclose(run(2 * dt, "exact"), run(2 * dt, "sample_mean"), atol=1e-12)
    # the open-loop simulator (interval means) is the sample-mean form at any delay
    mean = run(0.0123, "sample_mean")
    ol = simulate(apply_effects(MODEL, ["input_delay"]), parameter_values(
        apply_effects(MODEL, ["input_delay"]), parameters={"tau_delay": 0.0123}), [0.05, 0.0], U, dt,
        method="rk4", substeps=4)
    np.testing.assert_allclose(mean, ol.x, atol=1e-12)
    assert np.max(np.abs(run(0.0123, "exact") - mean)) > 1e-6


def test_exact_delay_open_and_closed_loop_agree():
    """The record's open-loop mapaccum and the sample-by-sample closed loop integrate the same pieces."""
    dt, n = 0.004, 100
    rng = np.random.default_rng(11)
    t = np.round(np.arange(n) * dt + np.r_[0.0, rng.uniform(-1e-3, 1e-3, n - 1)], 6)
    U = rng.uniform(-0.2, 0.2, size=(n, 1))
    plant = _delayed_plant(0.0061, "exact", dt)
    X, _ = plant.open_loop(np.array([0.05, 0.0]), t, U)
    run = closed_loop(plant, _Replay(U), [0.05, 0.0], t, np.zeros((n, 1)))
    np.testing.assert_allclose(run.x, X, atol=1e-12)


# --------------------------------------------------------------- sampler
def test_sensors_round_noisy_values_to_whole_steps():
    sensors = Sensors.of(["q"], {"q": SensorConfig(counts_per_rev=1024, noise_std=0.01)})
    step = 2 * np.pi / 1024
    y = np.linspace(-1, 1, 50)[:, None]
    noise = np.random.default_rng(3).standard_normal((50, 1))
    ym = sensors.measure(y, noise)
    np.testing.assert_allclose(ym / step, np.round(ym / step), atol=1e-9)
    assert np.max(np.abs(ym - y - 0.01 * noise)) <= step / 2 + 1e-12
    assert y[0, 0] == -1.0  # the true outputs are not modified


# ----------------------------------------------------------- parameters
def test_one_rule_preset_effects_values_ties_result(tmp_path):
    model = apply_effects(pendid.get_model("furuta"), ["coulomb_friction:arm"])
    effects = [{"name": "coulomb_friction:arm", "values": {"Fc_arm": 0.013}}]
    preset = model.parameter_vector(None)
    p = parameter_values(model, effects=effects)
    assert p[model.parameter_index("Fc_arm")] == 0.013
    p = parameter_values(model, effects=effects, parameters={"Fc_arm": {"value": 0.02}, "Bp": {"tie": "Br"}})
    assert p[model.parameter_index("Fc_arm")] == 0.02
    assert p[model.parameter_index("Bp")] == preset[model.parameter_index("Br")]
    path = tmp_path / "result.json"
    path.write_text(json.dumps({"parameters": {"Br": {"value": 0.5}, "nope": {"value": 1.0}}}))
    with pytest.raises(ConfigError, match=r"cfg.yaml: x.from: .*parameters.nope: model furuta has no such"):
        result_values(path, model, key="x.from", where="cfg.yaml")
    result = result_values(path, model, key="x.from", where="cfg.yaml", unknown="ignore")
    assert result == {"Br": 0.5}
    assert parameter_values(model, result=result)[model.parameter_index("Br")] == 0.5


def test_parameter_set_honours_extension_values_like_every_command():
    """The row of issue 11: ParameterSet ignored extension values that simulate, record and swing-up honour."""
    model = apply_effects(pendid.get_model("furuta"), ["coulomb_friction:arm"])
    effects = [{"name": "coulomb_friction:arm", "values": {"Fc_arm": 0.013}}]
    ps = ParameterSet.build(model, free=["Fc_arm"], effects=effects)
    np.testing.assert_array_equal(ps.values, parameter_values(model, effects=effects))
    assert ps.q0[0] == 0.013


def test_no_library_module_imports_the_command_layer():
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE)
        if rel.parts[0] == "commands" or rel.name == "cli.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            offenders += [f"{rel}: {n}" for n in names if n.startswith("pendid.commands")]
    assert offenders == []
