"""One least-squares fitter and one covariance: identify's Gauss-Newton serves diagnose's refits (issue 11).

The diagnosis refits a model with an input delay with a start of its own
(the best whole-sample delay), but on identify's sensitivity engine
(:func:`pendid.identify.seeds.run_sensitivities`), identify's solver
(:func:`pendid.identify.solvers.gauss_newton`) and identify's covariance
(:mod:`pendid.identify.uncertainty`).  Both paths must then reach one
optimum with one interval.  The robust (HAC sandwich)
covariance is checked against its formula written out term by term.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pendid.config import ParameterConfig
from pendid.diagnose import DiagnoseConfig
from pendid.diagnose.diagnosis import make_context
from tests.diagnose.lab import furuta_spec, virtual_experiment
from pendid.diagnose.refit import fit_from_result, refit
from pendid.effects import apply_effects
from pendid.identify import Identifier, identify
from pendid.identify.uncertainty import bartlett_bandwidth, robust_covariance


def test_delay_refit_and_identify_reach_one_optimum(tmp_path):
    """A 3.5-sample input delay (17.5 ms at 200 Hz) on the lab's SRV02: diagnose's refit and identify agree.

    The arm's viscous friction ``Br`` stays fixed: with it free these runs leave
    a direction of ``Br`` and ``km`` undetermined, along which the two fits
    stopped 0.16 standard deviations of ``km`` apart (measured; the other
    parameters agreed to 1e-4 standard deviations).
    """
    spec = furuta_spec([{"name": "input_delay", "values": {"tau_delay": 0.0175}}],
                       free=("Jarm", "Jp", "lp", "Bp", "Rm", "km"))
    ex = virtual_experiment(tmp_path, spec)
    ctx = make_context(ex.cfg, ex.model, ex.runs, DiagnoseConfig(jit=False))
    base = fit_from_result(ctx, ex.model, identify(ex.cfg, ex.model, ex.runs, jit=False))
    fit = refit(ctx, base, "input_delay", {"tau_delay": 0.015})
    assert fit.solver == "gauss_newton" and fit.status == "converged"
    # identify on the same model, from the refit's start (the base estimates), the delay free
    model = apply_effects(ex.model, ["input_delay"])
    params = {n: ParameterConfig(value=base.value(n), free=True) for n in base.free}
    params["tau_delay"] = ParameterConfig(value=fit.value("tau_delay"), free=True)
    res = Identifier(model, parameters=params, preset=ex.cfg.preset, options=ex.cfg.identify, jit=False).fit(ex.runs).result_
    assert res.status == "converged"
    assert fit.train_sse == pytest.approx(res.cost, rel=1e-9)
    i = model.parameter_index("tau_delay")
    assert abs(fit.values[i] - 0.0175) < 3 * fit.std_gn[i] + 0.005 / 20  # the lab's exact delay (test_diagnose)
    for name in fit.free:
        j = model.parameter_index(name)
        # one optimum: within a hundredth of a standard deviation; one covariance: the same Gauss-Newton std
        assert abs(fit.values[j] - res.values[j]) < 1e-2 * res.std_gn[j], name
        assert fit.std_gn[j] == pytest.approx(res.std_gn[j], rel=1e-2), name
        assert fit.ci95[j] == pytest.approx(fit.ci95_robust[j])  # the robust interval leads in both
        assert res.ci95[j] == pytest.approx(res.ci95_robust[j])


def _explicit_hac(B, r, runs, samples, L):
    """``sum_runs sum_{|l| <= L} (1 - |l| / (L + 1)) sum_t h_{t+l} h_t^T``, term by term."""
    n = B.shape[1]
    out = np.zeros((n, n))
    for k in np.unique(runs):
        rows = runs == k
        N = samples[rows].max() + 1
        h = np.zeros((N, n))
        for b, t, rr in zip(B[rows], samples[rows], r[rows]):
            h[t] += b * rr
        for lag in range(-L, L + 1):
            w = 1.0 - abs(lag) / (L + 1.0)
            for t in range(N):
                if 0 <= t + lag < N:
                    out += w * np.outer(h[t + lag], h[t])
    return out


def test_robust_covariance_is_the_newey_west_sum():
    """Two runs of AR(1) residuals (rho 0.8), two outputs, one missing sample: the FFT sum equals the explicit one."""
    rng = np.random.default_rng(7)
    runs, samples, r = [], [], []
    for k, N in enumerate((300, 220)):
        e = np.zeros((N, 2))
        for t in range(1, N):
            e[t] = 0.8 * e[t - 1] + rng.normal(size=2)
        keep = np.ones((N, 2), dtype=bool)
        keep[17, 1] = False
        idx = np.argwhere(keep)  # sample-major rows, as Problem lays them out
        runs.append(np.full(len(idx), k))
        samples.append(idx[:, 0])
        r.append(e[keep])
    runs, samples, r = np.concatenate(runs), np.concatenate(samples), np.concatenate(r)
    B = rng.normal(size=(r.size, 3))
    cov, L = robust_covariance(B, r, runs, samples)
    assert all(0 < b < 300 // 4 for b in L)  # rho 0.8: Andrews' rule gives a few samples to a few tens
    ref = sum(_explicit_hac(B[runs == k], r[runs == k], runs[runs == k], samples[runs == k], Lk)
              for k, Lk in zip((0, 1), L))
    np.testing.assert_allclose(cov, 0.5 * (ref + ref.T), rtol=1e-10, atol=1e-10 * np.abs(ref).max())
    assert np.all(np.linalg.eigvalsh(cov) > -1e-9 * np.abs(cov).max())  # the Bartlett taper: positive semi-definite


def test_robust_covariance_of_white_residuals_is_the_gauss_newton_one():
    """White residuals of variance 4 over 20000 rows: bandwidth 0-2 samples, covariance within 5 % of s^2 B^T B."""
    rng = np.random.default_rng(3)
    n = 20000
    r = 2.0 * rng.normal(size=n)
    B = rng.normal(size=(n, 2)) / math.sqrt(n)
    cov, L = robust_covariance(B, r, np.zeros(n, dtype=int), np.arange(n))
    assert L[0] <= 2
    gn = 4.0 * B.T @ B
    np.testing.assert_allclose(np.diag(cov), np.diag(gn), rtol=0.05)


def test_bartlett_bandwidth_grows_with_the_correlation():
    """Andrews' AR(1) rule: ``L = 1.1447 (a N)^(1/3)``, ``a = 4 rho^2 / ((1 - rho)^2 (1 + rho)^2)`` for one series."""
    rng = np.random.default_rng(11)
    N = 4000
    for rho in (0.0, 0.5, 0.9):
        e = np.zeros(N)
        for t in range(1, N):
            e[t] = rho * e[t - 1] + rng.normal()
        rho_hat = float(e[1:] @ e[:-1]) / float(e @ e)
        a = 4 * rho_hat**2 / ((1 - rho_hat) ** 2 * (1 + rho_hat) ** 2)
        assert bartlett_bandwidth(e[:, None]) == min(math.floor(1.1447 * (a * N) ** (1 / 3)), N // 4)
