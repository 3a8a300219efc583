"""Input dead zone: inputs smaller than a width ``d`` produce no effect.

Physics
-------
A motor with static friction in its brushes and gears, or a drive with a
minimum command, does not move until the input exceeds ``d``; above it acts
as ``u - d sign(u)`` (the classical dead-zone operator
``DZ(u) = u - clamp(u, -d, d)``).

Smooth form
-----------
``clamp(u, -d, d)`` is replaced by the smooth clamp ``u d / (u^4 + d^4 + eps^4)^(1/4)``::

    u_eff = u - u d / (u^4 + d^4 + eps^4)^(1/4)

with the fixed sharpness exponent ``4`` and ``eps = 1e-6`` (unit of the
input), which only keeps ``0 / 0`` away at ``u = d = 0``.  The hard operator
has kinks at ``|u| = d`` and a Jacobian in ``d`` that jumps; the smooth one is
differentiable in ``u`` and ``d``.  It gives ``u_eff < 0.008 d`` for
``|u| < d/2``, ``0.16 d`` at ``|u| = d`` and tends to ``u - d sign(u)`` for
``|u| >> d`` (``1.016 d`` at ``2 d``).  Unlike saturation, the Jacobian in
``d`` at ``d = 0`` is ``-u / |u|``, non-zero: Gauss-Newton can start at the
neutral value.

Neutral value ``d = 0``: the subtracted term is ``u * 0 / (...) = 0`` exactly
(the denominator is at least ``eps > 0``), so ``u_eff = u`` exactly.
"""

from __future__ import annotations

import dataclasses

from pendid.effects.base import SOURCE, InputEffect
from pendid.models.base import Parameter

__all__ = ["InputDeadzone"]

EPS = 1e-6
"""Guard of the smooth clamp against ``0 / 0`` at ``u = d = 0``, unit of the input."""
D_UPPER = 1.0
"""Upper bound of the dead-zone width, unit of the input (1 V, 1 N m, 1 m/s, or 1 for a normalised command)."""


class InputDeadzone(InputEffect):
    """``input_deadzone[:<input>]``: adds ``u_dz`` (dead-zone width, neutral 0).

    Upper bound ``max(1, U / 2)`` in the input's unit, ``U`` the largest recorded input.
    """

    kind = "input_deadzone"
    prefix = "u_dz"
    sentence = (
        "Inputs smaller than the dead-zone width u_dz do not move the plant, and larger ones act "
        "reduced by u_dz, as with a motor that needs a minimum command to overcome its internal friction."
    )
    smooth_form = f"u_eff = u - u d / (u^4 + d^4 + {EPS:g}^4)^(1/4)"

    def parameter(self, pname, input_name, unit):
        return Parameter(
            pname, 0.0, 0.0, D_UPPER, unit, SOURCE, f"dead-zone half-width of input {input_name}"
        )

    def scaled(self, q, size):
        if not 0.5 * size > D_UPPER:
            return q
        return dataclasses.replace(q, upper=0.5 * float(size))

    def transform(self, u, q):
        return u - u * q / (u**4 + q**4 + EPS**4) ** 0.25
