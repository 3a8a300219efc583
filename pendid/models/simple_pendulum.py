"""Torque-driven simple pendulum: the DFKI torque-limited pendulum rig.

The rig is the direct-drive simple pendulum of the DFKI Robotics Innovation
Center's underactuated lab (data in ``../shared/data/dfki_simple_pendulum/``,
BSD-3-Clause, github.com/dfki-ric-underactuated-lab/torque_limited_simple_pendulum).
Its recordings hold ``time, position, velocity, torque`` (rad, rad/s, N m):
every run starts hanging down at ``position = 0`` and swings up to
``position = +-pi`` (the angle is not wrapped: some runs end near ``+-5 pi``).

Conventions
-----------
* ``q`` (rad): pendulum angle, ``q = 0`` hanging **down**, ``q = pi`` upright;
  positive in the direction of positive motor torque.
* ``q_dot`` (rad/s): angular velocity.
* Input ``tau`` (N m): motor torque (the files' ``torque`` column).
* Output ``q`` (the files' ``position`` column).  The files also hold a
  measured ``velocity`` column; it is not a model output here, but a run
  mapping may compare it with the state ``q_dot``.

Equations
---------
The lab identified its rig (``pd_system_identification_result.txt``) with the
inverse-dynamics model::

    tau = J q'' + m*cx g sin(q) + Fv q' + Fc atan(100 q') + offset

The base model keeps inertia, gravity moment and viscous friction::

    q'     = q_dot
    q_dot' = (tau + tau_ext - m_cx g sin(q) - Fv q_dot) / J

where ``tau_ext`` is the external torque on the ``pendulum`` joint (zero in the
base model).  Coulomb friction (``Fc atan(100 q')``) and the torque offset are
*not* in the base model: they are effects, added through ``tau_ext`` by the
effect library.  This is the lab's own simulator model too
(``I q'' + b q' + c_f sign(q') + m g l sin(q) = tau`` with ``I = m l^2`` when no
inertia is given), which ``sp_parameters_ilqr.yaml`` parametrises.

Energy ``E = J q_dot^2 / 2 + m_cx g (1 - cos(q))`` (J), zero hanging down at
rest; ``Fv = 0`` makes the model conservative.
"""

from __future__ import annotations

import math

import casadi as ca

from pendid.models.base import ModelBuilder, PlantModel

__all__ = ["build", "GRAVITY"]

GRAVITY = 9.81
"""Gravitational acceleration in m/s^2 (``gravity: 9.81`` in sp_parameters_ilqr.yaml)."""

_IDENT = "dfki_simple_pendulum/pd_system_identification_result.txt"
_NOMINAL = "dfki_simple_pendulum/sp_parameters_ilqr.yaml"

# The lab's nominal data (sp_parameters_ilqr.yaml): mass 0.6755 kg (0.57288 in a
# comment), length 0.4 m, damping 0.35 N m s, inertia None -> J = m l^2.
_NOMINAL_MASS = 0.6755
_NOMINAL_LENGTH = 0.4
_NOMINAL_DAMPING = 0.35


def build() -> PlantModel:
    """Build the base model of the torque-driven simple pendulum.

    Returns
    -------
    PlantModel
        States ``[q, q_dot]`` (rad, rad/s), input ``tau`` (N m), output ``q``
        (rad), parameters ``J`` (kg m^2), ``m_cx`` (kg m), ``Fv`` (N m s),
        joint ``pendulum`` (N m).
    """
    b = ModelBuilder(
        "simple_pendulum",
        "torque-driven simple pendulum with viscous friction (DFKI torque-limited pendulum)",
    )
    q = b.state("q", "rad", "pendulum angle, 0 hanging down, pi upright")
    q_dot = b.state("q_dot", "rad/s", "pendulum angular velocity")
    tau = b.input("tau", "N m", "motor torque")

    J = b.parameter(
        "J",
        0.06259,
        1e-3,
        1.0,
        "kg m^2",
        f"{_IDENT} (J = +6.259e-02)",
        "moment of inertia about the motor axis (pendulum and rotor)", kind="positive",
    )
    m_cx = b.parameter(
        "m_cx",
        0.1022,
        1e-3,
        1.0,
        "kg m",
        f"{_IDENT} (m*cx = +1.022e-01)",
        "mass times distance from the axis to the centre of gravity (gravity moment arm)", kind="positive",
    )
    Fv = b.parameter(
        "Fv",
        0.04707,
        0.0,
        1.0,
        "N m s",
        f"{_IDENT} (Fv = +4.707e-02)",
        "viscous friction coefficient", kind="nonnegative",
    )
    tau_pendulum = b.joint(
        "pendulum", position="q", velocity="q_dot", unit="N m", description="motor axis carrying the pendulum"
    )

    g = GRAVITY
    # tau = J q'' + m*cx g sin(q) + Fv q' (the lab's model without Coulomb friction and offset),
    # solved for q'', with the external joint torque beside the motor torque.
    b.ode(q=q_dot, q_dot=(tau + tau_pendulum - m_cx * g * ca.sin(q) - Fv * q_dot) / J)
    b.output("q", q, "rad", "pendulum angle (motor encoder, the files' position column)")

    b.energy(0.5 * J * q_dot**2 + m_cx * g * (1 - ca.cos(q)), conservative={"Fv": 0.0})
    b.equilibrium("down", x=[0.0, 0.0], u=[0.0], description="hanging down at rest")
    b.equilibrium("upright", x=[math.pi, 0.0], u=[0.0], description="inverted at rest (unstable)")
    b.preset(
        "dfki",
        {"J": 0.06259, "m_cx": 0.1022, "Fv": 0.04707},
        source=f"{_IDENT}: the lab's inverse-dynamics least-squares identification on its PD run",
        default=True,
    )
    b.preset(
        "dfki_nominal",
        {
            "J": _NOMINAL_MASS * _NOMINAL_LENGTH**2,
            "m_cx": _NOMINAL_MASS * _NOMINAL_LENGTH,
            "Fv": _NOMINAL_DAMPING,
        },
        source=f"{_NOMINAL}: mass 0.6755 kg, length 0.4 m, damping 0.35 N m s, inertia None "
        "(point mass: J = m l^2, m_cx = m l)",
    )
    return b.build()
