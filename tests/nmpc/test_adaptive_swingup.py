"""The adaptive NMPC of issue #18: the EKF's augmented parameters, handed to the NMPC at every solve.

The closed-loop grid (seed 001's double pendulum, the true plant off by +-10 %) is
``scripts/bench_swingup.py --parts double --double swingup_double_pendulum_cart_adaptive.yaml``;
these tests check the pieces on the DFKI simple pendulum (preset dfki), a few CPU seconds.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from pendid.config import load_config
from pendid.estimate import AugmentedParameter
from pendid.models import get_model
from pendid.nmpc import parse_swingup_config
from pendid.nmpc.ocp import NMPC
from pendid.nmpc.plant import EKFObserver
from pendid.nmpc.policies import NMPCPolicy
from pendid.parameters import parameter_values

from tests.paths import CONFIGS

DT = 0.002  # s, the plant sample of the swing-up configs


@pytest.fixture(scope="module")
def pendulum():
    model = get_model("simple_pendulum")
    return model, parameter_values(model, preset="dfki")


def _observer(model, p, parameters=()):
    return EKFObserver(model, p, DT, {"q": 1e-8}, process_variance={"q_dot": 1e-8}, substeps=2, method="rk4",
                       parameters=parameters)


def test_ekf_observer_learns_the_mass_moment_the_model_has_wrong(pendulum):
    """Driven by a 1 N m square wave, the filter's m_cx moves from the model's value to the plant's (+20 %).

    The plant is the same RK4 step with m_cx x 1.2 (0.1226 instead of 0.1022 kg m, preset dfki);
    the filter starts at the model's value with a 10 % prior std.  After 1 s of data the estimate is
    within 2 % of the truth (it starts 17 % below it); the other parameters are the model's.
    """
    model, p = pendulum
    i = model.parameter_index("m_cx")
    true = p.copy()
    true[i] *= 1.2
    obs = _observer(model, p, [AugmentedParameter("m_cx", std=0.1 * p[i])])
    np.testing.assert_array_equal(obs.parameter_estimate(), p)  # before any update: the model's values
    step = obs.kf._transition()[0]
    x = np.array([0.0, 0.0])
    obs.reset(np.array([x[0]]), x)
    for k in range(500):
        u = np.array([1.0 if (k // 100) % 2 == 0 else -1.0])
        x = np.array(step(x, u, true), dtype=float).ravel()
        obs.predict(u)
        obs.update(np.array([x[0]]), u, x)
    est = obs.parameter_estimate()
    assert abs(est[i] / true[i] - 1.0) < 0.02, est[i] / true[i]
    np.testing.assert_array_equal(np.delete(est, i), np.delete(p, i))


def test_parameter_estimate_is_the_model_without_augmented_parameters_and_kept_in_bounds(pendulum):
    model, p = pendulum
    plain = _observer(model, p)
    x = np.array([0.1, 0.0])
    plain.reset(np.array([0.1]), x)
    np.testing.assert_array_equal(plain.parameter_estimate(), p)
    # an initial estimate beyond the parameter's upper bound (J <= 1 kg m^2) is handed on clipped
    wild = _observer(model, p, [AugmentedParameter("J", std=0.01, initial=5.0)])
    wild.reset(np.array([0.1]), x)
    assert wild.z_post[model.nx] == pytest.approx(5.0, abs=0.1)
    assert wild.parameter_estimate()[model.parameter_index("J")] == model.parameter("J").upper


def _nmpc(model, p):
    up = model.equilibrium("upright")
    return NMPC(model, p, dt=0.04, horizon=8, substeps=2, weights={"q": 10.0, "q_dot": 0.1, "tau": 1.0},
                x_ref=up.x, u_ref=up.u, angles=["q"], u_limits=[0.6], terminal="none", solver="rti",
                hessian="gauss-newton", max_iter=1)


class _Estimates:
    """An observer whose estimate is fixed: ``parameter_estimate()`` returns ``p``."""

    def __init__(self, p):
        self.p = np.asarray(p, dtype=float)

    def parameter_estimate(self):
        return self.p.copy()


def test_adaptive_policy_solves_as_an_nmpc_built_with_the_estimates_and_resets_to_the_model(pendulum):
    """An adaptive policy's solve is the solve of the same NMPC built with the estimated values.

    All three start cold (IPOPT from the guess rolled out with their values), so the adaptive
    policy's plan is the built NMPC's to rounding; the non-adaptive policy, given the same
    observer, keeps the model's values and plans another trajectory.
    """
    model, p = pendulum
    est = p * np.array([1.3, 0.8, 2.0])
    x0 = np.array([0.3, 0.0])
    adaptive = NMPCPolicy(_nmpc(model, p), DT, adaptive=True)
    adaptive.attach(_Estimates(est))
    fixed = NMPCPolicy(_nmpc(model, p), DT)
    fixed.attach(_Estimates(est))
    built = _nmpc(model, est).solve(x0)
    adaptive.step(0, 0.0, None, x0)
    fixed.step(0, 0.0, None, x0)
    np.testing.assert_allclose(adaptive.plan.U, built.U, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(adaptive.plan.X, built.X, rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(fixed.plan.X - built.X)) > 1e-2
    np.testing.assert_array_equal(adaptive.nmpc.p, est)
    assert [t for t, _ in adaptive.adapted] == [0.0] and fixed.adapted == []
    adaptive.reset()  # a restart (the catch released, a new run) starts from the model's values
    np.testing.assert_array_equal(adaptive.nmpc.p, p)


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda sw: sw.update(observer={"type": "true_state"}),
         r"swingup\.controllers\.nmpc\.adapt: expected observer\.type ekf with observer\.ekf\.augment_parameters.*"
         r"found observer\.type true_state with 0"),
        (lambda sw: sw["observer"]["ekf"]["augment_parameters"].update(m3={"std": 0.1}),
         r"swingup\.observer\.ekf\.augment_parameters\.m3: model double_pendulum_cart has no parameter 'm3'"),
        (lambda sw: sw["observer"]["ekf"]["augment_parameters"].update(m2={"std": -1.0}),
         r"swingup\.observer\.ekf\.augment_parameters\.m2\.std"),
    ],
)
def test_bad_adaptive_keys_are_one_config_error(refuses_swingup_change, change, match):
    refuses_swingup_change("swingup_double_pendulum_cart_adaptive.yaml", change, match)


def test_run_controller_hands_the_ekfs_estimates_to_the_adaptive_nmpc(tmp_path):
    """The shipped simple-pendulum config with its viscous friction Fv filtered and adapt on, 0.2 s.

    Every solve predicts with the EKF's estimate at its instant: only the Fv entry moves, from the
    model's 0.04707 N m s (preset dfki) towards the plant's 0.0518; the others stay the model's.
    """
    from pendid.nmpc import run_controller, setup_swingup
    from pendid.nmpc.experiment import build_controller

    raw = yaml.safe_load((CONFIGS / "swingup_simple_pendulum.yaml").read_text())
    sw = raw["swingup"]
    sw.update(duration=0.2, animation=False)
    sw["observer"] = {"type": "ekf", "ekf": {"method": "rk4", "substeps": 4, "input_std": {"tau": 0.01},
                                             "augment_parameters": {"Fv": {"std": 0.005}}}}
    nc = sw["controllers"]["nmpc"]
    nc.update(adapt=True, horizon=10)
    nc.pop("plan")
    path = tmp_path / "adaptive.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    cfg = load_config(path)
    s = setup_swingup(cfg, parse_swingup_config(cfg))
    controller = build_controller(s, "nmpc")
    res, metrics = run_controller(s, "nmpc", controller=controller)
    adapted = controller.swing.adapted
    assert [t for t, _ in adapted] == [r.t for r in res.solves] and len(adapted) == 6  # t = 0, 0.04, ..., 0.2 s
    i = s.model.parameter_index("Fv")
    assert s.p[i] == pytest.approx(0.04707)
    last = adapted[-1][1]
    assert s.p[i] < last[i] < 0.0518 * 1.2  # towards the plant's (0.0493 measured)
    np.testing.assert_array_equal(np.delete(last, i), np.delete(s.p, i))
    # the run's metrics end with the filter's estimate at the last sample (the values to re-plan with)
    est = metrics["parameter_estimates"]
    assert list(est) == ["Fv"] and est["Fv"]["model"] == s.p[i]
    assert est["Fv"]["estimate"] == last[i]  # the last solve (t = 0.2 s) used the last sample's posterior
    assert est["Fv"]["factor"] == est["Fv"]["estimate"] / s.p[i]


def test_bench_replan_refuses_a_config_that_does_not_adapt(tmp_path, capsys):
    """bench_swingup.py --replan-after needs the EKF's estimates: a non-adaptive config is one line, exit 2, no output."""
    import importlib.util

    from tests.paths import SCRIPTS

    spec = importlib.util.spec_from_file_location("bench_swingup", SCRIPTS / "bench_swingup.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = tmp_path / "out"
    code = bench.main(["--parts", "double", "--double", "swingup_double_pendulum_cart_margin_funnel_ekf.yaml",
                       "--replan-after", "2", "--cases", "nominal", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "--replan-after" in err and "swingup_double_pendulum_cart_margin_funnel_ekf.yaml" in err
    assert not out.exists()
