"""A spring on a joint: a restoring force towards a rest position (a cable, a preload).

Physics
-------
Seed 002 §2.1.1: "The cable powering and transmitting the encoder signal on
the pendulum joint may introduce minor and unmodeled oscillations."  A cable
bent between the arm and the pendulum acts as a torsional spring:
``F = -k (q - q_rest)``, ``q`` the joint position, ``q_rest`` where the cable
is relaxed.  It raises the oscillation frequency about a stable equilibrium
(``omega^2 = (m g l + k) / J`` for a pendulum) and shifts equilibria towards
``q_rest``.

Smooth form
-----------
The force is already smooth (linear in ``q``); no approximation.  The spring
stores ``k (q - q_rest)^2 / 2``, which is added to the model's energy so that
energy conservation checks still hold with a spring.

Neutral value ``k = 0``: the added force and energy are exactly 0 for any
``q_rest`` (neutral ``0``; ``q_rest`` is not identifiable while ``k = 0``).
The rest position is relative to the joint's own zero (on seed 002's
Furuta pendulum the hanging position is ``alpha = pi``).

Bounds: ``k`` in ``[0, max(2 N m/rad or 200 N/m, 2 F / d)]``, ``F`` the
joint's force scale and ``d`` half its recorded travel (at least 0.1; 1
without data); ``q_rest`` within ``+-2 pi`` rad, or ``+-max(2, 2 d)`` m (see
:mod:`pendid.effects.scale`).
"""

from __future__ import annotations

import math

from pendid.effects.base import SOURCE, Effect, Extension, add_joint_force, joint_kind
from pendid.effects.scale import MIN_TRAVEL, scale_of, scaled_upper
from pendid.models.base import Parameter, PlantModel

__all__ = ["Spring"]

_K_UPPER = {"revolute": 2.0, "prismatic": 200.0}  # N m/rad, N/m
_REST_BOUND = {"revolute": 2 * math.pi, "prismatic": 2.0}  # rad, m


class Spring(Effect):
    """``spring:<joint>``: adds ``k_spring_<joint>`` (neutral 0) and ``q_rest_<joint>`` (neutral 0)."""

    kind = "spring"
    target_type = "joint"
    sentence = (
        "A cable or spring on the joint pulls it back towards a rest position with a force proportional "
        "to the displacement, raising the oscillation frequency."
    )
    smooth_form = "F = -k (q - q_rest), q the joint position (already smooth); energy + k (q - q_rest)^2 / 2"

    def parameter_names(self, target):
        return (f"k_spring_{target}", f"q_rest_{target}")

    def parameters(self, model: PlantModel, target):
        jk = joint_kind(model, target)
        js = scale_of(model).joints[target]
        travel = max(js.travel, MIN_TRAVEL) if math.isfinite(js.travel) else 1.0
        rest = _REST_BOUND[jk.name]
        if jk.name == "prismatic" and math.isfinite(js.travel):
            rest = max(rest, 2 * js.travel)
        return (
            Parameter(
                f"k_spring_{target}",
                0.0,
                0.0,
                scaled_upper(_K_UPPER[jk.name], js.force / travel),
                f"{jk.force_unit}/{jk.position_unit}",
                SOURCE,
                f"stiffness of a spring or cable on joint {target}",
            ),
            Parameter(
                f"q_rest_{target}",
                0.0,
                -rest,
                rest,
                jk.position_unit,
                SOURCE,
                f"position of joint {target} at which the spring is relaxed",
            ),
        )

    def apply(self, model: PlantModel, target) -> PlantModel:
        ext = Extension(model, self.parameters(model, target))
        k = ext[f"k_spring_{target}"]
        rest = ext[f"q_rest_{target}"]
        stretch = model.joint_position(target) - rest
        changes = {"xdot": add_joint_force(model, target, -k * stretch)}
        if model.energy is not None:
            changes["energy"] = model.energy + 0.5 * k * stretch**2
        return ext.build(self.full_name(target), **changes)
