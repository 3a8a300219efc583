"""Viscous friction on a joint: a force proportional to the velocity, opposing it.

Physics
-------
Lubricated bearings, eddy currents and air drag give ``F = -B v``, ``v`` the
joint velocity (the ``B_r``, ``B_p`` terms of seed 002 eq. 1.28).  A rig whose
base model already has such a term on the joint (Furuta ``Br``/``Bp``,
cartpole ``M_fric``/``J_fric``, simple pendulum ``Fv``) gets a second,
redundant coefficient: fit only one of the two.

Smooth form
-----------
The force is already smooth (linear in ``v`` and ``B``); no approximation.

Neutral value ``B = 0``: the added force is ``-0 * v = 0`` exactly.

Bounds ``[0, max(0.5 N m s/rad or 50 N s/m, 2 F / v)]``, ``F`` the joint's
force scale and ``v`` its recorded speed (at least 0.1; 1 without data), see
:mod:`pendid.effects.scale`.
"""

from __future__ import annotations

import numpy as np

from pendid.effects.base import SOURCE, Effect, Extension, add_joint_force, joint_kind
from pendid.effects.scale import MIN_SPEED, scale_of, scaled_upper
from pendid.models.base import Parameter, PlantModel

__all__ = ["ViscousFriction"]

_UPPER = {"revolute": 0.5, "prismatic": 50.0}  # N m s/rad, N s/m


class ViscousFriction(Effect):
    """``viscous_friction:<joint>``: adds ``B_<joint>`` (N m s/rad or N s/m), neutral 0."""

    kind = "viscous_friction"
    target_type = "joint"
    sentence = (
        "Lubricated bearings and drag oppose the joint's motion with a force proportional to its "
        "velocity, so free oscillations decay exponentially."
    )
    smooth_form = "F = -B v, v the joint velocity (already smooth)"

    def parameter_names(self, target):
        return (f"B_{target}",)

    def parameters(self, model: PlantModel, target):
        jk = joint_kind(model, target)
        js = scale_of(model).joints[target]
        speed = max(js.velocity, MIN_SPEED) if np.isfinite(js.velocity) else 1.0
        return (
            Parameter(
                f"B_{target}",
                0.0,
                0.0,
                scaled_upper(_UPPER[jk.name], js.force / speed),
                f"{jk.force_unit} s/{jk.position_unit}",
                SOURCE,
                f"viscous friction coefficient on joint {target}",
            ),
        )

    def apply(self, model: PlantModel, target) -> PlantModel:
        ext = Extension(model, self.parameters(model, target))
        B = ext[f"B_{target}"]
        force = -B * model.joint_velocity(target)
        return ext.build(
            self.full_name(target),
            xdot=add_joint_force(model, target, force),
            conservative={f"B_{target}": 0.0},
        )
