"""The plant-model base: one CasADi model object that every consumer takes.

A rig module builds its model with :class:`ModelBuilder`: it declares named
states, inputs, outputs (each with a unit), a parameter table (nominal value,
bounds, unit, source), the *joints* on which external generalised forces act,
the continuous dynamics ``xdot = f(x, u, p, tau)`` and outputs ``y = h(x, p)``
as CasADi ``SX`` expressions, its equilibria and presets of parameter values.

``tau`` is one generalised force per joint (N m for a revolute joint, N for a
prismatic one), zero in the base model.  The effect library
(:mod:`pendid.effects`) adds friction, springs and the like through it, so a
rig never has to know which effects exist.

The simulator, the identifier, the EKF and the NMPC all take the same
:class:`PlantModel`; none of them re-derives dynamics or differentiates by
hand: every Jacobian comes from CasADi's automatic differentiation.

The model is written in three modules, re-exported here (the import path
every consumer and user rig takes):

* :mod:`pendid.models.specs`: :class:`Signal`, :class:`Parameter` (bounds,
  kind and hard limits), :class:`Joint`, :class:`Preset`, :class:`Equilibrium`;
* :mod:`pendid.models.plant`: :class:`PlantModel` and the kinds of objects
  built from it and kept on it (:class:`Derived`);
* :mod:`pendid.models.builder`: :class:`ModelBuilder`.
"""

from pendid.models.builder import ModelBuilder
from pendid.models.plant import Derived, PlantModel
from pendid.models.specs import PARAMETER_KINDS, Equilibrium, Joint, Parameter, Preset, Signal

__all__ = [
    "Signal",
    "Parameter",
    "Joint",
    "Preset",
    "Equilibrium",
    "PlantModel",
    "Derived",
    "ModelBuilder",
    "PARAMETER_KINDS",
]
