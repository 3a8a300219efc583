"""Pendulum hanging from a velocity-steered cart (seed 004).

The rig of seed 004 (Derez & Servaes, "Report Assignment 4: Control of a
pendulum", 2021-2022) is a pendulum on a small cart whose wheel motors are
speed controlled: the plant input is the cart *velocity* ``v_c`` (m/s), not a
force, so the cart is a kinematic input and only the pendulum has dynamics.

Conventions
-----------
* ``x`` (m): cart position, measured by the wheel encoder (seed 004 §1.1, §2).
* ``theta`` (rad): pendulum angle, measured by a 1024 counts/rev encoder;
  ``theta = 0`` is hanging **down** (stable: seed 004 eq. 6 has
  ``-g sin(theta)``), ``theta = pi`` is upright.  Positive ``theta`` moves the
  bob towards positive ``x``: the bob sits at ``x + L sin(theta)`` (eq. 35).
* ``v_tan`` (m/s): the seed's third state ``L theta_dot + x_dot cos(theta)``
  (eq. 4-5), the tangential velocity of the centre of gravity in the fixed
  frame.  ``theta_dot`` itself is **not** a state:
  ``theta_dot = (v_tan - v_c cos(theta)) / L``.
* Outputs ``y = [x, theta]`` (eq. 7 and 30).

Equations
---------
Newton's law for the rotation of a point mass ``m`` at distance ``L`` from
the pivot, ``J = m L^2`` (eq. 1), in the accelerating cart frame (eq. 2),
with an external torque ``tau`` on the pendulum joint added on the right::

    J theta'' = -m g L sin(theta) - m x'' L cos(theta) - c theta' + tau

Dividing by ``m L`` (eq. 3)::

    L theta'' + x'' cos(theta) = -g sin(theta) - c/(m L) theta' + tau/(m L)

and with ``v_tan = L theta' + x' cos(theta)``, ``x' = v_c``::

    x'     = v_c
    theta' = (v_tan - v_c cos(theta)) / L
    v_tan' = L theta'' + x'' cos(theta) - x' sin(theta) theta'
           = -g sin(theta) - (c/(m L) + v_c sin(theta)) theta' + tau/(m L)

which is seed 004 eq. 6 plus the external torque term ``tau / (m L)``: a torque
on the joint enters the third state's derivative divided by ``m L`` (the
joint's power ``tau theta'`` equals ``dE/dt``, checked by the tests).  The
cart acceleration ``x''`` (the derivative of the input) cancels by the choice
of ``v_tan``.

Damping
-------
The seed measures the damping as a ratio ``zeta = 0.0327`` by the logarithmic
decrement (eq. 15-16) but cannot compute ``c`` because the pendulum mass is
unknown (§1.4, eq. 19: ``zeta = c / (2 J omega_n)``).  The model therefore
takes ``zeta`` as its damping parameter and uses
``c / (m L^2) = 2 zeta omega_n``, ``omega_n = sqrt(g / L)`` (eq. 17-19), so the
damping term of eq. 6 is ``c/(m L) theta' = 2 zeta sqrt(g L) theta'``.
``zeta = 0`` makes the model conservative.

Mass
----
``m`` is not published (seed 004 §1.4).  It does not enter the base dynamics
at all: it only scales the external joint torque (``tau / (m L)``) and the
energy.  Its nominal value is an assumption; fix it during identification
(it is confounded with any torque an effect adds on the ``pendulum`` joint).

Energy
------
``E = m v_tan^2 / 2 + m g L (1 - cos(theta))`` (J), zero hanging down at rest.
This is the pendulum's mechanical energy in the fixed frame **when the cart
is at rest** (``v_c = 0``); with a moving cart the kinetic energy is
``m (v_tan^2 + v_c^2 sin^2(theta)) / 2``, which depends on the input and so
cannot be a function ``E(x, p)``.

The joint velocity is not a state
--------------------------------
The velocity of the ``pendulum`` joint is the expression
``theta_dot = (v_tan - v_c cos(theta)) / L``: no state holds it, and it
depends on the **input** ``v_c`` as well as on the states and ``L``.  The joint
is declared with ``velocity="theta_dot"`` (a descriptive name, not a state
name) and ``velocity_expr=theta_dot``, so ``model.joint_velocity("pendulum")``
gives the right expression.  A consumer must not look ``joint.velocity`` up
among the states, and must treat the joint velocity as a function of
``(x, u, p)``, not of ``(x, p)`` alone: an effect using it (viscous or
Coulomb friction on ``pendulum``) then makes ``f`` depend on ``v_c`` through
the friction torque too, which is physically right.

Seed 004 publishes no sampling time.  Its measurement noise variances
(eq. 27) are kept in :data:`MEASUREMENT_VARIANCE` for estimator configs.
"""

from __future__ import annotations

import math

import casadi as ca

from pendid.models.base import ModelBuilder, PlantModel

__all__ = ["build", "GRAVITY", "ENCODER_COUNTS_PER_REV", "MEASUREMENT_VARIANCE"]

GRAVITY = 9.81
"""Gravitational acceleration in m/s^2 (seed 004 does not state the value it used)."""

ENCODER_COUNTS_PER_REV = 1024
"""Pendulum encoder resolution in counts per revolution (seed 004 §2)."""

MEASUREMENT_VARIANCE = {"x": 2.7878e-9, "theta": 9.4124e-6}
"""Measurement noise variances of the outputs, m^2 and rad^2 (seed 004 §2, eq. 27).

``theta``: half an encoder step squared, ``(0.5 * 2 pi / 1024)^2``;
``x``: from the wheel encoder's smallest detectable rotation.
"""

_SEED = "seed 004"


def build() -> PlantModel:
    """Build the base model of the pendulum on a velocity-steered cart.

    Returns
    -------
    PlantModel
        States ``[x, theta, v_tan]`` (m, rad, m/s), input ``v_c`` (m/s),
        outputs ``[x, theta]`` (m, rad), parameters ``L`` (m), ``zeta`` (1),
        ``m`` (kg), joint ``pendulum`` (N m).
    """
    b = ModelBuilder(
        "cart_pendulum",
        "pendulum hanging from a velocity-steered cart; input cart velocity (seed 004)",
    )
    x = b.state("x", "m", "cart position")
    theta = b.state("theta", "rad", "pendulum angle, 0 hanging down, positive towards +x")
    v_tan = b.state(
        "v_tan",
        "m/s",
        "tangential velocity of the centre of gravity in the fixed frame, L theta_dot + x_dot cos(theta)",
    )
    v_c = b.input("v_c", "m/s", "cart velocity set-point (velocity-steered wheels)")

    L = b.parameter(
        "L",
        0.1258,
        0.05,
        0.20,
        "m",
        f"{_SEED} §1.4, eq. 18 (from T = 0.71 s, zeta = 0.0327); bounds: measured pivot-to-end length "
        "L_m = 0.151 m, with margin",
        "distance from the pivot to the centre of gravity (equivalent length, J = m L^2)", kind="positive",
    )
    zeta = b.parameter(
        "zeta",
        0.0327,
        0.0,
        0.5,
        "1",
        f"{_SEED} §1.4, eq. 15-16 (logarithmic decrement)",
        "damping ratio of the pendulum swing, zeta = c / (2 J omega_n) (eq. 19)", kind="nonnegative",
    )
    m = b.parameter(
        "m",
        0.05,
        0.005,
        1.0,
        "kg",
        f"assumed: {_SEED} §1.4 states the pendulum mass is unknown; only scales joint torques and energy",
        "pendulum mass (point mass at distance L)", kind="positive",
    )
    g = GRAVITY
    # theta_dot is not a state: from the definition of v_tan (eq. 4), theta_dot = (v_tan - v_c cos(theta)) / L
    theta_dot = (v_tan - v_c * ca.cos(theta)) / L
    tau_pendulum = b.joint(
        "pendulum",
        position="theta",
        velocity="theta_dot",
        velocity_expr=theta_dot,  # depends on the input v_c, see the module docstring
        unit="N m",
        description="pivot of the pendulum on the cart; velocity theta_dot = (v_tan - v_c cos(theta)) / L "
        "(not a state; depends on the input)",
    )

    damping_per_length = 2 * zeta * ca.sqrt(g * L)  # c / (m L) = 2 zeta omega_n L, eq. 19
    b.ode(
        x=v_c,  # eq. 6, row 1
        theta=theta_dot,  # eq. 6, row 2
        # eq. 6, row 3, plus the external joint torque divided by m L (eq. 2 -> eq. 3)
        v_tan=-g * ca.sin(theta) - (damping_per_length + v_c * ca.sin(theta)) * theta_dot + tau_pendulum / (m * L),
    )
    b.output("x", x, "m", "cart position (wheel encoder)")
    b.output("theta", theta, "rad", "pendulum angle (1024 counts/rev encoder)")

    b.energy(
        0.5 * m * v_tan**2 + m * g * L * (1 - ca.cos(theta)),
        conservative={"zeta": 0.0},
    )
    b.equilibrium("down", x=[0.0, 0.0, 0.0], u=[0.0], description="hanging down, cart at rest (seed 004 §1.3)")
    b.equilibrium("upright", x=[0.0, math.pi, 0.0], u=[0.0], description="inverted, cart at rest (unstable)")
    b.preset(
        "seed004",
        {"L": 0.1258, "zeta": 0.0327},
        source=f"{_SEED} §1.4: T = 0.71 s, L = 0.1258 m (eq. 18), zeta = 0.0327 (eq. 16); "
        "m is not published and keeps its assumed nominal",
        default=True,
    )
    return b.build()
