"""A force found in the data rather than taken from the library: coefficients times candidate terms on one joint.

Physics
-------
:mod:`pendid.discover` estimates the generalised force a model lacks on
each joint along the recorded runs and regresses it on a catalogue of
candidate physical terms of the joint's position ``q``, velocity ``v`` and
the inputs ``u`` (:data:`TERMS`): a constant, viscous ``v``, dry
``sign(v)``, quadratic drag ``v |v|``, ``v^3``, ``sin`` and ``cos`` of the
angle and of its multiples, powers of the position, each input.  The terms
the sparse regression keeps become this effect::

    F = sum_i c_i term_i(q, v, u)        on joint <joint>

named ``discovered_term:<joint>:<term>[+<term>...]``
(``discovered_term:pendulum:v_abs_v``: a drag torque ``c v |v|``, ``c < 0``
opposing the motion), one parameter ``c_<term>_<joint>`` per term.  It is
refitted by the simulation error method with the base parameters and kept
by the library's rule (validation gain and information criterion,
:mod:`pendid.diagnose.engine`).  It is never a library candidate
(:meth:`DiscoveredTerm.applies_to` is empty): ``pendid diagnose`` proposes
it only from the estimated force.

Smooth form
-----------
``sign(v)`` is ``tanh(v / v_eps)`` with ``v_eps`` =
:data:`~pendid.effects.base.VELOCITY_SMOOTHING` (0.01 rad/s or m/s), as the
Coulomb friction effect smooths it (:mod:`pendid.effects.coulomb_friction`
says why).  ``v |v|`` has a continuous derivative ``2 |v|`` and is used as
it stands; every other term is smooth.

Neutral value ``c = 0`` for every term: the added force is exactly 0.
Bounds ``+-max(1, 2 F) / s`` per coefficient (``[-B, B]``): ``F`` the
joint's force scale, ``s`` the term's size on the recorded motion (its
speed, half travel or input range raised to the term's powers, 1 for a
bounded term; :mod:`pendid.effects.scale`); at the bound the term alone
would exert twice the largest force on the joint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import casadi as ca

from pendid.effects.base import SOURCE, VELOCITY_SMOOTHING, Effect, Extension, add_joint_force, joint_kind
from pendid.effects.scale import MIN_SPEED, MIN_TRAVEL, scale_of
from pendid.errors import ConfigError, have
from pendid.models.base import Parameter, PlantModel

__all__ = ["Term", "TERMS", "DiscoveredTerm", "term_names", "term_expression", "term_size", "split_target"]


@dataclass(frozen=True)
class Term:
    """One candidate term of a joint's missing force.

    Attributes
    ----------
    name : str
        Identifier in effect and parameter names (``v_abs_v``).
    formula : str
        The term in words of ``q``, ``v``, ``u`` (``v |v|``).
    powers : tuple of int
        Powers of the position, velocity and input units in the term (for the
        coefficient's unit and the term's size; ``(0, 0, 0)``: dimensionless).
    meaning : str
        What a force of this form usually is, for the verdict.
    build : callable
        ``build(q, v, u) -> casadi.SX``; ``u`` is the one input of an input
        term, else unused.
    """

    name: str
    formula: str
    powers: tuple[int, int, int]
    meaning: str
    build: Callable[[ca.SX, ca.SX, ca.SX], ca.SX]


def _tanh(v):
    return ca.tanh(v / VELOCITY_SMOOTHING)


#: the catalogue of state terms (an input term ``u_<input>`` is added per input by :func:`term_names`)
TERMS: dict[str, Term] = {t.name: t for t in (
    Term("const", "1", (0, 0, 0), "a constant force (a preload, a tilted rig, an offset)", lambda q, v, u: ca.SX(1)),
    Term("v", "v", (0, 1, 0), "viscous damping", lambda q, v, u: v),
    Term("sign_v", "sign(v) [tanh(v / 0.01)]", (0, 0, 0), "dry (Coulomb) friction", lambda q, v, u: _tanh(v)),
    Term("v_abs_v", "v |v|", (0, 2, 0), "quadratic (air or fluid) drag", lambda q, v, u: v * ca.fabs(v)),
    Term("v3", "v^3", (0, 3, 0), "a damping that grows with the cube of the speed", lambda q, v, u: v**3),
    Term("sin_q", "sin(q)", (0, 0, 0), "a torque sinusoidal in the angle (gravity on a tilted axis, a cable, "
         "an unbalance)", lambda q, v, u: ca.sin(q)),
    Term("cos_q", "cos(q)", (0, 0, 0), "a torque sinusoidal in the angle (gravity on a tilted axis, a cable, "
         "an unbalance)", lambda q, v, u: ca.cos(q)),
    Term("sin_2q", "sin(2 q)", (0, 0, 0), "a torque periodic twice per turn (cogging, a misaligned coupling)",
         lambda q, v, u: ca.sin(2 * q)),
    Term("cos_2q", "cos(2 q)", (0, 0, 0), "a torque periodic twice per turn (cogging, a misaligned coupling)",
         lambda q, v, u: ca.cos(2 * q)),
    Term("sin_3q", "sin(3 q)", (0, 0, 0), "a torque periodic three times per turn (cogging)",
         lambda q, v, u: ca.sin(3 * q)),
    Term("cos_3q", "cos(3 q)", (0, 0, 0), "a torque periodic three times per turn (cogging)",
         lambda q, v, u: ca.cos(3 * q)),
    Term("q", "q", (1, 0, 0), "a linear spring", lambda q, v, u: q),
    Term("q2", "q^2", (2, 0, 0), "a force quadratic in the position (an asymmetric spring)", lambda q, v, u: q**2),
    Term("q3", "q^3", (3, 0, 0), "a hardening (cubic) spring, such as a cable wound up", lambda q, v, u: q**3),
)}

_INPUT_PREFIX = "u_"


def term_names(model: PlantModel) -> list[str]:
    """Every candidate term on ``model``: the catalogue, then ``u_<input>`` for each input."""
    return list(TERMS) + [_INPUT_PREFIX + name for name in model.input_names]


def _term(model: PlantModel, name: str) -> tuple[Term, int | None]:
    if name in TERMS:
        return TERMS[name], None
    if name.startswith(_INPUT_PREFIX) and name[len(_INPUT_PREFIX):] in model.input_names:
        i = model.input_index(name[len(_INPUT_PREFIX):])
        return Term(name, name[len(_INPUT_PREFIX):], (0, 0, 1), "a force in proportion to the input (a gain "
                    "error onto this joint)", lambda q, v, u: u), i
    raise ConfigError(f"extensions: discovered_term: no candidate term {name!r} {have(name, term_names(model))}")


def term_expression(model: PlantModel, joint: str, name: str) -> ca.SX:
    """The term ``name`` of joint ``joint`` as a CasADi expression in ``x``, ``u`` (and ``p``)."""
    term, i = _term(model, name)
    u = model.u[i] if i is not None else ca.SX(0)
    return term.build(model.joint_position(joint), model.joint_velocity(joint), u)


def term_info(model: PlantModel, name: str) -> Term:
    """The :class:`Term` called ``name`` on ``model`` (an input term included)."""
    return _term(model, name)[0]


def term_size(model: PlantModel, joint: str, name: str) -> float:
    """Typical size of the term on the recorded motion: speed, half travel, input range to the term's powers."""
    term, i = _term(model, name)
    sc = scale_of(model)
    js = sc.joints[joint]
    speed = max(js.velocity, MIN_SPEED) if math.isfinite(js.velocity) else 1.0
    travel = max(js.travel, MIN_TRAVEL) if math.isfinite(js.travel) else 1.0
    u_range = sc.inputs.get(model.input_names[i], math.nan) if i is not None else 1.0
    u_range = u_range if math.isfinite(u_range) and u_range > 0 else 1.0
    a, b, c = term.powers
    return float(travel**a * speed**b * u_range**c)


def _unit(model: PlantModel, joint: str, term: Term, input_index: int | None) -> str:
    jk = joint_kind(model, joint)
    parts = []
    for unit, power in ((jk.position_unit, term.powers[0]), ("(" + jk.velocity_unit + ")", term.powers[1])):
        if power:
            parts.append(unit if power == 1 else f"{unit}^{power}")
    if term.powers[2] and input_index is not None:
        parts.append(model.inputs[input_index].unit or "1")
    if not parts:
        return jk.force_unit
    return f"{jk.force_unit}/{parts[0]}" if len(parts) == 1 else f"{jk.force_unit}/({' '.join(parts)})"


def split_target(target: str | None) -> tuple[str, tuple[str, ...]]:
    """``"pendulum:v_abs_v+sin_q"`` -> ``("pendulum", ("v_abs_v", "sin_q"))``."""
    if not target or ":" not in target:
        raise ConfigError(
            f"extensions: discovered_term needs a joint and its terms: discovered_term:<joint>:<term>[+<term>...], "
            f"found {'discovered_term:' + target if target else 'discovered_term'}"
        )
    joint, _, terms = target.partition(":")
    names = tuple(t.strip() for t in terms.split("+"))
    if not all(names) or len(set(names)) != len(names):
        raise ConfigError(f"extensions: discovered_term:{target}: expected distinct terms joined by '+'")
    return joint.strip(), names


class DiscoveredTerm(Effect):
    """``discovered_term:<joint>:<term>[+<term>...]``: adds ``c_<term>_<joint>`` per term (neutral 0)."""

    kind = "discovered_term"
    target_type = "joint"
    sentence = (
        "A force the effect library does not have, found in the data: the generalised force the model lacked "
        "on the joint, estimated along the runs, is a sum of these terms of the joint's motion or the input."
    )
    smooth_form = "F = sum_i c_i term_i(q, v, u); sign(v) = tanh(v / 0.01); v |v| as it stands"

    @property
    def pattern(self) -> str:
        return f"{self.kind}:<joint>:<term>[+<term>...]"

    def applies_to(self, model: PlantModel) -> list[str | None]:
        return []  # never a library candidate: proposed only from an estimated force (pendid.discover)

    def resolve(self, model: PlantModel, target: str | None) -> str:
        joint, names = split_target(target)
        if joint not in [j.name for j in model.joints]:
            raise ConfigError(
                f"extensions: discovered_term:{target}: model {model.name} has no joint {joint!r} "
                f"{have(joint, [j.name for j in model.joints])}"
            )
        for name in names:
            _term(model, name)
        return target

    def parameter_names(self, target):
        joint, names = split_target(target)
        return tuple(f"c_{name}_{joint}" for name in names)

    def parameters(self, model: PlantModel, target):
        self.resolve(model, target)
        joint, names = split_target(target)
        force = scale_of(model).joints[joint].force
        force = force if math.isfinite(force) and force > 0 else 1.0
        out = []
        for name, pname in zip(names, self.parameter_names(target)):
            term, i = _term(model, name)
            bound = max(1.0, 2.0 * force) / term_size(model, joint, name)
            out.append(Parameter(pname, 0.0, -bound, bound, _unit(model, joint, term, i), SOURCE,
                                 f"coefficient of {term.formula} in the force found on joint {joint}", kind="real"))
        return tuple(out)

    def apply(self, model: PlantModel, target) -> PlantModel:
        joint, names = split_target(target)
        ext = Extension(model, self.parameters(model, target))
        force = 0
        for name, pname in zip(names, self.parameter_names(target)):
            force = force + ext[pname] * term_expression(model, joint, name)
        return ext.build(self.full_name(target), xdot=add_joint_force(model, joint, force))
