"""Virtual-lab experiments with hidden effects, for tests and benchmarks of the diagnosis.

Test scaffolding, not part of the library: ``tests/diagnose/test_diagnose.py``
imports it as ``tests.diagnose.lab``, ``scripts/bench_diagnose.py`` puts the
repo root on ``sys.path`` to do the same.

:func:`virtual_experiment` writes an experiment config (a ``record:``
section for the true plant, and the identification sections for the base
model) into a directory, records its runs there with :mod:`pendid.record`
(CSV files, ``truth.yaml``), and loads them back as the diagnosis will see
them: the whole path a lab takes, without touching anything outside the
directory.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import math

import yaml

from pendid.config import ExperimentConfig, config_model, load_config
from pendid.data import Run, load_runs
from pendid.models.base import PlantModel
from pendid.record import Recording, record, write_recording

__all__ = [
    "VirtualExperiment",
    "virtual_experiment",
    "furuta_spec",
    "pendulum_spec",
    "cart_spec",
    "double_pendulum_spec",
    "QUBE_RUNS",
    "real_qube",
]


@dataclass
class VirtualExperiment:
    """A recorded virtual-lab experiment: its config, base model, loaded runs and the recording (truth)."""

    cfg: ExperimentConfig
    model: PlantModel
    runs: list[Run]
    recording: Recording
    directory: Path


def virtual_experiment(directory: str | Path, spec: dict[str, Any], *, name: str = "experiment.yaml") -> VirtualExperiment:
    """Write ``spec`` as ``directory/name``, record its runs into ``directory`` and load them.

    Parameters
    ----------
    directory : path
        Where the config, the CSV files and ``truth.yaml`` go (created).
    spec : dict
        A whole experiment config: ``model``, ``preset``, ``parameters``,
        ``runs`` (files relative to ``directory``), ``record`` (the true
        plant: effects with values, sensors, run programmes), ``identify``,
        ``simulation`` and optionally ``diagnose``.

    Returns
    -------
    VirtualExperiment
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / name
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    cfg = load_config(path)
    recording = record(cfg)
    write_recording(cfg, recording, directory)
    model = config_model(cfg)
    runs = load_runs(cfg, model)
    return VirtualExperiment(cfg=cfg, model=model, runs=runs, recording=recording, directory=directory)


def furuta_spec(effects, *, free=("Jarm", "Jp", "lp", "Br", "Bp", "Rm", "km"), fixed=None, seed=1, noise=0.001) -> dict:
    """SRV02 Furuta pendulum (seed 002 Table 5.8 preset), hanging, driven by pulses and a PRBS: 5 s + 4 s at 200 Hz.

    True plant: the preset with a lightly damped pendulum (``Bp = 5e-4``, seed
    002 Table 2.1's identified value is 4e-4) plus ``effects``; 4096-count
    encoders (seed 002 §1.4.2) with ``noise`` rad of noise.  The arm and
    pendulum angles of each run's first sample are estimated (the first sample
    is quantised and noisy).

    Parameters
    ----------
    effects : list of dict
        ``{name, values}`` of the hidden effects (empty: clean data).
    free : sequence of str
        Free parameters of the base identification (seed 002 Table 2.1's set
        without the motor efficiencies; drop those an effect would duplicate).
    fixed : dict, optional
        Parameter -> value the base identification keeps fixed.
    seed : int
        Seed of the recording's noise.
    noise : float
        Encoder noise standard deviation, rad.

    Returns
    -------
    dict
        An experiment config for :func:`virtual_experiment`.
    """
    def run(name, role):
        return {"name": name, "file": f"{name}.csv", "role": role, "initial_state": {"theta_dot": 0.0, "alpha_dot": 0.0},
                "inputs": {"V": "V"}, "outputs": {"theta": "theta", "alpha": "alpha"}}

    params = {n: {"free": True} for n in free}
    params.update({n: {"value": v} for n, v in (fixed or {}).items()})
    sensor = {"counts_per_rev": 4096, "noise_std": noise}
    return {
        "model": "furuta", "preset": "srv02_seed002_nominal",
        "parameters": params,
        "simulation": {"integrator": "rk4", "substeps": 4},
        "identify": {"max_iterations": 60, "estimate_initial_state": ["theta", "alpha"]},
        "runs": [run("train", "train"), run("validation", "validation")],
        "record": {
            "seed": seed, "dt": 0.005,
            "truth": {"parameters": {"Bp": 5e-4}, "effects": effects},
            "integration": {"method": "rk4", "substeps": 10},
            "sensors": {"theta": sensor, "alpha": sensor},
            "runs": {
                "train": {"duration": 5.0, "initial_state": {"alpha": math.pi}, "inputs": {"V": [
                    {"type": "pulses", "times": [0.5, 2.0, 3.5], "amplitudes": [3.0, -4.0, 5.0], "width": 0.15},
                    {"type": "prbs", "amplitude": 0.5, "clock": 0.05, "order": 7}]}},
                "validation": {"duration": 4.0, "initial_state": {"alpha": math.pi}, "inputs": {"V": [
                    {"type": "pulses", "times": [0.5, 2.2], "amplitudes": [-5.0, 4.0], "width": 0.12},
                    {"type": "prbs", "amplitude": 0.4, "clock": 0.04, "order": 6}]}},
            },
        },
    }


def pendulum_spec(effects, *, seed=1, noise=0.002) -> dict:
    """DFKI simple pendulum (lab identification preset), 4 s + 3 s at 100 Hz, torque pulses and a PRBS.

    True plant ``J = 0.065 kg m^2, m_cx = 0.1 kg m, Fv = 0.05 N m s`` (near the
    lab's identification, so that the identification starts off the truth) plus
    ``effects``; a 4096-count encoder with ``noise`` rad of noise; the angle of
    each run's first sample is estimated.  Returns an experiment config.
    """
    def run(name, role):
        return {"name": name, "file": f"{name}.csv", "role": role, "initial_state": {"q_dot": 0.0},
                "inputs": {"tau": "tau"}, "outputs": {"q": "q"}}

    return {
        "model": "simple_pendulum", "preset": "dfki",
        "parameters": {"J": {"free": True}, "m_cx": {"free": True}, "Fv": {"free": True}},
        "simulation": {"integrator": "rk4", "substeps": 2},
        "identify": {"max_iterations": 40, "estimate_initial_state": ["q"]},
        "runs": [run("train", "train"), run("validation", "validation")],
        "record": {
            "seed": seed, "dt": 0.01,
            "truth": {"parameters": {"J": 0.065, "m_cx": 0.1, "Fv": 0.05}, "effects": effects},
            "integration": {"method": "rk4", "substeps": 10},
            "sensors": {"q": {"counts_per_rev": 4096, "noise_std": noise}},
            "runs": {
                "train": {"duration": 4.0, "initial_state": {"q": 0.4}, "inputs": {"tau": [
                    {"type": "pulses", "times": [0.5, 2.0], "amplitudes": [0.5, -0.6], "width": 0.3},
                    {"type": "prbs", "amplitude": 0.1, "clock": 0.05, "order": 6}]}},
                "validation": {"duration": 3.0, "initial_state": {"q": -0.3}, "inputs": {"tau": [
                    {"type": "pulses", "times": [0.8], "amplitudes": [0.7], "width": 0.25},
                    {"type": "prbs", "amplitude": 0.08, "clock": 0.04, "order": 5}]}},
            },
        },
    }


#: start values of the cart pendulum's base parameters that the identification frees (off the truth)
CART_STARTS = {"L": 0.14, "zeta": 0.02}


def cart_spec(effects, *, free=("L", "zeta"), fixed=None, seed=4, noise=1.0) -> dict:
    """Seed 004's pendulum on a velocity-steered cart: a release and cart-velocity steps, 6 s + 5 s at 100 Hz.

    True plant: the ``seed004`` preset (``L = 0.1258 m``, ``zeta = 0.0327``,
    seed 004 eqs. 16, 18; the mass ``m = 0.05 kg`` is the model's assumed
    nominal, fixed) plus ``effects``.  Sensors: the 1024 counts/rev pendulum
    encoder (seed 004 §2) with 0.002 rad of noise, the wheel encoder's
    1.056e-4 m steps (``2 sqrt(R_x)``, eq. 27) with 1e-4 m of noise (both
    times ``noise``).  The pendulum is released from 0.3 rad (train) and
    -0.2 rad (validation) while the cart follows velocity steps (train: 0.1,
    -0.3 and 0.2 m/s, so that a gain, a dead zone and a saturation of the
    velocity command change the run differently; 0.3 m/s is the fastest step
    of the shipped dataset, ``configs/record_cart_pendulum.yaml``).  The cart
    position and the angle of each run's first sample are estimated: read
    from one noisy sample, the position would leave a constant error that
    only an offset of ``x`` explains (the dynamics do not depend on ``x``).

    Parameters
    ----------
    effects : list of dict
        ``{name, values}`` of the hidden effects (empty: clean data).
    free : sequence of str
        Free parameters of the base identification, started off the truth
        (:data:`CART_STARTS`; drop ``zeta`` for a viscous pendulum friction,
        which it would duplicate).
    fixed : dict, optional
        Parameter -> value the base identification keeps fixed.
    seed : int
        Seed of the recording's noise.
    noise : float
        Factor on the sensors' noise standard deviations.

    Returns
    -------
    dict
        An experiment config for :func:`virtual_experiment`.
    """
    def run(name, role):
        return {"name": name, "file": f"{name}.csv", "role": role, "initial_state": {"v_tan": 0.0},
                "inputs": {"v_c": "v_c"}, "outputs": {"x": "x", "theta": "theta"}}

    params = {n: {"value": CART_STARTS[n], "free": True} if n in CART_STARTS else {"free": True} for n in free}
    params.update({n: {"value": v} for n, v in (fixed or {}).items()})
    return {
        "model": "cart_pendulum", "preset": "seed004",
        "parameters": params,
        "simulation": {"integrator": "rk4", "substeps": 4},
        "identify": {"max_iterations": 50, "estimate_initial_state": ["x", "theta"]},
        "runs": [run("train", "train"), run("validation", "validation")],
        "record": {
            "seed": seed, "dt": 0.01, "truth": {"effects": effects},
            "integration": {"method": "rk4", "substeps": 20},
            "sensors": {"theta": {"counts_per_rev": 1024, "noise_std": 0.002 * noise},
                        "x": {"resolution": 1.056e-4, "noise_std": 1e-4 * noise}},
            "runs": {
                "train": {"duration": 6.0, "initial_state": {"theta": 0.3}, "inputs": {"v_c": {
                    "type": "steps", "times": [1.0, 2.0, 3.0, 3.7, 4.5, 5.2],
                    "levels": [0.1, 0.0, -0.3, 0.0, 0.2, 0.0]}}},
                "validation": {"duration": 5.0, "initial_state": {"theta": -0.2}, "inputs": {"v_c": {
                    "type": "steps", "times": [1.0, 2.5, 3.0], "levels": [-0.15, 0.3, 0.0]}}},
            },
        },
    }


def double_pendulum_spec(effects, *, free=("I1", "I2", "Kref"), fixed=None, seed=1, noise=1.0) -> dict:
    """Seed 001's double pendulum on a motor-driven cart, arms hanging, chirps of the command: 1.5 s + 1 s at 500 Hz.

    True plant: the ``seed001`` preset (seed 001 Appendix B, ±8 A current
    limit of §3.7.2) with the lower-arm inertia ``I1 = 0.02868 kg m^2`` that
    reproduces the rig's published linear model (eq. 3.51; Table B.2 gives
    0.02678, where the identification starts), plus ``effects``.  Sensors: the
    potentiometers of ``configs/record_double_pendulum_cart.yaml`` (seed 001
    Table 6.1 factors, a 16-bit converter, the 1.2 mV noise of §6.1; noise
    times ``noise``).  The arms hang at rest; the cart position of each run's
    first sample is estimated.  The command is a chirp (train: 1.5 V from
    0.3 to 3 Hz; validation: 1 V from 2 to 0.5 Hz): it passes through every
    level up to its amplitude (a gain, a dead zone and a saturation change
    the runs differently) and keeps the motor current inside the amplifier's
    ±8 A limit most of the time.  Command steps would saturate the current
    (a 0.5 V step demands ``Kref Ktacho U / Ra`` = 60 A): at the limit the
    cart's acceleration does not depend on the command, so a sub-sample input
    delay has no first-order effect (its score test finds nothing to test)
    and a friction refit started from a linearised step lands in a false
    minimum.

    Parameters
    ----------
    effects : list of dict
        ``{name, values}`` of the hidden effects (empty: clean data).
    free : sequence of str
        Free parameters of the base identification (drop ``Kref`` for an
        effect that scales the command: input gain, sign).
    fixed : dict, optional
        Parameter -> value the base identification keeps fixed.
    seed : int
        Seed of the recording's noise.
    noise : float
        Factor on the sensors' noise standard deviations.

    Returns
    -------
    dict
        An experiment config for :func:`virtual_experiment`.
    """
    init = {"theta1": math.pi, "theta2": math.pi, "x_dot": 0.0, "theta1_dot": 0.0, "theta2_dot": 0.0, "i": 0.0}

    def run(name, role):
        return {"name": name, "file": f"{name}.csv", "role": role, "initial_state": init,
                "inputs": {"U": "U"}, "outputs": {"x": "x", "theta1": "theta1", "theta3": "theta3"}}

    params = {n: {"free": True} for n in free}
    params.update({n: {"value": v} for n, v in (fixed or {}).items()})
    return {
        "model": "double_pendulum_cart", "preset": "seed001",
        "parameters": params,
        # RK4 steps of 0.25 ms: the motor's electrical pole (-5600 1/s) gives |lambda h| = 1.4, well inside RK4's
        # stability interval (2.79); the refits' BIC drops agree with 10 sub-steps to 0.5 (measured on Coulomb
        # friction of the cart and its rival, a dead zone); at 5 sub-steps (|lambda h| = 2.2) a friction refit
        # started at its upper bound diverges
        "simulation": {"integrator": "rk4", "substeps": 8},
        "identify": {"max_iterations": 30, "estimate_initial_state": ["x"]},
        "runs": [run("train", "train"), run("validation", "validation")],
        "record": {
            "seed": seed, "dt": 0.002, "truth": {"parameters": {"I1": 0.02868}, "effects": effects},
            "integration": {"method": "rk4", "substeps": 20},
            # the sensors of configs/record_double_pendulum_cart.yaml (seed 001 Table 6.1, §6.1)
            "sensors": {"x": {"resolution": 5.98144e-5, "noise_std": 2.352e-4 * noise},
                        "theta1": {"resolution": 8.69751e-5, "noise_std": 3.42e-4 * noise},
                        "theta3": {"resolution": 1.101685e-4, "noise_std": 4.332e-4 * noise}},
            "runs": {
                "train": {"duration": 1.5, "initial_state": {"theta1": math.pi, "theta2": math.pi}, "inputs": {"U": {
                    "type": "chirp", "amplitude": 1.5, "f0": 0.3, "f1": 3.0, "duration": 1.4, "start": 0.1}}},
                "validation": {"duration": 1.0, "initial_state": {"theta1": math.pi, "theta2": math.pi}, "inputs": {"U": {
                    "type": "chirp", "amplitude": 1.0, "f0": 2.0, "f1": 0.5, "duration": 0.9, "start": 0.1}}},
            },
        },
    }


#: two real closed-loop QUBE-Servo 2 runs (../shared/data/qube_servo2_closed_loop): training, validation
QUBE_RUNS = [("train", "qube_20230828T150615_434_696_394.csv"), ("validation", "qube_20230828T162807_494_586_378.csv")]


def real_qube(tmp_path: Path, plant=None, edit=None, *, window=(1.0, 5.0),
              config: str = "configs/identify_qube_servo2.yaml"):
    """The two :data:`QUBE_RUNS` with ``config``'s mapping and loop, edited in ``tmp_path``: ``(cfg, model, runs)``.

    ``plant(frame)`` edits each recording (a planted effect), ``edit(doc)``
    the config document; ``window`` (s) is each run's window.
    """
    import copy

    import pandas as pd

    from tests.paths import REPO, SHARED_DATA

    base = yaml.safe_load((REPO / config).read_text())
    if edit is not None:
        edit(base)
    template = base["runs"][0]
    runs = []
    for role, fname in QUBE_RUNS:
        frame = pd.read_csv(SHARED_DATA / "qube_servo2_closed_loop" / fname, skipinitialspace=True)
        frame.columns = [c.strip() for c in frame.columns]
        if plant is not None:
            plant(frame)
        frame.to_csv(tmp_path / fname, index=False)
        r = copy.deepcopy(template)
        r.update({"name": role, "role": role, "file": fname, "window": list(window)})
        runs.append(r)
    base["runs"] = runs
    path = tmp_path / "qube.yaml"
    path.write_text(yaml.safe_dump(base, sort_keys=False))
    cfg = load_config(path)
    model = config_model(cfg)
    return cfg, model, load_runs(cfg, model)

