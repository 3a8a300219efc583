"""The base every model effect follows, and the helpers effects share.

An *effect* is a named, physically explained addition to a rig's base model:
friction on a joint, a saturated or delayed input, an offset on an output.
Each effect is one module in :mod:`pendid.effects` with one :class:`Effect`
subclass; the registry in :mod:`pendid.effects` lists them.  An effect

* has a name pattern: ``coulomb_friction:<joint>``, ``input_delay``,
  ``output_offset:<output>``;
* adds parameters (:class:`~pendid.models.base.Parameter`) whose nominal value
  is the effect's *neutral* value: with every added parameter at its nominal
  value the extended model is exactly the base model;
* explains itself in one sentence (:attr:`Effect.sentence`);
* lists the targets it applies to on a model (:meth:`Effect.applies_to`);
* returns a *new* :class:`~pendid.models.base.PlantModel` from
  :meth:`Effect.apply`: the parameter table extended, ``p`` extended with new
  symbols, ``xdot`` / ``y`` rewritten with ``casadi.substitute`` and the full
  effect name appended to ``effects``.

Three kinds of target exist:

``joint``
    The effect adds a generalised force (N m on a revolute joint, N on a
    prismatic one) to the joint's external force symbol ``tau``:
    ``tau -> tau + force(x, p)``.  Joint positions and velocities come from
    :meth:`PlantModel.joint_position` / :meth:`PlantModel.joint_velocity`.
``input``
    The effect maps one model input: ``u_i -> g(u_i, p)`` everywhere the input
    appears (``xdot`` and the joint-velocity expressions).  On a model with one
    input the target may be omitted (``input_gain``); otherwise it names the
    input (``input_gain:F``).  When several input effects act on the same input,
    the one applied *last* acts *first* on the recorded signal
    (``[gain, saturation]`` gives ``gain * sat(u)``).
``output``
    The effect maps one output: ``y_i -> g(y_i, p)``; later effects act on the
    result of earlier ones (``[sign, offset]`` gives ``s y + c``).

Non-smooth physics (sign functions, clamps) is replaced by smooth forms with
fixed sharpness constants so that Gauss-Newton identification gets
well-defined Jacobians by automatic differentiation; each module says which
form it uses and why.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import ClassVar, Iterable, Mapping

import casadi as ca

from pendid.errors import ConfigError, have
from pendid.models.base import Parameter, PlantModel

__all__ = [
    "SOURCE",
    "VELOCITY_SMOOTHING",
    "SMOOTHING_BOUNDS",
    "smoothing_parameter",
    "JointKind",
    "REVOLUTE",
    "PRISMATIC",
    "joint_kind",
    "Effect",
    "InputEffect",
    "OutputEffect",
    "Extension",
    "add_joint_force",
    "map_input",
    "map_output",
    "input_parameter_name",
    "input_unit",
    "inverse_unit",
]

SOURCE = "effect library"
"""``Parameter.source`` of every parameter an effect adds."""

VELOCITY_SMOOTHING = 0.01
"""Velocity scale ``v_eps`` of the smoothed sign ``tanh(v / v_eps)``, in rad/s or m/s.

Used by the Coulomb and stiction effects.  The friction force is within 4 % of
its full value above ``2 v_eps`` (``tanh(2) = 0.964``), small against the
rad/s (m/s) speeds of a swinging pendulum or a moving cart, yet the slope
``F / v_eps`` stays moderate, so the ODE does not turn stiff: for a Furuta arm
(``F = 5e-3`` N m, ``J = 1e-3`` kg m^2) the friction eigenvalue is
``F / (v_eps J) = 500`` 1/s, stable for RK4 steps below ``2.8 / 500 = 5.6`` ms.
The DFKI simple-pendulum lab uses the same scale, ``atan(100 q')``
(``pd_system_identification_result.txt``).

It is the default (nominal) value of each friction effect's width parameter
(:func:`smoothing_parameter`), fixed unless a config frees it.
"""

SMOOTHING_BOUNDS = (VELOCITY_SMOOTHING / 5, 1.0)
"""Bounds of a friction effect's smoothing width ``v_eps``, rad/s or m/s.

Below: a fifth of the default, where the Furuta arm's friction eigenvalue
(see :data:`VELOCITY_SMOOTHING`) reaches 2500 1/s, still stable for the RK4
sub-steps of 0.5 ms the shipped configs use; above: 1 rad/s (m/s), the speed
scale of a swinging rig, where ``tanh(v / v_eps)`` is nearly linear over the
motion and the friction turns into a viscous one (``Fc / v_eps`` times ``v``),
which the width and the force then cannot be told apart in.
"""


def smoothing_parameter(name: str, joint: str, velocity_unit: str, of: str) -> Parameter:
    """The smoothing width ``v_eps`` of a friction effect's ``tanh(v / v_eps)``, a parameter of the effect.

    Parameters
    ----------
    name : str
        Parameter name (``v_eps_Fc_arm``).
    joint : str
        The joint the friction acts on.
    velocity_unit : str
        ``rad/s`` or ``m/s``.
    of : str
        The force whose sign it smooths (``Fc_arm``), for the description.

    Returns
    -------
    Parameter
        Nominal :data:`VELOCITY_SMOOTHING`, bounds :data:`SMOOTHING_BOUNDS`.
        Fixed unless freed (``parameters.<name>.free`` in a config, or
        ``diagnose.friction_width``).
    """
    return Parameter(
        name, VELOCITY_SMOOTHING, SMOOTHING_BOUNDS[0], SMOOTHING_BOUNDS[1], velocity_unit, SOURCE,
        f"velocity width of the smoothed sign tanh(v / v_eps) of {of} on joint {joint}", kind="positive",
    )


@dataclass(frozen=True)
class JointKind:
    """Units of a joint, from the unit of its generalised force."""

    name: str
    position_unit: str
    velocity_unit: str
    force_unit: str


REVOLUTE = JointKind("revolute", "rad", "rad/s", "N m")
PRISMATIC = JointKind("prismatic", "m", "m/s", "N")


def joint_kind(model: PlantModel, joint: str) -> JointKind:
    """Revolute (force in N m) or prismatic (force in N) joint ``joint`` of ``model``."""
    unit = model.joint(joint).unit.replace("*", " ").replace("\u00b7", " ").replace(".", " ")
    words = unit.split()
    if words in (["N", "m"], ["Nm"]):
        return REVOLUTE
    if words == ["N"]:
        return PRISMATIC
    raise ConfigError(
        f"model {model.name}: joint {joint!r} has force unit {model.joint(joint).unit!r}; "
        "effects know 'N m' (revolute) and 'N' (prismatic)"
    )


class Effect(abc.ABC):
    """A named effect added on top of a base model.

    Subclasses set the class attributes and implement :meth:`parameter_names`,
    :meth:`parameters` and :meth:`apply`.

    Attributes
    ----------
    kind : str
        The name before the colon (``coulomb_friction``).
    target_type : {"joint", "input", "output", None}
        What the part after the colon names; None: the effect takes no target.
    sentence : str
        One-sentence physical explanation, for reports and ``pendid diagnose``.
    smooth_form : str
        The expression used, with its fixed constants (one line).
    """

    kind: ClassVar[str]
    target_type: ClassVar[str | None]
    sentence: ClassVar[str]
    smooth_form: ClassVar[str]

    # ------------------------------------------------------------- names
    @property
    def pattern(self) -> str:
        """Name pattern: ``coulomb_friction:<joint>``, ``input_gain[:<input>]``, ``input_delay``."""
        if self.target_type is None:
            return self.kind
        if self.target_type == "input":
            return f"{self.kind}[:<input>]"
        return f"{self.kind}:<{self.target_type}>"

    def full_name(self, target: str | None) -> str:
        """Full effect name for ``target`` (``coulomb_friction:arm``)."""
        return self.kind if target is None else f"{self.kind}:{target}"

    def _targets(self, model: PlantModel) -> list[str]:
        if self.target_type == "joint":
            return [j.name for j in model.joints]
        if self.target_type == "input":
            return model.input_names
        if self.target_type == "output":
            return model.output_names
        return []

    def applies_to(self, model: PlantModel) -> list[str | None]:
        """Targets of this effect on ``model`` (None: the effect's bare name applies).

        Joint and output effects: every joint / output.  Input effects: ``[None]``
        on a one-input model, every input name otherwise.  Untargeted effects:
        ``[None]``.
        """
        if self.target_type is None:
            return [None]
        if self.target_type == "input":
            return [None] if model.nu == 1 else model.input_names
        return list(self._targets(model))

    def resolve(self, model: PlantModel, target: str | None) -> str | None:
        """The model signal or joint ``target`` stands for; a ConfigError when it is wrong.

        Returns the joint / input / output name acted on (for an input effect
        without target: the model's only input), or None for an untargeted effect.
        """
        if self.target_type is None:
            if target is not None:
                raise ConfigError(f"extensions: effect {self.kind} takes no target, found {self.kind}:{target}")
            return None
        names = self._targets(model)
        if target is None:
            if self.target_type == "input" and model.nu == 1:
                return names[0]
            article = "an" if self.target_type[0] in "aeiou" else "a"
            raise ConfigError(
                f"extensions: effect {self.kind} needs {article} {self.target_type}: {self.kind}:<{self.target_type}> "
                f"(model {model.name} has {self.target_type}s: {', '.join(names) or 'none'})"
            )
        if target not in names:
            raise ConfigError(
                f"extensions: {self.kind}:{target}: model {model.name} has no {self.target_type} {target!r} "
                f"{have(target, names)}"
            )
        return target

    # -------------------------------------------------------- parameters
    @abc.abstractmethod
    def parameter_names(self, target: str | None) -> tuple[str, ...]:
        """Names of the parameters the effect adds for ``target`` (no model needed)."""

    @abc.abstractmethod
    def parameters(self, model: PlantModel, target: str | None) -> tuple[Parameter, ...]:
        """The parameters the effect adds, nominal = neutral value, in the target's units."""

    def smoothing_names(self, target: str | None) -> tuple[str, ...]:
        """Names of the effect's smoothing widths (a friction's ``v_eps``): not physics, fixed unless freed.

        ``pendid diagnose`` refits them only as its ``friction_width`` option says.
        """
        return ()

    # -------------------------------------------------------------- apply
    @abc.abstractmethod
    def apply(self, model: PlantModel, target: str | None) -> PlantModel:
        """A new model: ``model`` with this effect on ``target`` (checked by :meth:`resolve`)."""


class Extension:
    """New parameter symbols of one effect on top of a model, and the new model.

    Parameters
    ----------
    model : PlantModel
        The model being extended.
    parameters : iterable of Parameter
        The parameters the effect adds; their names must be new to ``model``.
    """

    def __init__(self, model: PlantModel, parameters: Iterable[Parameter]):
        self.model = model
        self.parameters = tuple(parameters)
        for q in self.parameters:
            if q.name in model.parameter_names:
                raise ConfigError(
                    f"extensions: parameter {q.name!r} of the effect is already a parameter of model {model.name}"
                )
        self.symbols = {q.name: ca.SX.sym(q.name) for q in self.parameters}

    def __getitem__(self, name: str) -> ca.SX:
        return self.symbols[name]

    def build(
        self,
        effect_name: str,
        *,
        conservative: Mapping[str, float] | None = None,
        **changes,
    ) -> PlantModel:
        """The extended model: parameters and ``p`` appended, ``effect_name`` recorded.

        ``conservative`` adds parameter values that make the model conservative
        (dissipative effects: zero); other keyword arguments replace fields of
        :class:`PlantModel` (``xdot``, ``y``, ``energy``, ``joint_velocities``,
        ``input_delay``).
        """
        m = self.model
        return m.with_changes(
            parameters=m.parameters + self.parameters,
            p=ca.vertcat(m.p, *self.symbols.values()),
            conservative={**m.conservative, **(conservative or {})},
            effects=m.effects + (effect_name,),
            **changes,
        )


def add_joint_force(model: PlantModel, joint: str, force: ca.SX) -> ca.SX:
    """``model.xdot`` with ``force`` added to the external force on ``joint``.

    Substitutes ``tau -> tau + e_j force`` so that the joint keeps its symbol
    for further effects and for ``f_tau``.
    """
    idx = model.joint_index(joint)
    extra = ca.SX.zeros(model.tau.shape)
    extra[idx] = force
    return ca.substitute(model.xdot, model.tau, model.tau + extra)


def map_input(model: PlantModel, name: str, expr: ca.SX) -> dict[str, object]:
    """Field changes replacing input ``name`` by ``expr`` (an expression in that input).

    Returns ``xdot`` and ``joint_velocities`` with the substitution made, for
    :meth:`Extension.build`.
    """
    sym = model.u[model.input_index(name)]
    xdot = ca.substitute(model.xdot, sym, expr)
    velocities = tuple(ca.substitute(v, sym, expr) for v in model.joint_velocities)
    return {"xdot": xdot, "joint_velocities": velocities}


def map_output(model: PlantModel, name: str, expr_of_output) -> ca.SX:
    """``model.y`` with output ``name`` replaced by ``expr_of_output(y_name)``."""
    idx = model.output_index(name)
    parts = [model.y[k] for k in range(model.ny)]
    parts[idx] = expr_of_output(parts[idx])
    return ca.vertcat(*parts)


def input_parameter_name(prefix: str, target: str | None) -> str:
    """``u_gain`` for an untargeted input effect, ``u_gain_F`` for ``input_gain:F``."""
    return prefix if target is None else f"{prefix}_{target}"


def input_unit(model: PlantModel, name: str) -> str:
    """Unit of input ``name`` (``1`` for a dimensionless input)."""
    return model.inputs[model.input_index(name)].unit or "1"


def inverse_unit(unit: str) -> str:
    """``1/V`` for ``V``; ``1`` for a dimensionless unit."""
    if unit in ("", "1"):
        return "1"
    return f"1/({unit})" if " " in unit or "/" in unit else f"1/{unit}"


class InputEffect(Effect):
    """An effect mapping one input through ``transform(u, q)`` with one parameter ``q``.

    Subclasses set :attr:`prefix` (the parameter name for an untargeted effect,
    ``u_gain``; ``u_gain_<input>`` when the input is named) and implement
    :meth:`parameter` and :meth:`transform`.
    """

    target_type = "input"
    prefix: ClassVar[str]

    def parameter_names(self, target):
        return (input_parameter_name(self.prefix, target),)

    def parameters(self, model: PlantModel, target):
        from pendid.effects.scale import scale_of

        name = self.resolve(model, target)
        q = self.parameter(self.parameter_names(target)[0], name, input_unit(model, name))
        return (self.scaled(q, scale_of(model).inputs.get(name, float("nan"))),)

    def scaled(self, q: Parameter, size: float) -> Parameter:
        """``q`` with bounds fitted to the recorded input's largest magnitude ``size`` (NaN: unknown).

        Default: ``q`` unchanged (a gain, a sign: dimensionless).
        """
        return q

    @abc.abstractmethod
    def parameter(self, pname: str, input_name: str, unit: str) -> Parameter:
        """The effect's parameter named ``pname`` acting on input ``input_name`` (unit ``unit``)."""

    @abc.abstractmethod
    def transform(self, u: ca.SX, q: ca.SX) -> ca.SX:
        """The input the plant sees, given the recorded input ``u`` and the parameter ``q``."""

    def apply(self, model: PlantModel, target) -> PlantModel:
        name = self.resolve(model, target)
        ext = Extension(model, self.parameters(model, target))
        u = model.u[model.input_index(name)]
        expr = self.transform(u, ext[self.parameter_names(target)[0]])
        return ext.build(self.full_name(target), **map_input(model, name, expr))


class OutputEffect(Effect):
    """An effect mapping one output through ``transform(y, q)`` with one parameter ``q``.

    Subclasses set :attr:`prefix` (``y_offset``; the parameter is
    ``y_offset_<output>``) and implement :meth:`parameter` and :meth:`transform`.
    """

    target_type = "output"
    prefix: ClassVar[str]

    def parameter_names(self, target):
        return (f"{self.prefix}_{target}",)

    def parameters(self, model: PlantModel, target):
        from pendid.effects.scale import scale_of

        name = self.resolve(model, target)
        unit = model.outputs[model.output_index(name)].unit or "1"
        q = self.parameter(self.parameter_names(target)[0], name, unit)
        return (self.scaled(q, scale_of(model).outputs.get(name, float("nan"))),)

    def scaled(self, q: Parameter, size: float) -> Parameter:
        """``q`` with bounds fitted to the recorded output's largest magnitude ``size`` (NaN: unknown)."""
        return q

    @abc.abstractmethod
    def parameter(self, pname: str, output_name: str, unit: str) -> Parameter:
        """The effect's parameter named ``pname`` acting on output ``output_name`` (unit ``unit``)."""

    @abc.abstractmethod
    def transform(self, y: ca.SX, q: ca.SX) -> ca.SX:
        """The recorded output, given the model output ``y`` and the parameter ``q``."""

    def apply(self, model: PlantModel, target) -> PlantModel:
        name = self.resolve(model, target)
        ext = Extension(model, self.parameters(model, target))
        q = ext[self.parameter_names(target)[0]]
        y = map_output(model, name, lambda yi: self.transform(yi, q))
        return ext.build(self.full_name(target), y=y)
