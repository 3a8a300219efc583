"""Input saturation: the actuator cannot deliver more than a limit ``u_max``.

Physics
-------
An amplifier's supply rails or a drive's current limit clip the input the
plant sees to ``[-u_max, u_max]`` (the Quanser VoltPAQ limits the motor
voltage, seed 003; the DFKI pendulum's torque is limited).

Smooth form
-----------
The parameter is the *inverse* limit ``c = 1 / u_max`` (``u_sat_inv``, in
1/unit of the input), and the clamp is the smooth, odd, monotone map::

    u_eff = u / (1 + (c u)^4)^(1/4)

(sharpness exponent ``4`` fixed).  A hard clamp ``min(max(u, -L), L)`` has a
kinked input map and a Jacobian in ``L`` that is zero or one, which
Gauss-Newton handles badly; this form is smooth in ``u`` and ``c``.  It gives
``u_eff = 0.84 u_max`` at ``u = u_max``, ``0.984 u_max`` at ``2 u_max``, and
deviates from ``u`` by less than ``(c u)^4 / 4`` relative below the limit
(``1.6e-3`` at half the limit).

Neutral value ``c = 0`` (no saturation, ``u_max = inf``), exactly:
``(0 u)^4 = 0``, ``(1 + 0)^(1/4) = 1`` and ``u / 1 = u`` in floating point.
Using the inverse is what makes exact neutrality possible: a limit parameter
would need ``u_max = inf``.  Note that at ``c = 0`` the Jacobian in ``c`` is
zero (a limit far above the inputs has no first-order effect): start an
identification of ``c`` at a limit inside the range of the recorded input,
e.g. ``c = 1 / (0.8 max|u|)``.
"""

from __future__ import annotations


from pendid.effects.base import SOURCE, InputEffect, inverse_unit
from pendid.models.base import Parameter

__all__ = ["InputSaturation"]

SHARPNESS = 4
"""Exponent ``n`` of the smooth clamp ``u / (1 + (c u)^n)^(1/n)``."""
C_UPPER = 20.0
"""Upper bound of ``c = 1 / u_max``: limits down to 0.05 in the input's unit."""


class InputSaturation(InputEffect):
    """``input_saturation[:<input>]``: adds ``u_sat_inv`` = 1 / u_max (neutral 0: no limit)."""

    kind = "input_saturation"
    prefix = "u_sat_inv"
    sentence = (
        "The actuator saturates: the plant never receives more than u_max = 1 / u_sat_inv in magnitude, "
        "however large the commanded input."
    )
    smooth_form = f"u_eff = u / (1 + (c u)^{SHARPNESS})^(1/{SHARPNESS}), c = 1 / u_max"

    def parameter(self, pname, input_name, unit):
        return Parameter(
            pname,
            0.0,
            0.0,
            C_UPPER,
            inverse_unit(unit),
            SOURCE,
            f"inverse saturation limit 1 / u_max of input {input_name} (0: no saturation)",
        )

    def transform(self, u, q):
        cu2 = (q * u) ** 2
        return u / (1 + cu2 ** (SHARPNESS // 2)) ** (1.0 / SHARPNESS)
