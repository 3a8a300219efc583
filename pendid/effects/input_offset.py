"""Input offset: the plant sees the recorded input plus a constant.

Physics
-------
An amplifier or a torque sensor with a zero error, a current loop with a bias,
or a constant load the model lacks acting through the actuator:
``u_eff = u + c``.  The DFKI simple-pendulum lab (``../shared/data/
dfki_simple_pendulum``) identifies such a torque offset, -0.076 N m, beside
its Coulomb friction.

Smooth form
-----------
Linear in ``u`` and ``c``; no approximation.

Neutral value ``c = 0``: ``u + 0 = u`` exactly.  Bounds ``+-max(10, U)`` in
the input's unit (V, N m, N, m/s), ``U`` the largest recorded input: far
beyond any zero error, so a bound is never what stops the fit.
"""

from __future__ import annotations

import dataclasses

from pendid.effects.base import SOURCE, InputEffect
from pendid.models.base import Parameter

__all__ = ["InputOffset"]

_BOUND = 10.0


class InputOffset(InputEffect):
    """``input_offset[:<input>]``: adds ``u_offset`` (unit of the input, neutral 0)."""

    kind = "input_offset"
    prefix = "u_offset"
    sentence = (
        "The actuator delivers the recorded input plus a constant, as with an amplifier or torque "
        "sensor whose zero is off."
    )
    smooth_form = "u_eff = u + c (already smooth)"

    def parameter(self, pname, input_name, unit):
        return Parameter(pname, 0.0, -_BOUND, _BOUND, unit or "1", SOURCE, f"offset added to input {input_name}")

    def scaled(self, q, size):
        if not size > _BOUND:
            return q
        return dataclasses.replace(q, lower=-float(size), upper=float(size))

    def transform(self, u, q):
        return u + q
