"""Double inverted pendulum on a cart driven by a DC motor through a servo amplifier.

The DTU test rig of seed 001 (thesis, DTU 2020, building on [Pou01]): a cart
on rails, driven by a DC motor through a belt drive, carries a lower arm on a
joint; the upper arm sits on a joint at the lower arm's tip.  The motor is fed
by a servo amplifier with an embedded tacho-feedback speed loop and a current
limiter (seed 001 §3.2, §3.4, §3.7.2).  The input is the amplifier's command
voltage ``U``; the rig measures the cart position and the two *joint* angles
with potentiometers (seed 001 Appendix C.1).

Conventions (seed 001 Appendix A, Figure A.1)
---------------------------------------------
States ``[x, theta1, theta2, x_dot, theta1_dot, theta2_dot, i]``
(m, rad, rad, m/s, rad/s, rad/s, A).

* ``x``: cart position along the rails, positive to the right.
* ``theta1``, ``theta2``: angles of the lower and upper arm **from the upward
  vertical** (both absolute), counter-clockwise positive; ``0`` upright, ``pi``
  hanging down.  Centres of mass (eqs. A.6-A.7)::

      p1 = (x - l1cm sin(theta1),                  l1cm cos(theta1))
      p2 = (x - l1 sin(theta1) - l2cm sin(theta2),  l1 cos(theta1) + l2cm cos(theta2))

  This is the Lagrange model ``G_alt`` which seed 001 §3.7.1 (eq. 3.51,
  Figures 3.6-3.7) shows matches the test rig: from rest upright a positive
  cart acceleration makes ``theta1`` increase and ``theta2`` decrease.  (The
  Newton model of seed 001 ch. 3, ``G``, describes the mirror image.)
* ``i``: motor current, positive when it accelerates the cart to ``+x``.
* Input ``U`` (V): the command voltage of the servo amplifier ("control
  signal (voltage)", Table B.4; the speed reference of the tacho loop,
  eq. 3.8).  Positive ``U`` drives the cart to ``+x`` (eqs. 3.12, 3.15); in
  steady state the cart runs at ``Kref Ktacho U / ((Ke + Keta Ktacho) N / rc3)``
  = 0.146 m/s per volt with the Table B values and no friction.
* Outputs ``x``, ``theta1`` and ``theta3 = theta2 - theta1``: the upper
  potentiometer sits in the upper joint and measures the angle of the upper
  arm relative to the lower arm (seed 001 output vector eq. 3.34 / 3.47,
  measurement noise ``n_3`` "in theta_3", Table B.3; §4.2 "theta_3 is measured
  with respect to theta_1").

Equations
---------
Mechanics: Euler-Lagrange (eq. A.1) with the kinetic and potential energies of
eqs. A.3-A.13 plus the kinetic energy of the motor rotor and belt drive, which
turn rigidly with the cart (``theta_m = N x / rc3``, eq. A.32; inertia ``Im``
seen from the motor axis, eqs. B.1-B.2)::

    T = 1/2 (m0 + m1 + m2 + Im (N/rc3)^2) x_dot^2
        - h1 cos(theta1) x_dot theta1_dot - h2 cos(theta2) x_dot theta2_dot
        + 1/2 a theta1_dot^2 + b cos(theta1 - theta2) theta1_dot theta2_dot
        + 1/2 c theta2_dot^2
    V = g (h1 cos(theta1) + h2 cos(theta2))

    h1 = m1 l1cm + m2 l1,  h2 = m2 l2cm,
    a = I1 + m1 l1cm^2 + m2 l1^2,  b = m2 l1 l2cm,  c = I2 + m2 l2cm^2

``I1``, ``I2`` enter as inertias about the arms' centres of mass, as in
eq. A.3 (and eqs. 3.4, 3.7, which balance torques about the centres of mass),
whatever Table B's wording ("inertia around lower joint").  The Lagrange
equations ``M(q) q_dd = Q - k(q, q_d) - dV/dq`` with ``q = (x, theta1, theta2)``::

    M = [[m0+m1+m2+Im (N/rc3)^2, -h1 cos th1,        -h2 cos th2       ],
         [-h1 cos th1,            a,                  b cos(th1 - th2)  ],
         [-h2 cos th2,            b cos(th1 - th2),   c                 ]]
    k = [h1 sin th1 th1_d^2 + h2 sin th2 th2_d^2,
         b sin(th1 - th2) th2_d^2,
        -b sin(th1 - th2) th1_d^2]
    dV/dq = [0, -h1 g sin th1, -h2 g sin th2]

are eqs. A.19-A.21 (there written with the opposite overall sign, and with a
typo ``l1cm m2`` for ``l1cm m1`` in ``K_1``), and eliminating the cart row
through the motor equation reproduces the coupling of eqs. 3.22-3.24 /
A.36-A.42: the reflected motor inertia is the ``Im N / rc3`` part of ``C_x``
(eq. 3.24).  The 3 x 3 system is solved symbolically (CasADi), which avoids
the error-prone closed forms A.24-A.28 and A.37-A.42.

Generalised forces (``Q``) on ``(x, theta1, theta2)``::

    Q_x  = (N/rc3) (Kt i - Kdm sgn(x_dot) - Kvm (N/rc3) x_dot) + tau_cart
    Q_1  = -Kd1 sgn(theta1_dot) - Kv1 theta1_dot
           + Kd2 sgn(theta3_dot) + Kv2 theta3_dot + tau_link1
    Q_2  = -Kd2 sgn(theta3_dot) - Kv2 theta3_dot + tau_link2,   theta3_dot = theta2_dot - theta1_dot

* ``Kt i``: motor torque (eq. 3.13 / A.34); ``Kdm``: Coulomb friction of the
  motor and drive (eq. 3.13, sign of the rotor speed, Appendix D.2.2 ``mdm``);
  ``Kvm``: viscous friction at the motor shaft (the ``K_vm`` term of eq. 3.23;
  Table B gives no value, nominal 0).
* ``Kd1``, ``Kd2``, ``Kv1``, ``Kv2``: Coulomb and viscous joint friction
  (eqs. 3.4, 3.7, A.17-A.18; ``K_v1 = K_v2 = 0`` in the seed, §3.3).  The
  upper joint's friction acts on the *relative* rotation ``theta3`` and its
  reaction on the lower arm, as the seed's simulator does
  (Appendix D.2.2: ``Md1 = sign(th1_d) - sign(th2_d - th1_d)``,
  ``Md2 = sign(th2_d - th1_d)``); eqs. A.17-A.18 write ``Kv2 theta2_dot``
  instead, which is the same for the seed's ``Kv2 = 0``.
* ``sgn(v) = tanh(v / v_eps)`` is the smoothed sign with
  :data:`FRICTION_SMOOTHING` (0.01 rad/s, 0.01 m/s, as the effect library's
  Coulomb friction), so that Gauss-Newton gets well-defined Jacobians.
* ``tau_cart`` (N), ``tau_link1``, ``tau_link2`` (N m) are the external
  generalised forces of the joints ``cart``, ``link1``, ``link2`` on the
  Lagrange coordinates ``x``, ``theta1``, ``theta2`` (absolute angles; a
  torque acting *in the upper joint* is ``+tau`` on ``link2`` and ``-tau``
  on ``link1``).

Motor and amplifier (eqs. 3.8-3.12 / A.29-A.33, current limiter §3.7.2)::

    u_amp = Kref Ktacho U - Keta Ktacho theta_m_dot           (amplifier output, V)
    i_cmd = (u_amp - Ke theta_m_dot) / Ra                      (current the loop demands, A)
    di/dt = (Ra / La) (sat(i_cmd) - i),     theta_m_dot = (N / rc3) x_dot

Without the limiter (``sat(z) = z``) this is exactly eq. 3.12 / A.45,
``La di/dt = Kref Ktacho U - (Ke + Keta Ktacho) (N/rc3) x_dot - Ra i``.  The
amplifier's ±8 A current limiter (§3.7.2, §4.1, Figure 3.8) was a saturation
block in the seed's Simulink motor sub-system (Appendix D.1); here it limits
the current the amplifier drives, i.e. the target towards which the current
relaxes with the armature time constant ``La / Ra`` (0.13 ms).  Since
``|sat| < I_max``, a current that starts within the limit never leaves it.
A saturation after the electrical lag (on the torque-producing current, as a
Simulink block may sit) differs from this only within that 0.13 ms.  ``sat``
is the smooth clamp :func:`pendid.models.smooth.smooth_clamp` (see there for the choice).  The
±10 V range of the tacho loop (Figure 4.2 caption) is not modelled.

The motor's fast electrical pole makes the model stiff (eigenvalues about
-5600 and -2100 1/s at upright with the Table B values), so the model is
marked stiff and the simulator defaults to Radau collocation.

Energy
------
:meth:`PlantModel.energy_function` is the mechanical energy ``T + V`` of the
cart, the two arms and the rotor/belt drive (J; ``V = 0`` at the height of
the lower joint, so the upright rest state has ``g (h1 + h2)`` = 3.38 J).
The magnetic energy ``La i^2 / 2`` (2.1 mJ at 8 A) is not part of it.  The motor is
fed by an *active* amplifier (the tacho loop is a controller), so the
mechanical energy is not conserved with the amplifier working, even with zero
command and no friction: it holds the cart still against the swinging arms.
The model's conservative configuration is therefore the amplifier switched
off: ``I_max = 0`` (the drive's current limit turned to zero, i.e. the drive
inhibited, which leaves the motor open-circuited), so ``sat = 0``, the current
decays (``di/dt = -(Ra/La) i``; from ``i = 0`` it stays 0 to rounding), the
motor exerts no torque, and with all friction zero the cart, arms and rotor form a
conservative mechanical system.  No back-EMF or torque constant is zeroed:
the rotor still turns with the cart and keeps its inertia.  With the
amplifier on, the power balance is ``d(T + V + La i^2/2)/dt = i u_amp - Ra i^2
- friction`` within the current limit (checked in the tests).

Identifiability
---------------
Only ``Kref Ktacho`` and ``Keta Ktacho`` enter the amplifier, and ``rc3`` and
``N`` only through ``N / rc3``; identification must fix one of each group
(``Kref``, ``N``, e.g.).  ``Kt`` and ``Ke`` are equal in SI units (Table B.4).

Seed numbers this model reproduces (tests/models/test_double_pendulum_cart.py)
-----------------------------------------------------------------------------
* Pendulum eigenvalues about upright ``±6.4``, ``±4.1`` 1/s and one zero
  eigenvalue (eq. 4.1): ``±6.384``, ``±4.083`` here.
* The sign pattern of ``B_2p`` of ``G_alt`` (eq. 3.51), ``(+, -)``.

and numbers it does not:

* ``B_2p = (1.9842, -0.1881)`` (eq. 3.51) versus ``(2.0114, -0.2328)`` from
  the Table B values; a lower-arm inertia ``I1 = 0.02868`` kg m^2 instead of
  0.02678 would give ``(1.9842, -0.1882)``.
* The motor eigenvalues ``-7335.6``, ``-336.8`` 1/s of eq. 4.1 versus
  ``-5588.7``, ``-2103.7`` here; they would need ``Ktacho`` of about 12
  instead of the table's 60 (and ``Ra / La`` of 7672 instead of 7692 1/s).
* Figure 4.1's "about 6 times" faster response without the limiter: 13
  times here (time constants 0.7 ms and 9.2 ms for a 1 V step); the seed's
  ideal amplifier also had the ±10 V tacho-loop range, not modelled here.

See the module tests for details.
"""

from __future__ import annotations

import math

import casadi as ca

from pendid.models.base import ModelBuilder, PlantModel
from pendid.models.smooth import smooth_clamp, smooth_sign

__all__ = [
    "build",
    "GRAVITY",
    "FRICTION_SMOOTHING",
    "CLAMP_SHARPNESS",
    "MOTOR_INERTIA_SEED001",
]

GRAVITY = 9.81
"""Gravitational acceleration in m/s^2 (seed 001 uses ``g`` without a value)."""

FRICTION_SMOOTHING = 0.01
"""Velocity scale of the smoothed sign ``tanh(v / v_eps)`` of the Coulomb terms (rad/s on
the joints, m/s on the cart velocity for the motor/drive friction).

The same scale as the effect library's Coulomb friction (``pendid.effects.base``):
the friction is within 4 % of its full value above 0.02 rad/s (m/s), small against
the swinging arms' and the moving cart's speeds.  On the cart the slope is
``Kdm (N/rc3) / v_eps`` = 1000 N s/m with the seed values, about a third of the
tacho loop's damping (2900 N s/m), so it adds no pole faster than the motor's own.
"""

CLAMP_SHARPNESS = 2.0
"""Sharpness ``k`` (1/A) of the current limiter's smooth clamp :func:`pendid.models.smooth.smooth_clamp`.

The clamp is within ``ln(2) / (2 k)`` = 0.17 A (2 % of 8 A) of the hard
saturation at its knee and its slope is within 4e-4 of 1 for currents more
than 2 A inside the limit (``(1 - tanh(k * 2 A)) / 2`` = 3.4e-4), so it is the
seed's hard ±8 A saturation except for a 0.5 A wide rounded knee.
"""


def _belt_drive_inertia() -> float:
    """Belt-drive inertia ``I_c`` seen from the motor axis, kg m^2 (seed 001 eq. B.1, Table B.4)."""
    n = 5.0
    m_c1, r_c1 = 5.3e-3, 5.3e-3
    m_c2, r_c2 = 0.1, 28.27e-3
    m_c3, r_c3 = 0.675, 30.32e-3
    m_axle, r_axle = 0.1, 5e-3
    return 0.5 * (m_c1 * r_c1**2 + (m_c2 * r_c2**2 + 2 * m_c3 * r_c3**2 + 2 * m_axle * r_axle**2) / n**2)


MOTOR_INERTIA_SEED001 = 64.7e-7 + _belt_drive_inertia()
"""``Im = I_rm + I_c`` = 3.3064e-5 kg m^2 (seed 001 eqs. B.1-B.2 with Table B.4)."""

_TB = "seed 001 Appendix B"
_SEED001_VALUES = {
    "m0": 0.84,
    "m1": 0.584,
    "m2": 0.21,
    "I1": 2.678e-2,
    "I2": 5.217e-3,
    "l1": 0.535,
    "l1cm": 0.355,
    "l2cm": 0.12,
    "Im": MOTOR_INERTIA_SEED001,
    "rc3": 30.32e-3,
    "N": 5.0,
    "Kt": 21.44e-3,
    "Ke": 21.44e-3,
    "Keta": 41.06e-3,
    "Ktacho": 60.0,
    "Kref": 1.0,
    "Ra": 0.5,
    "La": 65e-6,
    "I_max": 8.0,
    "Kv1": 0.0,
    "Kv2": 0.0,
    "Kvm": 0.0,
    "Kd1": 4.0e-4,
    "Kd2": 4.0e-4,
    "Kdm": 6.06e-2,
}


def build() -> PlantModel:
    """Build the base model of seed 001's double inverted pendulum on a motor-driven cart.

    Returns
    -------
    PlantModel
        States ``[x, theta1, theta2, x_dot, theta1_dot, theta2_dot, i]``
        (m, rad, rad, m/s, rad/s, rad/s, A), input ``U`` (V, amplifier command),
        outputs ``x`` (m), ``theta1`` and ``theta3 = theta2 - theta1`` (rad),
        joints ``cart`` (N), ``link1`` and ``link2`` (N m); marked stiff.
    """
    b = ModelBuilder(
        "double_pendulum_cart",
        "double inverted pendulum on a cart driven by a DC motor through a current-limited "
        "tacho-feedback servo amplifier (seed 001, DTU test rig)",
    )
    x = b.state("x", "m", "cart position along the rails, positive to the right")
    theta1 = b.state("theta1", "rad", "lower arm angle from the upward vertical, counter-clockwise positive")
    theta2 = b.state("theta2", "rad", "upper arm angle from the upward vertical (absolute), counter-clockwise positive")
    x_dot = b.state("x_dot", "m/s", "cart velocity")
    theta1_dot = b.state("theta1_dot", "rad/s", "lower arm angular velocity")
    theta2_dot = b.state("theta2_dot", "rad/s", "upper arm angular velocity (absolute)")
    current = b.state("i", "A", "motor (armature) current, positive accelerating the cart to +x")
    U = b.input("U", "V", "servo amplifier command voltage (speed reference of the tacho loop, seed 001 eq. 3.8)")

    # ----------------------------------------------------------- parameters
    m0 = b.parameter("m0", 0.84, 0.2, 3.0, "kg", f"{_TB} Table B.1 (M_0)", "cart mass", kind="positive")
    m1 = b.parameter("m1", 0.584, 0.1, 2.0, "kg", f"{_TB} Table B.2 (M_1)", "lower arm mass", kind="positive")
    m2 = b.parameter("m2", 0.21, 0.03, 1.0, "kg", f"{_TB} Table B.3 (M_2)", "upper arm mass", kind="positive")
    I1 = b.parameter(
        "I1", 2.678e-2, 1e-4, 0.1, "kg m^2", f"{_TB} Table B.2 (I_1)",
        "lower arm inertia about its centre of mass (as it enters eq. A.3)", kind="positive",
    )
    I2 = b.parameter(
        "I2", 5.217e-3, 1e-5, 0.03, "kg m^2", f"{_TB} Table B.3 (I_2)",
        "upper arm inertia about its centre of mass (as it enters eq. A.3)", kind="positive",
    )
    l1 = b.parameter(
        "l1", 0.535, 0.3, 0.8, "m", f"{_TB} Table B.2 (l_1)", "lower arm length (joint to joint)", kind="positive"
    )
    l1cm = b.parameter(
        "l1cm", 0.355, 0.05, 0.6, "m", f"{_TB} Table B.2 (l_1cm)", "lower joint to lower arm centre of mass",
        kind="positive"
    )
    l2cm = b.parameter(
        "l2cm", 0.12, 0.02, 0.5, "m", f"{_TB} Table B.3 (l_2cm)", "upper joint to upper arm centre of mass",
        kind="positive"
    )
    Im = b.parameter(
        "Im", MOTOR_INERTIA_SEED001, 5e-6, 2e-4, "kg m^2",
        f"{_TB} eqs. B.1-B.2 with Table B.4 (I_rm + I_c, computed)",
        "inertia of rotor and belt drive seen from the motor axis", kind="positive",
    )
    rc3 = b.parameter(
        "rc3", 30.32e-3, 0.02, 0.045, "m", f"{_TB} Table B.4 (r_c3)", "radius of the cart's cog wheel", kind="positive"
    )
    N = b.parameter(
        "N", 5.0, 4.0, 6.0, "1", f"{_TB} Table B.4 (N)", "gear ratio, theta_m = N x / rc3 (eq. 3.11)", kind="positive"
    )
    Kt = b.parameter(
        "Kt", 21.44e-3, 0.01, 0.04, "N m/A", f"{_TB} Table B.4 (K_t)", "motor torque constant", kind="positive"
    )
    Ke = b.parameter(
        "Ke", 21.44e-3, 0.01, 0.04, "V s/rad", f"{_TB} Table B.4 (K_e)", "motor back-EMF constant", kind="positive"
    )
    Keta = b.parameter(
        "Keta", 41.06e-3, 0.01, 0.1, "V s/rad", f"{_TB} Table B.4 (K_eta)", "tachometer EMF constant", kind="positive"
    )
    Ktacho = b.parameter(
        "Ktacho", 60.0, 1.0, 200.0, "1", f"{_TB} Table B.4 (K_tacho)",
        "amplifier gain of the tacho speed loop (adjustable on the amplifier, Figure 3.2)", kind="nonnegative",
    )
    Kref = b.parameter(
        "Kref", 1.0, 0.1, 10.0, "1", f"{_TB} Table B.4 (K_ref)",
        "amplifier gain on the command voltage (adjustable on the amplifier, Figure 3.2)", kind="positive",
    )
    Ra = b.parameter(
        "Ra", 0.5, 0.1, 5.0, "ohm", f"{_TB} Table B.4 (R_a)", "armature (terminal) resistance", kind="positive"
    )
    La = b.parameter("La", 65e-6, 1e-5, 1e-3, "H", f"{_TB} Table B.4 (L_a)", "armature inductance", kind="positive")
    I_max = b.parameter(
        "I_max", 8.0, 0.0, 24.0, "A", "seed 001 §3.7.2 and §4.1 (±8 A limiter, Figure 3.8)",
        "current limit of the amplifier (0: amplifier off); §4.1 suggests up to 24 A for the motor",
        kind="nonnegative",
    )
    Kv1 = b.parameter(
        "Kv1", 0.0, 0.0, 0.05, "N m s/rad", "seed 001 eq. 3.4 / A.17 (K_v1 = 0, §3.3.2)",
        "viscous friction of the lower joint", kind="nonnegative",
    )
    Kv2 = b.parameter(
        "Kv2", 0.0, 0.0, 0.05, "N m s/rad", "seed 001 eq. 3.7 / A.18 (K_v2 = 0, §3.3.3)",
        "viscous friction of the upper joint (on the relative rotation theta2 - theta1)", kind="nonnegative",
    )
    Kvm = b.parameter(
        "Kvm", 0.0, 0.0, 1e-3, "N m s/rad", "seed 001 eq. 3.23 (K_vm, no value given)",
        "viscous friction at the motor shaft (motor, belt drive and track, seen from the motor)", kind="nonnegative",
    )
    Kd1 = b.parameter(
        "Kd1", 4.0e-4, 0.0, 0.05, "N m", f"{_TB} Table B.2 (K_d1, printed in N)",
        "Coulomb friction torque of the lower joint", kind="nonnegative",
    )
    Kd2 = b.parameter(
        "Kd2", 4.0e-4, 0.0, 0.05, "N m", f"{_TB} Table B.3 (K_d2, printed in N)",
        "Coulomb friction torque of the upper joint (on the relative rotation theta2 - theta1)", kind="nonnegative",
    )
    Kdm = b.parameter(
        "Kdm", 6.06e-2, 0.0, 0.2, "N m", f"{_TB} Table B.4 (K_dm, printed in N)",
        "Coulomb friction torque of motor and drive, seen from the motor axis", kind="nonnegative",
    )

    tau_cart = b.joint("cart", position="x", velocity="x_dot", unit="N", description="cart on its rails (force)")
    tau_link1 = b.joint(
        "link1", position="theta1", velocity="theta1_dot", unit="N m",
        description="generalised force on the lower arm's absolute angle theta1",
    )
    tau_link2 = b.joint(
        "link2", position="theta2", velocity="theta2_dot", unit="N m",
        description="generalised force on the upper arm's absolute angle theta2 "
        "(a torque in the upper joint is +tau here and -tau on link1)",
    )

    # ------------------------------------------------------------ mechanics
    g = GRAVITY
    gear = N / rc3  # theta_m = gear * x (eq. 3.11 / A.32), rad/m
    h1 = m1 * l1cm + m2 * l1
    h2 = m2 * l2cm
    a = I1 + m1 * l1cm**2 + m2 * l1**2
    bb = m2 * l1 * l2cm
    c = I2 + m2 * l2cm**2
    c1, s1 = ca.cos(theta1), ca.sin(theta1)
    c2, s2 = ca.cos(theta2), ca.sin(theta2)
    c12, s12 = ca.cos(theta1 - theta2), ca.sin(theta1 - theta2)
    m_cart = m0 + m1 + m2 + Im * gear**2  # cart, arms and reflected rotor/belt inertia

    # Mass matrix of eqs. A.19-A.21 (sign-flipped to the standard form) plus Im on x.
    M = ca.vertcat(
        ca.horzcat(m_cart, -h1 * c1, -h2 * c2),
        ca.horzcat(-h1 * c1, a, bb * c12),
        ca.horzcat(-h2 * c2, bb * c12, c),
    )
    # Coriolis/centrifugal (K_1..K_3 of eqs. A.19-A.21) and gravity (G_2, G_3).
    coriolis = ca.vertcat(
        h1 * s1 * theta1_dot**2 + h2 * s2 * theta2_dot**2,
        bb * s12 * theta2_dot**2,
        -bb * s12 * theta1_dot**2,
    )
    gravity = ca.vertcat(0, -h1 * g * s1, -h2 * g * s2)

    # ------------------------------------------------- motor and amplifier
    motor_speed = gear * x_dot  # rad/s
    u_amp = Kref * Ktacho * U - Keta * Ktacho * motor_speed  # amplifier output, eq. 3.8 (V)
    i_cmd = (u_amp - Ke * motor_speed) / Ra  # current the loop demands (A)
    di_dt = (Ra / La) * (smooth_clamp(i_cmd, I_max, CLAMP_SHARPNESS) - current)  # eq. 3.12 with the limiter

    # -------------------------------------------------- generalised forces
    theta3_dot = theta2_dot - theta1_dot
    upper_joint_friction = Kd2 * smooth_sign(theta3_dot, FRICTION_SMOOTHING) + Kv2 * theta3_dot  # torque opposing theta3_dot
    Q = ca.vertcat(
        gear * (Kt * current - Kdm * smooth_sign(x_dot, FRICTION_SMOOTHING) - Kvm * motor_speed) + tau_cart,
        -Kd1 * smooth_sign(theta1_dot, FRICTION_SMOOTHING) - Kv1 * theta1_dot + upper_joint_friction + tau_link1,
        -upper_joint_friction + tau_link2,
    )
    qdd = ca.solve(M, Q - coriolis - gravity)

    b.ode(
        x=x_dot,
        theta1=theta1_dot,
        theta2=theta2_dot,
        x_dot=qdd[0],
        theta1_dot=qdd[1],
        theta2_dot=qdd[2],
        i=di_dt,
    )

    b.output("x", x, "m", "cart position (potentiometer on the track)")
    b.output("theta1", theta1, "rad", "lower joint angle (potentiometer), from the upward vertical")
    b.output(
        "theta3", theta2 - theta1, "rad",
        "upper joint angle (potentiometer): upper arm relative to the lower arm, theta2 - theta1",
    )

    qd = ca.vertcat(x_dot, theta1_dot, theta2_dot)
    kinetic = 0.5 * ca.mtimes([qd.T, M, qd])
    potential = g * (h1 * c1 + h2 * c2)
    b.energy(
        kinetic + potential,
        conservative={
            "Kv1": 0.0,
            "Kv2": 0.0,
            "Kvm": 0.0,
            "Kd1": 0.0,
            "Kd2": 0.0,
            "Kdm": 0.0,
            # amplifier off (current limit zero): no motor torque, the current decays
            "I_max": 0.0,
        },
    )

    pi = math.pi
    b.equilibrium(
        "down", x=[0.0, pi, pi, 0.0, 0.0, 0.0, 0.0], u=[0.0],
        description="both arms hanging down, cart and motor at rest",
    )
    b.equilibrium(
        "upright", x=[0.0] * 7, u=[0.0],
        description="both arms upright at rest (unstable; the control target)",
    )
    b.equilibrium(
        "down_up", x=[0.0, pi, 0.0, 0.0, 0.0, 0.0, 0.0], u=[0.0],
        description="lower arm hanging down, upper arm pointing up (unstable)",
    )
    b.equilibrium(
        "up_down", x=[0.0, 0.0, pi, 0.0, 0.0, 0.0, 0.0], u=[0.0],
        description="lower arm upright, upper arm hanging down (unstable)",
    )
    b.preset(
        "seed001",
        dict(_SEED001_VALUES),
        source="seed 001 Appendix B (Tables B.1-B.4; Im from eqs. B.1-B.2), current limit ±8 A "
        "(§3.7.2), K_v1 = K_v2 = 0 (§3.3), K_vm = 0 (eq. 3.23, no value given)",
        default=True,
    )
    b.stiff()
    return b.build()
