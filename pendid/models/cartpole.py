"""Force-driven cart-pole: the physical cart-pole of the Sensors group (INI, UZH-ETH Zurich).

The rig is a cart driven by a DC motor on a 0.44 m track, carrying a freely
swinging pole; data in ``../shared/data/cartpole_physical/`` (MIT licence,
github.com/SensorsINI/CartPoleSimulation at commit
29631817d1887ec46c4006a2ef144f35c2792d5d, ``SI_Toolkit_ApplicationSpecificFiles/
Experiments/PhysicalData-1/Recordings V1/``).  Its recordings hold
``time, angle, angleD, angle_cos, angle_sin, position, positionD, Q,
target_position`` (rad, rad/s, m, m/s, normalised command).

Conventions (the lab's, so that a run maps every column with scale 1)
----------------------------------------------------------------------
* ``x`` (m): cart position, positive to the right (the files' ``position``).
* ``theta`` (rad): pole angle, ``theta = 0`` **upright**, ``+-pi`` hanging down,
  counter-clockwise positive (the lab: "Pole upright position defines 0
  angle; cart movement to the right is positive; clockwise angle rotation is
  defined as negative").  The pole's centre of mass sits at
  ``(x - L sin(theta), L cos(theta))``: a positive angle leans the pole
  towards negative ``x``, so pushing the cart to the right makes ``theta``
  grow.  This is the files' ``angle`` column; the files **wrap** it into
  ``(-pi, pi]``, so a run must unwrap it (or compare ``angle_cos``,
  ``angle_sin``) before using it as the continuous state ``theta``.
* ``x_dot`` (m/s), ``theta_dot`` (rad/s): the files' ``positionD`` and
  ``angleD`` (the lab's own derivative estimates).
* Input ``Q`` (dimensionless, in [-1, 1]): the normalised motor command; the
  force on the cart is ``u_max * Q`` (the lab's ``Q2u``), positive ``Q``
  pushing the cart to the right.
* Outputs ``x`` and ``theta``.

These conventions were checked on the recordings (``tests/models/test_cartpole.py``):
runs start near ``+-pi`` and end balanced at 0; finite-difference cart
accelerations correlate positively with the model's (so the sign of ``Q``
is right), and the pole's measured angular acceleration follows the model's
pole equation with slope 1.0 given the measured cart acceleration (so the
angle direction, ``L`` and ``k`` are right).

Equations
---------
The lab's "Marcin-Sharpneat" equations (derived by the lab, checked against
sharpneat.sourceforge.io/research/cart-pole/cart-pole-equations.html), read in
SensorsINI/CartPoleSimulation ``CartPole/cartpole_equations.py`` (stored
version at commit 0a6be698029d580013c931d4975d710998844148, function
``_cartpole_ode``) and, in an algebraically identical older form with the
angle sign flipped internally, ``CartPole/cartpole_model.py`` at commit
d2ff311625c3059f69107b310dee620288d821ae.  With ``c = cos(theta)``,
``s = sin(theta)``::

    F = u_max Q - M_fric x_dot + tau_cart          (N, force on the cart)
    T = -J_fric theta_dot + tau_pole               (N m, torque at the joint)
    A = (k + 1) (M + m) - m c^2
    x''     = (m g s c + T c / L + (k + 1) (F - m L theta_dot^2 s)) / A
    theta'' = (g s + x'' c + T / (m L)) / ((k + 1) L)

``M_fric x_dot`` is viscous friction of the cart on the track and
``J_fric theta_dot`` viscous friction in the pole joint, as in the lab's
equations (``F_fric = -M_fric * positionD``, ``T_fric = -J_fric * angleD``).
``L`` is **half** the pole length (distance from the joint to the pole's
centre of mass) and ``k`` the pole's inertia factor about its centre of
mass, ``I = k m L^2``: ``k = 1/3`` for a uniform rod of length ``2 L``
(``k: 1.0/3.0`` in the lab's ``CartPole_config_savefile.yml`` stored with
the data; an older ``cartpole_model.py`` used ``4/3`` with a FIXME saying it
should be 1/3).

These are the Euler-Lagrange equations of
``T_kin = (M + m) x_dot^2 / 2 - m L c x_dot theta_dot + (1 + k) m L^2 theta_dot^2 / 2``,
``V = m g L c`` with generalised forces ``F`` on ``x`` and ``T`` on ``theta``,
i.e. the mass-matrix form::

    [ M + m      -m L c       ] [x''    ]   [ F - m L theta_dot^2 s ]
    [ -m L c     (1 + k) m L^2] [theta''] = [ m g L s + T           ]

solved for the accelerations (the lab's form above).  So the external joint
forces ``tau_cart`` (N) and ``tau_pole`` (N m) of the effect library enter
as generalised forces beside ``u_max Q`` and the joint friction.

Energy ``E = T_kin + m g L cos(theta)`` (J), ``m g L`` upright at rest;
``M_fric = J_fric = 0`` make the model conservative.  (The lab's
``cartpole_energy`` counts the pole's rotational energy as
``2/3 m L^2 theta_dot^2``, which belongs to ``k = 4/3``; the energy here is
the one whose Lagrange equations are the lab's ODE for any ``k``.)

Only mass ratios and forces per mass matter for the motion: scaling ``M``,
``m``, ``M_fric``, ``J_fric`` and ``u_max`` together leaves the trajectories
unchanged, and ``k`` trades off with ``L``; identification must fix one of
each pair.
"""

from __future__ import annotations

import math

import casadi as ca

from pendid.models.base import ModelBuilder, PlantModel

__all__ = ["build", "GRAVITY", "HALF_POLE_LENGTH", "TRACK_LENGTH"]

GRAVITY = 9.81
"""Gravitational acceleration in m/s^2 (``g: 9.81`` in CartPole_config_savefile.yml)."""

HALF_POLE_LENGTH = 0.395 / 2.0
"""Half the pole length in m (``L: 0.395/2.0`` in CartPole_config_savefile.yml)."""

TRACK_LENGTH = 0.44
"""Usable track length in m (``usable_track_length: 0.44``); the cart's range is +-0.22 m."""

_CONFIG = "cartpole_physical/CartPole_config_savefile.yml"


def build() -> PlantModel:
    """Build the base model of the force-driven cart-pole.

    Returns
    -------
    PlantModel
        States ``[x, theta, x_dot, theta_dot]`` (m, rad, m/s, rad/s), input
        ``Q`` (normalised command, force ``u_max * Q`` in N), outputs ``x`` (m)
        and ``theta`` (rad), parameters ``M, m`` (kg), ``L`` (m), ``k`` (-),
        ``M_fric`` (N s/m), ``J_fric`` (N m s/rad), ``u_max`` (N), joints
        ``cart`` (N) and ``pole`` (N m).
    """
    b = ModelBuilder(
        "cartpole",
        "force-driven cart-pole with viscous cart and joint friction (INI physical cart-pole)",
    )
    x = b.state("x", "m", "cart position, positive to the right (files' position)")
    theta = b.state("theta", "rad", "pole angle, 0 upright, counter-clockwise positive (files' angle, unwrapped)")
    x_dot = b.state("x_dot", "m/s", "cart velocity (files' positionD)")
    theta_dot = b.state("theta_dot", "rad/s", "pole angular velocity (files' angleD)")
    Q = b.input("Q", "1", "normalised motor command in [-1, 1]; force on the cart u_max * Q")

    M = b.parameter("M", 0.23, 0.05, 2.0, "kg", f"{_CONFIG} (M: 0.23)", "cart mass", kind="positive")
    m = b.parameter("m", 0.087, 0.01, 0.5, "kg", f"{_CONFIG} (m: 0.087)", "pole mass", kind="positive")
    L = b.parameter(
        "L",
        HALF_POLE_LENGTH,
        0.05,
        0.5,
        "m",
        f"{_CONFIG} (L: 0.395/2.0)",
        "half pole length: distance from the joint to the pole's centre of mass", kind="positive",
    )
    k = b.parameter(
        "k",
        1.0 / 3.0,
        0.0,
        1.5,
        "1",
        f"{_CONFIG} (k: 1.0/3.0)",
        "pole inertia factor about its centre of mass, I = k m L^2 (1/3: uniform rod)", kind="nonnegative",
    )
    M_fric = b.parameter(
        "M_fric",
        6.34,
        0.0,
        50.0,
        "N s/m",
        f"{_CONFIG} (M_fric: 6.34)",
        "viscous friction of the cart on the track (includes the motor's back-EMF damping)", kind="nonnegative",
    )
    J_fric = b.parameter(
        "J_fric",
        2.5e-4,
        0.0,
        0.05,
        "N m s/rad",
        f"{_CONFIG} (J_fric: 0.00025)",
        "viscous friction in the pole joint", kind="nonnegative",
    )
    u_max = b.parameter(
        "u_max",
        6.21,
        0.1,
        30.0,
        "N",
        f"{_CONFIG} (u_max: 6.21)",
        "force on the cart per unit command Q", kind="positive",
    )
    tau_cart = b.joint(
        "cart", position="x", velocity="x_dot", unit="N", description="cart on its track (horizontal force)"
    )
    tau_pole = b.joint(
        "pole", position="theta", velocity="theta_dot", unit="N m", description="pole joint on the cart (torque)"
    )

    g = GRAVITY
    c = ca.cos(theta)
    s = ca.sin(theta)
    # Generalised forces: motor force, cart friction and the external force on
    # the cart joint; joint friction and the external torque on the pole joint
    # (the lab's F_fric = -M_fric*positionD, T_fric = -J_fric*angleD).
    force = u_max * Q - M_fric * x_dot + tau_cart
    torque = -J_fric * theta_dot + tau_pole
    # The lab's _cartpole_ode (cartpole_equations.py), i.e. the Lagrange
    # equations (module docstring) solved for the accelerations.
    A = (k + 1) * (M + m) - m * c**2
    x_ddot = (m * g * s * c + torque * c / L + (k + 1) * (force - m * L * theta_dot**2 * s)) / A
    theta_ddot = (g * s + x_ddot * c + torque / (m * L)) / ((k + 1) * L)
    b.ode(x=x_dot, theta=theta_dot, x_dot=x_ddot, theta_dot=theta_ddot)

    b.output("x", x, "m", "cart position (files' position)")
    b.output("theta", theta, "rad", "pole angle, 0 upright (files' angle, unwrapped)")

    kinetic = (
        0.5 * (M + m) * x_dot**2
        - m * L * c * x_dot * theta_dot
        + 0.5 * (1 + k) * m * L**2 * theta_dot**2
    )
    b.energy(kinetic + m * g * L * c, conservative={"M_fric": 0.0, "J_fric": 0.0})

    b.equilibrium("down", x=[0.0, math.pi, 0.0, 0.0], u=[0.0], description="pole hanging down, cart at rest")
    b.equilibrium("upright", x=[0.0, 0.0, 0.0, 0.0], u=[0.0], description="pole upright at rest (unstable)")
    b.preset(
        "physical_cartpole",
        {
            "M": 0.23,
            "m": 0.087,
            "L": HALF_POLE_LENGTH,
            "k": 1.0 / 3.0,
            "M_fric": 6.34,
            "J_fric": 2.5e-4,
            "u_max": 6.21,
        },
        source=f"{_CONFIG}: the lab's nominal values stored with the recordings "
        "(SensorsINI/CartPoleSimulation commit 29631817d1887ec46c4006a2ef144f35c2792d5d)",
        default=True,
    )
    return b.build()
