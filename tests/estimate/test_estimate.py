"""Tests of the EKF / linear KF (pendid.estimate) and of ``pendid estimate``.

Known truth first: runs are simulated with :func:`pendid.simulate.simulate`
from known parameters, with white noise on the input (the process noise) and
measurements that are noisy and quantised like encoders; the filters must
recover the true states.  Published numbers are seed 004 section 2 (encoder
variance, eq. 27) and seed 002 section 4.3.2 (Kalman gain, eqs. 4.8-4.10).
Every other number is measured here, as its comment says.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

import pendid.estimate.ekf as ekf_module
from pendid import get_model
from pendid.cli import main
from pendid.config import load_config
from pendid.errors import ConfigError, DataError
from pendid.estimate import (
    AugmentedParameter,
    ExtendedKalmanFilter,
    InputDisturbance,
    LinearKalmanFilter,
    continuous_kalman_gain,
    encoder_variance,
    nis_band,
)
from pendid.estimate.baseline import derivative_lowpass, derivative_lowpass_coefficients
from pendid.estimate.config import MeasurementNoiseConfig
from pendid.estimate.reference import filter_loop
from pendid.linear import linearize
from pendid.simulate import simulate

from tests.paths import CONFIGS, SHARED_DATA

needs_shared = pytest.mark.skipif(
    not SHARED_DATA.is_dir(), reason=f"real recordings not found at {SHARED_DATA} (the shared data folder beside the repo)"
)

DT = 0.002  # s: 500 Hz, the QUBE recordings' rate
STEP = 2 * math.pi / 2048  # rad: one count of a 2048-count encoder (QUBE-Servo 2)


def quantise(y: np.ndarray, step: float) -> np.ndarray:
    return np.round(y / step) * step


@pytest.fixture(scope="module")
def furuta():
    model = get_model("furuta")
    return model, model.parameter_vector("qube_servo2")


@pytest.fixture(scope="module")
def swing_run(furuta):
    """A swing-up-like Furuta run: released 0.3 rad from upright, it swings through large angles.

    Driven by a 1 Hz, 1 V sine plus white input noise of 0.1 V (the process
    noise); encoders with 1 count of Gaussian noise before quantisation to
    2048 counts.  3 s at 500 Hz.
    """
    model, p = furuta
    rng = np.random.default_rng(7)
    n = 1500
    t = np.arange(n) * DT
    u = (1.0 * np.sin(2 * np.pi * 1.0 * t))[:, None]
    w = 0.1 * rng.standard_normal((n, 1))
    x0 = np.array([0.0, 0.3, 0.0, 0.0])
    sim = simulate(model, p, x0, u + w, DT, substeps=8)
    y = quantise(sim.y + STEP * rng.standard_normal(sim.y.shape), STEP)
    # variance of Gaussian noise of one count plus uniform quantisation (step^2 / 12)
    R = {"theta": STEP**2 * (1 + 1 / 12), "alpha": STEP**2 * (1 + 1 / 12)}
    return {"x": sim.x, "y": y, "u": u, "x0": x0, "R": R, "input_variance": {"V": 0.1**2}}


@pytest.fixture(scope="module")
def swing_estimates(furuta, swing_run):
    model, p = furuta
    r = swing_run
    ekf = ExtendedKalmanFilter(model, p, DT, measurement_variance=r["R"], input_variance=r["input_variance"], substeps=1)
    lkf = LinearKalmanFilter(
        model, p, DT, at="down", measurement_variance=r["R"], input_variance=r["input_variance"], substeps=1
    )
    return ekf.filter(r["y"], r["u"], x0=r["x0"]), lkf.filter(r["y"], r["u"], x0=r["x0"])


def velocity_rmse(estimate: np.ndarray, truth: np.ndarray, skip: int = 50) -> np.ndarray:
    """RMSE per column after the first ``skip`` samples (0.1 s: the start-up of every estimator)."""
    return np.sqrt(np.mean((estimate[skip:] - truth[skip:]) ** 2, axis=0))


# ------------------------------------------------------------ published numbers
def test_encoder_variance_is_seed004_eq27():
    # seed 004 section 2, eq. 27: R_theta = 9.4124e-6 rad^2 for a 1024-step encoder, (0.5 * 2 pi / 1024)^2
    assert encoder_variance(1024) == pytest.approx(9.4124e-6, rel=1e-4)
    assert MeasurementNoiseConfig(counts_per_rev=1024).value() == pytest.approx(9.4124e-6, rel=1e-4)
    # with extra noise the variances add
    assert MeasurementNoiseConfig(counts_per_rev=1024, noise_std=1e-3).value() == pytest.approx(9.4124e-6 + 1e-6, rel=1e-4)
    with pytest.raises(ConfigError, match="counts_per_rev"):
        encoder_variance(0)


def test_seed002_kalman_gain_from_its_weights():
    """Seed 002 section 4.3.2 designs its filter with Q_KF = diag(9, 8, 7.5e3, 3.7e3) (eq. 4.8) and
    R_KF = diag(3e-3, 1.5e-3) (eq. 4.9) on its identified model at upright, and prints L_KF (eq. 4.10)
    and the estimator poles {-36.72 +- 8.39i, -34.28, -70.53}.  With the srv02_seed002_identified preset
    our model gives them within 7 % (measured: largest entry difference 6.0 %, largest pole 6.4 %;
    Table 2.1's rounded values are not exactly the seed's model)."""
    model = get_model("furuta")
    lin = linearize(model, model.parameter_vector("srv02_seed002_identified"), at="upright")
    L = continuous_kalman_gain(lin.A, lin.C, np.diag([9, 8, 7.5e3, 3.7e3]), np.diag([3e-3, 1.5e-3]))
    L_seed = np.array([[66.2, -6.73], [-3.4, 95.01], [702.4, -323.9], [-380.9, 1858.5]])
    np.testing.assert_allclose(L, L_seed, rtol=0.07)
    poles = np.sort_complex(np.linalg.eigvals(lin.A - L @ lin.C))
    poles_seed = np.sort_complex(np.array([-36.72 + 8.39j, -36.72 - 8.39j, -34.28, -70.53]))
    np.testing.assert_allclose(poles, poles_seed, rtol=0.07)


# --------------------------------------------------------------- the machinery
def test_whole_run_in_casadi_equals_python_loop(furuta, swing_run, monkeypatch):
    """The fold over the run, in one call or in chunks, gives the sample-by-sample loop's numbers."""
    model, p = furuta
    r = swing_run
    n = 300
    ekf = ExtendedKalmanFilter(
        model, p, DT, measurement_variance=r["R"], input_variance=r["input_variance"],
        process_variance={"alpha_dot": 1e-4},
        parameters=[AugmentedParameter("Bp", std=2e-4, random_walk=1e-5)],
        disturbances=[InputDisturbance("V", std=0.1, random_walk=0.05)], substeps=2,
    )
    assert ekf.names == ("theta", "alpha", "theta_dot", "alpha_dot", "d_V", "Bp")
    whole = ekf.filter(r["y"][:n], r["u"][:n], x0=r["x0"])
    loop = filter_loop(ekf, r["y"][:n], r["u"][:n], x0=r["x0"])
    for key in ("x", "std", "y_pred", "y_est", "innovation", "innovation_std", "nis", "P_final"):
        np.testing.assert_allclose(getattr(whole, key), getattr(loop, key), rtol=1e-9, atol=1e-12, err_msg=key)
    monkeypatch.setattr(ekf_module, "CHUNK", 128)  # 300 samples: chunks of 128, 128, 44
    chunked = ekf.filter(r["y"][:n], r["u"][:n], x0=r["x0"])
    np.testing.assert_allclose(chunked.x, whole.x, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(chunked.P_final, whole.P_final, rtol=1e-12, atol=1e-16)


def test_unmeasured_samples_skip_the_update(furuta, swing_run):
    """A NaN output (a masked sample) is left out of the update: the CasADi filter and the numpy loop agree,
    a sample with no output measured keeps the prediction, and the estimate carries on through the gap."""
    model, p = furuta
    r = swing_run
    n = 400
    y = r["y"][:n].copy()
    y[50:60, 0] = np.nan  # theta unmeasured for 10 samples
    y[100:105, :] = np.nan  # nothing measured for 5
    ekf = ExtendedKalmanFilter(model, p, DT, measurement_variance=r["R"], input_variance=r["input_variance"], substeps=2)
    whole = ekf.filter(y, r["u"][:n], x0=r["x0"])
    loop = filter_loop(ekf, y, r["u"][:n], x0=r["x0"])
    for key in ("x", "std", "y_pred", "y_est", "P_final"):
        np.testing.assert_allclose(getattr(whole, key), getattr(loop, key), rtol=1e-9, atol=1e-12, err_msg=key)
    np.testing.assert_array_equal(whole.y_est[100:105], whole.y_pred[100:105])  # no update: posterior = prior
    assert np.all(whole.y_est[50:60, 1] != whole.y_pred[50:60, 1])  # alpha still updates
    assert np.all(np.isnan(whole.innovation[50:60, 0])) and np.all(np.isfinite(whole.innovation[50:60, 1]))
    # no NIS where an output is missing (its band counts every output); the consistency fractions skip them
    assert np.all(np.isnan(whole.nis[50:60])) and np.all(np.isnan(whole.nis[100:105]))
    assert np.isfinite(whole.nis[:50]).all() and 0.0 < whole.nis_fraction() <= 1.0 and np.isfinite(whole.mean_nis())
    # the prior widens through the gap: the theta std grows over the 5 samples with nothing measured
    assert np.all(np.diff(whole.std[100:105, 0]) > 0)
    full = ekf.filter(r["y"][:n], r["u"][:n], x0=r["x0"])
    # after the gap the estimate rejoins the fully measured filter's (within 3 encoder steps by sample 150)
    assert np.max(np.abs(whole.x[150:, :2] - full.x[150:, :2])) < 3 * STEP


def test_compiled_step_equals_virtual_machine(furuta, swing_run):
    import shutil

    if not (shutil.which("gcc") or shutil.which("cc") or shutil.which("clang")):
        pytest.skip("no C compiler on PATH for jit")
    model, p = furuta
    r = swing_run
    kw = dict(measurement_variance=r["R"], input_variance=r["input_variance"], substeps=1)
    vm = ExtendedKalmanFilter(model, p, DT, **kw).filter(r["y"][:200], r["u"][:200], x0=r["x0"])
    jit = ExtendedKalmanFilter(model, p, DT, jit=True, **kw).filter(r["y"][:200], r["u"][:200], x0=r["x0"])
    np.testing.assert_allclose(jit.x, vm.x, rtol=1e-10, atol=1e-12)


def test_derivative_lowpass_is_the_seed002_transfer_function():
    """Both discretisations follow H(s) = s / (1 + s/125): a ramp gives its slope, a sine the gain |H(jw)|."""
    dt = 0.002
    t = np.arange(5000) * dt
    for method in ("tustin", "backward_euler"):
        v = derivative_lowpass(2.0 * t, dt, method=method)
        assert v[-1] == pytest.approx(2.0, rel=1e-9)  # steady state of a ramp: the slope
        w = 10.0  # rad/s, well below the 125 rad/s pole and the 1571 rad/s Nyquist frequency
        v = derivative_lowpass(np.sin(w * t), dt, method=method)
        gain = np.max(np.abs(v[2500:]))
        # |H(jw)| = w / sqrt(1 + (w/125)^2); discretisation error at w dt = 0.02 is below 0.1 %
        assert gain == pytest.approx(w / math.sqrt(1 + (w / 125) ** 2), rel=2e-3)
    b, a = derivative_lowpass_coefficients(dt)
    assert np.sum(b) == pytest.approx(0.0, abs=1e-12)  # zero at DC: a differentiator
    with pytest.raises(ConfigError, match="derivative_discretisation"):
        derivative_lowpass_coefficients(dt, method="forward")


# ------------------------------------------------------------- known truth
@pytest.mark.xdist_group("swing_estimates")
def test_ekf_velocities_beat_differentiate_and_lowpass(swing_run, swing_estimates):
    """Seed 002 section 4.1's s/(1+s/125) (Tustin) against the EKF on the same 2048-count encoders.

    Measured: RMSE 0.027 / 0.024 rad/s (EKF) against 0.42 / 0.47 rad/s, ratios 15.3 (theta_dot) and
    19.5 (alpha_dot); the issue asks for at least 3."""
    r = swing_run
    ekf, _ = swing_estimates
    dlp = derivative_lowpass(r["y"], DT, method="tustin")
    ratio = velocity_rmse(dlp, r["x"][:, 2:]) / velocity_rmse(ekf.x[:, 2:4], r["x"][:, 2:])
    assert np.all(ratio >= 3.0), ratio


@pytest.mark.xdist_group("swing_estimates")
def test_ekf_is_consistent(swing_run, swing_estimates):
    """NIS inside its two-sided 95 % chi-square band (2 dof) about 95 % of the time (measured 94.9 %:
    2.7 % below, 2.3 % above), and the state errors normalised by the filter's own standard
    deviations have unit spread (measured 0.99-1.06)."""
    r = swing_run
    ekf, _ = swing_estimates
    lo, hi = nis_band(2, 0.95)
    assert (lo, hi) == pytest.approx((0.0506356, 7.3777589), rel=1e-6)  # chi2.ppf(0.025 / 0.975, 2)
    assert 0.90 <= ekf.nis_fraction(0.95) <= 0.99
    assert ekf.mean_nis() == pytest.approx(2.0, rel=0.15)  # E[chi2(2)] = 2; measured 1.98
    z = (ekf.x[50:, :4] - r["x"][50:]) / ekf.std[50:, :4]
    assert np.all(np.abs(np.std(z, axis=0) - 1.0) < 0.15), np.std(z, axis=0)


@pytest.mark.xdist_group("swing_estimates")
def test_ekf_beats_linear_kf_far_from_equilibrium(swing_run, swing_estimates):
    """On the large swing (alpha from 0.3 to beyond 3.5 rad) the linear KF at 'down' is wrong and
    inconsistent.  Measured: alpha from 0.3 to 3.78 rad, velocity RMSE ratio 84 (theta_dot) and
    136 (alpha_dot), linear KF NIS inside its band 48 %."""
    r = swing_run
    ekf, lkf = swing_estimates
    assert np.ptp(r["x"][:, 1]) > 3.0  # far from the equilibrium: a swing over more than 3 rad
    ratio = velocity_rmse(lkf.x[:, 2:4], r["x"][:, 2:]) / velocity_rmse(ekf.x[:, 2:4], r["x"][:, 2:])
    assert np.all(ratio > 10.0), ratio
    assert lkf.nis_fraction(0.95) < 0.8


@pytest.mark.xdist_group("swing_estimates")
def test_result_plots(swing_estimates):
    ekf, _ = swing_estimates
    fig = ekf.plot("nis")
    assert fig.axes[0].get_ylabel() == "NIS"
    fig = ekf.plot("states")
    assert [ax.get_ylabel() for ax in fig.axes] == [
        "theta [rad]", "alpha [rad]", "theta_dot [rad/s]", "alpha_dot [rad/s]"
    ]
    from pendid.plotting import plt

    plt.close("all")
    with pytest.raises(ConfigError, match="expected 'states' or 'nis'"):
        ekf.plot("velocities")


def test_linear_kf_matches_ekf_near_its_equilibrium(furuta):
    """Fair comparison: a small swing about 'down' (0.05 rad), where the linearisation holds, gives
    the two filters the same velocities (measured RMSE ratios 1.0001 and 1.0000)."""
    model, p = furuta
    rng = np.random.default_rng(3)
    n = 1000
    u = 0.1 * rng.standard_normal((n, 1))
    x0 = [0.0, math.pi - 0.05, 0.0, 0.0]
    sim = simulate(model, p, x0, u, DT, substeps=8)
    y = quantise(sim.y + STEP * rng.standard_normal(sim.y.shape), STEP)
    kw = dict(measurement_variance={"theta": STEP**2 * 13 / 12, "alpha": STEP**2 * 13 / 12},
              input_variance={"V": 0.1**2}, substeps=1)
    zero = np.zeros((n, 1))  # the filters see no input: the whole input is process noise
    ekf = ExtendedKalmanFilter(model, p, DT, **kw).filter(y, zero, x0=x0)
    lkf = LinearKalmanFilter(model, p, DT, at="down", **kw).filter(y, zero, x0=x0)
    ratio = velocity_rmse(lkf.x[:, 2:], sim.x[:, 2:]) / velocity_rmse(ekf.x[:, 2:], sim.x[:, 2:])
    assert np.all(np.abs(ratio - 1.0) < 0.05), ratio


@pytest.fixture(scope="module")
def pendulum_run():
    """DFKI simple pendulum (preset dfki), 10 s at 200 Hz, torque sine + square wave, white torque
    noise 0.02 N m; position with 1 step of Gaussian noise, quantised to the rig's 2.9145e-3 rad steps."""
    model = get_model("simple_pendulum")
    p = model.parameter_vector("dfki")
    dt, n = 0.005, 2000
    t = np.arange(n) * dt
    u = 0.8 * np.sin(2 * np.pi * 0.5 * t) + 0.3 * np.sign(np.sin(2 * np.pi * 1.3 * t))
    step = 0.0029144732  # rad: the smallest position step in the rig's files (measured)
    return model, p, dt, t, u, step


def test_augmented_parameter_converges_to_truth(pendulum_run):
    """Viscous friction Fv starts at 0.15 N m s (truth 0.04707, the lab's value) with std 0.1;
    the filter ends within 1 % of the truth (measured 0.10 %, 0.46 sigma) with its standard
    deviation shrunk a thousandfold (measured to 1.0e-3 of the start)."""
    model, p, dt, t, u, step = pendulum_run
    rng = np.random.default_rng(0)
    sim = simulate(model, p, [0.5, 0.0], (u + 0.02 * rng.standard_normal(t.size))[:, None], dt, substeps=8)
    y = quantise(sim.y + step * rng.standard_normal(sim.y.shape), step)
    ekf = ExtendedKalmanFilter(
        model, p, dt, measurement_variance={"q": step**2 * 13 / 12}, input_variance={"tau": 0.02**2},
        parameters=[AugmentedParameter("Fv", std=0.1, initial=0.15)],
    )
    res = ekf.filter(y, u, x0=[0.5, 0.0])
    truth = p[model.parameter_index("Fv")]
    est, std = res.estimate("Fv"), res.std_of("Fv")
    assert abs(est[0] - truth) > 0.5 * truth  # wrong at the start
    assert abs(est[-1] - truth) < 0.01 * truth
    assert abs(est[-1] - truth) < 3 * std[-1]
    assert std[-1] < 0.01 * std[0]


def test_input_disturbance_recovers_a_torque_offset(pendulum_run):
    """A constant torque error of +0.0759 N m (minus the lab's identified offset -0.07586 N m) is
    estimated by the disturbance state d_tau within 0.002 N m (measured error -0.0003 N m,
    final std 0.0005 N m)."""
    model, p, dt, t, u, step = pendulum_run
    rng = np.random.default_rng(1)
    offset = 0.07586
    sim = simulate(model, p, [0.5, 0.0], (u + offset + 0.02 * rng.standard_normal(t.size))[:, None], dt, substeps=8)
    y = quantise(sim.y + step * rng.standard_normal(sim.y.shape), step)
    ekf = ExtendedKalmanFilter(
        model, p, dt, measurement_variance={"q": step**2 * 13 / 12}, input_variance={"tau": 0.02**2},
        disturbances=[InputDisturbance("tau", std=0.2)],
    )
    res = ekf.filter(y, u, x0=[0.5, 0.0])
    assert res.estimate("d_tau")[-1] == pytest.approx(offset, abs=0.002)


def test_filter_refuses_bad_input(furuta):
    model, p = furuta
    ekf = ExtendedKalmanFilter(model, p, DT, measurement_variance={"theta": 1e-6, "alpha": 1e-6})
    y = np.zeros((10, 2))
    y[3, 1] = np.inf
    with pytest.raises(DataError, match="inf, first at sample 3"):
        ekf.filter(y, np.zeros((10, 1)), x0=[0, 0, 0, 0])
    with pytest.raises(DataError, match="inputs of shape"):
        ekf.filter(np.zeros((10, 2)), np.zeros((9, 1)), x0=[0, 0, 0, 0])
    # the filter keeps the model's output order, whatever the mapping's
    swapped = ExtendedKalmanFilter(model, p, DT, measurement_variance={"alpha": 2e-6, "theta": 1e-6})
    assert swapped.measured == ("theta", "alpha") and np.allclose(np.diag(swapped.R), [1e-6, 2e-6])
    with pytest.raises(ConfigError, match="no output named 'beta'"):
        ExtendedKalmanFilter(model, p, DT, measurement_variance={"beta": 1e-6})
    with pytest.raises(ConfigError, match="no parameter named 'Bx'"):
        ExtendedKalmanFilter(model, p, DT, measurement_variance={"theta": 1e-6}, parameters=[AugmentedParameter("Bx", std=1)])
    with pytest.raises(ConfigError, match="augmented parameters need the nonlinear step"):
        LinearKalmanFilter(model, p, DT, at="down", measurement_variance={"theta": 1e-6},
                           parameters=[AugmentedParameter("Bp", std=1e-3)])
    with pytest.raises(ConfigError, match="no equilibrium 'sideways'"):
        LinearKalmanFilter(model, p, DT, at="sideways", measurement_variance={"theta": 1e-6})


# ---------------------------------------------------------------- the command
def _write_run(tmp_path: Path, n: int = 600) -> Path:
    """A recorded-looking run of the Furuta pendulum (true velocities in extra columns)."""
    model = get_model("furuta")
    p = model.parameter_vector("qube_servo2")
    rng = np.random.default_rng(11)
    t = np.arange(n) * DT
    u = np.sin(2 * np.pi * t)
    sim = simulate(model, p, [0.0, math.pi - 0.5, 0.0, 0.0], (u + 0.1 * rng.standard_normal(n))[:, None], DT, substeps=8)
    y = quantise(sim.y, STEP)
    frame = pd.DataFrame({"t": t, "theta": y[:, 0], "alpha": y[:, 1], "V": u,
                          "theta_dot_true": sim.x[:, 2], "alpha_dot_true": sim.x[:, 3]})
    path = tmp_path / "run.csv"
    frame.to_csv(path, index=False)
    return path


def _config(tmp_path: Path, estimate: dict, **top) -> Path:
    cfg = {
        "model": "furuta",
        "preset": "qube_servo2",
        "runs": [{"name": "r1", "file": "run.csv", "inputs": {"V": "V"}, "outputs": {"theta": "theta", "alpha": "alpha"}}],
        "estimate": estimate,
        **top,
    }
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


BASE_ESTIMATE = {
    "substeps": 1,
    "measurement_noise": {"theta": {"counts_per_rev": 2048}, "alpha": {"counts_per_rev": 2048}},
    "input_noise": {"V": {"std": 0.1}},
}


def phases_ended(err: str) -> list[str]:
    """The end lines of the progress phases on stderr, without their seconds (a line while one runs is timed: left out)."""
    return re.findall(r"^pendid estimate: (.*) \(\d+\.\d s\)$", err, re.M)


def test_cli_estimate_writes_estimates_innovations_and_figures(tmp_path, capsys):
    _write_run(tmp_path)
    est = {
        **BASE_ESTIMATE,
        "linear_kf": {"equilibrium": "down"},
        "input_disturbance": {"V": {"std": 0.2, "random_walk": 0.01}},
        "reference_states": {"theta_dot": "theta_dot_true", "alpha_dot": {"column": "alpha_dot_true"}},
        "settle_time": 0.1,
    }
    cfg = _config(tmp_path, est)
    out = tmp_path / "out"
    assert main(["estimate", str(cfg), "--out", str(out)]) == 0
    printed, err = capsys.readouterr()
    assert "r1 (600 samples): NIS inside its 95 % band" in printed
    # the figures of a run are the detail of the filtering phase: they do not count as runs
    assert phases_ended(err) == ["filtering: 1/1 runs"], err
    for name in ("r1.csv", "r1_outputs.png", "r1_velocities.png", "r1_nis.png", "r1_augmented.png", "estimate.json"):
        assert (out / name).is_file(), name
    table = pd.read_csv(out / "r1.csv")
    for col in ("t", "V", "theta_dot", "theta_dot_std", "d_V", "d_V_std", "alpha_measured", "alpha_predicted",
                "alpha_filtered", "alpha_innovation", "alpha_innovation_std", "nis", "alpha_dot_lkf", "nis_lkf",
                "alpha_dot_derivative_lowpass", "alpha_dot_reference"):
        assert col in table.columns, col
    assert len(table) == 600 and np.all(np.isfinite(table.to_numpy()))
    summary = json.loads((out / "estimate.json").read_text())
    info = summary["runs"]["r1"]
    assert info["nis"]["band"] == pytest.approx([0.0506356, 7.3777589], rel=1e-6)
    assert info["nis"]["fraction_inside"] + info["nis"]["fraction_below"] + info["nis"]["fraction_above"] == pytest.approx(1.0)
    rmse = info["rmse_against_reference"]["alpha_dot"]
    # the EKF beats the derivative on a large swing (measured 0.018 against 0.14 rad/s)
    assert rmse["ekf"] < rmse["derivative_lowpass"] / 3
    assert summary["config_sha256"] and summary["data"]["r1"]["sha256"]


def test_cli_estimate_no_figures_filters_and_writes_all_but_the_figures(tmp_path, capsys):
    _write_run(tmp_path)
    cfg = _config(tmp_path, BASE_ESTIMATE)
    out = tmp_path / "out"
    assert main(["estimate", str(cfg), "--out", str(out), "--no-figures"]) == 0
    printed, err = capsys.readouterr()
    assert "r1 (600 samples): NIS inside its 95 % band" in printed
    assert not list(out.glob("*.png")) and (out / "r1.csv").is_file()
    assert json.loads((out / "estimate.json").read_text())["figures_skipped"] is True
    # the progress on stderr (not a terminal: plain lines): the filtering phase, one run of one
    assert phases_ended(err) == ["filtering: 1/1 runs"], err


def test_cli_estimate_parameters_from_result_json(tmp_path):
    _write_run(tmp_path, n=200)
    (tmp_path / "result.json").write_text(json.dumps({"parameters": {"Bp": {"value": 0.0007, "std": 1e-5}}}))
    cfg = _config(tmp_path, {**BASE_ESTIMATE, "parameters_from": "result.json", "figures": False})
    from pendid.commands.estimate import run_estimate

    summary = run_estimate(cfg, tmp_path / "out")
    assert summary["parameters"]["Bp"] == 0.0007
    assert summary["parameters_from"] == str((tmp_path / "result.json").resolve())
    assert not (tmp_path / "out" / "r1_nis.png").exists()


@pytest.mark.parametrize(
    "change, match",
    [
        ({"measurment_noise": {}}, r"estimate\.measurment_noise: unknown key"),
        ({"measurement_noise": {"theta": {"counts_per_rev": 2048, "resolution": 0.01}, "alpha": {"variance": 1e-6}}},
         r"estimate\.measurement_noise\.theta: give counts_per_rev \(encoder\) or resolution, not both"),
        ({"measurement_noise": {"theta": {"variance": 1e-6}}},
         r"estimate\.measurement_noise: no noise given for alpha, measured by runs\[0\] \(r1\)"),
        ({"process_noise": {"omega": {"std": 1.0}}}, r"estimate\.process_noise\.omega: model furuta has no state 'omega'"),
        ({"process_noise": {"alpha_dot": {"std": 1.0, "density": 1.0}}},
         r"estimate\.process_noise\.alpha_dot: expected exactly one of std, variance, density, found 2"),
        ({"augment_parameters": {"Bx": {"std": 1.0}}}, r"estimate\.augment_parameters\.Bx: model furuta has no parameter"),
        ({"augment_parameters": {"Bp": {"std": 1e-3, "initial": -1.0}}},
         r"estimate\.augment_parameters\.Bp\.initial: expected within \[0, 0\.05\]"),
        ({"input_disturbance": {"V": {"random_walk": 0.1}}}, r"estimate\.input_disturbance\.V\.std: required key missing"),
        ({"linear_kf": {"equilibrium": "sideways"}}, r"estimate\.linear_kf\.equilibrium: model furuta has no equilibrium 'sideways'"),
        ({"initial_covariance": {"d_V": {"std": 1.0}}}, r"estimate\.initial_covariance\.d_V: model furuta has no filtered state"),
        ({"nis_confidence": 1.5}, r"estimate\.nis_confidence: Input should be less than 1"),
        ({"parameters_from": "missing.json"}, r"estimate\.parameters_from: file not found"),
    ],
)
def test_bad_estimate_config_is_one_line_naming_file_and_key(tmp_path, capsys, change, match):
    _write_run(tmp_path, n=50)
    cfg = _config(tmp_path, {**BASE_ESTIMATE, **change})
    assert main(["estimate", str(cfg), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith(f"pendid estimate: error: {cfg.resolve()}: ")
    assert __import__("re").search(match, err), err
    assert not (tmp_path / "out").exists()


def test_missing_section_and_bad_result_json_are_refused(tmp_path, capsys):
    _write_run(tmp_path, n=50)
    cfg = _config(tmp_path, None)
    assert main(["estimate", str(cfg), "--out", str(tmp_path / "out")]) == 2
    assert "estimate: section missing" in capsys.readouterr().err
    (tmp_path / "result.json").write_text(json.dumps({"parameters": {"Rq": {"value": 1.0}}}))
    cfg = _config(tmp_path, {**BASE_ESTIMATE, "parameters_from": "result.json"})
    assert main(["estimate", str(cfg), "--out", str(tmp_path / "out")]) == 2
    assert "result.json: parameters.Rq: model furuta has no such parameter" in capsys.readouterr().err
    cfg = _config(tmp_path, {**BASE_ESTIMATE, "reference_states": {"alpha_dot": "no_such_column"}, "figures": False})
    assert main(["estimate", str(cfg), "--out", str(tmp_path / "out")]) == 2
    assert "estimate.reference_states.alpha_dot: column 'no_such_column' not in file" in capsys.readouterr().err


def test_existing_output_directory_is_refused(tmp_path, capsys):
    _write_run(tmp_path, n=50)
    cfg = _config(tmp_path, {**BASE_ESTIMATE, "figures": False})
    (tmp_path / "out").mkdir()
    assert main(["estimate", str(cfg), "--out", str(tmp_path / "out")]) == 2
    assert "pass --overwrite" in capsys.readouterr().err
    assert main(["estimate", str(cfg), "--out", str(tmp_path / "out"), "--overwrite"]) == 0


@pytest.mark.parametrize("name", sorted(p.name for p in CONFIGS.glob("estimate_*.yaml")))
def test_shipped_estimate_configs_are_valid(name):
    cfg = load_config(CONFIGS / name)
    from pendid.estimate.config import parse_estimate_config

    est = parse_estimate_config(cfg)
    assert est.measurement_noise and est.linear_kf is not None


# ----------------------------------------------------------------- real data
@pytest.mark.shared
@needs_shared
def test_dfki_ekf_velocity_from_position_against_the_rig_velocity(shipped_experiment):
    """configs/estimate_dfki_simple_pendulum.yaml: the EKF's velocity from the position alone against
    the rig's own velocity column, RMSE after 0.1 s (rad/s).

    Measured (EKF / s/(1+s/125)): ddp 0.123 / 0.134, direct_collocation 0.151 / 0.198,
    energy_shaping 0.518 / 0.376, ilqr 0.223 / 0.258, pd_1nm 0.112 / 0.116,
    pd_system_identification 2.06 / 1.75.  On the two runs where the EKF loses, the rig chatters
    (gear backlash: the velocity column swings +-1 rad/s at 30 Hz upright in energy_shaping, +-9 rad/s
    under 17 N m torque spikes in pd_system_identification), motion a rigid-body model cannot
    follow and the filter smooths away."""
    from pendid.commands.estimate import reference_signals
    from pendid.commands.simulate import config_parameters
    from pendid.estimate.config import build_filter, initial_variances, parse_estimate_config

    cfg, model, runs = shipped_experiment("estimate_dfki_simple_pendulum.yaml")
    est = parse_estimate_config(cfg)
    p = config_parameters(cfg, model)
    rmse = {}
    for i, run in enumerate(runs):
        kf = build_filter(cfg, est, model, p, run.dt, run.measured)
        res = kf.filter(run.y, run.u, x0=run.x0, P0=kf.initial_covariance(initial_variances(est)))
        ref = reference_signals(cfg, est, i, run, model)["q_dot"]
        keep = run.t >= run.t[0] + est.settle_time
        dlp = derivative_lowpass(run.y[:, 0], run.dt)
        rmse[run.name] = (
            float(np.sqrt(np.mean((res.estimate("q_dot")[keep] - ref[keep]) ** 2))),
            float(np.sqrt(np.mean((dlp[keep] - ref[keep]) ** 2))),
        )
    for name in ("ddp", "direct_collocation", "ilqr", "pd_1nm_torque_limited_swingup_failure"):
        ekf_rmse, dlp_rmse = rmse[name]
        assert ekf_rmse < 0.25, (name, rmse[name])
        assert ekf_rmse < dlp_rmse, (name, rmse[name])
    for name in ("energy_shaping", "pd_system_identification"):
        assert rmse[name][0] < 1.5 * rmse[name][1], (name, rmse[name])  # chattering runs: bounded loss


@pytest.mark.shared
@needs_shared
def test_qube_filter_runs_and_stays_consistent(shipped_experiment):
    """configs/estimate_qube_servo2.yaml on the 8 real QUBE runs (balanced upright, nominal maker's
    parameters).  Measured per run: NIS inside its 95 % band 79-82 %, above it 1.3-3.1 % (2.5 % for a
    consistent filter), below it 15-20 %, mean NIS 1.1-1.5, innovation RMS about half a count.
    The excess below the band is the 2048-count encoders on a pendulum held still: in 47 % of the
    samples of the first run neither encoder changes, and then the NIS is below the band 42 % of the
    time (1.8 % otherwise); quantisation error is not white noise there."""
    from pendid.commands.simulate import config_parameters
    from pendid.estimate.config import build_filter, initial_variances, parse_estimate_config

    cfg, model, runs = shipped_experiment("estimate_qube_servo2.yaml")
    est = parse_estimate_config(cfg)
    p = config_parameters(cfg, model)
    assert len(runs) == 8
    kf = build_filter(cfg, est, model, p, runs[0].dt, runs[0].measured)
    for run in runs:
        res = kf.filter(run.y, run.u, x0=run.x0, P0=kf.initial_covariance(initial_variances(est)))
        assert not res.diverged, run.name
        below, above = res.nis_outside(0.95, start=est.settle_time)
        assert above < 0.05, (run.name, above)  # measured at most 3.1 %
        assert 0.70 < res.nis_fraction(0.95, start=est.settle_time) < 0.99, run.name
        assert 0.5 < res.mean_nis(start=est.settle_time) < 3.0, run.name
        # the estimates follow the encoders: innovations within 2 counts RMS
        assert np.sqrt(np.mean(res.innovation**2)) < STEP, run.name  # measured 0.46-0.56 counts
