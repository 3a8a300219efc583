"""Masks (:mod:`pendid.masks`): output samples a sensor did not measure are NaN in the run.

The model is ``simple_pendulum`` (input ``tau``, output ``q``, states ``q``,
``q_dot``); the runs are small CSV files written into ``tmp_path`` whose
masked samples are placed by hand, so every count below is counted from the
file the test writes.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from pendid.cli import main
from pendid.config import load_config
from pendid.data import load_runs
from pendid.errors import ConfigError, DataError
from pendid.identify.runs import state_guess
from pendid.masks import held_repeats
from pendid.metrics import fit_percent, noise_variance
from pendid.models import get_model

N, DT = 100, 0.01


def _write(tmp_path: Path, q: np.ndarray, extra: dict[str, list] | None = None) -> Path:
    t = np.arange(q.size) * DT
    columns = {"t": t, "tau": 0.1 * np.sin(t), "q": q, **(extra or {})}
    lines = [",".join(columns)]
    lines += [",".join(f"{v}" for v in row) for row in zip(*columns.values())]
    path = tmp_path / "run.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def _config(tmp_path: Path, q_spec: str, *, run_extra: str = "", inputs: str = "{tau: tau}") -> Path:
    body = f"""\
    model: simple_pendulum
    preset: dfki
    runs:
      - file: run.csv
        inputs: {inputs}
        outputs:
          q: {q_spec}
    {run_extra}"""
    path = tmp_path / "exp.yaml"
    path.write_text(textwrap.dedent(body))
    return path


def _swing() -> np.ndarray:
    """A smooth swing of 0.4 rad amplitude, quantised like a 4096-count encoder (so exact repeats occur)."""
    q = 0.4 * np.cos(2.0 * np.pi * 0.8 * np.arange(N) * DT)
    step = 2 * np.pi / 4096
    return np.round(q / step) * step


def _load(path: Path):
    model = get_model("simple_pendulum")
    (run,) = load_runs(load_config(path), model)
    return model, run


def test_held_repeats_keeps_the_first_reading_of_each_hold():
    values = np.array([1, 1, 2, 3, 3, 3, 4, 5, 5, 5, 5])
    np.testing.assert_array_equal(held_repeats(values, 3),
                                  [0, 0, 0, 0, 1, 1, 0, 0, 1, 1, 1])
    np.testing.assert_array_equal(held_repeats(values, 2),
                                  [0, 1, 0, 0, 1, 1, 0, 0, 1, 1, 1])
    assert not held_repeats(np.arange(5.0), 2).any()


def test_exclude_range_masks_the_recorded_values_inside_it(tmp_path):
    q = _swing()
    _write(tmp_path, q)
    model, run = _load(_config(tmp_path, "{column: q, sign: -1, offset: 1.0, mask: {exclude: [[0.1, 0.2]]}}"))
    inside = (q >= 0.1) & (q <= 0.2)
    assert inside.sum() > 5
    col = run.y[:, model.output_index("q")]
    # the range is on the recorded column, before sign and offset
    np.testing.assert_array_equal(np.isnan(col), inside)
    np.testing.assert_allclose(col[~inside], 1.0 - q[~inside])
    assert any(f"q: {inside.sum()} of {N} samples masked as not measured (exclude {inside.sum()})" in n
               for n in run.notes)
    assert run.measured == ("q",)


def test_stale_and_measured_column_combine(tmp_path):
    q = _swing()
    q[40:46] = q[40]  # a reading held on 6 samples: 5 repeats
    flag = np.ones(N, dtype=int)
    flag[[10, 70]] = 0
    _write(tmp_path, q, {"valid": flag})
    model, run = _load(_config(tmp_path, "{column: q, mask: {stale: 4, measured: valid}}"))
    masked = np.isnan(run.y[:, 0])
    expected = held_repeats(q, 4) | (flag == 0)
    np.testing.assert_array_equal(masked, expected)
    assert masked[41:46].all() and not masked[40]
    # the encoder's own 2-sample repeats at the turning points are below 4 and kept
    assert held_repeats(q, 2).sum() > held_repeats(q, 4).sum()


def test_stale_true_means_any_repeat(tmp_path):
    q = _swing()
    _write(tmp_path, q)
    _, run = _load(_config(tmp_path, "{column: q, mask: {stale: true}}"))
    np.testing.assert_array_equal(np.isnan(run.y[:, 0]), held_repeats(q, 2))


def test_masked_samples_are_left_out_of_fit_and_noise_and_state_guesses(tmp_path):
    q = _swing()
    q_read = q.copy()
    zone = (q >= 0.1) & (q <= 0.2)
    q_read[zone] = 0.2  # a dead zone: the sensor sticks at its edge
    _write(tmp_path, q_read)
    model, run = _load(_config(tmp_path, "{column: q, mask: {exclude: [[0.1, 0.2]]}}"))
    # fit %: the true signal fits 100 % on the measured samples, and the stuck readings would cost it
    assert fit_percent(run.y[:, 0], q) == pytest.approx(100.0)
    assert fit_percent(q_read, q) < 99.0
    # noise: a masked gap is not a jump (third differences across it are skipped)
    assert noise_variance(run.y[:, 0]) < 2 * noise_variance(q) + 1e-12
    guess = state_guess(model, run)
    np.testing.assert_array_equal(np.isnan(guess[:, 0]), zone)
    velocity = guess[:, 1]
    assert np.isnan(velocity[zone]).all()
    true_velocity = np.gradient(0.4 * np.cos(2.0 * np.pi * 0.8 * np.arange(N) * DT), DT)
    far = ~np.isnan(velocity)
    assert far.sum() > N / 2
    assert np.max(np.abs(velocity[far] - true_velocity[far])) < 0.1


def test_initial_state_skips_a_masked_first_sample(tmp_path):
    q = 0.1 + 0.5 * np.arange(N) * DT  # moving at 0.5 rad/s
    flag = np.ones(N, dtype=int)
    flag[:3] = 0
    _write(tmp_path, q, {"valid": flag})
    model, run = _load(_config(tmp_path, "{column: q, mask: {measured: valid}}"))
    assert np.isnan(run.y[0, 0])
    assert run.x0[model.state_index("q")] == pytest.approx(0.1, abs=1e-9)
    assert run.x0[model.state_index("q_dot")] == pytest.approx(0.5, abs=1e-9)


def test_resampling_leaves_samples_interpolated_from_masked_ones_unmeasured(tmp_path):
    q = _swing()
    flag = np.ones(N, dtype=int)
    flag[50] = 0
    _write(tmp_path, q, {"valid": flag})
    _, run = _load(_config(tmp_path, "{column: q, mask: {measured: valid}}", run_extra="    dt: 0.015\n"))
    masked_t = run.t[np.isnan(run.y[:, 0])]
    # the grid samples between the file's samples 49 and 51 (0.49 .. 0.51 s), and only those
    assert masked_t.size >= 1
    assert np.all((masked_t > 0.49 - 1e-9) & (masked_t < 0.51 + 1e-9))


@pytest.mark.parametrize(
    "q_spec, inputs, match",
    [
        ("{column: q, mask: {exclude: [[0.2, 0.1]]}}", "{tau: tau}", r"outputs\.q\.mask\.exclude.*low < high"),
        ("{column: q, mask: {stale: 1}}", "{tau: tau}",
         r"outputs\.q\.mask\.stale: expected true or a whole number of samples >= 2 \(found 1\)$"),
        ("{column: q, mask: {stale: 2.5}}", "{tau: tau}", r"mask\.stale: .* >= 2 \(found 2\.5\)$"),
        ("{column: q, mask: {exclud: [[0.1, 0.2]]}}", "{tau: tau}", r"mask\.exclud: unknown key.*exclude"),
        ("{column: q, mask: {}}", "{tau: tau}", r"mask.*at least one of exclude, stale, measured"),
        ("q", "{tau: {column: tau, mask: {stale: 3}}}", r"inputs\.tau\.mask: a mask applies to outputs only"),
    ],
)
def test_bad_mask_config_is_one_line(tmp_path, q_spec, inputs, match):
    _write(tmp_path, _swing())
    with pytest.raises(ConfigError, match=match) as err:
        load_config(_config(tmp_path, q_spec, inputs=inputs))
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    "q_spec, extra, match",
    [
        ("{column: q, mask: {measured: valid}}", {"valid": [1] * 50 + [2] + [1] * 49},
         r"run\.csv: runs\[0\]\.outputs\.q\.mask\.measured: column 'valid' must hold 1 \(measured\) or 0 "
         r"\(not measured\) per sample, found 2 at data row 51"),
        ("{column: q, mask: {measured: vaild}}", {"valid": [1] * N}, r"column 'vaild' not in file.*'valid'"),
        ("{column: q, mask: {exclude: [[-1.0, 1.0]]}}", None,
         r"runs\[0\]\.outputs\.q\.mask: every one of the 100 samples of column 'q' is masked \(exclude 100\)"),
    ],
)
def test_bad_mask_data_is_one_line(tmp_path, q_spec, extra, match):
    _write(tmp_path, _swing(), extra)
    with pytest.raises(DataError, match=match) as err:
        _load(_config(tmp_path, q_spec))
    assert "\n" not in str(err.value)


def test_cli_refuses_a_bad_mask_with_exit_2_and_no_result(tmp_path, capsys):
    _write(tmp_path, _swing(), {"valid": [1] * 50 + [7] + [1] * 49})
    path = _config(tmp_path, "{column: q, mask: {measured: valid}}")
    out = tmp_path / "sim"
    assert main(["simulate", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "mask.measured" in err[0] and "Traceback" not in err[0]
    assert not out.exists()


def test_simulate_reports_fit_on_the_measured_samples(tmp_path):
    q = _swing()
    _write(tmp_path, q)
    path = _config(tmp_path, "{column: q, mask: {exclude: [[0.1, 0.2]]}}")
    out = tmp_path / "sim"
    assert main(["simulate", str(path), "--out", str(out), "--no-figures"]) == 0
    import json

    summary = json.loads((out / "simulate.json").read_text())
    fit = summary["runs"]["run"]["fit_percent"]["q"]
    simulated = np.loadtxt(out / "run.csv", delimiter=",", skiprows=1)[:, 1]
    kept = ~((q >= 0.1) & (q <= 0.2))
    assert fit is not None and np.isfinite(fit)
    assert fit == pytest.approx(fit_percent(np.where(kept, q, np.nan), simulated), abs=1e-6)


def test_a_run_from_arrays_takes_nan_samples_as_not_measured():
    from pendid.run import Run

    model = get_model("simple_pendulum")
    t = np.arange(N) * DT
    q = 0.2 - 0.3 * t  # moving at -0.3 rad/s
    q[:2] = np.nan
    run = Run.from_arrays(t, u=np.zeros(N), y=q, model=model)
    assert run.measured == ("q",)
    assert run.x0[model.state_index("q")] == pytest.approx(0.2, abs=1e-9)
    assert run.x0[model.state_index("q_dot")] == pytest.approx(-0.3, abs=1e-9)
