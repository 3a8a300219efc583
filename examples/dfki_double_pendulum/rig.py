"""The DFKI double pendulum (design A.0), written as a user's own rig with pendid's public API.

This file is not part of pendid: it is what a lab outside the package writes
to bring its rig.  It imports only ``pendid.models.ModelBuilder`` and CasADi,
and its :func:`build` returns the :class:`~pendid.models.PlantModel` that every
pendid command takes (``model: rig.py`` in a config).

The rig (data in ``../shared/data/dfki_double_pendulum/``, BSD-3-Clause,
github.com/dfki-ric-underactuated-lab/double_pendulum): two links, both joints
driven by geared motors (gear ratio ``gr = 6``), joint 1 at the base, joint 2
between the links.

Conventions
-----------
* ``q1`` (rad): angle of link 1 from hanging straight down; ``q2`` (rad):
  angle of link 2 relative to link 1; both 0 hanging down, positive with
  positive motor torque (the files' ``pos_meas1``, ``pos_meas2``).
* ``q1_dot``, ``q2_dot`` (rad/s): joint velocities (``vel_meas1``, ``vel_meas2``,
  from the motors).
* Inputs ``tau1``, ``tau2`` (N m): motor torques at the joints (``tau_con1``,
  ``tau_con2``, the torques commanded).

Equations
---------
The lab's model (``src/python/double_pendulum/model/symbolic_plant.py``,
"UnderactuatedLecture" form), ``M(q) q'' + C(q, q') q' = G(q) + tau - F(q')``,
with ``I1``, ``I2`` the link inertias about their own joints, ``l1`` the length
of link 1, ``r1``, ``r2`` the distances of the centres of mass from the joints,
and ``Ir`` the rotor inertia of a motor, reflected through the gear::

    M11 = I1 + I2 + m2 l1^2 + 2 m2 l1 r2 cos q2 + gr^2 Ir + Ir
    M12 = M21 = I2 + m2 l1 r2 cos q2 - gr Ir
    M22 = I2 + gr^2 Ir
    C q' = m2 l1 r2 sin q2 [-(2 q1' q2' + q2'^2), q1'^2]      (Christoffel symbols of M)
    G = -g [(m1 r1 + m2 l1) sin q1 + m2 r2 sin(q1 + q2), m2 r2 sin(q1 + q2)]
    F = [b1 q1' + cf1 atan(100 q1'), b2 q2' + cf2 atan(100 q2')]

The friction ``F`` is the lab's (viscous plus a smoothed Coulomb term); with
``b1 = b2 = cf1 = cf2 = 0`` the model is frictionless and pendid's effect
library can add friction through the two declared joints instead.

Which parameters the runs can tell apart: the equations depend on the
inertial parameters only through five combinations,
``I1 + I2 + m2 l1^2 + (gr^2 + 1) Ir``, ``I2 + gr^2 Ir``, ``I2 - gr Ir``,
``m2 r2`` and ``m1 r1 + m2 l1`` (see :func:`base_parameters`); ``m1`` and
``r1`` only as their product, and a change of ``m2`` that ``m1``, ``I1`` and
``r2`` compensate changes no trajectory.
"""

from __future__ import annotations

import math

import casadi as ca

from pendid.models import ModelBuilder, PlantModel

__all__ = ["build", "base_parameters", "LAB_MODEL_2", "LAB_MODEL_1", "GRAVITY", "GEAR_RATIO", "L1", "L2"]

GRAVITY = 9.81
"""Gravitational acceleration in m/s^2 (the lab's ``g``)."""
GEAR_RATIO = 6.0
"""Motor gear ratio (the lab's ``gr``)."""
L1 = 0.3
"""Length of link 1 in m (the lab's ``l1``)."""
L2 = 0.2
"""Length of link 2 in m (the lab's ``l2``; it enters no equation of motion)."""

_M2 = "lab_identified_model_2.0.yml (design_A.0/model_2.0)"
_M1 = "design_A.0/model_1.0 (../shared/data/README.md)"

LAB_MODEL_2 = {
    "m1": 0.5593806151425046, "m2": 0.6043459469186889, "I1": 0.053470810264216295,
    "I2": 0.02392374528789766, "r1": 0.3, "r2": 0.18377686083653508, "Ir": 7.659297952841183e-05,
    "b1": 0.001, "b2": 0.001, "cf1": 0.093, "cf2": 0.078,
}
"""The lab's model_2.0: inverse-dynamics least squares with friction fixed (b = 0.001, cf1 = 0.093, cf2 = 0.078)."""

LAB_MODEL_1 = {
    "m1": 0.608, "m2": 0.630, "I1": 0.05472, "I2": 0.02522, "r1": 0.275, "r2": 0.166, "Ir": 6.07e-5,
    "b1": 0.081, "b2": 0.0, "cf1": 0.093, "cf2": 0.186,
}
"""The lab's model_1.0, an earlier identification of the same design (b2 not listed: 0 here)."""

# name, lower, upper, unit, description (nominal and source: model_2.0)
_TABLE = (
    ("m1", 0.1, 2.0, "kg", "mass of link 1 with motor 2 (only m1 r1 enters the dynamics)"),
    ("m2", 0.1, 2.0, "kg", "mass of link 2"),
    ("I1", 1e-3, 0.2, "kg m^2", "inertia of link 1 about joint 1"),
    ("I2", 1e-3, 0.1, "kg m^2", "inertia of link 2 about joint 2"),
    ("r1", 0.05, 0.4, "m", "distance of link 1's centre of mass from joint 1"),
    ("r2", 0.02, 0.3, "m", "distance of link 2's centre of mass from joint 2"),
    ("Ir", 0.0, 5e-4, "kg m^2", "rotor inertia of one motor (reflected through the gear: gr^2 Ir)"),
    ("b1", 0.0, 0.5, "N m s", "viscous friction of joint 1"),
    ("b2", 0.0, 0.5, "N m s", "viscous friction of joint 2"),
    ("cf1", 0.0, 0.5, "N m", "Coulomb friction of joint 1 (lab's form cf atan(100 q'))"),
    ("cf2", 0.0, 0.5, "N m", "Coulomb friction of joint 2 (lab's form cf atan(100 q'))"),
)


def build() -> PlantModel:
    """Build the DFKI double pendulum with the lab's equations and friction.

    Returns
    -------
    PlantModel
        States ``[q1, q2, q1_dot, q2_dot]`` (rad, rad/s), inputs ``tau1``,
        ``tau2`` (N m), outputs ``q1``, ``q2`` (rad) and ``q1_dot``, ``q2_dot``
        (rad/s), eleven parameters (kg, m, kg m^2, N m s, N m), joints
        ``shoulder`` (joint 1) and ``elbow`` (joint 2) (N m), presets ``lab_model_2`` (default),
        ``lab_model_1`` and ``lab_model_2_frictionless``.
    """
    b = ModelBuilder("dfki_double_pendulum", "DFKI double pendulum, design A.0: two links, both joints driven (gr = 6)")
    q1 = b.state("q1", "rad", "link 1 angle from hanging down")
    q2 = b.state("q2", "rad", "link 2 angle relative to link 1")
    w1 = b.state("q1_dot", "rad/s", "joint 1 velocity")
    w2 = b.state("q2_dot", "rad/s", "joint 2 velocity")
    tau1 = b.input("tau1", "N m", "motor torque at joint 1 (tau_con1)")
    tau2 = b.input("tau2", "N m", "motor torque at joint 2 (tau_con2)")
    p = {name: b.parameter(name, LAB_MODEL_2[name], lo, hi, unit, f"{_M2}: {name} = {LAB_MODEL_2[name]:.6g}", text)
         for name, lo, hi, unit, text in _TABLE}
    ext1 = b.joint("shoulder", position="q1", velocity="q1_dot", unit="N m", description="joint 1, at the base (motor 1)")
    ext2 = b.joint("elbow", position="q2", velocity="q2_dot", unit="N m", description="joint 2, between the links (motor 2)")

    g, gr, l1 = GRAVITY, GEAR_RATIO, L1
    m1, m2, I1, I2, r1, r2, Ir = (p[k] for k in ("m1", "m2", "I1", "I2", "r1", "r2", "Ir"))
    h = m2 * l1 * r2
    m11 = I1 + I2 + m2 * l1**2 + 2 * h * ca.cos(q2) + gr**2 * Ir + Ir
    m12 = I2 + h * ca.cos(q2) - gr * Ir
    m22 = I2 + gr**2 * Ir
    coriolis1 = -h * ca.sin(q2) * (2 * w1 * w2 + w2**2)
    coriolis2 = h * ca.sin(q2) * w1**2
    gravity1 = -g * ((m1 * r1 + m2 * l1) * ca.sin(q1) + m2 * r2 * ca.sin(q1 + q2))
    gravity2 = -g * m2 * r2 * ca.sin(q1 + q2)
    friction1 = p["b1"] * w1 + p["cf1"] * ca.atan(100 * w1)
    friction2 = p["b2"] * w2 + p["cf2"] * ca.atan(100 * w2)
    rhs1 = tau1 + ext1 + gravity1 - coriolis1 - friction1
    rhs2 = tau2 + ext2 + gravity2 - coriolis2 - friction2
    det = m11 * m22 - m12**2
    b.ode(q1=w1, q2=w2, q1_dot=(m22 * rhs1 - m12 * rhs2) / det, q2_dot=(m11 * rhs2 - m12 * rhs1) / det)

    b.output("q1", q1, "rad", "joint 1 angle (pos_meas1)")
    b.output("q2", q2, "rad", "joint 2 angle (pos_meas2)")
    b.output("q1_dot", w1, "rad/s", "joint 1 velocity from the motor (vel_meas1)")
    b.output("q2_dot", w2, "rad/s", "joint 2 velocity from the motor (vel_meas2)")

    kinetic = 0.5 * (m11 * w1**2 + 2 * m12 * w1 * w2 + m22 * w2**2)
    potential = g * ((m1 * r1 + m2 * l1) * (1 - ca.cos(q1)) + m2 * r2 * (1 - ca.cos(q1 + q2)))
    b.energy(kinetic + potential, conservative={"b1": 0.0, "b2": 0.0, "cf1": 0.0, "cf2": 0.0})
    b.equilibrium("down", x=[0.0, 0.0, 0.0, 0.0], u=[0.0, 0.0], description="both links hanging down at rest")
    b.equilibrium("up", x=[math.pi, 0.0, 0.0, 0.0], u=[0.0, 0.0], description="both links upright (unstable)")
    b.preset("lab_model_2", LAB_MODEL_2, source=f"{_M2}: the lab's inverse-dynamics fit", default=True)
    b.preset("lab_model_1", LAB_MODEL_1, source=f"{_M1}: the lab's earlier identification")
    b.preset("lab_model_2_frictionless", {**LAB_MODEL_2, "b1": 0.0, "b2": 0.0, "cf1": 0.0, "cf2": 0.0},
             source=f"{_M2} with the friction removed (a base model for pendid diagnose)")
    return b.build()


def base_parameters(values: dict) -> dict:
    """The five inertial combinations the equations of motion depend on.

    Parameters
    ----------
    values : dict
        ``m1, m2, I1, I2, r1, r2, Ir`` in kg, kg m^2, m.

    Returns
    -------
    dict
        ``M11_0`` = I1 + I2 + m2 l1^2 + (gr^2 + 1) Ir (kg m^2), ``M22`` =
        I2 + gr^2 Ir (kg m^2), ``M12_0`` = I2 - gr Ir (kg m^2), ``m2r2`` (kg m),
        ``m1r1_m2l1`` = m1 r1 + m2 l1 (kg m).
    """
    v = values
    gr, l1 = GEAR_RATIO, L1
    return {
        "M11_0": v["I1"] + v["I2"] + v["m2"] * l1**2 + (gr**2 + 1) * v["Ir"],
        "M22": v["I2"] + gr**2 * v["Ir"],
        "M12_0": v["I2"] - gr * v["Ir"],
        "m2r2": v["m2"] * v["r2"],
        "m1r1_m2l1": v["m1"] * v["r1"] + v["m2"] * l1,
    }
