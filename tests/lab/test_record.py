"""The virtual lab (``pendid record``): reproducible, faithful to the model, sampled like a rig.

Most tests record small configs of the ``simple_pendulum`` model (states
``q``, ``q_dot``, input ``tau``, output ``q``) into ``tmp_path``; the closed
loop uses ``furuta`` with the QUBE-Servo 2 preset and the recorded QUBE
controller.  The last tests check the configs and datasets the repo ships.
"""

from __future__ import annotations

import math
import re
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml

from pendid.cli import main
from pendid.config import load_config
from pendid.data import load_runs, read_csv
from pendid.errors import ConfigError, PendidError
from pendid.models import get_model
from pendid.record import (
    ChirpProgramme,
    MultisineProgramme,
    PRBSProgramme,
    PulsesProgramme,
    StepsProgramme,
    parse_record_config,
    prbs_sequence,
    programme_values,
    record,
)
from pendid.simulate import simulate

from tests.paths import REPO

STEP_4096 = 2 * math.pi / 4096


def write_config(tmp_path: Path, body: str, name: str = "rec.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(body))
    return path


PENDULUM = """\
model: simple_pendulum
preset: dfki
runs:
  - file: lab/swing.csv
    inputs: {{tau: tau}}
    outputs: {{q: q}}
  - file: lab/chirp.csv
    inputs: {{tau: tau}}
    outputs: {{q: q}}
record:
  seed: {seed}
  dt: 0.01
  time_jitter: {jitter}
  truth:
    effects: {effects}
  integration: {{method: rk4, substeps: 20}}
  sensors:
    q: {sensor}
  runs:
    swing:
      duration: 3.0
      initial_state: {{q: 0.6}}
    chirp:
      duration: 4.0
      inputs:
        tau:
          - {{type: chirp, amplitude: 0.3, f0: 0.1, f1: 3.0, start: 0.2, duration: 3.5}}
          - {{type: prbs, amplitude: 0.05, clock: 0.05, order: 7}}
"""


def pendulum_config(tmp_path, *, seed=1, jitter=0.0, effects="[]", sensor="{counts_per_rev: 4096, noise_std: 0.002}",
                    name="rec.yaml") -> Path:
    return write_config(
        tmp_path, PENDULUM.format(seed=seed, jitter=jitter, effects=effects, sensor=sensor), name=name
    )


def files(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}


# ------------------------------------------------------------ reproducibility
def test_same_seed_gives_identical_files(tmp_path, capsys):
    cfg = pendulum_config(tmp_path, jitter=0.0005)
    assert main(["record", str(cfg), "--out", str(tmp_path / "a")]) == 0
    assert main(["record", str(cfg), "--out", str(tmp_path / "b")]) == 0
    a, b = files(tmp_path / "a"), files(tmp_path / "b")
    assert sorted(a) == [".pendid-result", "README.md", "chirp.csv", "swing.csv", "truth.yaml"]
    assert a == b
    assert "swing.csv" in capsys.readouterr().out


def test_different_seed_gives_different_noise(tmp_path):
    # no quantisation here, so the measured output is the true output plus noise
    sensor = "{noise_std: 0.002}"
    rec1 = record(load_config(pendulum_config(tmp_path, seed=1, sensor=sensor, name="s1.yaml")))
    rec2 = record(load_config(pendulum_config(tmp_path, seed=2, sensor=sensor, name="s2.yaml")))
    for r1, r2 in zip(rec1.runs, rec2.runs):
        # the plant and the (deterministic) programmes do not depend on the seed
        np.testing.assert_array_equal(r1.u, r2.u)
        np.testing.assert_array_equal(r1.y_true, r2.y_true)
        n1, n2 = r1.y - r1.y_true, r2.y - r2.y_true
        assert not np.array_equal(n1, n2)
        # each is noise of the configured size: sample std within 15 % of 0.002 over 300+ samples
        for n in (n1, n2):
            assert np.std(n) == pytest.approx(0.002, rel=0.15)
        # and the two draws are independent (correlation of independent normals ~ 1/sqrt(N))
        assert abs(np.corrcoef(n1[:, 0], n2[:, 0])[0, 1]) < 0.2


# ------------------------------------------------------ faithful to the model
def test_recording_matches_simulate_with_effects_and_noise_off(tmp_path):
    # an effect at its neutral value (Fc = 0) leaves the base model; no noise, no quantisation
    cfg = load_config(pendulum_config(
        tmp_path, effects='[{name: "coulomb_friction:pendulum", values: {Fc_pendulum: 0.0}}]', sensor="{}"
    ))
    rec = record(cfg)
    assert main(["record", str(cfg.path), "--out", str(tmp_path / "lab")]) == 0
    model = get_model("simple_pendulum")
    p = model.parameter_vector("dfki")
    for run, r in zip(load_runs(cfg, model), rec.runs):
        x0 = r.x[0]
        assert run.u == pytest.approx(r.u)
        same = simulate(model, p, x0, run.u, run.dt, method="rk4", substeps=20)
        # same integrator and step: equal to rounding (the recorded file holds repr-exact numbers)
        np.testing.assert_allclose(run.y, same.y, rtol=0, atol=1e-12)
        # an independent adaptive integrator (CVODES, reltol 1e-8): equal to integration accuracy
        ref = simulate(model, p, x0, run.u, run.dt, method="cvodes")
        np.testing.assert_allclose(run.y, ref.y, rtol=0, atol=1e-6)


@pytest.mark.parametrize("method", ["cvodes", "collocation"])
def test_implicit_integrators_agree_with_rk4(tmp_path, method):
    explicit = record(load_config(pendulum_config(tmp_path, sensor="{}", jitter=0.001, name="rk4.yaml")))
    path = pendulum_config(tmp_path, sensor="{}", jitter=0.001, name=f"{method}.yaml")
    path.write_text(path.read_text().replace("{method: rk4, substeps: 20}", f"{{method: {method}, substeps: 8}}"))
    implicit = record(load_config(path))
    assert implicit.method == method
    for a, b in zip(explicit.runs, implicit.runs):
        np.testing.assert_array_equal(a.t, b.t)
        np.testing.assert_allclose(a.y, b.y, rtol=0, atol=1e-7)


def test_effect_in_the_truth_changes_the_recording(tmp_path):
    # dry friction on the pendulum joint stops the free swing earlier than viscous damping alone:
    # with Fc = 0.05 N m (5 % of the gravity moment m_cx g) the swing after 2 s is a quarter of the
    # frictionless one (0.056 against 0.242 rad, computed with pendid.simulate)
    plain = record(load_config(pendulum_config(tmp_path, sensor="{}", name="plain.yaml")))
    dry = record(load_config(pendulum_config(
        tmp_path, sensor="{}", name="dry.yaml",
        effects='[{name: "coulomb_friction:pendulum", values: {Fc_pendulum: 0.05}}]',
    )))
    swing_plain, swing_dry = plain.runs[0], dry.runs[0]
    late = swing_plain.t > 2.0
    assert np.max(np.abs(swing_dry.y[late])) < 0.5 * np.max(np.abs(swing_plain.y[late]))
    truth = dry.truth
    assert truth["parameters"]["Fc_pendulum"] == 0.05
    assert truth["effects"] == [{"name": "coulomb_friction:pendulum", "values": {"Fc_pendulum": 0.05}}]


def test_continuous_input_delay_is_applied_exactly(tmp_path):
    # a delay of 1.5 samples: the recorded run must equal the base model driven, on a grid of
    # half samples, by the same held input shifted by three half samples
    body = """\
        model: simple_pendulum
        runs:
          - file: lab/step.csv
            inputs: {tau: tau}
            outputs: {q: q}
        record:
          seed: 0
          dt: 0.02
          truth:
            effects: [{name: input_delay, values: {tau_delay: 0.03}}]
          integration: {substeps: 20}
          runs:
            step:
              duration: 2.0
              inputs:
                tau: {type: pulses, times: [0.2, 1.0], amplitudes: [0.4, -0.3], width: 0.3}
        """
    rec = record(load_config(write_config(tmp_path, body)))
    r = rec.runs[0]
    model = get_model("simple_pendulum")
    p = model.parameter_vector()
    u_fine = np.repeat(r.u[:, 0], 2)  # held over two half samples each
    u_fine = np.concatenate([np.full(3, u_fine[0]), u_fine[:-3]])  # 3 half samples = 0.03 s later
    fine = simulate(model, p, r.x[0], u_fine, 0.01, method="rk4", substeps=10)
    np.testing.assert_allclose(r.y[:, 0], fine.y[::2, 0], rtol=0, atol=1e-9)
    # and the delay is visible: the response differs from the undelayed one
    undelayed = simulate(model, p, r.x[0], r.u, 0.02, method="rk4", substeps=20)
    assert np.max(np.abs(undelayed.y[:, 0] - r.y[:, 0])) > 1e-3


def test_jittered_instants_are_the_sampling_instants(tmp_path):
    from scipy.integrate import solve_ivp

    rec = record(load_config(pendulum_config(tmp_path, jitter=0.002, sensor="{}")))
    swing = rec.runs[0]
    t = swing.t
    k = np.arange(t.size)
    steps = np.diff(t)
    assert np.all(steps > 0) and t[0] == 0.0
    assert np.max(np.abs(t - k * 0.01)) <= 0.01 / 4 + 1e-12  # clipped at dt/4
    assert np.std(t - k * 0.01) > 0.001  # jitter of std 2 ms is there (clipped at 2.5 ms)
    np.testing.assert_allclose(t, np.round(t, 6), rtol=0, atol=1e-12)  # 1 µs logger resolution
    # zero input: the free swing is sampled at the jittered instants themselves
    model = get_model("simple_pendulum")
    p = model.parameter_vector()
    f = model.f

    def rhs(_, x):
        return np.array(f(x, [0.0], p)).reshape(-1)

    ref = solve_ivp(rhs, (0.0, t[-1]), swing.x[0], t_eval=t, rtol=1e-11, atol=1e-12, method="DOP853")
    np.testing.assert_allclose(swing.y[:, 0], ref.y[0], rtol=0, atol=1e-7)


# --------------------------------------------------------------- sampling
def test_quantisation_steps_equal_two_pi_over_counts(tmp_path):
    rec = record(load_config(pendulum_config(tmp_path, sensor="{counts_per_rev: 4096}")))
    for r in rec.runs:
        q = r.y[:, 0]
        counts = q / STEP_4096
        np.testing.assert_allclose(counts, np.round(counts), rtol=0, atol=1e-9)
        steps = np.abs(np.diff(q))
        moving = steps[steps > 0]
        assert moving.min() == pytest.approx(STEP_4096, rel=1e-12)
        np.testing.assert_allclose(moving / STEP_4096, np.round(moving / STEP_4096), rtol=0, atol=1e-9)
        # rounding to the nearest count: never more than half a step from the truth
        assert np.max(np.abs(q - r.y_true[:, 0])) <= STEP_4096 / 2 + 1e-15


def test_csv_follows_the_recording_conventions(tmp_path, capsys):
    cfg = pendulum_config(tmp_path)
    assert main(["record", str(cfg), "--out", str(tmp_path / "lab")]) == 0
    # the progress on stderr (not a terminal: one plain line per phase that ended)
    ended = re.findall(r"^pendid record: (.*) \(\d+\.\d s\)$", capsys.readouterr().err, re.M)
    runs = len(yaml.safe_load(cfg.read_text())["runs"])
    assert ended == [f"recording: {runs}/{runs} runs", "writing: done"], ended
    text = (tmp_path / "lab" / "swing.csv").read_text()
    lines = text.splitlines()
    assert lines[0] == "t, tau, q"
    frame = read_csv(tmp_path / "lab" / "swing.csv", "test")
    assert list(frame.columns) == ["t", "tau", "q"]
    assert frame["t"].iloc[1] == 0.01 and len(frame) == 301
    # numbers are repr-exact: parsing them back gives the recorded floats bit for bit
    rec = record(load_config(cfg))
    np.testing.assert_array_equal(frame["q"].to_numpy(), rec.runs[0].y[:, 0])
    truth = yaml.safe_load((tmp_path / "lab" / "truth.yaml").read_text())
    assert truth["seed"] == 1 and truth["model"] == "simple_pendulum"
    assert truth["parameters"] == {"J": 0.06259, "m_cx": 0.1022, "Fv": 0.04707}  # preset dfki
    assert truth["sensors"]["q"]["quantisation_step"] == STEP_4096
    assert truth["runs"]["swing"]["samples"] == 301


def test_existing_output_refused_without_overwrite(tmp_path, capsys):
    cfg = pendulum_config(tmp_path)
    out = tmp_path / "lab"
    assert main(["record", str(cfg), "--out", str(out)]) == 0
    assert main(["record", str(cfg), "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["record", str(cfg), "--out", str(out), "--overwrite"]) == 0


# ----------------------------------------------------------- closed loop
QUBE_LOOP = """\
model: furuta
preset: qube_servo2
controller:
  type: filtered_pd
  outputs: [theta, alpha]
  kp: [6.0, -30.0]
  kd: [1.8, -2.5]
  tau: 50.0
  sign: -1.0
  u_limit: 10.0
simulation: {closed_loop: true}
runs:
  - file: lab/balance.csv
    inputs: {V: plant_input}
    outputs: {theta: theta, alpha: alpha}
    reference: {theta: target_theta, alpha: target_alpha}
    feedforward: {V: feedforward}
record:
  seed: 7
  dt: 0.002
  sensors:
    theta: {counts_per_rev: 2048}
    alpha: {counts_per_rev: 2048}
  runs:
    balance:
      duration: 3.0
      initial_state: {alpha: 0.05}
      closed_loop: true
      reference:
        theta: {type: steps, times: [1.0, 2.0], levels: [0.1, 0.0]}
      feedforward:
        V: {type: random_levels, levels: [-0.5, -0.25, 0.25, 0.5], hold: 0.2, time_constant: 0.006, start: 0.5}
"""


def test_closed_loop_balancing_with_random_feedforward(tmp_path):
    cfg = load_config(write_config(tmp_path, QUBE_LOOP))
    rec = record(cfg)
    r = rec.runs[0]
    assert r.columns == ("t", "plant_input", "theta", "alpha", "target_theta", "target_alpha", "feedforward")
    model = get_model("furuta")
    a = model.output_index("alpha")
    # the model's QUBE preset is balanced by the recorded QUBE controller (configs/identify_qube_servo2.yaml)
    assert np.max(np.abs(r.y[:, a])) < 0.2
    ff = r.feedforward[:, 0]
    assert np.max(np.abs(ff)) <= 0.5 + 1e-12 and np.all(ff[r.t < 0.5] == 0.0) and np.std(ff[r.t > 1.0]) > 0.1
    # the controller saw the recorded (quantised) angles: running it over the file's columns
    # reproduces the recorded plant input to rounding, as the QUBE data's controller does
    from pendid.controllers import build_controller

    ctrl = build_controller(cfg.controller, model).step_function(model, 0.002)
    c = np.zeros(4)
    u = np.zeros(r.t.size)
    for k in range(r.t.size):
        c_next, uk = ctrl(c, r.y[k], r.x[k], r.reference[k], r.feedforward[k])
        c, u[k] = np.array(c_next).reshape(-1), float(uk)
    np.testing.assert_allclose(u, r.u[:, 0], rtol=0, atol=1e-12)
    # and the file is loadable as a closed-loop run of the same config
    out = tmp_path / "lab"
    assert main(["record", str(cfg.path), "--out", str(out)]) == 0
    (run,) = load_runs(cfg, model)
    np.testing.assert_array_equal(run.feedforward[:, 0], ff)


# ------------------------------------------------------------- programmes
def test_programmes_values():
    t = np.arange(0, 10, 0.001)
    pulses = PulsesProgramme(type="pulses", times=[1.0, 4.0], amplitudes=[2.0, 3.0], width=0.1)
    u = programme_values(pulses, t)
    assert np.sum(u == 2.0) == 100 and np.sum(u == 3.0) == 100 and set(np.unique(u)) == {0.0, 2.0, 3.0}
    steps = StepsProgramme(type="steps", times=[1.0, 2.0], levels=[0.5, -0.5], initial=0.1)
    u = programme_values(steps, np.array([0.0, 0.999, 1.0, 1.5, 2.0, 9.0]))
    assert u.tolist() == [0.1, 0.1, 0.5, 0.5, -0.5, -0.5]
    # a linear chirp from 0 to 12 Hz over 10 s has phase 2 pi (f1/2) T = 60 cycles: 120 zero crossings
    chirp = ChirpProgramme(type="chirp", amplitude=1.0, f0=0.0, f1=12.0, duration=10.0)
    u = programme_values(chirp, np.arange(0, 10, 1e-4))
    crossings = np.sum(np.diff(np.signbit(u).astype(int)) != 0)
    assert abs(crossings - 120) <= 1
    # Schroeder multisine scaled to its peak
    ms = MultisineProgramme(type="multisine", amplitude=2.0, frequencies=[0.5, 1.0, 1.5, 2.0])
    assert np.max(np.abs(programme_values(ms, t))) == pytest.approx(2.0)


@pytest.mark.parametrize("order", [3, 4, 5, 6, 7, 8, 9, 10])
def test_prbs_is_maximal_length(order):
    # a maximal-length LFSR of length n repeats after exactly 2^n - 1 bits, with 2^(n-1) ones per period
    period = 2**order - 1
    bits = prbs_sequence(order, 2 * period)
    assert np.array_equal(bits[:period], bits[period:])
    assert int(bits[:period].sum()) == 2 ** (order - 1)
    for shift in range(1, period):
        assert not np.array_equal(bits[:period], np.roll(bits[:period], shift))
    prbs = PRBSProgramme(type="prbs", amplitude=1.5, clock=0.1, order=order, offset=0.5)
    assert set(np.unique(programme_values(prbs, np.arange(0, 5, 0.01)))) == {-1.0, 2.0}


# ------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "edit, message",
    [
        (("  sensors:", "  sensor:"), r"record\.sensor: unknown key"),
        (("    effects: []", "    efects: []"), r"record\.truth\.efects: unknown key"),
        (("      duration: 3.0", "      duration: 3.0\n      durration: 1"), r"record\.runs\.swing\.durration: unknown key"),
        (("clock: 0.05", "clok: 0.05"), r"record\.runs\.chirp\.inputs\.tau\[1\]\.clok: unknown key"),
        (("type: chirp", "type: sweep"), r"unknown programme type 'sweep'"),
        (("  dt: 0.01", "  dt: -0.01"), r"record\.dt: .*greater than 0"),
        (("  seed: 1", ""), r"record\.seed: required key missing"),
        (("    swing:", "    swung:"), r"runs\[0\]: no record\.runs\.swing entry"),
        (("initial_state: {q: 0.6}", "initial_state: {theta: 0.6}"), r"record\.runs\.swing\.initial_state\.theta: model has no state"),
        (("    q: {counts_per_rev: 4096, noise_std: 0.002}", "    y: {noise_std: 0.1}"), r"record\.sensors\.y: model simple_pendulum has no output"),
        (("    effects: []", "    effects: [spring:pendulum]\n    parameters: {k_sprng_pendulum: 1.0}"),
         r"record\.truth\.parameters\.k_sprng_pendulum: the true model has no such parameter"),
        (("    effects: []", "    effects: [friction:pendulum]"), r"record\.truth\.effects: .*unknown effect 'friction'"),
    ],
)
def test_bad_record_config_is_refused_naming_the_key(tmp_path, capsys, edit, message):
    path = pendulum_config(tmp_path)
    old, new = edit
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError, match=message) as info:
        parse_record_config(load_config(path))
    assert str(path.resolve()) in str(info.value) and "\n" not in str(info.value)
    # the command line prints it as one line and exits with 2
    assert main(["record", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pendid record: error:")
    assert not (tmp_path / "out").exists()


def test_encoder_on_a_linear_output_is_refused(tmp_path):
    body = """\
        model: cart_pendulum
        runs:
          - file: lab/a.csv
            inputs: {v_c: v_c}
            outputs: {x: x, theta: theta}
        record:
          seed: 0
          dt: 0.01
          sensors: {x: {counts_per_rev: 1024}}
          runs: {a: {duration: 1.0}}
        """
    with pytest.raises(ConfigError, match=r"record\.sensors\.x\.counts_per_rev: an encoder measures an angle"):
        parse_record_config(load_config(write_config(tmp_path, body)))


def test_config_without_record_section_is_refused(tmp_path):
    body = """\
        model: simple_pendulum
        runs:
          - file: a.csv
            inputs: {tau: tau}
            outputs: {q: q}
        """
    with pytest.raises(ConfigError, match=r"record: section missing"):
        parse_record_config(load_config(write_config(tmp_path, body)))


# -------------------------------------------------- shipped configs and data
SHIPPED = ("furuta_srv02", "cart_pendulum", "double_pendulum_cart")


def _data_available(cfg) -> bool:
    return all(cfg.resolve(run.file).is_file() for run in cfg.runs)


# swing-up configs name in `runs:` the trajectory files they write, not recorded data;
# tests/nmpc/test_swingup.py loads and checks them
CONFIGS = sorted(p for p in (REPO / "configs").glob("*.yaml") if not p.name.startswith("swingup_"))
SHARED = REPO.parent / "shared"


def _smallest_of_each_model(paths) -> set[str]:
    """Of each model's configs, the one with the fewest runs (then the first in sorted order): drawn with figures.

    The figures of the others are of the same kinds on the same rig (drawing them is 2-4 s of CPU a config, and
    27 s for the 60 episodes of the cart-pole fleet, more than the simulation; pendid/plotting is tested in
    tests/plotting and tests/test_simulate.py).
    """
    best: dict[str, tuple[int, str]] = {}
    for p in paths:
        try:
            cfg = load_config(p)
        except PendidError:  # its runs are a glob of ../shared, absent here: the test skips it
            continue
        entry = (len(cfg.runs), p.name)
        best[str(cfg.model)] = min(best.get(str(cfg.model), entry), entry)
    return {name for _, name in best.values()}


WITH_FIGURES = _smallest_of_each_model(CONFIGS)


@pytest.mark.slow
@pytest.mark.parametrize("path", CONFIGS, ids=[p.stem for p in CONFIGS])
def test_shipped_config_simulates(tmp_path, path):
    try:
        cfg = load_config(path)
    except ConfigError:
        if SHARED.is_dir():
            raise
        pytest.skip(f"{path.name}: its runs are a glob of ../shared/data, absent here (fresh clone without the shared data)")
    if not _data_available(cfg):
        if SHARED.is_dir():
            pytest.fail(f"{path.name}: a run file is missing although ../shared is present")
        pytest.skip(f"{path.name} reads ../shared/data, absent here (fresh clone without the shared data)")
    figures = [] if path.name in WITH_FIGURES else ["--no-figures"]
    assert main(["simulate", str(path), "--out", str(tmp_path / "sim"), *figures]) == 0
    assert (tmp_path / "sim" / "simulate.json").is_file()
    assert bool(list((tmp_path / "sim").glob("*.png"))) == (not figures)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_dataset_is_complete_and_small(name):
    folder = REPO / "datasets" / name
    cfg = load_config(REPO / "configs" / f"record_{name}.yaml")
    rec = parse_record_config(cfg)
    truth = yaml.safe_load((folder / "truth.yaml").read_text())
    assert (folder / "README.md").is_file()
    assert set(truth["runs"]) == set(rec.runs)
    for run in cfg.runs:
        assert cfg.resolve(run.file).parent == folder.resolve()
        assert cfg.resolve(run.file).is_file()
    # every parameter of the true model is in truth.yaml
    from pendid.record import truth_model

    model = truth_model(get_model(cfg.model), rec.truth)
    assert list(truth["parameters"]) == model.parameter_names
    # the identification config of the dataset reads the same files
    ident = load_config(REPO / "configs" / f"identify_{name}.yaml")
    assert [cfg.resolve(r.file) for r in cfg.runs] == [ident.resolve(r.file) for r in ident.runs]
    assert any(p.free for p in ident.parameters.values())
    size = sum(p.stat().st_size for p in folder.iterdir())
    assert size < 1.5e6  # the three folders together stay below a few MB


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_dataset_is_reproduced_by_its_config(tmp_path, name):
    # byte identity holds on one machine; across CPUs a libm may round a last bit differently,
    # so compare numbers: time and inputs to 1e-12, outputs to at most one quantisation step
    assert main(["record", str(REPO / "configs" / f"record_{name}.yaml"), "--out", str(tmp_path / name)]) == 0
    folder = REPO / "datasets" / name
    truth = yaml.safe_load((folder / "truth.yaml").read_text())
    for run_name, info in truth["runs"].items():
        shipped = read_csv(folder / info["file"], "shipped")
        fresh = read_csv(tmp_path / name / info["file"], "fresh")
        assert list(shipped.columns) == list(fresh.columns) == info["columns"]
        for col in shipped.columns:
            sensor = truth["sensors"].get(col)
            step = (sensor or {}).get("quantisation_step") or 0.0
            tol = max(1e-12, 1.0001 * step) if sensor and (sensor["noise_std"] or step) else 1e-9
            np.testing.assert_allclose(fresh[col].to_numpy(), shipped[col].to_numpy(), rtol=0, atol=tol)
