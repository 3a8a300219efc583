"""True-plant effects of the virtual lab that the effect library does not have.

They exist so that a recording can carry a cause ``pendid diagnose`` was not
told about (issue 15: find the force the model lacks even when it was not
foreseen).  They are named like library effects in a config's
``record.truth.effects`` (``{name: quadratic_drag:pendulum, values: {Cd_pendulum:
0.02}}``) and follow :mod:`pendid.effects.base`, but
:func:`pendid.effects.apply_effects` refuses them outside the lab's true
plant (``lab_only``), and no library search ever proposes them
(:meth:`applies_to` is empty).

``quadratic_drag:<joint>``
    Air or fluid drag on a body moving fast: ``F = -Cd v |v|``, ``Cd >= 0``
    (N m s^2/rad^2, N s^2/m^2).
``angle_torque:<joint>``
    A torque sinusoidal in the joint angle, as gravity on a slightly tilted
    axis or a cable pulling to one side gives: ``F = -A sin(q - q0)``
    (``A`` N m, ``q0`` rad; with ``A > 0`` it pulls towards ``q0``).
``hardening_cable:<joint>``
    A cable that stiffens as it winds up: ``F = -k3 q^3`` (N m/rad^3), no
    force at ``q = 0``, and hardly any near it.

Neutral values are 0 (no force).  None needs smoothing: ``v |v|`` has a
continuous derivative, the others are smooth.
"""

from __future__ import annotations

import casadi as ca

from pendid.effects.base import Effect, Extension, add_joint_force, joint_kind
from pendid.models.base import Parameter, PlantModel

__all__ = ["LAB_EFFECTS", "QuadraticDrag", "AngleTorque", "HardeningCable"]

LAB_SOURCE = "virtual lab true plant"


class _LabJointEffect(Effect):
    """A joint effect of the lab's true plant only (never searched, refused in a model to fit)."""

    target_type = "joint"
    lab_only = True

    def applies_to(self, model: PlantModel) -> list[str | None]:
        return []


class QuadraticDrag(_LabJointEffect):
    """``quadratic_drag:<joint>``: ``F = -Cd_<joint> v |v|``."""

    kind = "quadratic_drag"
    sentence = "Air or fluid drag opposes the motion with a force growing with the square of the speed."
    smooth_form = "F = -Cd v |v| (continuously differentiable as it stands)"

    def parameter_names(self, target):
        return (f"Cd_{target}",)

    def parameters(self, model: PlantModel, target):
        jk = joint_kind(model, target)
        return (Parameter(f"Cd_{target}", 0.0, 0.0, 1e3, f"{jk.force_unit}/({jk.velocity_unit})^2", LAB_SOURCE,
                          f"quadratic drag coefficient on joint {target}", kind="nonnegative"),)

    def apply(self, model: PlantModel, target) -> PlantModel:
        ext = Extension(model, self.parameters(model, target))
        v = model.joint_velocity(target)
        force = -ext[f"Cd_{target}"] * v * ca.fabs(v)
        return ext.build(self.full_name(target), xdot=add_joint_force(model, target, force),
                         conservative={f"Cd_{target}": 0.0})


class AngleTorque(_LabJointEffect):
    """``angle_torque:<joint>``: ``F = -A_<joint> sin(q - q0_<joint>)``."""

    kind = "angle_torque"
    sentence = "A torque sinusoidal in the joint angle (gravity on a tilted axis, a cable pulling to one side)."
    smooth_form = "F = -A sin(q - q0) (smooth)"

    def parameter_names(self, target):
        return (f"A_{target}", f"q0_{target}")

    def parameters(self, model: PlantModel, target):
        jk = joint_kind(model, target)
        return (
            Parameter(f"A_{target}", 0.0, -1e3, 1e3, jk.force_unit, LAB_SOURCE,
                      f"amplitude of the angle-dependent torque on joint {target}", kind="real"),
            Parameter(f"q0_{target}", 0.0, -10.0, 10.0, jk.position_unit, LAB_SOURCE,
                      f"angle towards which the torque on joint {target} pulls", kind="real"),
        )

    def apply(self, model: PlantModel, target) -> PlantModel:
        ext = Extension(model, self.parameters(model, target))
        force = -ext[f"A_{target}"] * ca.sin(model.joint_position(target) - ext[f"q0_{target}"])
        return ext.build(self.full_name(target), xdot=add_joint_force(model, target, force))


class HardeningCable(_LabJointEffect):
    """``hardening_cable:<joint>``: ``F = -k3_<joint> q^3``."""

    kind = "hardening_cable"
    sentence = "A cable that stiffens as it winds up pulls the joint back with a force cubic in the angle."
    smooth_form = "F = -k3 q^3 (smooth)"

    def parameter_names(self, target):
        return (f"k3_{target}",)

    def parameters(self, model: PlantModel, target):
        jk = joint_kind(model, target)
        return (Parameter(f"k3_{target}", 0.0, 0.0, 1e3, f"{jk.force_unit}/{jk.position_unit}^3", LAB_SOURCE,
                          f"cubic stiffness of a cable on joint {target}", kind="nonnegative"),)

    def apply(self, model: PlantModel, target) -> PlantModel:
        ext = Extension(model, self.parameters(model, target))
        q = model.joint_position(target)
        changes = {"xdot": add_joint_force(model, target, -ext[f"k3_{target}"] * q**3)}
        if model.energy is not None:
            changes["energy"] = model.energy + 0.25 * ext[f"k3_{target}"] * q**4
        return ext.build(self.full_name(target), **changes)


#: kind -> effect, for :mod:`pendid.effects`'s lookup of names
LAB_EFFECTS: dict[str, Effect] = {e.kind: e for e in (QuadraticDrag(), AngleTorque(), HardeningCable())}
