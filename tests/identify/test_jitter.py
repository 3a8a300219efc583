"""Time-stamp jitter (issue 13): runs stay on their recorded time stamps, and the fit is unbiased.

The Furuta runs are recorded by ``pendid record`` with 0.2 ms jitter on a 4 ms
step (5 %), as in the issue; the true plant is the model itself (no hidden
effect), so the only error source besides quantisation is the timing.
Simulated over the recorded intervals, every true value lies inside its 95 %
interval; resampled onto the 4 ms grid (``dt: 0.004``, what pendid did by
default before) the fit is biased: computed on these runs, Jarm -15 %, Br
-17 %, Bp -12 %, Jp -1.1 %, Rm +0.7 %, every one outside its interval.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from pendid.cli import main
from pendid.config import ParameterConfig, load_config
from pendid.controllers import StateFeedback
from pendid.data import Run, load_runs
from pendid.identify import Identifier, identify
from pendid.models import get_model
from pendid.record import parse_record_config, record
from pendid.simulate import simulate, simulate_closed_loop

RUNS = """
runs:
  - name: pulses
    file: {dir}/pulses.csv
    initial_state: {{theta_dot: 0.0, alpha_dot: 0.0}}
    role: train
    inputs: {{V: V}}
    outputs: {{theta: theta, alpha: alpha}}{dt}
  - name: chirp
    file: {dir}/chirp.csv
    initial_state: {{theta_dot: 0.0, alpha_dot: 0.0}}
    role: train
    inputs: {{V: V}}
    outputs: {{theta: theta, alpha: alpha}}{dt}
"""

RECORD = """
name: jitter
model: furuta
preset: srv02_seed002_nominal
record:
  seed: 13
  dt: 0.004
  time_jitter: 0.0002
  truth:
    preset: srv02_seed002_nominal
    parameters: {Rm: 2.3834, Br: 2.1e-3, Bp: 4.0e-4}
  integration: {method: rk4, substeps: 20}
  sensors:
    theta: {counts_per_rev: 4096}
    alpha: {counts_per_rev: 4096}
  runs:
    pulses:
      duration: 8.0
      initial_state: {alpha: 3.141592653589793}
      inputs:
        V: {type: pulses, times: [1.0, 3.5, 6.0], amplitudes: [2.0, 3.0, 2.5], width: 0.1}
    chirp:
      duration: 10.0
      initial_state: {alpha: 3.141592653589793}
      inputs:
        V: {type: chirp, amplitude: 1.0, f0: 0.2, f1: 10.0, start: 0.5, duration: 9.0}
"""

IDENTIFY = """
name: jitter_identify
model: furuta
preset: srv02_seed002_nominal
parameters:
  Jarm: {free: true, lower: 1.0e-5, upper: 2.5e-3, value: 1.2e-3}
  Jp: {free: true, lower: 1.0e-5, upper: 1.7e-3, value: 1.0e-3}
  Br: {free: true, lower: 0.0, upper: 3.0e-3}
  Bp: {free: true, lower: 1.0e-4, upper: 3.0e-3}
  Rm: {free: true, lower: 1.5, upper: 3.5, value: 2.7}
simulation: {integrator: rk4, substeps: 4}
identify: {solver: gauss_newton, shooting: single, weights: auto, max_iterations: 100}
"""

FREE = ("Jarm", "Jp", "Br", "Bp", "Rm")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """The jittered runs written by ``pendid record``, and the true parameters."""
    root = tmp_path_factory.mktemp("jitter")
    cfg = root / "record.yaml"
    cfg.write_text(RECORD + RUNS.format(dir="rec", dt=""))
    assert main(["record", str(cfg), "--out", str(root / "rec")]) == 0
    truth = yaml.safe_load((root / "rec" / "truth.yaml").read_text())["parameters"]
    return root, truth


def _identify(root: Path, dt: str):
    cfg_path = root / ("ident_dt.yaml" if dt else "ident.yaml")
    cfg_path.write_text(IDENTIFY + RUNS.format(dir="rec", dt=dt))
    cfg = load_config(cfg_path)
    model = get_model("furuta")
    runs = load_runs(cfg, model)
    return model, runs, identify(cfg, model, runs)


def test_jittered_runs_keep_their_time_stamps(recorded):
    root, _ = recorded
    cfg_path = root / "load.yaml"
    cfg_path.write_text(IDENTIFY + RUNS.format(dir="rec", dt=""))
    runs = load_runs(load_config(cfg_path), get_model("furuta"))
    for run in runs:
        steps = np.diff(run.t)
        assert run.irregular and not run.resampled
        assert np.std(steps) > 0.04 * run.dt  # the 5 % jitter is in the stamps
        np.testing.assert_array_equal(run.intervals[:-1], steps)
        assert any("recorded intervals" in n for n in run.notes)


def test_simulation_over_the_recorded_intervals_reproduces_the_virtual_lab(recorded):
    """The input held over each recorded interval: pendid's rollout matches the lab's true outputs."""
    root, _ = recorded
    cfg = load_config(root / "record.yaml")
    rec = record(cfg, parse_record_config(cfg))
    for r in rec.runs:
        h = np.diff(r.t)
        sim = simulate(rec.model, rec.p, r.x[0], r.u, 0.004, method="rk4", substeps=20, intervals=h)
        np.testing.assert_allclose(sim.x, r.x, atol=1e-9)
        grid = simulate(rec.model, rec.p, r.x[0], r.u, 0.004, method="rk4", substeps=20)
        # on the nominal grid the run is off by more than an encoder count (computed: 1.9e-3 rad on theta)
        assert np.max(np.abs(grid.y - r.y_true)) > 2 * math.pi / 4096


def test_jittered_furuta_runs_recover_the_truth_inside_the_intervals(recorded):
    root, truth = recorded
    model, runs, res = _identify(root, dt="")
    assert res.status == "converged"
    for name in FREE:
        i = model.parameter_index(name)
        lo, hi = res.ci95[i]
        assert lo <= truth[name] <= hi, (name, res.values[i], lo, hi, truth[name])
    assert abs(res.values[model.parameter_index("Jarm")] / truth["Jarm"] - 1) < 0.01


def test_grid_resampling_of_the_same_runs_is_biased(recorded):
    """What ``dt:`` (and pendid's old default for jittered runs) gives: the truth outside the intervals."""
    root, truth = recorded
    model, runs, res = _identify(root, dt="\n    dt: 0.004")
    assert all(r.resampled for r in runs)
    def outside(ci95):
        names = []
        for name in FREE:
            lo, hi = ci95[model.parameter_index(name)]
            if not lo <= truth[name] <= hi:
                names.append(name)
        return names

    # measured: all five outside the Gauss-Newton intervals; Jarm and Jp outside the wider robust ones
    assert "Jarm" in outside(res.ci95_gn) and len(outside(res.ci95_gn)) >= 3, outside(res.ci95_gn)
    assert "Jarm" in outside(res.ci95_robust), outside(res.ci95_robust)
    assert res.values[model.parameter_index("Jarm")] < 0.9 * truth["Jarm"]


def test_closed_loop_identification_on_jittered_time_stamps():
    """A pendulum balanced by state feedback at a nominal 5 ms with 5 % jitter: the truth comes back."""
    from pendid.models.base import ModelBuilder
    import casadi as ca

    b = ModelBuilder("jitter_upright", "upright pendulum driven by a torque")
    q, w = b.state("q", "rad"), b.state("w", "rad/s")
    tau = b.input("tau", "N m")
    J = b.parameter("J", 0.012, 1e-4, 1.0, "kg m^2", "test")
    c = b.parameter("c", 0.003, 1e-6, 0.1, "N m s/rad", "test")
    mgl = b.parameter("mgl", 0.25, 0.01, 2.0, "N m", "test")
    b.joint("pivot", position="q", velocity="w", unit="N m")
    b.ode(q=w, w=(tau - c * w + mgl * ca.sin(q)) / J)
    b.output("q", q, "rad")
    b.equilibrium("rest", [0.0, 0.0], [0.0])
    model = b.build()
    p = model.nominal
    ctrl = StateFeedback(K=np.array([[1.2, 0.12]]), x_ref=np.zeros(2), u_ref=np.zeros(1), u_limit=1.0)
    n, dt = 1500, 0.005
    rng = np.random.default_rng(21)
    h = dt + np.clip(rng.normal(0, 0.05 * dt, n - 1), -dt / 4, dt / 4)
    uff = np.repeat(rng.uniform(-0.1, 0.1, (n // 40 + 1, 1)), 40, axis=0)[:n]
    sim = simulate_closed_loop(model, ctrl, p, [0.05, 0.0], dt, n, feedforward=uff, intervals=h)
    enc = 2 * math.pi / 4096
    y = np.round((sim.y + 0.001 * rng.standard_normal(sim.y.shape)) / enc) * enc
    t = np.concatenate([[0.0], np.cumsum(h)])
    run = Run(name="r", role="train", file=Path("r.csv"), sha256="0" * 64, dt=dt, t=t, u=sim.u, y=y,
              measured=("q",), x0=np.array([0.05, 0.0]), feedforward=uff, irregular=True)
    params = {k: ParameterConfig(value=float(p[model.parameter_index(k)] * f), free=True)
              for k, f in (("J", 0.8), ("c", 1.5), ("mgl", 1.2))}
    res = Identifier(model, parameters=params, controller=ctrl, jit=False).fit([run]).result_
    assert res.closed_loop and res.status == "converged"
    for name in ("J", "c", "mgl"):
        i = model.parameter_index(name)
        lo, hi = res.ci95[i]
        assert lo <= p[i] <= hi, (name, res.values[i], lo, hi)
    assert np.allclose(res.run("r").y_sim, sim.y, atol=5e-3)
