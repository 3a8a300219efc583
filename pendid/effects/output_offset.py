"""Output offset: a sensor reads the model output plus a constant.

Physics
-------
An encoder counts from wherever it was at power-up: seed 002 §1.4.2 adds an
offset of ``pi`` to the pendulum angle because the rig starts hanging down;
a cart's zero may be off-centre.  ``y_meas = y + c``.

Smooth form
-----------
Linear; no approximation.  Later output effects act on the offset output.

Neutral value ``c = 0``: ``y + 0 = y`` exactly.  Bounds ``+-2 pi`` for an
angle, ``+-2`` m for a position, ``+-10`` in the output's unit otherwise, or
the largest recorded magnitude of the output when that is larger.
"""

from __future__ import annotations

import dataclasses
import math

from pendid.effects.base import SOURCE, OutputEffect
from pendid.models.base import Parameter

__all__ = ["OutputOffset"]

_BOUND = {"rad": 2 * math.pi, "m": 2.0}
_DEFAULT_BOUND = 10.0


class OutputOffset(OutputEffect):
    """``output_offset:<output>``: adds ``y_offset_<output>`` (unit of the output, neutral 0)."""

    kind = "output_offset"
    prefix = "y_offset"
    sentence = (
        "The sensor's zero differs from the model's, so the recorded output is the model output plus "
        "a constant offset (e.g. an encoder that starts counting with the pendulum hanging down)."
    )
    smooth_form = "y_meas = y + c (already smooth)"

    def parameter(self, pname, output_name, unit):
        bound = _BOUND.get(unit, _DEFAULT_BOUND)
        return Parameter(pname, 0.0, -bound, bound, unit, SOURCE, f"offset added to output {output_name}")

    def scaled(self, q, size):
        if not size > q.upper:
            return q
        return dataclasses.replace(q, lower=-float(size), upper=float(size))

    def transform(self, y, q):
        return y + q
