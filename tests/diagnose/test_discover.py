"""Diagnose beyond the library (pendid.discover): a force the library does not have is named as a term, or located.

The virtual lab (:func:`tests.diagnose.lab.virtual_experiment`) records short
runs of a true plant that carries an effect the library lacks
(:mod:`pendid.lab.extra_effects`: quadratic drag on the simple pendulum, a
sinusoidal torque and a hardening cable on the Furuta arm); the base model
is identified without it, and :func:`pendid.discover.discover` must name a
``discovered_term`` of the right joint and form, with the planted
coefficient inside its 95 % interval, and a clean run must raise nothing.
Every truth value below is one this file plants; the others say where they
were measured.  The sparse regression itself is checked on synthetic data
with a known sparse law.
"""

from __future__ import annotations

import numpy as np
import pytest

from pendid.diagnose import DiagnoseConfig
from pendid.diagnose.diagnosis import make_context
from pendid.diagnose.refit import fit_from_result
from pendid.discover import cross_validate, discover, stlsq
from pendid.discover.locate import locate
from pendid.identify import Identifier

from tests.diagnose.lab import furuta_spec, pendulum_spec, virtual_experiment

FAST = DiagnoseConfig(jit=False)


def base_fit(directory, spec):
    """The recorded experiment's context and its base fit (the identified model without the planted effect)."""
    ex = virtual_experiment(directory, spec)
    ctx = make_context(ex.cfg, ex.model, ex.runs, FAST)
    est = Identifier(ex.model, parameters=ex.cfg.parameters, preset=ex.cfg.preset, options=ex.cfg.identify,
                     simulation=ex.cfg.simulation, jit=False)
    return ctx, fit_from_result(ctx, ex.model, est.fit(ex.runs).result_)


def assert_discovered(dg, name, term, truth):
    """``dg`` names exactly ``name``; the planted coefficient ``truth`` of ``term`` is inside its 95 % interval."""
    assert dg.cause == name, dg.verdict()
    lo, hi = dg.coefficient(term)["ci95"]
    assert lo <= truth <= hi, f"c_{term}: truth {truth} outside [{lo}, {hi}] ({dg.verdict()})"
    assert dg.verdict().startswith("Discovered, not taken from the library")
    assert not dg.located  # named: no need to locate


# ------------------------------------------------------------------ the regression on a known law
def _synthetic(seed, n_runs=3, n=400):
    """Runs of a force ``2 x1 - 0.5 x4`` plus a nuisance ``0.3 g`` and white noise of 0.05, 8 columns."""
    rng = np.random.default_rng(seed)
    blocks = []
    for _ in range(n_runs):
        theta = rng.normal(size=(n, 8))
        # correlation 0.98 with column 1 (q and sin q over +-1 rad: 0.99)
        theta[:, 5] = theta[:, 1] + 0.2 * rng.normal(size=n)
        g = rng.normal(size=(n, 1))
        theta[:, 6] = g[:, 0] + 0.01 * rng.normal(size=n)  # what the nuisance column already makes
        f = 2.0 * theta[:, 1] - 0.5 * theta[:, 4] + 0.3 * g[:, 0] + 0.05 * rng.normal(size=n)
        blocks.append((theta, f, np.full(n, 1 / 0.05**2), g))
    return blocks


def test_stlsq_finds_the_sparse_law_beside_a_collinear_term_and_a_nuisance():
    """Cross-validated over three runs, the support is exactly {1, 4} (the collinear column 5 and the
    nuisance's twin 6 are dropped), each coefficient within 0.01 of the truth (measured: 2e-3)."""
    cv = cross_validate(_synthetic(0))
    assert cv.folds == 3
    assert list(np.flatnonzero(cv.fit.active)) == [1, 4]
    assert cv.fit.coefficients[[1, 4]] == pytest.approx([2.0, -0.5], abs=0.01)
    assert cv.fit.nuisance == pytest.approx([0.3], abs=0.02)
    assert cv.explained > 0.99


def test_stlsq_on_noise_keeps_nothing():
    rng = np.random.default_rng(1)
    blocks = [(rng.normal(size=(300, 8)), rng.normal(size=300), np.ones(300), np.zeros((300, 0))) for _ in range(3)]
    cv = cross_validate(blocks)
    assert not cv.fit.active.any() and cv.explained == pytest.approx(0.0, abs=1e-12)
    # with a threshold of 0 every column stays (the threshold is what makes it sparse)
    assert stlsq(*blocks[0][:3], 0.0).active.all()


def test_locate_finds_the_cell_that_carries_the_force():
    """A force of 1 only where q > 0.5 and v < -0.5, on noise of std 1 per sample."""
    rng = np.random.default_rng(2)
    q, v = rng.uniform(-1, 1, 4000), rng.uniform(-1, 1, 4000)
    f = np.where((q > 0.5) & (v < -0.5), 1.0, 0.0) + rng.normal(size=q.size)
    loc = locate("pendulum", q, v, f, np.ones_like(f), 10 * np.ones_like(f), 2.0, ("rad", "rad/s", "N m"))
    assert loc.q_range[0] == pytest.approx(0.5, abs=0.05) and loc.v_range[1] == pytest.approx(-0.5, abs=0.05)
    assert loc.force == pytest.approx(1.0, abs=0.2) and loc.z > 10
    assert "joint pendulum" in loc.sentence()


# ------------------------------------------------------------------ planted effects the library lacks
@pytest.fixture(scope="module")
def drag(tmp_path_factory):
    """Simple pendulum with quadratic drag Cd = 0.1 N m s^2/rad^2 (0.17 N m at the runs' top speed of 1.3 rad/s,
    against 0.07 N m of the viscous Fv v there: a paddle in air); Fv, J and m_cx free in the base fit."""
    spec = pendulum_spec([{"name": "quadratic_drag:pendulum", "values": {"Cd_pendulum": 0.1}}])
    return base_fit(tmp_path_factory.mktemp("drag") / "lab", spec)


def test_quadratic_drag_on_the_pendulum_is_discovered(drag, tmp_path):
    """Named -c v|v| with c = 0.1 inside its interval (measured -0.1011, [-0.1025, -0.0997]); v^3, which
    fits the force nearly as well, is refitted too and validates worse (measured -95.6 % against -96.7 %)."""
    ctx, fit = drag
    dg = discover(ctx, fit, FAST)
    assert_discovered(dg, "discovered_term:pendulum:v_abs_v", "v_abs_v", -0.1)
    assert "quadratic (air or fluid) drag" in dg.verdict()
    from pendid.plotting.forces import write_discovery_figures

    files = write_discovery_figures(dg, tmp_path)
    assert [f.name for f in files] == ["force_pendulum.png"] and files[0].stat().st_size > 0
    runs, unit, label = dg.term_forces()
    assert unit == "N m" and "v |v|" in label and len(runs) == 2
    # the smoothed force and its standard deviation, per run, in the summary and in CSV files
    summary = {r["run"]: r for r in dg.to_dict()["forces"]}
    assert set(summary) == {"train", "validation"} and all(r["std_rms"] > 0 for r in summary.values())
    paths = dg.write_forces(tmp_path)
    import pandas as pd

    table = pd.read_csv(paths[0])
    assert list(table.columns) == ["t", "force_pendulum", "std_pendulum"] and len(table) == len(dg.forces[0].t)
    from pendid.errors import ResultExistsError

    with pytest.raises(ResultExistsError, match="does not replace"):
        dg.write_forces(tmp_path)


def test_after_the_library_ladder_finds_nothing_the_drag_is_discovered(drag):
    """The library ladder keeps nothing on the drag (measured: its one admissible candidate, an input saturation,
    raises the validation SSE), and the hook at its end discovers it (:func:`pendid.discover.discover_after_ladder`,
    run by :func:`pendid.diagnose.engine.search`): by default (``discover: auto``) because the last rung's residuals
    still alarm and the library kept nothing; ``discover: false`` turns it off."""
    from pendid.diagnose.engine import search

    ctx, fit = drag
    assert FAST.discover == "auto"
    steps = search(ctx, fit, FAST)
    assert all(s.chosen is None for s in steps) and not steps[-1].analysis.white
    dg = steps[-1].discovery
    assert_discovered(dg, "discovered_term:pendulum:v_abs_v", "v_abs_v", -0.1)
    assert search(ctx, fit, FAST.model_copy(update={"discover": False}))[-1].discovery is None  # off: not run


def test_a_force_whose_terms_are_not_kept_is_located(drag, tmp_path):
    """When no refit passes the keep rule (here: a BIC drop of 1e6 demanded; the drag's is 1496), the force is
    located instead: on the pendulum joint, the verdict says where, how large, and why the terms were not kept."""
    ctx, fit = drag
    strict = DiagnoseConfig(jit=False, min_criterion_drop=1e6)
    dg = discover(ctx, fit, strict)
    assert dg.cause is None and dg.candidates and not any(c.kept for c in dg.candidates)
    (loc,) = dg.located
    assert loc.joint == "pendulum" and loc.units == ("rad", "rad/s", "N m")
    assert 0 < loc.share_of_scale < 1 and 0 < loc.share_of_modelled < 1
    verdict = dg.verdict()
    assert verdict.startswith("Nothing sparse explains the missing force; the model lacks a force on joint pendulum")
    assert "no refit passes the library's rule" in verdict and "BIC falls by only" in verdict
    from pendid.plotting.forces import write_discovery_figures

    assert [f.name for f in write_discovery_figures(dg, tmp_path)] == ["force_map_pendulum.png"]


def test_angle_torque_on_the_furuta_arm_is_discovered(tmp_path):
    """A torque -A sin(theta), A = 0.02 N m (a fifth of the arm's motor torque at 1 V), named as sin(q) on the arm
    (measured -0.01998, [-0.02002, -0.01994]; q, its rival over the arm's +-1 rad, validates worse)."""
    ctx, fit = base_fit(tmp_path / "lab", furuta_spec([{"name": "angle_torque:arm", "values": {"A_arm": 0.02}}]))
    assert_discovered(discover(ctx, fit, FAST), "discovered_term:arm:sin_q", "sin_q", -0.02)


def test_hardening_cable_on_the_furuta_arm_is_discovered(tmp_path):
    """A cable -k3 theta^3, k3 = 0.01 N m/rad^3, named as q^3 on the arm (measured -0.009997, [-0.01003, -0.00996])."""
    ctx, fit = base_fit(tmp_path / "lab", furuta_spec([{"name": "hardening_cable:arm", "values": {"k3_arm": 0.01}}]))
    assert_discovered(discover(ctx, fit, FAST), "discovered_term:arm:q3", "q3", -0.01)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_clean_pendulum_runs_raise_nothing(tmp_path, seed):
    ctx, fit = base_fit(tmp_path / "lab", pendulum_spec([], seed=seed))
    dg = discover(ctx, fit, FAST)
    assert dg.cause is None and not dg.candidates and not dg.located, dg.verdict()
    assert dg.verdict() == "No joint shows a missing force beyond its estimate's uncertainty."


def test_clean_furuta_runs_raise_nothing(tmp_path):
    ctx, fit = base_fit(tmp_path / "lab", furuta_spec([]))
    dg = discover(ctx, fit, FAST)
    assert dg.cause is None and not dg.candidates and not dg.located, dg.verdict()
    # the smoothed force is zero within its band: every joint's force beyond the free parameters' is below
    # its smoother's standard deviation (measured: 0.48 times it on both joints)
    assert all(f.snr < 1.0 for f in dg.findings)


def test_pendid_diagnose_with_discover_names_the_drag_in_its_verdict_json_files_and_figures(tmp_path, capsys):
    """``pendid diagnose`` with its default ``discover: auto``: the command's verdict ends with the discovered term,
    diagnosis.json carries it (cause, coefficient, forces), the smoothed forces are written per run and the force
    figure drawn."""
    import json

    from pendid.cli import main

    spec = pendulum_spec([{"name": "quadratic_drag:pendulum", "values": {"Cd_pendulum": 0.1}}])
    spec["diagnose"] = {"jit": False}  # discover: auto, the default
    ex = virtual_experiment(tmp_path / "lab", spec)
    out = tmp_path / "out"
    assert main(["diagnose", str(ex.cfg.path), "--out", str(out)]) == 0
    data = json.loads((out / "diagnosis.json").read_text())
    assert data["cause"] == [] and data["discovery"]["cause"] == "discovered_term:pendulum:v_abs_v"
    assert "Discovered, not taken from the library: a force on joint pendulum" in data["verdict"]
    assert data["verdict"] in capsys.readouterr().out
    files = data["discovery"]["force_files"]
    assert files == [f"forces_{name}.csv" for name in data["runs"]] and all((out / f).is_file() for f in files)
    assert "force_pendulum.png" in data["figures"] and (out / "force_pendulum.png").stat().st_size > 0
    header = (out / files[0]).read_text().splitlines()[0]
    assert header == "t,force_pendulum,std_pendulum"
