"""Stiction on a joint: extra friction at low speed (Stribeck curve) that holds a body still.

Physics
-------
At rest a joint needs a breakaway force ``Fs`` larger than the Coulomb level
``Fc`` to start moving; once sliding, the friction drops towards ``Fc`` over a
Stribeck velocity ``vs``.  Seed 002 §2.1.1 ("unmodeled static friction
affecting the gears") and §2.1.2 blame this for the arm stopping early.  This
effect adds only the *excess* of static over Coulomb friction::

    F = -(Fs - Fc) exp(-(v / vs)^2) sign(v)

so ``coulomb_friction:<joint>`` + ``stiction:<joint>`` is the full Stribeck
curve ``-(Fc + (Fs - Fc) exp(-(v/vs)^2)) sign(v)``.  The parameter ``Fst_<joint>``
is ``Fs - Fc``.

Smooth form
-----------
``F = -Fst exp(-(v / vs)^2) tanh(v / v_eps)``, ``v_eps`` the parameter
``v_eps_Fst_<joint>`` (nominal :data:`~pendid.effects.base.VELOCITY_SMOOTHING`
``= 0.01`` rad/s or m/s, fixed unless freed, bounds
:data:`~pendid.effects.base.SMOOTHING_BOUNDS`): the sign is smoothed as in
:mod:`pendid.effects.coulomb_friction`, for the same reason (a
differentiable, non-stiff right-hand side for RK4 and Gauss-Newton).
``vs`` is bounded below by ``0.02`` (twice the default ``v_eps``) so that
the hump is not smoothed away.  A torque ``T`` below the peak of the curve
(about ``Fst`` for ``vs >> v_eps``) lets the body creep at
``v = v_eps artanh(T / Fst)`` (``0.0055`` rad/s at ``T = Fst / 2``): it
stays practically still.

Neutral value ``Fst = 0``: the added force is ``-0 * (...) = 0`` exactly, for
any ``vs`` (whose neutral value ``0.1`` is then irrelevant; ``vs`` is not
identifiable while ``Fst = 0``).

Bounds: ``Fst`` in ``[0, max(0.5 N m or 20 N, 2 F)]`` as Coulomb friction;
``vs`` in ``[0.02, max(2, v)]``, ``v`` the recorded speed of the joint
(:mod:`pendid.effects.scale`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from pendid.effects.base import (
    SOURCE,
    VELOCITY_SMOOTHING,
    Effect,
    Extension,
    add_joint_force,
    joint_kind,
    smoothing_parameter,
)
from pendid.effects.scale import scale_of, scaled_upper
from pendid.models.base import Parameter, PlantModel

__all__ = ["Stiction"]

_UPPER = {"revolute": 0.5, "prismatic": 20.0}  # N m, N
VS_NEUTRAL = 0.1
"""Neutral (start) Stribeck velocity, rad/s or m/s."""
VS_BOUNDS = (2 * VELOCITY_SMOOTHING, 2.0)
"""Bounds of the Stribeck velocity, rad/s or m/s."""


class Stiction(Effect):
    """``stiction:<joint>``: adds ``Fst_<joint>`` (``Fs - Fc``, neutral 0), ``vs_<joint>`` and the width ``v_eps_Fst_<joint>``."""

    kind = "stiction"
    target_type = "joint"
    sentence = (
        "Static friction in the joint exceeds the sliding friction by Fst below the Stribeck velocity vs, "
        "so a small force cannot start the body moving and a slowing body sticks early."
    )
    smooth_form = "F = -Fst exp(-(v / vs)^2) tanh(v / v_eps), v the joint velocity, v_eps = 0.01 unless freed"

    def parameter_names(self, target):
        return (f"Fst_{target}", f"vs_{target}", f"v_eps_Fst_{target}")

    def smoothing_names(self, target):
        return (f"v_eps_Fst_{target}",)

    def parameters(self, model: PlantModel, target):
        jk = joint_kind(model, target)
        js = scale_of(model).joints[target]
        vs_upper = max(VS_BOUNDS[1], js.velocity) if np.isfinite(js.velocity) else VS_BOUNDS[1]
        return (
            Parameter(
                f"Fst_{target}",
                0.0,
                0.0,
                scaled_upper(_UPPER[jk.name], js.force),
                jk.force_unit,
                SOURCE,
                f"stiction on joint {target}: static minus Coulomb friction, Fs - Fc",
            ),
            Parameter(
                f"vs_{target}",
                VS_NEUTRAL,
                VS_BOUNDS[0],
                vs_upper,
                jk.velocity_unit,
                SOURCE,
                f"Stribeck velocity on joint {target} (width of the stiction hump)",
            ),
            smoothing_parameter(f"v_eps_Fst_{target}", target, jk.velocity_unit, f"Fst_{target}"),
        )

    def apply(self, model: PlantModel, target) -> PlantModel:
        ext = Extension(model, self.parameters(model, target))
        Fst = ext[f"Fst_{target}"]
        vs = ext[f"vs_{target}"]
        v = model.joint_velocity(target)
        force = -Fst * ca.exp(-((v / vs) ** 2)) * ca.tanh(v / ext[f"v_eps_Fst_{target}"])
        return ext.build(
            self.full_name(target),
            xdot=add_joint_force(model, target, force),
            conservative={f"Fst_{target}": 0.0},
        )
