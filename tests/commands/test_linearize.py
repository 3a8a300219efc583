"""``pendid linearize``: seed 003's and seed 001's published numbers through the command line.

Seed 003 (the Furuta SRV02 thesis) publishes the upright eigenvalues, an LQR
gain and a pole-placement gain; seed 001 (the double inverted pendulum on a
cart) the upright pendulum poles +-6.4 and +-4.1 1/s (eq. 4.1) of its linear
model, which carries the Coulomb friction as a disturbance input, not in A:
``--set`` switches the model's smooth Coulomb terms off to get them.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

import pendid
from pendid.cli import main

SEED003 = ["linearize", "furuta", "--preset", "srv02_seed003", "--at", "upright"]
NO_COULOMB = ["--set", "Kd1=0", "--set", "Kd2=0", "--set", "Kdm=0"]


def _json(capsys, argv) -> dict:
    assert main([*argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _error(capsys, argv) -> str:
    with pytest.raises(SystemExit) as exit_:  # a usage error: argparse's exit, one line
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err


def test_linearize_json_seed003_upright_lqr(capsys):
    """seed 003: upright eigenvalues {0, -22.840, 7.372, -5.253}; LQR Q = diag(0.01,1,1,1), R = 100."""
    out = _json(capsys, [*SEED003, "--lqr-q", "0.01,1,1,1", "--lqr-r", "100"])
    assert set(out) >= {"A", "B", "C", "D", "eigenvalues", "K"}
    eig = sorted(complex(re, im).real for re, im in out["eigenvalues"])
    assert np.allclose(eig, sorted([0.0, -22.840, 7.372, -5.253]), atol=2e-3)
    assert np.allclose(out["K"][0], [-0.0100, 12.6269, -1.1253, 1.5628], atol=2e-4)


@pytest.mark.parametrize("poles", [["--poles", "-3,-23,-4,-6"], ["--poles=-3,-23,-4,-6"]])
def test_linearize_poles_seed003_negative_list_as_written(capsys, poles):
    """seed 003: pole placement at {-3, -23, -4, -6} upright gives [-1.0414 14.4046 -1.3955 1.8348].

    ``--poles -3,...`` (a value starting with '-') was read as an unknown option before issue 17.
    """
    out = _json(capsys, [*SEED003, *poles])
    assert np.allclose(out["K"][0], [-1.0414, 14.4046, -1.3955, 1.8348], atol=2e-4)
    assert sorted(re for re, _ in out["closed_loop_eigenvalues"]) == pytest.approx([-23, -6, -4, -3], abs=1e-8)


def test_negative_lqr_weights_are_read_as_a_list_too(capsys):
    # a negative weight is a value error of the LQR, not an unknown option of the parser
    assert main([*SEED003, "--lqr-q", "-1,1,1,1"]) == 2
    err = capsys.readouterr().err
    assert err == "pendid linearize: error: lqr: Q must be positive semi-definite (weights >= 0), found -1, 1, 1, 1\n"


def test_poles_and_lqr_together_are_one_line_exit_2(capsys):
    err = _error(capsys, [*SEED003, "--poles", "-3,-23,-4,-6", "--lqr-q", "0.01,1,1,1"])
    assert err.startswith("pendid linearize: error: argument --lqr-q: not allowed with argument --poles"), err
    assert main([*SEED003, "--lqr-r", "100"]) == 2
    assert "--lqr-r: needs --lqr-q" in capsys.readouterr().err


def test_set_gives_seed001_upright_poles(capsys):
    """seed 001 eq. 4.1: pendulum poles +-6.4 and +-4.1 1/s (one decimal: half a unit of tolerance)."""
    out = _json(capsys, ["linearize", "double_pendulum_cart", "--at", "upright", *NO_COULOMB])
    assert out["set"] == {"Kd1": 0.0, "Kd2": 0.0, "Kdm": 0.0}
    eig = np.array([complex(re, im) for re, im in out["eigenvalues"]])
    assert np.allclose(eig.imag, 0.0, atol=1e-9)
    slow = np.sort(eig.real[np.abs(eig.real) < 100])  # the two motor poles are near -5589 and -2104
    assert slow == pytest.approx([-6.4, -4.1, 0.0, 4.1, 6.4], abs=0.05)
    # with the preset's smooth Coulomb friction (tanh(v / v_eps): steep at zero speed) the poles move
    with_friction = _json(capsys, ["linearize", "double_pendulum_cart", "--at", "upright"])
    moved = np.sort([re for re, _ in with_friction["eigenvalues"] if abs(re) < 100])
    assert np.max(np.abs(moved - slow)) > 1.0


def test_set_after_params_and_preset(tmp_path, capsys):
    (tmp_path / "result.json").write_text(json.dumps({"parameters": {"J": {"value": 0.07}, "Fv": {"value": 0.03}}}))
    out = _json(capsys, ["linearize", "simple_pendulum", "--at", "down", "--params", str(tmp_path / "result.json"),
                         "--set", "Fv=0.01"])
    model = pendid.get_model("simple_pendulum")
    expected = pendid.linearize(model, model.parameter_vector(overrides={"J": 0.07, "Fv": 0.01}), at="down")
    np.testing.assert_array_equal(np.array(out["A"]), expected.A)
    assert out["parameters"]["J"] == 0.07 and out["parameters"]["Fv"] == 0.01


@pytest.mark.parametrize(
    "item, message",
    [
        ("Kd=0", "--set Kd=0: model double_pendulum_cart has no parameter 'Kd' (did you mean 'Kdm', 'Kd2' or 'Kd1'?"),
        ("Kd1=1", "--set Kd1=1: expected Kd1 within [0, 0.05] N m, found 1"),
        ("Kd1=nan", "--set Kd1=nan: expected a finite number for Kd1, found 'nan'"),
        ("Kd1", "--set Kd1: expected NAME=VALUE"),
    ],
)
def test_bad_set_is_one_line(capsys, item, message):
    assert main(["linearize", "double_pendulum_cart", "--at", "upright", "--set", item]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err


def test_dt_gives_the_zoh_model_and_the_discrete_lqr(capsys):
    dt, Q, R = 0.01, [0.01, 1.0, 1.0, 1.0], 100.0
    cont = _json(capsys, SEED003)
    out = _json(capsys, [*SEED003, "--dt", str(dt), "--lqr-q", ",".join(map(str, Q)), "--lqr-r", str(R)])
    # the zero-order hold by scipy, independently of pendid's expm
    Ad, Bd, *_ = scipy.signal.cont2discrete((np.array(cont["A"]), np.array(cont["B"]), np.array(cont["C"]),
                                             np.array(cont["D"])), dt, method="zoh")
    np.testing.assert_allclose(out["Ad"], Ad, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(out["Bd"], Bd, rtol=1e-10, atol=1e-12)
    # the discrete LQR: K = (R + Bd' P Bd)^-1 Bd' P Ad with P from the discrete Riccati equation
    P = scipy.linalg.solve_discrete_are(Ad, Bd, np.diag(Q), np.array([[R]]))
    K = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
    np.testing.assert_allclose(out["K"], K, rtol=1e-8)
    assert max(abs(complex(re, im)) for re, im in out["closed_loop_eigenvalues"]) < 1.0  # z-plane, stable
    # and not the continuous gain of seed 003 (which it approaches as dt -> 0)
    assert abs(out["K"][0][1] - 12.6269) > 0.1


def test_dt_places_z_plane_poles(capsys):
    out = _json(capsys, [*SEED003, "--dt", "0.01", "--poles", "0.9,0.8,0.7,0.6"])
    assert sorted(re for re, _ in out["closed_loop_eigenvalues"]) == pytest.approx([0.6, 0.7, 0.8, 0.9], abs=1e-8)


def test_text_output_names_the_set_values_and_the_discrete_model(capsys):
    assert main(["linearize", "double_pendulum_cart", "--at", "upright", *NO_COULOMB, "--dt", "0.001"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("double_pendulum_cart (seed001; Kd1=0, Kd2=0, Kdm=0) linearised at upright")
    assert "zero-order hold at dt = 0.001 s:" in out and "discrete eigenvalues:" in out


@pytest.mark.parametrize(
    "args, match",
    [
        (["linearize", "segway", "--at", "upright"], "unknown model 'segway'"),
        (["linearize", "furuta", "--at", "sideways"], "no equilibrium 'sideways'"),
        (["linearize", "furuta", "--preset", "x", "--at", "down"], "no preset 'x'"),
        (["linearize", "furuta", "--at", "down", "--lqr-q", "1,1"], "Q must have 4 diagonal entries, found 2"),
        (["linearize", "furuta", "--at", "down", "--dt", "0"], "dt: expected a sampling period > 0 s, found 0"),
    ],
)
def test_linearize_bad_input_one_line_exit_2(capsys, args, match):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1
