"""Rotary inverted (Furuta) pendulum driven by a geared DC motor.

A horizontal arm turns about the vertical motor axis (angle ``theta``); at its
tip a pendulum swings about the arm's own axis (angle ``alpha``).  The motor
voltage ``V`` is the input; the two encoders give ``theta`` and ``alpha``.

Conventions
-----------
States ``[theta, alpha, theta_dot, alpha_dot]`` (rad, rad, rad/s, rad/s), the
order of seed 003 (Part III section 1.1) and seed 002 (eq. 1.24).

* ``theta``: arm angle, right-handed about the vertical axis pointing up
  (counter-clockwise seen from above).  Positive ``V`` drives positive
  ``theta`` (seed 002 section 1.4.2).
* ``alpha``: pendulum angle, right-handed about the arm's outward axis
  (counter-clockwise seen from beyond the arm tip, looking back at the motor).
  **``alpha = 0`` is upright**, ``alpha = pi`` (or ``-pi``) hanging down.
  Near upright, a small ``alpha > 0`` tips the pendulum towards ``-theta``,
  away from the way a positive ``theta`` moves the arm tip.

This is seed 002's convention exactly (pendulum centre of mass, eq. 1.3:
``G_p = (r cos th + l_p sin a sin th, r sin th - l_p sin a cos th, l_p cos a)``).
Seed 003 measures its angle from hanging down with the same positive
direction: ``alpha_003 = alpha - pi``.  A constant offset does not change a
Jacobian, so linearising this model at ``down`` (``alpha = pi``) and
``upright`` (``alpha = 0``) gives seed 003's published matrices directly
(Part IV section 1: ``A(3,2) = +52.837`` at both, ``B(4) = -34.997`` hanging and
``+34.997`` upright); no coordinate transform is needed.

Equations
---------
Lagrangian of seed 003 Part II section 1 (= seed 002 eqs. 1.5-1.9), in the
matrix form of seed 003 Part II section 2 and of its Matlab listing
(``D qdd + C qd + g = tau``), rewritten with ``alpha = alpha_003 + pi``
(``cos -> -cos``, ``sin -> -sin``), which gives seed 002's eqs. 1.13-1.14::

    D11 = J_arm + m_p r^2 + m_p l_p^2 sin(a)^2
    D12 = -m_p l_p r cos(a)
    D22 = J_p + m_p l_p^2
    D11 th'' + D12 a'' + m_p l_p^2 sin(2a) th' a' + m_p l_p r sin(a) a'^2
        = tau_m - B_r th' + tau_arm
    D12 th'' + D22 a'' - m_p l_p^2 sin(a) cos(a) th'^2 - m_p g l_p sin(a)
        = -B_p a' + tau_pendulum

``J_p`` is the pendulum's inertia about its own centre of mass (seed 002
Table 5.8 "w.r.t. G_P"), ``J_arm`` the arm's inertia about the motor axis,
``l_p`` the pivot-to-centre-of-mass distance, ``r`` the arm length to the
pendulum pivot.  ``tau_arm`` and ``tau_pendulum`` are the external generalised
forces of the joints ``arm`` and ``pendulum`` (zero in the base model; the
effect library acts through them).  The viscous terms ``B_r th'`` and
``B_p a'`` are seed 002 eq. 1.11 (seed 003's ``B_arm``, ``B_p``).

Motor (seed 002 eqs. 1.15-1.18, seed 003 Part II section 1 and its listing),
armature inductance neglected::

    tau_m = eta_g K_g eta_m k_t (V - K_g k_m th') / R_m

A direct-drive motor (QUBE-Servo 2) has ``K_g = 1`` and ``eta_g = eta_m = 1``.
Gravity ``g = 9.81 m/s^2`` (seeds 002 and 003) is a constant, not a parameter.

Energy (J): ``E = qd' D qd / 2 + m_p g l_p (1 + cos a)``, the potential of
seed 002 eq. 5.3, zero hanging at rest and ``2 m_p g l_p`` upright at rest.
``B_r = B_p = 0`` and ``k_m = 0`` (no back-e.m.f. braking) with ``V = 0`` make the
model conservative.

Presets
-------
``srv02_seed003`` (default)
    Quanser SRV02 with the rotary pendulum: seed 003's Matlab listing.
``srv02_seed002_nominal``
    Seed 002 Table 5.8 (nominal values).  ``J_p`` is printed ``1.2e-2`` there
    (and in Table 2.1); we read it as ``1.2e-3``: the identification bounds
    (seed 002 eq. A1) cap ``J_p`` at ``1.7e-3``; Table 2.4 puts the nominal
    model's ``alpha`` resonance at 6.3-6.6 rad/s, near which ``1.2e-3`` puts it
    (6.95 rad/s) and far from ``1.2e-2``'s 3.6 rad/s; and the same pendulum has
    ``J_p = 0.0012`` in seed 003.  ``J_arm = 9.98e-4`` is Table 5.8's; Table 2.1's
    nominal column says ``2e-3``.
``srv02_seed002_identified``
    Seed 002 Table 2.1 identified values (``J_a, J_p, l_p, B_r, B_p, eta_g,
    eta_m, k_t, k_m, R_m``), the rest (``m_p, r, K_g``) from Table 5.8.  Seed 002
    identifies no parameter this model lacks, so none is added.  Its sign
    gain of -1 (section 1.4.2) is a wiring fact of that rig, not a parameter:
    a run mapping should scale the recorded voltage instead.
``qube_servo2``
    Quanser QUBE-Servo 2, direct drive.  Maker's values: ``R_m = 8.4 ohm``,
    ``k_t = 0.042 N m/A``, ``k_m = 0.042 V s/rad``, arm ``m_r = 0.095 kg``,
    ``L_r = 0.085 m``, pendulum ``m_p = 0.024 kg``, ``L_p = 0.129 m``, damping
    ``D_r = 0.0015``, ``D_p = 0.0005 N m s/rad`` (Quanser's QUBE-Servo 2
    courseware file ``qube2_rotpen_param.m``, as copied in
    github.com/weilunwc/rotary_pendulum); rotor inertia ``J_m = 4.0e-6`` and
    attachment-hub inertia ``J_h = 0.6e-6 kg m^2`` (QUBE-Servo 2 system
    parameter table; the same motor values are in the Quanser Aero 2 manual,
    Table 2, and the hub values in the Qube-Servo 3 user manual, Table 2.2).
    Mapped as ``r = L_r``, ``l_p = L_p / 2``, ``J_p = m_p L_p^2 / 12`` and
    ``J_arm = J_m + J_h + m_r L_r^2 / 12``.  The arm term follows Quanser's file
    (``Jr = Mr*Lr^2/12``, though a uniform rod about its end would have
    ``m_r L_r^2 / 3``): with the larger value the PD balance loop recorded in
    ``../shared/data/qube_servo2_closed_loop`` is unstable in the model, with
    Quanser's it is stable, as the real loop was.
``qube_servo2_identified``
    ``qube_servo2`` with the values identified on the real QUBE's recordings
    (``configs/identify_qube_servo2.yaml`` on
    ``../shared/data/qube_servo2_closed_loop``, ``k_m`` and ``k_t`` fixed at the
    maker's 0.042): ``R_m = 7.80 +- 0.12 ohm``, ``J_arm = 1.239e-4 +- 2.6e-6``,
    ``J_p = 2.927e-5 +- 1.9e-7 kg m^2``, ``B_p = 5.65e-5 +- 3.9e-6 N m s/rad``
    (a tenth of the maker's ``D_p``), ``B_r = 0`` (at its bound; the back-e.m.f.
    damping ``k_m^2 / R_m`` remains).

Identifiability
---------------
From ``V`` to ``(theta, alpha)`` only these combinations are seen: the voltage
gain ``eta_g eta_m K_g k_t / R_m``, the back-e.m.f. damping ``eta_g eta_m K_g^2
k_t k_m / R_m``, and ``J_arm + m_p r^2``, ``m_p l_p^2``, ``m_p l_p r``,
``J_p + m_p l_p^2``, ``m_p l_p``, ``B_r``, ``B_p`` (up to one common scale of all
of them).  The separate factors are kept because the sources quote them; fix
some (``K_g``, ``eta_m``, ``r``, ``m_p``) when identifying.

Note on the QUBE recordings: their ``alpha`` is also 0 upright, but counts the
other way (the recorded PD loop only balances the model with ``alpha`` mirrored:
``alpha_data = -alpha``, or equivalently ``theta`` and ``V`` both mirrored).
"""

from __future__ import annotations

import math

import casadi as ca

from pendid.models.base import ModelBuilder, PlantModel

__all__ = ["build", "GRAVITY", "QUBE_SERVO2", "QUBE_SERVO2_IDENTIFIED"]

GRAVITY = 9.81
"""Gravitational acceleration in m/s^2 (seed 003 Matlab listing ``g = 9.81``; seed 002 Table 5.8)."""

_S003 = "seed 003 Part VI Matlab listing (function furuta)"
_S002_NOM = "seed 002 Table 5.8"
_S002_ID = "seed 002 Table 2.1 (identified)"
_QUBE_FILE = "Quanser QUBE-Servo 2 courseware qube2_rotpen_param.m"
_QUBE_TABLE = "Quanser QUBE-Servo 2 system parameters (motor Jm, hub Jh)"

QUBE_SERVO2 = {
    "Rm": 8.4,  # ohm, terminal resistance
    "kt": 0.042,  # N m/A, current-torque constant
    "km": 0.042,  # V s/rad, back-emf constant
    "Jm": 4.0e-6,  # kg m^2, rotor inertia
    "Jh": 0.6e-6,  # kg m^2, module attachment hub inertia
    "mr": 0.095,  # kg, rotary arm mass
    "Lr": 0.085,  # m, rotary arm length (pivot to end of metal rod)
    "Dr": 0.0015,  # N m s/rad, arm equivalent viscous damping
    "mp": 0.024,  # kg, pendulum link mass
    "Lp": 0.129,  # m, pendulum link length
    "Dp": 0.0005,  # N m s/rad, pendulum equivalent viscous damping
}
"""The maker's published QUBE-Servo 2 values (SI units) that the ``qube_servo2`` preset maps."""


_QUBE_ID = (
    "pendid identify configs/identify_qube_servo2.yaml on shared/data/qube_servo2_closed_loop "
    "(real QUBE-Servo 2, closed-loop balancing runs; gauss_newton, fit 84-94 %)"
)
QUBE_SERVO2_IDENTIFIED = {
    "Rm": 7.80,  # ohm (std 0.12; strongly correlated with Jarm, -0.965)
    "Jarm": 1.239e-4,  # kg m^2 (std 2.6e-6)
    "Jp": 2.927e-5,  # kg m^2 (std 1.9e-7)
    "Bp": 5.65e-5,  # N m s/rad (std 3.9e-6)
    "Br": 0.0,  # N m s/rad: at its lower bound (the data push it past 0)
}
"""The QUBE-Servo 2 values identified on the real rig's recordings (``qube_servo2_identified`` preset)."""


def _qube_preset() -> dict[str, float]:
    q = QUBE_SERVO2
    return {
        "Rm": q["Rm"],
        "kt": q["kt"],
        "km": q["km"],
        "Kg": 1.0,
        "eta_g": 1.0,
        "eta_m": 1.0,
        "mp": q["mp"],
        "lp": q["Lp"] / 2.0,
        "r": q["Lr"],
        "Jp": q["mp"] * q["Lp"] ** 2 / 12.0,
        "Jarm": q["Jm"] + q["Jh"] + q["mr"] * q["Lr"] ** 2 / 12.0,
        "Br": q["Dr"],
        "Bp": q["Dp"],
    }


def build() -> PlantModel:
    """Build the base model of the rotary inverted (Furuta) pendulum.

    Returns
    -------
    PlantModel
        States ``[theta, alpha, theta_dot, alpha_dot]`` (rad, rad, rad/s, rad/s;
        ``alpha = 0`` upright), input ``V`` (V), outputs ``theta``, ``alpha``
        (rad), joints ``arm`` and ``pendulum`` (N m), equilibria ``down`` and
        ``upright``, presets ``srv02_seed003`` (default),
        ``srv02_seed002_nominal``, ``srv02_seed002_identified``, ``qube_servo2``,
        ``qube_servo2_identified``.
    """
    b = ModelBuilder(
        "furuta",
        "rotary inverted (Furuta) pendulum driven by a geared DC motor, viscous damping on both joints",
    )
    theta = b.state("theta", "rad", "arm angle, counter-clockwise seen from above")
    alpha = b.state("alpha", "rad", "pendulum angle, 0 upright, pi hanging down")
    theta_dot = b.state("theta_dot", "rad/s", "arm angular velocity")
    alpha_dot = b.state("alpha_dot", "rad/s", "pendulum angular velocity")
    V = b.input("V", "V", "motor voltage")

    # Nominal values are seed 003's (the default preset).
    Rm = b.parameter("Rm", 2.6, 0.1, 50.0, "ohm", f"{_S003}: Rm = 2.6", "motor armature resistance", kind="positive")
    kt = b.parameter(
        "kt", 7.68e-3, 1e-3, 0.2, "N m/A", f"{_S003}: Kt = 7.68e-3", "motor current-torque constant", kind="positive"
    )
    km = b.parameter(
        "km", 7.68e-3, 0.0, 0.2, "V s/rad", f"{_S003}: Km = 7.68e-3", "motor back-e.m.f. constant", kind="nonnegative"
    )
    Kg = b.parameter(
        "Kg", 70.0, 1.0, 200.0, "1", f"{_S003}: Kg = 70", "gearbox ratio (1: direct drive)", kind="positive"
    )
    eta_g = b.parameter("eta_g", 0.9, 0.1, 1.0, "1", f"{_S003}: Eg = 0.9", "gearbox efficiency", kind="fraction")
    eta_m = b.parameter("eta_m", 0.69, 0.1, 1.0, "1", f"{_S003}: Em = 0.69", "motor efficiency", kind="fraction")
    mp = b.parameter("mp", 0.127, 1e-3, 2.0, "kg", f"{_S003}: mp = 0.127", "pendulum mass", kind="positive")
    lp = b.parameter(
        "lp", 0.1556, 1e-3, 0.5, "m", f"{_S003}: lp = 0.1556", "distance from pendulum pivot to its centre of mass",
        kind="positive"
    )
    r = b.parameter(
        "r", 0.2159, 0.01, 0.5, "m", f"{_S003}: r = 0.2159", "arm length, motor axis to pendulum pivot", kind="positive"
    )
    Jp = b.parameter(
        "Jp", 0.0012, 1e-7, 0.05, "kg m^2", f"{_S003}: Jp = 0.0012", "pendulum inertia about its centre of mass",
        kind="positive"
    )
    Jarm = b.parameter(
        "Jarm", 0.002, 1e-6, 0.05, "kg m^2", f"{_S003}: Jarm = 0.002", "arm inertia about the motor axis",
        kind="positive"
    )
    Br = b.parameter(
        "Br", 0.0024, 0.0, 0.1, "N m s/rad", f"{_S003}: Barm = 0.0024", "viscous damping of the arm joint",
        kind="nonnegative"
    )
    Bp = b.parameter(
        "Bp", 0.0024, 0.0, 0.05, "N m s/rad", f"{_S003}: Bp = 0.0024", "viscous damping of the pendulum joint",
        kind="nonnegative"
    )
    tau_arm = b.joint(
        "arm", position="theta", velocity="theta_dot", unit="N m", description="arm about the vertical motor axis"
    )
    tau_pendulum = b.joint(
        "pendulum", position="alpha", velocity="alpha_dot", unit="N m", description="pendulum about the arm axis"
    )

    g = GRAVITY
    sa = ca.sin(alpha)
    ca_ = ca.cos(alpha)
    # Mass matrix D (seed 003 Part II section 2 with alpha_003 = alpha - pi; seed 002 eqs. 1.13-1.14).
    D11 = Jarm + mp * r**2 + mp * lp**2 * sa**2
    D12 = -mp * lp * r * ca_
    D22 = Jp + mp * lp**2
    # Motor torque at the arm (seed 002 eq. 1.15; seed 003 Part II section 1).
    tau_m = eta_g * Kg * eta_m * kt * (V - Kg * km * theta_dot) / Rm
    # Right-hand sides: generalised forces minus Coriolis/centrifugal and gravity terms.
    h1 = (
        tau_m
        - Br * theta_dot
        + tau_arm
        - 2.0 * mp * lp**2 * sa * ca_ * theta_dot * alpha_dot
        - mp * lp * r * sa * alpha_dot**2
    )
    h2 = -Bp * alpha_dot + tau_pendulum + mp * lp**2 * sa * ca_ * theta_dot**2 + mp * g * lp * sa
    det = D11 * D22 - D12**2
    b.ode(
        theta=theta_dot,
        alpha=alpha_dot,
        theta_dot=(D22 * h1 - D12 * h2) / det,
        alpha_dot=(D11 * h2 - D12 * h1) / det,
    )
    b.output("theta", theta, "rad", "arm angle (motor encoder)")
    b.output("alpha", alpha, "rad", "pendulum angle (pendulum encoder), 0 upright")

    kinetic = 0.5 * (D11 * theta_dot**2 + 2.0 * D12 * theta_dot * alpha_dot + D22 * alpha_dot**2)
    potential = mp * g * lp * (1.0 + ca_)  # seed 002 eq. 5.3
    b.energy(kinetic + potential, conservative={"Br": 0.0, "Bp": 0.0, "km": 0.0})

    b.equilibrium("down", x=[0.0, math.pi, 0.0, 0.0], u=[0.0], description="pendulum hanging down at rest")
    b.equilibrium("upright", x=[0.0, 0.0, 0.0, 0.0], u=[0.0], description="pendulum upright at rest (unstable)")

    b.preset(
        "srv02_seed003",
        {
            "Rm": 2.6,
            "kt": 7.68e-3,
            "km": 7.68e-3,
            "Kg": 70.0,
            "eta_g": 0.9,
            "eta_m": 0.69,
            "mp": 0.127,
            "lp": 0.1556,
            "r": 0.2159,
            "Jp": 0.0012,
            "Jarm": 0.002,
            "Br": 0.0024,
            "Bp": 0.0024,
        },
        source=f"{_S003}: SRV02 with rotary pendulum",
        default=True,
    )
    nominal_002 = {
        "Rm": 2.6,
        "kt": 7.68e-3,
        "km": 7.68e-3,
        "Kg": 70.0,
        "eta_g": 0.90,
        "eta_m": 0.69,
        "mp": 0.127,
        "lp": 0.156,
        "r": 0.216,
        "Jp": 1.2e-3,  # printed 1.2e-2; see the module docstring
        "Jarm": 9.98e-4,
        "Br": 0.0024,
        "Bp": 0.0024,
    }
    b.preset(
        "srv02_seed002_nominal",
        nominal_002,
        source=f"{_S002_NOM} nominal values (Jp printed 1.2e-2, read as 1.2e-3: bounds eq. A1, Table 2.4)",
    )
    b.preset(
        "srv02_seed002_identified",
        {
            **nominal_002,
            "Jarm": 1e-4,
            "Jp": 8e-4,
            "lp": 2.92e-2,
            "Br": 2.1e-3,
            "Bp": 4e-4,
            "eta_g": 0.9339,
            "eta_m": 0.7077,
            "kt": 7.4e-3,
            "km": 8.5e-3,
            "Rm": 2.3834,
        },
        source=f"{_S002_ID}; mp, r, Kg from {_S002_NOM}",
    )
    b.preset(
        "qube_servo2",
        _qube_preset(),
        source=f"{_QUBE_FILE} (Rm, kt, km, Mr, Lr, Dr, Mp, Lp, Dp; Jr = Mr Lr^2/12, Jp = Mp Lp^2/12) "
        f"and {_QUBE_TABLE}; direct drive Kg = 1, eta = 1; lp = Lp/2, Jarm = Jm + Jh + Mr Lr^2/12",
    )
    b.preset(
        "qube_servo2_identified",
        {**_qube_preset(), **QUBE_SERVO2_IDENTIFIED},
        source=f"{_QUBE_ID}: Rm 7.80 +- 0.12 ohm, Jarm 1.239e-4 +- 2.6e-6 kg m^2, Jp 2.927e-5 +- 1.9e-7 kg m^2, "
        "Bp 5.65e-5 +- 3.9e-6 N m s/rad, Br 0 (at its bound); the rest (km, kt fixed) the qube_servo2 preset's",
    )
    return b.build()
