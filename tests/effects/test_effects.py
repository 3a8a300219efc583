"""Tests of the named model-effects library (pendid.effects).

Most tests run on two small models built here with ModelBuilder, whose
responses are known in closed form:

* ``pendulum``: ``J w' = T + tau_pivot - mgl sin(q)`` (one input, revolute
  joint ``pivot``); with ``mgl = 0`` it is a free rotor.
* ``sled``: ``M v' = F1 + F2 + tau_track`` (two inputs, prismatic joint).

The last tests apply every applicable effect to every rig of the registry.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
import yaml

from pendid.config import config_model, load_config
from pendid.effects import (
    apply_effects,
    candidate_effects,
    effect_info,
    effect_names,
    effect_values,
)
from pendid.effects.base import VELOCITY_SMOOTHING
from pendid.effects.input_deadzone import EPS as DZ_EPS
from pendid.errors import ConfigError
from pendid.models import get_model, model_names
from pendid.models.base import ModelBuilder
from pendid.simulate import rollout_function, simulate

J_ROTOR = 0.01  # kg m^2, test value
MGL = 0.1  # N m, test value: small-angle frequency sqrt(MGL / J) = sqrt(10) rad/s
DT = 0.01  # s


def _pendulum(name="pendulum", extra_param=None, joint_unit="N m"):
    b = ModelBuilder(name, "rigid pendulum driven by a torque (effect tests)")
    q = b.state("q", "rad", "angle, 0 hanging down")
    w = b.state("w", "rad/s", "angular velocity")
    T = b.input("T", "N m", "applied torque")
    J = b.parameter("J", J_ROTOR, 1e-4, 1.0, "kg m^2", "test value")
    mgl = b.parameter("mgl", MGL, 0.0, 10.0, "N m", "test value (0: free rotor)")
    if extra_param is not None:
        b.parameter(extra_param, 0.0, -1.0, 1.0, "1", "test value")
    tau = b.joint("pivot", position="q", velocity="w", unit=joint_unit, description="pivot")
    b.ode(q=w, w=(T + tau - mgl * ca.sin(q)) / J)
    b.output("q", q, "rad", "angle")
    b.energy(0.5 * J * w**2 + mgl * (1 - ca.cos(q)), conservative={})
    return b.build()


def _sled():
    b = ModelBuilder("sled", "mass on a track pushed by two forces (effect tests)")
    x = b.state("x", "m", "position")
    v = b.state("v", "m/s", "velocity")
    F1 = b.input("F1", "N", "first force")
    F2 = b.input("F2", "N", "second force")
    M = b.parameter("M", 2.0, 0.1, 10.0, "kg", "test value")
    tau = b.joint("track", position="x", velocity="v", unit="N", description="track")
    b.ode(x=v, v=(F1 + F2 + tau) / M)
    b.output("x", x, "m", "position")
    b.energy(0.5 * M * v**2, conservative={})
    return b.build()


PENDULUM = _pendulum()
SLED = _sled()


def _t(n):
    return np.arange(n) * DT


def _excitation(n, amplitude=0.3):
    t = _t(n)
    return amplitude * np.sin(2.0 * t) + 0.4 * amplitude * np.sin(5.3 * t + 0.3) + amplitude * (t > 1.0)


def _params(model, **values):
    """Extended model's parameter vector: nominal (effects neutral) with overrides."""
    return model.parameter_vector(None, values)


def _sim(model, u, x0=(0.4, 0.0), **values):
    u = np.asarray(u, dtype=float)
    return simulate(model, _params(model, **values), x0, u.reshape(len(u), -1), DT)


# ------------------------------------------------------------------ the API
def test_effect_names_are_the_documented_ones():
    assert effect_names() == [
        "coulomb_friction:<joint>",
        "viscous_friction:<joint>",
        "stiction:<joint>",
        "spring:<joint>",
        "input_saturation[:<input>]",
        "input_deadzone[:<input>]",
        "input_delay",
        "input_gain[:<input>]",
        "input_offset[:<input>]",
        "input_sign[:<input>]",
        "output_offset:<output>",
        "output_sign:<output>",
    ]


def test_candidate_effects_of_one_and_two_input_models():
    assert candidate_effects(PENDULUM) == [
        "coulomb_friction:pivot",
        "viscous_friction:pivot",
        "stiction:pivot",
        "spring:pivot",
        "input_saturation",
        "input_deadzone",
        "input_delay",
        "input_gain",
        "input_offset",
        "input_sign",
        "output_offset:q",
        "output_sign:q",
    ]
    sled = candidate_effects(SLED)
    assert "input_gain:F1" in sled and "input_gain:F2" in sled and "input_gain" not in sled
    # already applied effects are no longer candidates
    ext = apply_effects(PENDULUM, ["viscous_friction:pivot", "input_gain:T", "input_delay"])
    left = candidate_effects(ext)
    assert "viscous_friction:pivot" not in left and "input_gain" not in left and "input_delay" not in left
    assert "coulomb_friction:pivot" in left


def test_apply_effects_extends_the_model():
    ext = apply_effects(PENDULUM, ["coulomb_friction:pivot", {"name": "input_delay"}])
    assert ext is not PENDULUM
    assert ext.parameter_names == ["J", "mgl", "Fc_pivot", "v_eps_Fc_pivot", "tau_delay"]
    assert ext.effects == ("coulomb_friction:pivot", "input_delay")
    assert ext.input_delay == "tau_delay"
    assert ext.p.shape == (5, 1)
    # the friction's smoothing width: today's fixed 0.01 rad/s as its nominal (VELOCITY_SMOOTHING)
    width = ext.parameter("v_eps_Fc_pivot")
    assert (width.nominal, width.lower, width.upper, width.unit) == (VELOCITY_SMOOTHING, 0.002, 1.0, "rad/s")
    fc = ext.parameter("Fc_pivot")
    assert (fc.nominal, fc.lower, fc.unit, fc.source) == (0.0, 0.0, "N m", "effect library")
    assert ext.conservative["Fc_pivot"] == 0.0
    # the base model is untouched
    assert PENDULUM.parameter_names == ["J", "mgl"] and PENDULUM.effects == ()
    assert apply_effects(PENDULUM, []) is PENDULUM


def test_every_parameter_is_neutral_at_its_nominal_and_inside_its_bounds():
    for model in (PENDULUM, SLED):
        ext = apply_effects(model, candidate_effects(model))
        added = ext.parameters[model.np_ :]
        assert len({q.name for q in ext.parameters}) == ext.np_
        for q in added:
            assert q.source == "effect library"
            assert q.lower <= q.nominal <= q.upper


def test_prismatic_joint_units():
    ext = apply_effects(SLED, ["coulomb_friction:track", "viscous_friction:track", "spring:track", "stiction:track"])
    units = {q.name: q.unit for q in ext.parameters}
    assert units["Fc_track"] == "N"
    assert units["B_track"] == "N s/m"
    assert units["k_spring_track"] == "N/m"
    assert units["q_rest_track"] == "m"
    assert units["vs_track"] == "m/s"
    assert units["v_eps_Fc_track"] == units["v_eps_Fst_track"] == "m/s"


def test_effect_info_and_values():
    info = effect_info("stiction:arm")
    assert info.parameter_names == ("Fst_arm", "vs_arm", "v_eps_Fst_arm")
    assert info.smoothing == ("v_eps_Fst_arm",)
    assert info.parameters == ()
    assert "static friction" in info.sentence.lower()
    info = effect_info("input_saturation", PENDULUM)
    assert [q.name for q in info.parameters] == ["u_sat_inv"]
    assert info.parameters[0].unit == "1/(N m)"
    specs = [
        "viscous_friction:pivot",
        {"name": "coulomb_friction:pivot", "values": {"Fc_pivot": 0.004}},
        {"name": "input_delay", "values": {"tau_delay": 0.012}},
    ]
    assert effect_values(specs) == {"Fc_pivot": 0.004, "tau_delay": 0.012}
    assert effect_values(specs, PENDULUM) == {"Fc_pivot": 0.004, "tau_delay": 0.012}
    ext = apply_effects(PENDULUM, specs)
    p = ext.parameter_vector(None, effect_values(specs))
    assert p[ext.parameter_index("Fc_pivot")] == 0.004
    assert p[ext.parameter_index("B_pivot")] == 0.0  # not named: neutral


# ------------------------------------------------------- neutral = base model
ALL_EFFECTS = [(PENDULUM, name) for name in candidate_effects(PENDULUM)] + [
    (SLED, name) for name in candidate_effects(SLED)
]


@pytest.mark.parametrize("model,name", ALL_EFFECTS, ids=[f"{m.name}-{n}" for m, n in ALL_EFFECTS])
def test_neutral_effect_leaves_the_simulation_unchanged(model, name):
    ext = apply_effects(model, [name])
    n = 300
    u = np.column_stack([_excitation(n, 0.3 * (k + 1)) for k in range(model.nu)])
    x0 = [0.4, 0.7]
    base = simulate(model, model.parameter_vector(), x0, u, DT)
    out = simulate(ext, ext.parameter_vector(), x0, u, DT)
    # the neutral model performs the same floating-point operations: equal to ~1e-12
    np.testing.assert_allclose(out.x, base.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out.y, base.y, rtol=0, atol=1e-12)
    E0 = model.energy_function(x0, model.parameter_vector())
    E1 = ext.energy_function(x0, ext.parameter_vector())
    assert float(E1) == pytest.approx(float(E0), abs=1e-15)


def test_all_effects_at_once_are_neutral():
    ext = apply_effects(PENDULUM, candidate_effects(PENDULUM))
    u = _excitation(400)
    base = _sim(PENDULUM, u)
    out = _sim(ext, u)
    np.testing.assert_allclose(out.y, base.y, rtol=0, atol=1e-12)


# ----------------------------------------------------- behaviour away from neutral
FREE = {"mgl": 0.0}  # free rotor


def test_coulomb_friction_stops_a_spinning_rotor_at_J_w0_over_Fc():
    ext = apply_effects(PENDULUM, ["coulomb_friction:pivot"])
    w0, Fc = 2.0, 0.01
    n = 300
    res = _sim(ext, np.zeros(n), x0=(0.0, w0), Fc_pivot=Fc, **FREE)
    w = res.x[:, 1]
    # hard Coulomb friction decelerates at Fc / J = 1 rad/s^2: stops at t = J w0 / Fc = 2 s;
    # the tanh smoothing only rounds off the last ~2 v_eps = 0.02 rad/s (about 0.02 s)
    t_stop = res.t[np.argmax(w < 0.01 * w0)]
    assert abs(t_stop - J_ROTOR * w0 / Fc) < 0.03
    np.testing.assert_allclose(w[50], w0 - Fc / J_ROTOR * 0.5, rtol=1e-6)  # linear deceleration
    assert abs(w[-1]) < 1e-3
    # viscous friction with the same initial force B w0 = Fc never stops the rotor:
    # w(2 s) = w0 exp(-B t / J) = 2 exp(-1)
    vis = apply_effects(PENDULUM, ["viscous_friction:pivot"])
    wv = _sim(vis, np.zeros(n), x0=(0.0, w0), B_pivot=Fc / w0, **FREE).x[:, 1]
    assert wv[200] == pytest.approx(w0 * math.exp(-1.0), rel=1e-6)


def _peaks(s):
    idx = np.nonzero((s[1:-1] > s[:-2]) & (s[1:-1] >= s[2:]))[0] + 1
    return s[idx]


def test_coulomb_friction_reduces_the_amplitude_linearly():
    ext = apply_effects(PENDULUM, ["coulomb_friction:pivot"])
    Fc, q0 = 0.001, 0.2
    n = 600  # three periods of 2 pi / sqrt(10) = 1.99 s
    q = _sim(ext, np.zeros(n), x0=(q0, 0.0), Fc_pivot=Fc).y[:, 0]
    peaks = np.concatenate([[q0], _peaks(q)])
    drops = -np.diff(peaks)
    # a Coulomb-damped oscillator with restoring stiffness k = mgl loses 4 Fc / k per period
    # (linear, not exponential, decay); sin(q) ~ q at 0.2 rad to 0.7 %
    np.testing.assert_allclose(drops[:2], 4 * Fc / MGL, rtol=0.03)
    base = _sim(PENDULUM, np.zeros(n), x0=(q0, 0.0)).y[:, 0]
    assert np.max(np.abs(q[400:])) < np.max(np.abs(base[400:])) - 0.05


def test_viscous_friction_makes_oscillations_decay_exponentially():
    ext = apply_effects(PENDULUM, ["viscous_friction:pivot"])
    B, q0 = 0.004, 0.05
    q = _sim(ext, np.zeros(800), x0=(q0, 0.0), B_pivot=B).y[:, 0]
    peaks = _peaks(q)
    # linear damped oscillator: amplitude ratio per period exp(-B / (2 J) * T_d),
    # T_d = 2 pi / sqrt(k/J - (B / 2J)^2)
    wd = math.sqrt(MGL / J_ROTOR - (B / (2 * J_ROTOR)) ** 2)
    ratio = math.exp(-B / (2 * J_ROTOR) * 2 * math.pi / wd)
    np.testing.assert_allclose(peaks[1:3] / peaks[0:2], ratio, rtol=2e-3)


def test_stiction_holds_a_body_still_under_a_small_torque():
    ext = apply_effects(PENDULUM, ["stiction:pivot"])
    Fst, n = 0.02, 101
    held = _sim(ext, np.full(n, 0.5 * Fst), x0=(0.0, 0.0), Fst_pivot=Fst, vs_pivot=0.1, **FREE)
    # creep velocity v_eps artanh(T / Fst) = 0.01 * artanh(0.5) = 0.0055 rad/s: 0.0055 rad after 1 s,
    # where the free rotor turns T t^2 / (2 J) = 0.5 rad
    assert abs(held.y[-1, 0]) < 0.01
    assert held.x[-1, 1] == pytest.approx(VELOCITY_SMOOTHING * math.atanh(0.5), rel=0.05)
    free = _sim(PENDULUM, np.full(n, 0.5 * Fst), x0=(0.0, 0.0), **FREE)
    assert free.y[-1, 0] == pytest.approx(0.5 * Fst / (2 * J_ROTOR), rel=1e-9)
    # twice the stiction level breaks the body loose: it then turns almost like the free rotor
    loose = _sim(ext, np.full(n, 2 * Fst), x0=(0.0, 0.0), Fst_pivot=Fst, vs_pivot=0.1, **FREE)
    assert loose.y[-1, 0] > 0.9 * 2 * Fst / (2 * J_ROTOR)


def test_stiction_vanishes_above_the_stribeck_velocity():
    ext = apply_effects(PENDULUM, ["stiction:pivot"])
    # at w = 2 rad/s = 20 vs the stiction force is Fst exp(-400): nothing
    res = _sim(ext, np.zeros(101), x0=(0.0, 2.0), Fst_pivot=0.02, vs_pivot=0.1, **FREE)
    np.testing.assert_allclose(res.x[:, 1], 2.0, rtol=1e-12)


def _upward_crossings(t, s):
    idx = np.nonzero((s[:-1] < 0) & (s[1:] >= 0))[0]
    return t[idx] - s[idx] * (t[idx + 1] - t[idx]) / (s[idx + 1] - s[idx])


def test_spring_raises_the_oscillation_frequency():
    ext = apply_effects(PENDULUM, ["spring:pivot"])
    k, n = 0.1, 1000
    q = _sim(ext, np.zeros(n), x0=(0.01, 0.0), k_spring_pivot=k).y[:, 0]
    period = np.mean(np.diff(_upward_crossings(_t(n), q)))
    # small oscillations: omega^2 = (mgl + k) / J = 20 (rad/s)^2, twice the base 10
    assert 2 * math.pi / period == pytest.approx(math.sqrt((MGL + k) / J_ROTOR), rel=1e-3)
    qb = _sim(PENDULUM, np.zeros(n), x0=(0.01, 0.0)).y[:, 0]
    period_b = np.mean(np.diff(_upward_crossings(_t(n), qb)))
    assert 2 * math.pi / period_b == pytest.approx(math.sqrt(MGL / J_ROTOR), rel=1e-3)


def test_spring_pulls_towards_its_rest_position_and_stores_energy():
    ext = apply_effects(PENDULUM, ["spring:pivot"])
    values = {"k_spring_pivot": 0.05, "q_rest_pivot": 0.3, **FREE}
    n = 2000
    res = _sim(ext, np.zeros(n), x0=(0.0, 0.0), **values)
    # free rotor on a spring: q = q_rest (1 - cos(omega t)), mean q_rest, maximum 2 q_rest
    assert np.mean(res.y[:, 0]) == pytest.approx(0.3, abs=0.01)
    assert np.max(res.y[:, 0]) == pytest.approx(0.6, rel=1e-3)
    # energy including the spring's k (q - q_rest)^2 / 2 is conserved (RK4, dt/4 steps)
    p = _params(ext, **values)
    E = np.array([float(ext.energy_function(x, p)) for x in res.x[::100]])
    assert np.max(np.abs(E - E[0])) / E[0] < 1e-6


def _smooth_input(t):
    """A smooth input that starts at rest (zero value and slope) behind a 0.5 s ramp."""
    ramp = np.sin(0.5 * np.pi * np.clip(t / 0.5, 0.0, 1.0)) ** 2
    return ramp * (0.3 * np.sin(3.0 * t) + 0.15 * np.sin(7.1 * t + 0.4) + 0.1)


def test_input_delay_shifts_the_response_by_a_fractional_delay():
    ext = apply_effects(PENDULUM, ["input_delay"])
    delay, n = 0.0237, 400  # 2.37 samples
    t = _t(n)
    u = _smooth_input(t)
    out = _sim(ext, u, x0=(0.0, 0.0), tau_delay=delay).y[:, 0]
    # the same plant driven by the continuously delayed input, sampled (zero before t = 0, as is
    # the held first input): equal up to the linear interpolation error dt^2 / 8 |u''| ~ 1e-4
    # of the input
    u_shift = _smooth_input(np.maximum(t - delay, 0.0))
    ref = _sim(PENDULUM, u_shift, x0=(0.0, 0.0)).y[:, 0]
    assert np.max(np.abs(out - ref)) < 2e-3 * np.max(np.abs(ref))
    # the shift, measured by least squares over a 0.1 ms grid against the undelayed response
    # (from rest with a zero input at first, the delayed run is the base run shifted in time)
    base = _sim(PENDULUM, u, x0=(0.0, 0.0)).y[:, 0]
    grid = np.arange(0.0, 0.05, 1e-4)
    err = [np.sum((out[50:] - np.interp(t[50:] - d, t, base)) ** 2) for d in grid]
    assert grid[int(np.argmin(err))] == pytest.approx(delay, abs=3e-4)


def test_input_delay_by_whole_samples_is_a_pure_shift():
    ext = apply_effects(PENDULUM, ["input_delay"])
    n, shift = 300, 3
    u = _excitation(n)
    out = _sim(ext, u, tau_delay=shift * DT).y
    u_shift = np.concatenate([np.full(shift, u[0]), u[:-shift]])
    ref = _sim(PENDULUM, u_shift).y
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-12)


def _effective_input(model, u, **values):
    """Input the free rotor sees, from its acceleration at rest: J w'."""
    p = _params(model, **values, **FREE)
    return np.array([J_ROTOR * float(model.f([0.0, 0.0], [ui], p)[1]) for ui in u])


def test_input_saturation_caps_the_effective_input():
    ext = apply_effects(PENDULUM, ["input_saturation"])
    u_max = 2.0
    u = np.linspace(-10, 10, 201)
    ueff = _effective_input(ext, u, u_sat_inv=1 / u_max)
    assert np.all(np.abs(ueff) < u_max)
    assert np.all(np.diff(ueff) > 0)  # monotone
    # smooth clamp u / (1 + (u/u_max)^4)^(1/4): 10 -> 10 / 626^(1/4) = 1.9984; 0.2 -> 0.2 (1 - 2.5e-5)
    assert ueff[-1] == pytest.approx(10 / 626**0.25, rel=1e-12)
    assert ueff[-1] > 0.99 * u_max
    assert ueff[np.argmin(np.abs(u - 0.2))] == pytest.approx(0.2, rel=1e-4)
    # in a run: after 1 s under 10 N m the rotor turns at u_eff t / J = 199.84 rad/s, not 10 t / J = 1000
    res = _sim(ext, np.full(101, 10.0), x0=(0.0, 0.0), u_sat_inv=1 / u_max, **FREE)
    assert res.x[-1, 1] == pytest.approx(10 / 626**0.25 / J_ROTOR, rel=1e-12)


def test_input_deadzone_removes_small_inputs():
    ext = apply_effects(PENDULUM, ["input_deadzone"])
    d = 0.5
    u = np.array([-3.0, -0.2, 0.0, 0.1, 0.25, 3.0])
    ueff = _effective_input(ext, u, u_dz=d)
    # u - u d / (u^4 + d^4 + eps^4)^(1/4): 0.1 -> 4e-5, 0.25 -> 3.7e-3, 3 -> 2.5001
    expected = u - u * d / (u**4 + d**4 + DZ_EPS**4) ** 0.25
    np.testing.assert_allclose(ueff, expected, rtol=1e-12, atol=1e-15)
    assert abs(ueff[3]) < 1e-4 and abs(ueff[4]) < 0.01 * d and ueff[2] == 0.0
    assert ueff[-1] == pytest.approx(3.0 - d, abs=1e-3)
    assert ueff[0] == pytest.approx(-3.0 + d, abs=1e-3)
    # a small oscillating input (0.2 < d) barely moves the pendulum
    u_small = 0.2 * np.sin(3.0 * _t(300))
    moved = _sim(ext, u_small, x0=(0.0, 0.0), u_dz=d).y[:, 0]
    base = _sim(PENDULUM, u_small, x0=(0.0, 0.0)).y[:, 0]
    assert np.max(np.abs(moved)) < 0.01 * np.max(np.abs(base))


@pytest.mark.parametrize(
    "name,values,mapping",
    [
        ("input_gain", {"u_gain": 2.5}, lambda u: 2.5 * u),
        ("input_sign", {"u_sign": -1.0}, lambda u: -u),
        ("input_offset", {"u_offset": -0.3}, lambda u: u - 0.3),
        ("input_saturation", {"u_sat_inv": 2.0}, lambda u: u / (1 + (2.0 * u) ** 4) ** 0.25),
    ],
)
def test_input_effect_is_the_base_model_driven_by_the_mapped_input(name, values, mapping):
    ext = apply_effects(PENDULUM, [name])
    u = _excitation(300, 0.5)
    out = _sim(ext, u, **values).x
    ref = _sim(PENDULUM, mapping(u)).x
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-12)


def test_input_sign_flips_the_response():
    ext = apply_effects(PENDULUM, ["input_sign"])
    u = _excitation(300)
    flipped = _sim(ext, u, x0=(0.0, 0.0), u_sign=-1.0).y
    base = _sim(PENDULUM, u, x0=(0.0, 0.0)).y
    # the pendulum is odd-symmetric: the response to -u from rest is minus the response to u
    np.testing.assert_allclose(flipped, -base, rtol=0, atol=1e-12)


def test_targeted_input_effect_acts_on_that_input_only():
    ext = apply_effects(SLED, ["input_gain:F2"])
    assert ext.parameter_names == ["M", "u_gain_F2"]
    p = _params(ext, u_gain_F2=3.0)
    # M v' = F1 + 3 F2 with M = 2 kg
    assert float(ext.f([0, 0], [1.0, 0.0], p)[1]) == pytest.approx(0.5, rel=1e-15)
    assert float(ext.f([0, 0], [0.0, 1.0], p)[1]) == pytest.approx(1.5, rel=1e-15)


def test_output_offset_and_sign_change_only_the_output():
    ext = apply_effects(PENDULUM, ["output_sign:q", "output_offset:q"])
    u = _excitation(200)
    out = _sim(ext, u, y_sign_q=-1.0, y_offset_q=math.pi)
    base = _sim(PENDULUM, u)
    np.testing.assert_allclose(out.x, base.x, rtol=0, atol=0)
    # applied in order: sign first, then offset: y = -q + pi (seed 002 §1.4.2 adds pi to alpha)
    np.testing.assert_allclose(out.y, -base.y + math.pi, rtol=0, atol=1e-15)


def test_friction_on_a_joint_whose_velocity_depends_on_the_input():
    # a joint velocity that is an expression (as on seed 004's cart pendulum): input effects
    # must rewrite it too, so friction sees the input the plant actually receives
    b = ModelBuilder("belt", "body dragged by a belt of commanded speed")
    x = b.state("x", "m")
    vc = b.input("vc", "m/s")
    tau = b.joint("belt", position="x", velocity="vel", unit="N", velocity_expr=vc)
    b.ode(x=vc + tau)
    b.output("x", x, "m")
    belt = b.build()
    ext = apply_effects(belt, ["viscous_friction:belt", "input_gain"])
    p = _params(ext, B_belt=0.5, u_gain=2.0)
    # x' = g vc - B g vc = 2 * 1 - 0.5 * 2 * 1 = 1
    assert float(ext.f([0.0], [1.0], p)) == pytest.approx(1.0, rel=1e-15)


# ------------------------------------------------------------- Jacobians
GENERIC = {
    "Fc_pivot": 0.003,
    "v_eps_Fc_pivot": 0.03,
    "B_pivot": 0.002,
    "Fst_pivot": 0.004,
    "vs_pivot": 0.15,
    "v_eps_Fst_pivot": 0.02,
    "k_spring_pivot": 0.05,
    "q_rest_pivot": 0.1,
    "u_sat_inv": 1 / 0.35,
    "u_dz": 0.05,
    "tau_delay": 0.0137,
    "u_gain": 1.3,
    "u_sign": 0.9,
    "y_offset_q": 0.05,
    "y_sign_q": -0.8,
}


@pytest.fixture(scope="module")
def sensitivities():
    """AD and central-difference Jacobians dY/dp of one run with every effect, at GENERIC."""
    ext = apply_effects(PENDULUM, candidate_effects(PENDULUM))
    n = 300
    t = _t(n)
    u = 0.5 * np.sin(2.3 * t) + 0.2 * np.sin(6.1 * t)
    sim = rollout_function(ext, DT, n)
    p = ca.MX.sym("p", ext.np_)
    Y = sim(ca.DM([0.2, 0.0]), ca.DM(u).T, p)[1]
    jac = ca.Function("run_jacobian", [p], [ca.jacobian(ca.vec(Y), p), ca.vec(Y)])
    p0 = ext.parameter_vector(None, GENERIC)
    J_ad = np.array(jac(p0)[0])
    J_fd = np.zeros_like(J_ad)
    for i in range(ext.np_):
        h = 1e-6 * (abs(p0[i]) or ext.parameters[i].scale)  # relative step
        dp = np.zeros(ext.np_)
        dp[i] = h
        J_fd[:, i] = (np.array(jac(p0 + dp)[1]) - np.array(jac(p0 - dp)[1])).ravel() / (2 * h)
    return ext, J_ad, J_fd


@pytest.mark.xdist_group("sensitivities")
@pytest.mark.parametrize("pname", list(GENERIC))
def test_jacobian_of_each_effect_parameter_is_finite_nonzero_and_correct(sensitivities, pname):
    ext, J_ad, J_fd = sensitivities
    col = ext.parameter_index(pname)
    assert np.all(np.isfinite(J_ad[:, col]))
    norm = np.linalg.norm(J_ad[:, col]) * ext.parameter(pname).scale
    # |dY/dp| times the parameter's scale (Parameter.scale): the output change in rad for a
    # parameter change of its typical size; the effects move the angle by far more than 1e-4 rad
    assert norm > 1e-4
    np.testing.assert_allclose(J_ad[:, col], J_fd[:, col], rtol=0, atol=1e-4 * np.max(np.abs(J_ad[:, col])))


def test_deadzone_jacobian_is_nonzero_at_its_neutral_value():
    # unlike saturation, the dead zone can be found by Gauss-Newton started at d = 0:
    # d u_eff / d d = -u / (u^4 + eps^4)^(1/4) ~ -sign(u)
    ext = apply_effects(PENDULUM, ["input_deadzone"])
    u, d = ca.SX.sym("u"), ext.p[-1]
    f = ca.Function("g", [ext.x, u, ext.p], [ca.jacobian(ext.f(ext.x, u, ext.p)[1], d)])
    p = ext.parameter_vector()
    assert float(f([0.0, 0.0], 0.7, p)) * J_ROTOR == pytest.approx(-1.0, rel=1e-12)


# ------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "model,specs,match",
    [
        (PENDULUM, ["coulom_friction:pivot"], r"unknown effect 'coulom_friction' \(did you mean 'coulomb_friction'.*\? have: coulomb_friction:<joint>"),
        (PENDULUM, ["coulomb_friction:elbow"], r"no joint 'elbow' \(have: pivot\)"),
        (PENDULUM, ["output_offset:theta"], r"no output 'theta' \(have: q\)"),
        (PENDULUM, ["input_gain:V"], r"no input 'V' \(have: T\)"),
        (PENDULUM, ["coulomb_friction"], r"needs a joint: coulomb_friction:<joint>.*joints: pivot"),
        (PENDULUM, ["output_sign"], r"needs an output"),
        (PENDULUM, ["coulomb_friction:"], r"empty target"),
        (PENDULUM, ["input_delay:T"], r"takes no target"),
        (SLED, ["input_gain"], r"needs an input: input_gain:<input> \(model sled has inputs: F1, F2\)"),
        (PENDULUM, ["viscous_friction:pivot", "viscous_friction:pivot"], r"given twice"),
        (PENDULUM, ["input_gain", "input_gain:T"], r"input_gain:T given twice \(already applied as input_gain\)"),
        (PENDULUM, ["input_delay", {"name": "input_delay"}], r"given twice"),
        (PENDULUM, [{"name": "input_delay", "value": {}}], r"unknown key 'value'"),
        (PENDULUM, [{"values": {}}], r"without 'name'"),
        (PENDULUM, [{"name": "input_delay", "values": {"delay": 0.01}}], r"has no parameter 'delay' \(did you mean 'tau_delay'\? have: tau_delay\)"),
        (PENDULUM, [{"name": "input_delay", "values": {"tau_delay": 1.0}}], r"tau_delay: expected within \[0, 0.1\] s"),
        (PENDULUM, [{"name": "input_delay", "values": {"tau_delay": "x"}}], r"expected a number"),
        (PENDULUM, [42], r"expected an effect name or a mapping"),
        (PENDULUM, "input_delay", r"expected a list of effects"),
    ],
)
def test_bad_effect_specs_are_refused(model, specs, match):
    with pytest.raises(ConfigError, match=match):
        apply_effects(model, specs)


def test_duplicate_on_an_already_extended_model_is_refused():
    ext = apply_effects(PENDULUM, ["input_delay", "spring:pivot"])
    with pytest.raises(ConfigError, match=r"spring:pivot given twice"):
        apply_effects(ext, ["spring:pivot"])
    with pytest.raises(ConfigError, match=r"input_delay given twice"):
        apply_effects(ext, ["input_delay"])


def test_parameter_name_clash_and_unknown_joint_unit_are_refused():
    with pytest.raises(ConfigError, match=r"'Fc_pivot' of the effect is already a parameter of model clash"):
        apply_effects(_pendulum("clash", extra_param="Fc_pivot"), ["coulomb_friction:pivot"])
    with pytest.raises(ConfigError, match=r"joint 'pivot' has force unit 'W'"):
        apply_effects(_pendulum("odd", joint_unit="W"), ["viscous_friction:pivot"])


def test_effect_values_refuses_bad_specs():
    with pytest.raises(ConfigError, match=r"has no parameter 'Fc' \(have: Fc_arm, v_eps_Fc_arm\)"):
        effect_values([{"name": "coulomb_friction:arm", "values": {"Fc": 0.1}}])
    with pytest.raises(ConfigError, match=r"expected within \[0, 0.5\] N m"):
        effect_values([{"name": "coulomb_friction:pivot", "values": {"Fc_pivot": 5.0}}], PENDULUM)
    with pytest.raises(ConfigError, match=r"unknown effect"):
        effect_info("friction")


# ------------------------------------------------------------- configs
def _write_config(tmp_path, extensions, parameters=None):
    cfg = {
        "model": "cartpole",
        "extensions": extensions,
        "parameters": parameters or {},
        "runs": [{"file": "run.csv", "inputs": {"Q": "u"}, "outputs": {"x": "x"}}],
    }
    path = tmp_path / "exp.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_config_extensions_build_the_extended_model(tmp_path):
    path = _write_config(
        tmp_path,
        ["coulomb_friction:cart", {"name": "input_delay", "values": {"tau_delay": 0.01}}],
        {"Fc_cart": {"free": True}},
    )
    cfg = load_config(path)
    model = config_model(cfg)
    assert model.effects == ("coulomb_friction:cart", "input_delay")
    assert {"Fc_cart", "tau_delay"} <= set(model.parameter_names)
    assert effect_values(cfg.extensions, get_model("cartpole")) == {"tau_delay": 0.01}


def test_config_with_a_bad_extension_names_the_file(tmp_path):
    path = _write_config(tmp_path, ["coulomb_friction:wheel"])
    with pytest.raises(ConfigError, match=r"exp.yaml: extensions: coulomb_friction:wheel: model cartpole has no joint 'wheel' \(have: cart, pole\)"):
        load_config(path)


# ------------------------------------------------------------- the real rigs
def _rig(name):
    try:
        return get_model(name)
    except ModuleNotFoundError as exc:  # a rig module not written yet: visible skip, never silent
        pytest.skip(f"rig module for {name!r} missing: {exc}")


# a friction's width at 0.5 (as vs at 2): at the default 0.01 its derivative, sech^2(v / v_eps) v / v_eps^2,
# underflows to 0 at the random states' speeds (cart pendulum)
GENERIC_RIG = {"Fc": 0.01, "B": 0.01, "Fst": 0.01, "vs": 2.0, "k_spring": 0.05, "q_rest": 0.1,
               "u_sat_inv": 0.5, "u_dz": 0.05, "u_gain": 1.2, "u_sign": 0.8, "y_offset": 0.1, "y_sign": 0.9,
               "v_eps": 0.5}


def _generic_value(q):
    for prefix, value in GENERIC_RIG.items():
        if q.name == prefix or q.name.startswith(prefix + "_"):
            return min(max(value, q.lower), q.upper)
    return q.nominal


@pytest.mark.parametrize("rig", model_names())
def test_every_effect_on_every_rig(rig):
    base = _rig(rig)
    names = candidate_effects(base)
    assert "input_delay" in names and any(n.startswith("output_offset:") for n in names)
    assert len([n for n in names if n.startswith("coulomb_friction:")]) == len(base.joints)
    ext = apply_effects(base, names)
    assert ext.effects == tuple(names)
    rng = np.random.default_rng(0)
    p0 = base.parameter_vector()
    p1 = ext.parameter_vector()
    np.testing.assert_array_equal(p1[: base.np_], p0)
    for _ in range(5):
        eq = list(base.equilibria.values())
        x = np.array(eq[0].x) + 0.3 * rng.standard_normal(base.nx) if eq else rng.standard_normal(base.nx)
        u = rng.standard_normal(base.nu)
        np.testing.assert_allclose(np.array(ext.f(x, u, p1)), np.array(base.f(x, u, p0)), rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(np.array(ext.h(x, p1)), np.array(base.h(x, p0)), rtol=0, atol=0)
        if base.energy_function is not None:
            assert float(ext.energy_function(x, p1)) == pytest.approx(float(base.energy_function(x, p0)), rel=1e-14)
    # a whole run with every effect at its neutral value is the base model's run
    x0 = np.array(next(iter(base.equilibria.values())).x) if base.equilibria else np.zeros(base.nx)
    x0 = x0 + 0.05
    n = 60
    dt = 0.005
    u = 0.2 * np.sin(np.arange(n) * dt * 20.0)[:, None] * np.ones((1, base.nu))
    r0 = simulate(base, p0, x0, u, dt)
    r1 = simulate(ext, p1, x0, u, dt)
    np.testing.assert_allclose(r1.y, r0.y, rtol=1e-12, atol=1e-12)
    # away from neutral every effect parameter moves f (joint and input effects) or h (output effects)
    pg = np.array([_generic_value(q) for q in ext.parameters])
    x = x0 + 0.1 * rng.standard_normal(base.nx)
    xs, us, ps = ca.SX.sym("x", ext.nx), ca.SX.sym("u", ext.nu), ca.SX.sym("p", ext.np_)
    sens = ca.Function(
        "s", [xs, us, ps], [ca.jacobian(ext.f(xs, us, ps), ps), ca.jacobian(ext.h(xs, ps), ps)]
    )
    Jf, Jh = (np.array(m) for m in sens(x, np.full(base.nu, 0.7), pg))
    for i, q in enumerate(ext.parameters[base.np_ :], start=base.np_):
        if q.name == "tau_delay":
            continue  # acts in the simulator, not in f (covered by the pendulum tests)
        column = Jh[:, i] if q.name.startswith("y_") else Jf[:, i]
        assert np.all(np.isfinite(column)), q.name
        assert np.linalg.norm(column) > 0, f"{rig}: {q.name} does not act"


@pytest.mark.parametrize("rig", model_names())
def test_rig_with_springs_and_dissipation_off_conserves_energy(rig):
    # springs on every joint store k (q - q_rest)^2 / 2 in the model's energy; with the rig's and the
    # effects' dissipation at their conservative values and zero input the total must not drift
    base = _rig(rig)
    if base.energy is None:
        pytest.skip(f"rig {rig} defines no energy")
    ext = apply_effects(base, [f"spring:{j.name}" for j in base.joints] + [f"coulomb_friction:{j.name}" for j in base.joints])
    values = dict(ext.conservative)
    for j in base.joints:
        values[f"k_spring_{j.name}"] = 2.0 if j.unit == "N" else 0.02
        values[f"q_rest_{j.name}"] = 0.2
    assert all(f"Fc_{j.name}" in ext.conservative for j in base.joints)
    p = ext.parameter_vector(None, values)
    x0 = np.array(next(iter(base.equilibria.values())).x) + 0.05
    res = simulate(ext, p, x0, np.zeros((1000, base.nu)), 1e-3, method="rk4", substeps=4)
    E = np.array([float(ext.energy_function(x, p)) for x in res.x[::50]])
    assert np.max(np.abs(E - E[0])) / abs(E[0]) < 1e-6
