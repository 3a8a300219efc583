"""Configs and recorded runs: every bad input is refused with one line naming it.

The model used is ``simple_pendulum`` (input ``tau``, output ``q``, states
``q``, ``q_dot``); the runs are small CSV files written into ``tmp_path``.
"""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from pendid.cli import main
from pendid.config import load_config
from pendid.data import load_runs
from pendid.errors import ConfigError, DataError
from pendid.models import get_model


def write_csv(path: Path, t, tau, q, *, comment: str | None = None, header="t,tau,q") -> Path:
    lines = [] if comment is None else [comment]
    lines.append(header)
    lines += [f"{float(a):.17g},{float(b):.17g},{float(c):.17g}" for a, b, c in zip(t, tau, q)]
    path.write_text("\n".join(lines) + "\n")
    return path


def good_run(tmp_path: Path, name="run.csv", n=200, dt=0.01) -> Path:
    t = np.arange(n) * dt
    return write_csv(tmp_path / name, t, 0.1 * np.sin(t), 0.2 * np.cos(3 * t))


def write_config(tmp_path: Path, body: str, name="exp.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(body))
    return path


BASE = """\
model: simple_pendulum
preset: dfki
runs:
  - file: run.csv
    inputs: {tau: tau}
    outputs: {q: q}
"""


def test_good_config_loads_and_maps_columns(tmp_path):
    good_run(tmp_path)
    cfg = load_config(write_config(tmp_path, BASE))
    model = get_model("simple_pendulum")
    (run,) = load_runs(cfg, model)
    assert run.name == "run"
    assert run.dt == pytest.approx(0.01)
    assert run.u.shape == (200, model.nu)
    assert run.y[0, model.output_index("q")] == pytest.approx(0.2)
    # the initial angle comes from the first measured sample
    assert run.x0[model.state_index("q")] == pytest.approx(0.2)
    # the initial rate from a local fit: d/dt 0.2 cos(3t) = 0 at t = 0
    assert abs(run.x0[model.state_index("q_dot")]) < 0.01
    assert len(cfg.sha256) == 64 and len(run.sha256) == 64


def test_scale_offset_sign_and_comment_lines(tmp_path):
    t = np.arange(50) * 0.02
    write_csv(tmp_path / "deg.csv", t, np.ones(50), np.full(50, 90.0), comment="# Saving: 0.02 s")
    cfg = load_config(write_config(tmp_path, """\
        model: simple_pendulum
        runs:
          - file: deg.csv
            inputs: {tau: {column: tau, sign: -1, scale: 2.0}}
            outputs: {q: {column: q, scale: 0.017453292519943295, offset: 1.0}}
        """))
    (run,) = load_runs(cfg, get_model("simple_pendulum"))
    assert run.u[0, 0] == pytest.approx(-2.0)
    assert run.y[0, 0] == pytest.approx(np.pi / 2 + 1.0)


def test_unwrap_removes_wrapping_jumps(tmp_path):
    t = np.arange(100) * 0.01
    angle = 4.0 * t - 2.0
    wrapped = np.angle(np.exp(1j * angle))
    write_csv(tmp_path / "wrap.csv", t, np.zeros(100), wrapped)
    cfg = load_config(write_config(tmp_path, """\
        model: simple_pendulum
        runs:
          - file: wrap.csv
            inputs: {tau: tau}
            outputs: {q: {column: q, unwrap: true}}
        """))
    (run,) = load_runs(cfg, get_model("simple_pendulum"))
    assert np.allclose(run.y[:, 0], angle)


def test_irregular_time_is_resampled(tmp_path):
    rng = np.random.default_rng(1)
    t = np.cumsum(0.005 + 0.001 * rng.random(400))
    write_csv(tmp_path / "irr.csv", t, np.sign(np.sin(3 * t)), np.sin(2 * t))
    cfg = load_config(write_config(tmp_path, BASE.replace("run.csv", "irr.csv").replace(
        "    inputs", "    dt: 0.005\n    inputs")))
    (run,) = load_runs(cfg, get_model("simple_pendulum"))
    assert run.resampled
    assert np.allclose(np.diff(run.t), 0.005)
    # outputs linearly interpolated: sin(2t) back within interpolation error
    assert np.max(np.abs(run.y[:, 0] - np.sin(2 * run.t))) < 1e-4
    # inputs zero-order hold: only the values that were applied
    assert set(np.unique(run.u[:, 0])) <= {-1.0, 0.0, 1.0}


def test_window(tmp_path):
    good_run(tmp_path)
    cfg = load_config(write_config(tmp_path, BASE.replace("    inputs", "    window: [0.5, 1.0]\n    inputs")))
    (run,) = load_runs(cfg, get_model("simple_pendulum"))
    assert run.t[0] == pytest.approx(0.5) and run.t[-1] == pytest.approx(1.0)


def test_split_cuts_a_run_into_pieces_with_their_own_initial_states(tmp_path):
    good_run(tmp_path)  # 200 samples at 10 ms: q = 0.2 cos(3 t)
    body = BASE.replace("    inputs", "    split: 0.5\n    initial_state: {q_dot: 7.0}\n    inputs")
    runs = _load(tmp_path, body)
    model = get_model("simple_pendulum")
    # 200 samples in pieces of 50: four, named by their start time, one series
    assert [r.name for r in runs] == ["run@0", "run@0.5", "run@1", "run@1.5"]
    assert {r.series for r in runs} == {"run"} and all(r.n_samples == 50 for r in runs)
    np.testing.assert_array_equal(np.concatenate([r.t for r in runs]), np.arange(200) * 0.01)
    iq, iv = model.state_index("q"), model.state_index("q_dot")
    # each piece starts from its own first sample; the config's initial state holds for the first piece only
    assert runs[2].x0[iq] == pytest.approx(0.2 * np.cos(3.0))
    assert runs[0].x0[iv] == 7.0
    assert runs[2].x0[iv] == pytest.approx(-0.6 * np.sin(3.0), abs=0.01)
    # a last piece shorter than half the length joins the one before: 200 = 3 x 60 + 20 -> 60, 60, 80
    runs = _load(tmp_path, BASE.replace("    inputs", "    split: 0.6\n    inputs"))
    assert [r.n_samples for r in runs] == [60, 60, 80]


def test_unsplit_run_is_its_own_series(tmp_path):
    good_run(tmp_path)
    (run,) = _load(tmp_path)
    assert run.series == run.name == "run"


# ---------------------------------------------------------------- refusals
@pytest.mark.parametrize(
    "body, match",
    [
        (BASE + "simulaton: {}\n", r"exp.yaml: simulaton: unknown key"),
        (BASE.replace("preset: dfki", "preset: nope"), r"preset: .*no preset 'nope'"),
        (BASE.replace("simple_pendulum", "segway"), r"unknown model 'segway'"),
        (BASE.replace("outputs: {q: q}", "outputs: {qq: q}"), r"runs\[0\]\.outputs\.qq: .*no output 'qq'"),
        (BASE.replace("    inputs", "    role: test\n    inputs"), r"runs\[0\]\.role: .*'train' or 'validation'"),
        (BASE + "simulation: {substeps: many}\n", r"simulation\.substeps: .*integer.*found 'many'"),
        (BASE + "parameters: {J: {lower: 1.0, upper: 0.1}}\n", r"parameters\.J: lower bound 1 > upper bound 0\.1"),
        (BASE + "parameters: {J: {value: 100.0}}\n", r"parameters\.J\.value: expected within"),
        (BASE + "parameters: {Jx: {free: true}}\n", r"parameters\.Jx: .*no such parameter"),
        (BASE.replace("    inputs", "    window: [2.0, 1.0]\n    inputs"), r"runs\[0\]\.window: expected start < end"),
        ("model: simple_pendulum\nruns: []\n", r"runs: .*at least 1"),
        (BASE.replace("    inputs", "    split: -1\n    inputs"), r"runs\[0\]\.split: .*greater than 0"),
        ("- just\n- a list\n", r"expected a mapping"),
        ("model: [unclosed\n", r"not valid YAML at line"),
        (BASE + "model: furuta\n", r"not valid YAML at line 7: key 'model' given twice \(first at line 1\)"),
    ],
)
def test_bad_config_is_refused_with_one_line(tmp_path, body, match):
    good_run(tmp_path)
    with pytest.raises(ConfigError, match=match) as info:
        load_config(write_config(tmp_path, body))
    assert "\n" not in str(info.value)


def _load(tmp_path, body=BASE):
    cfg = load_config(write_config(tmp_path, body))
    return load_runs(cfg, get_model("simple_pendulum"))


def test_missing_file(tmp_path):
    with pytest.raises(DataError, match=r"runs\[0\]\.file: file not found: .*run\.csv"):
        _load(tmp_path)


def test_missing_column_lists_what_the_file_has(tmp_path):
    write_csv(tmp_path / "run.csv", [0, 0.01, 0.02], [0, 0, 0], [0, 0, 0], header="t,torque,q")
    with pytest.raises(DataError, match=r"runs\[0\]\.inputs\.tau: column 'tau' not in file \(have: t, torque, q\)"):
        _load(tmp_path)


def test_nan_is_refused_naming_column_and_row(tmp_path):
    write_csv(tmp_path / "run.csv", [0, 0.01, 0.02, 0.03], [0, 0, 0, 0], [0, float("nan"), 0, 0])
    with pytest.raises(DataError, match=r"runs\[0\]\.outputs\.q: column 'q' has 1 non-numeric or NaN value\(s\), first at data row 2"):
        _load(tmp_path)


def test_non_increasing_time_is_refused(tmp_path):
    write_csv(tmp_path / "run.csv", [0, 0.01, 0.01, 0.03], [0, 0, 0, 0], [0, 0, 0, 0])
    with pytest.raises(DataError, match=r"runs\[0\]\.time: column 't' is not increasing at data row 3"):
        _load(tmp_path)


def test_unsorted_time_is_refused(tmp_path):
    write_csv(tmp_path / "run.csv", [0, 0.02, 0.01, 0.03], [0, 0, 0, 0], [0, 0, 0, 0])
    with pytest.raises(DataError, match=r"not increasing at data row 3 \(0\.02 s then 0\.01 s\)"):
        _load(tmp_path)


def test_split_into_too_short_pieces(tmp_path):
    good_run(tmp_path)
    with pytest.raises(ConfigError, match=r"runs\[0\]\.split: expected pieces of at least 5 samples \(0\.05 s\), found 0\.02 s"):
        _load(tmp_path, BASE.replace("    inputs", "    split: 0.02\n    inputs"))


def test_window_outside_data(tmp_path):
    good_run(tmp_path)
    with pytest.raises(DataError, match=r"window: \[10\.0, 11\.0\] s keeps 0 samples"):
        _load(tmp_path, BASE.replace("    inputs", "    window: [10.0, 11.0]\n    inputs"))


def test_duplicate_run_names(tmp_path):
    good_run(tmp_path)
    body = BASE + "  - file: run.csv\n    inputs: {tau: tau}\n    outputs: {q: q}\n"
    with pytest.raises(ConfigError, match=r"runs\[1\]\.name: duplicate run name 'run'"):
        _load(tmp_path, body)


# ---------------------------------------------------------------- the CLI
def test_cli_reports_bad_input_in_one_line_exit_2(tmp_path, capsys):
    good_run(tmp_path)
    cfg = write_config(tmp_path, BASE + "typo_key: 1\n")
    code = main(["simulate", str(cfg), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "typo_key: unknown key" in err
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_cli_simulate_writes_results_and_never_overwrites(tmp_path, capsys):
    good_run(tmp_path)
    cfg = write_config(tmp_path, BASE)
    out = tmp_path / "out"
    assert main(["simulate", str(cfg), "--out", str(out)]) == 0
    assert (out / "run.csv").is_file() and (out / "run.png").is_file() and (out / "simulate.json").is_file()
    before = (out / "simulate.json").read_bytes()
    capsys.readouterr()
    assert main(["simulate", str(cfg), "--out", str(out)]) == 2
    assert "exists; pass --overwrite" in capsys.readouterr().err
    assert (out / "simulate.json").read_bytes() == before
    assert main(["simulate", str(cfg), "--out", str(out), "--overwrite"]) == 0
    # no temporary directories are left behind
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_failed_command_leaves_no_output(tmp_path):
    write_csv(tmp_path / "run.csv", [0, 0.01, 0.02], [0, 0, 0], [0, 0, 0], header="t,torque,q")
    cfg = write_config(tmp_path, BASE)
    assert main(["simulate", str(cfg), "--out", str(tmp_path / "out")]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exp.yaml", "run.csv"]


# ------------------------------------------------------------ units, delimiter, column names
CART = """\
model: cart_pendulum
preset: seed004
parameters:
  L: {{value: 0.151, free: true}}
  zeta: {{value: 0.0, free: true}}
identify: {{max_iterations: 50}}
runs:
  - name: release
    file: {file}
    initial_state: {{v_tan: 0.0}}
{extra}"""


def _cart_runs(tmp_path):
    """The shipped cart-pendulum free swing, as shipped (rad, s, comma) and rewritten in deg, ms, mm and ';'
    with bracketed column names; configs for both."""
    import pandas as pd

    from tests.paths import DATASETS

    src = DATASETS / "cart_pendulum" / "release_small.csv"
    frame = pd.read_csv(src, skipinitialspace=True)
    converted = pd.DataFrame({
        "time [ms]": frame["t"] * 1e3, "cart speed [mm/s]": frame["v_c"] * 1e3,
        "cart [mm]": frame["x"] * 1e3, "theta [deg]": np.degrees(frame["theta"]),
    })
    converted.to_csv(tmp_path / "release_deg.csv", sep=";", index=False, float_format="%.17g")
    plain = CART.format(file=src, extra="""\
    inputs: {v_c: v_c}
    outputs: {x: x, theta: theta}
""")
    # block style: the names with spaces and brackets need no quotes
    units = CART.format(file="release_deg.csv", extra="""\
    time: time [ms]
    time_unit: ms
    delimiter: ";"
    inputs:
      v_c: {column: cart speed [mm/s], unit: mm/s}
    outputs:
      x: {column: cart [mm], unit: mm}
      theta:
        column: theta [deg]
        unit: deg
""")
    return write_config(tmp_path, plain, "plain.yaml"), write_config(tmp_path, units, "units.yaml")


def test_deg_ms_mm_and_semicolon_load_and_fit_as_the_rad_s_comma_file(tmp_path):
    plain, units = _cart_runs(tmp_path)
    model = get_model("cart_pendulum")
    (a,), (b,) = load_runs(load_config(plain), model), load_runs(load_config(units), model)
    np.testing.assert_allclose(b.t, a.t, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(b.y, a.y, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(b.u, a.u, rtol=1e-12, atol=1e-15)
    assert b.dt == pytest.approx(a.dt, rel=1e-12)
    results = []
    for cfg in (plain, units):
        out = tmp_path / f"out_{cfg.stem}"
        assert main(["identify", str(cfg), "--out", str(out), "-q"]) == 0
        results.append(json.loads((out / "result.json").read_text()))
    (fit_a,), (fit_b,) = results[0]["fit"]["train"].values(), results[1]["fit"]["train"].values()
    assert fit_b["theta"] == pytest.approx(fit_a["theta"], abs=1e-6)
    for name in ("L", "zeta"):
        assert results[1]["parameters"][name]["value"] == pytest.approx(results[0]["parameters"][name]["value"],
                                                                       rel=1e-6)


@pytest.mark.parametrize("extra, message", [
    ("    inputs: {v_c: v_c}\n    outputs: {x: {column: x, unit: deg}}\n",
     "runs[0].outputs.x.unit: 'deg' converts to rad, expected a unit of m (the model signal's unit): m, cm, mm"),
    ("    time_unit: ms\n    time_scale: 0.001\n    inputs: {v_c: v_c}\n    outputs: {x: x}\n",
     "runs[0]: give time_unit or time_scale, not both"),
    ("    time_unit: min\n    inputs: {v_c: v_c}\n    outputs: {x: x}\n",
     "runs[0].time_unit: Input should be 's', 'ms' or 'us' (found 'min')"),
    ("    inputs: {v_c: v_c}\n    outputs: {theta: {column: theta, unit: grad}}\n",
     "runs[0].outputs.theta.unit: Input should be"),
])
def test_bad_units_are_one_line_naming_the_key(tmp_path, capsys, extra, message):
    from tests.paths import DATASETS

    cfg = write_config(tmp_path, CART.format(file=DATASETS / "cart_pendulum" / "release_small.csv", extra=extra))
    assert main(["simulate", str(cfg), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and not (tmp_path / "out").exists()


def test_a_semicolon_file_read_as_comma_separated_says_which_delimiter(tmp_path):
    _, units = _cart_runs(tmp_path)
    text = units.read_text().replace('    delimiter: ";"\n', "")
    with pytest.raises(DataError, match=r"looks separated by ';' \(give the run delimiter: ';'\)"):
        load_runs(load_config(write_config(tmp_path, text, "nodelim.yaml")), get_model("cart_pendulum"))
