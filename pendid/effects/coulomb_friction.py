"""Coulomb friction on a joint: a force of constant size opposing the motion.

Physics
-------
Dry (Coulomb) friction in a bearing, gearbox or on a cart's track:
``F = -Fc sign(v)``, ``v`` the joint velocity.  Seed 002 §2.1.1 blames
unmodelled friction in the gears for the premature stop of the arm rotation.

Smooth form
-----------
``F = -Fc tanh(v / v_eps)``, ``v_eps`` the parameter ``v_eps_Fc_<joint>``
(nominal :data:`~pendid.effects.base.VELOCITY_SMOOTHING` ``= 0.01`` rad/s,
m/s on a prismatic joint; fixed unless freed).  ``sign(v)`` jumps at
``v = 0``: the right-hand side would be discontinuous, RK4 would lose its
order at every velocity reversal and the simulated run would not be
differentiable in the parameters, which Gauss-Newton needs.  ``tanh`` is
smooth, and ``v_eps`` is small against the speeds of a swinging rig (the
force is within 4 % of ``Fc`` above ``2 v_eps``) and large enough to keep
the ODE non-stiff (see ``VELOCITY_SMOOTHING``).  Consequence: under a steady
torque ``T < Fc`` the body creeps at ``v = v_eps artanh(T / Fc)`` instead of
sticking.  A rig whose friction changes sign over a wider band of speeds
(a compliant gear, a lubricated bearing) is a larger ``v_eps``: fixed at
0.01, the fit biases ``Fc`` and lets the geometry absorb the difference, so
a config may free it (``parameters.v_eps_Fc_<joint>.free``) and
``pendid diagnose`` refits it when the data determine it
(``diagnose.friction_width``).  Bounds of ``v_eps``:
:data:`~pendid.effects.base.SMOOTHING_BOUNDS`.

Neutral value ``Fc = 0``: the added force is ``-0 * tanh(...) = 0`` exactly.

Bounds ``[0, max(0.5 N m or 20 N, 2 F)]``, ``F`` the joint's force scale
(:mod:`pendid.effects.scale`: the input's range times its gain onto the joint,
the gravity moment or the moving mass's weight).
"""

from __future__ import annotations

import casadi as ca

from pendid.effects.base import (
    SOURCE,
    Effect,
    Extension,
    add_joint_force,
    joint_kind,
    smoothing_parameter,
)
from pendid.effects.scale import scale_of, scaled_upper
from pendid.models.base import Parameter, PlantModel

__all__ = ["CoulombFriction"]

_UPPER = {"revolute": 0.5, "prismatic": 20.0}  # N m, N: the floor, well above bench-top rigs' dry friction


class CoulombFriction(Effect):
    """``coulomb_friction:<joint>``: adds ``Fc_<joint>`` (N m or N, neutral 0) and its width ``v_eps_Fc_<joint>``."""

    kind = "coulomb_friction"
    target_type = "joint"
    sentence = (
        "Dry friction in the joint's bearing, gears or track opposes the motion with a force of "
        "constant size Fc, which stops the motion earlier than viscous damping would."
    )
    smooth_form = "F = -Fc tanh(v / v_eps), v the joint velocity, v_eps = 0.01 unless freed"

    def parameter_names(self, target):
        return (f"Fc_{target}", f"v_eps_Fc_{target}")

    def smoothing_names(self, target):
        return (f"v_eps_Fc_{target}",)

    def parameters(self, model: PlantModel, target):
        jk = joint_kind(model, target)
        return (
            Parameter(
                f"Fc_{target}",
                0.0,
                0.0,
                scaled_upper(_UPPER[jk.name], scale_of(model).joints[target].force),
                jk.force_unit,
                SOURCE,
                f"Coulomb (dry) friction force on joint {target}",
            ),
            smoothing_parameter(f"v_eps_Fc_{target}", target, jk.velocity_unit, f"Fc_{target}"),
        )

    def apply(self, model: PlantModel, target) -> PlantModel:
        ext = Extension(model, self.parameters(model, target))
        Fc = ext[f"Fc_{target}"]
        v = model.joint_velocity(target)
        force = -Fc * ca.tanh(v / ext[f"v_eps_Fc_{target}"])
        return ext.build(
            self.full_name(target),
            xdot=add_joint_force(model, target, force),
            conservative={f"Fc_{target}": 0.0},
        )

