"""The discovered-term effect (pendid.effects.discovered_term) and the lab's extras (pendid.lab.extra_effects).

Each force is checked on the joint acceleration it adds (``1 / J`` times the
force on the simple pendulum, ``J`` the preset's inertia), and the names
against what the library searches.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pendid import get_model
from pendid.effects import apply_effects, candidate_effects, effect_info, effect_names
from pendid.errors import ConfigError

PENDULUM = get_model("simple_pendulum")
X, U = [0.4, -1.5], [0.2]  # q (rad), q_dot (rad/s); tau (N m)


def _added_acceleration(model, values):
    p = model.parameter_vector("dfki", values)
    p0 = model.parameter_vector("dfki")
    return float(model.f(X, U, p)[1] - model.f(X, U, p0)[1]), p[model.parameter_index("J")]


@pytest.mark.parametrize("terms, values, force", [
    ("v_abs_v", {"c_v_abs_v_pendulum": -0.1}, -0.1 * -1.5 * 1.5),
    ("sin_q+q3", {"c_sin_q_pendulum": 0.3, "c_q3_pendulum": -0.2}, 0.3 * math.sin(0.4) - 0.2 * 0.4**3),
    ("sign_v", {"c_sign_v_pendulum": 0.05}, 0.05 * math.tanh(-1.5 / 0.01)),
    ("u_tau+const", {"c_u_tau_pendulum": 0.1, "c_const_pendulum": -0.02}, 0.1 * 0.2 - 0.02),
], ids=["v_abs_v", "sin_q+q3", "sign_v", "u_tau+const"])
def test_discovered_term_adds_coefficient_times_term_on_its_joint(terms, values, force):
    model = apply_effects(PENDULUM, [f"discovered_term:pendulum:{terms}"])
    assert model.parameter_names[-len(values):] == list(values)
    da, J = _added_acceleration(model, values)
    assert da == pytest.approx(force / J, rel=1e-12)
    # neutral at zero
    assert _added_acceleration(model, {})[0] == 0.0


def test_discovered_term_is_never_a_library_candidate_and_its_names_are_checked():
    assert not any(n.startswith("discovered_term") for n in candidate_effects(PENDULUM))
    assert not any(n.startswith("discovered_term") for n in effect_names())
    info = effect_info("discovered_term:pendulum:v_abs_v", PENDULUM)
    assert info.parameters[0].unit == "N m/(rad/s)^2" and info.parameters[0].lower < 0 < info.parameters[0].upper
    with pytest.raises(ConfigError, match="no candidate term 'v4'"):
        apply_effects(PENDULUM, ["discovered_term:pendulum:v4"])
    with pytest.raises(ConfigError, match="no joint 'arm'"):
        apply_effects(PENDULUM, ["discovered_term:arm:v"])
    with pytest.raises(ConfigError, match="needs a joint and its terms"):
        apply_effects(PENDULUM, ["discovered_term:pendulum"])
    with pytest.raises(ConfigError, match="distinct terms"):
        apply_effects(PENDULUM, ["discovered_term:pendulum:v+v"])


@pytest.mark.parametrize("name, values, force", [
    ("quadratic_drag:pendulum", {"Cd_pendulum": 0.1}, -0.1 * -1.5 * 1.5),
    ("angle_torque:pendulum", {"A_pendulum": 0.02, "q0_pendulum": 0.1}, -0.02 * math.sin(0.4 - 0.1)),
    ("hardening_cable:pendulum", {"k3_pendulum": 0.5}, -0.5 * 0.4**3),
], ids=["quadratic_drag", "angle_torque", "hardening_cable"])
def test_lab_effects_exist_only_in_the_true_plant(name, values, force):
    with pytest.raises(ConfigError, match="exists only in the virtual lab's true plant"):
        apply_effects(PENDULUM, [name])
    model = apply_effects(PENDULUM, [name], lab=True)
    da, J = _added_acceleration(model, values)
    assert da == pytest.approx(force / J, rel=1e-12)
    assert name.split(":")[0] not in {n.split(":")[0] for n in effect_names()}
    assert not candidate_effects(model) or all(not n.startswith(name.split(":")[0]) for n in candidate_effects(model))


def test_hardening_cable_keeps_energy_conserved():
    """Without damping, the cable's energy k3 q^4 / 4 makes E constant along the motion: dE/dt = tau q_dot."""
    import casadi as ca

    model = apply_effects(PENDULUM, ["hardening_cable:pendulum"], lab=True)
    dE = ca.jacobian(model.energy, model.x) @ model.f(model.x, model.u, model.p)
    fun = ca.Function("dE", [model.x, model.u, model.p], [dE])
    p = model.parameter_vector("dfki", {"k3_pendulum": 0.5, "Fv": 0.0})
    assert float(fun(X, [0.0], p)) == pytest.approx(0.0, abs=1e-12)
    assert np.isfinite(float(fun(X, U, p)))
