"""Named model effects (friction, saturation, delay, offsets, ...) added on top of a rig.

Each effect lives in its own module following :mod:`pendid.effects.base`;
adding one is a new module and one line in ``_EFFECTS`` below.

Effect names (``<joint>``, ``<output>`` name a joint / output of the model;
an input effect takes ``:<input>`` only on a model with several inputs)::

    coulomb_friction:<joint>   Fc_<joint>, v_eps_Fc_<joint>           neutral Fc = 0
    viscous_friction:<joint>   B_<joint>                  neutral 0
    stiction:<joint>           Fst_<joint>, vs_<joint>, v_eps_Fst_<joint>   neutral Fst = 0
    spring:<joint>             k_spring_<joint>, q_rest_<joint>   neutral k = 0
    input_saturation           u_sat_inv (= 1 / u_max)    neutral 0
    input_deadzone             u_dz                       neutral 0
    input_delay                tau_delay (s)              neutral 0
    input_gain                 u_gain                     neutral 1
    input_offset               u_offset                   neutral 0
    input_sign                 u_sign in [-1, 1]          neutral 1
    output_offset:<output>     y_offset_<output>          neutral 0
    output_sign:<output>       y_sign_<output> in [-1, 1] neutral 1

In a config, ``extensions`` lists specs: a name (``coulomb_friction:arm``) or a
mapping ``{name: coulomb_friction:arm, values: {Fc_arm: 0.004}}``, whose
``values`` are the effect's parameter values in a virtual lab's true plant
(see :func:`effect_values`).  At the neutral values the extended model is
exactly the base model.  ``v_eps_*`` is the velocity width of a friction's
smoothed sign ``tanh(v / v_eps)``: 0.01 rad/s (m/s) and fixed unless a config
frees it (:mod:`pendid.effects.coulomb_friction`).

Two kinds of effect are known by name but never searched
(:func:`candidate_effects` and :func:`effect_names` list the library only):
``discovered_term:<joint>:<term>[+<term>...]``
(:mod:`pendid.effects.discovered_term`), a force found in the data by
:mod:`pendid.discover`, and the virtual lab's true-plant effects that the
library does not have (:mod:`pendid.lab.extra_effects`: quadratic drag, an
angle-dependent torque, a hardening cable), which :func:`apply_effects`
accepts only for a true plant (``lab=True``).

Bounds follow the rig: the force, speed and travel scales of each joint and
the ranges of the inputs and outputs (:mod:`pendid.effects.scale`, from the
model's AD and, in ``identify`` and ``diagnose``, the training runs) widen the
bench-top bounds listed in each effect's module.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from pendid.effects.base import Effect
from pendid.effects.coulomb_friction import CoulombFriction
from pendid.effects.discovered_term import DiscoveredTerm
from pendid.effects.input_deadzone import InputDeadzone
from pendid.effects.input_delay import InputDelay
from pendid.effects.input_gain import InputGain
from pendid.effects.input_offset import InputOffset
from pendid.effects.input_saturation import InputSaturation
from pendid.effects.input_sign import InputSign
from pendid.effects.output_offset import OutputOffset
from pendid.effects.output_sign import OutputSign
from pendid.effects.spring import Spring
from pendid.effects.stiction import Stiction
from pendid.effects.viscous_friction import ViscousFriction
from pendid.errors import ConfigError, did_you_mean, have
from pendid.models.base import Derived, Parameter, PlantModel

__all__ = [
    "Effect",
    "EffectInfo",
    "apply_effects",
    "candidate_effects",
    "effect_info",
    "effect_values",
    "effect_names",
    "get_effect",
]

_EFFECTS: dict[str, Effect] = {
    e.kind: e
    for e in (
        CoulombFriction(),
        ViscousFriction(),
        Stiction(),
        Spring(),
        InputSaturation(),
        InputDeadzone(),
        InputDelay(),
        InputGain(),
        InputOffset(),
        InputSign(),
        OutputOffset(),
        OutputSign(),
    )
}

_SPEC_KEYS = ("name", "values")


def _unsearched() -> dict[str, Effect]:
    """Effects known by name that no search proposes: the discovered term and the lab's true-plant extras."""
    from pendid.lab.extra_effects import LAB_EFFECTS  # here: pendid.lab imports pendid.effects

    return {_DISCOVERED.kind: _DISCOVERED, **LAB_EFFECTS}


_DISCOVERED = DiscoveredTerm()


def effect_names() -> list[str]:
    """Name patterns of every effect (``coulomb_friction:<joint>``, ``input_delay``, ...)."""
    return [e.pattern for e in _EFFECTS.values()]


def get_effect(kind: str) -> Effect:
    """The effect called ``kind`` (the part before the colon)."""
    if kind in _EFFECTS:
        return _EFFECTS[kind]
    others = _unsearched()
    if kind not in others:
        hint = did_you_mean(kind, _EFFECTS)  # the kind's name, not its pattern
        raise ConfigError(f"extensions: unknown effect {kind!r} ({hint + ' ' if hint else ''}have: {', '.join(effect_names())})")
    return others[kind]


def _split(name: Any) -> tuple[Effect, str | None]:
    if not isinstance(name, str) or not name.strip():
        raise ConfigError(f"extensions: expected an effect name such as 'coulomb_friction:arm', found {name!r}")
    kind, sep, target = name.strip().partition(":")
    effect = get_effect(kind.strip())
    target = target.strip() if sep else None
    if sep and not target:
        raise ConfigError(f"extensions: effect name {name!r} has an empty target after ':'")
    return effect, target


def _parse_spec(spec: Any) -> tuple[str, dict[str, float]]:
    """``(name, values)`` of one spec: a string or ``{name: ..., values: {...}}``."""
    if isinstance(spec, str):
        return spec, {}
    if not isinstance(spec, Mapping):
        raise ConfigError(
            f"extensions: expected an effect name or a mapping with 'name' and 'values', found {spec!r}"
        )
    unknown = [k for k in spec if k not in _SPEC_KEYS]
    if unknown:
        raise ConfigError(f"extensions: {spec.get('name', spec)!r}: unknown key {unknown[0]!r} (have: name, values)")
    if "name" not in spec:
        raise ConfigError(f"extensions: effect mapping without 'name': {dict(spec)!r}")
    values = spec.get("values") or {}
    if not isinstance(values, Mapping):
        raise ConfigError(f"extensions: {spec['name']}.values: expected a mapping parameter -> value, found {values!r}")
    out: dict[str, float] = {}
    for key, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"extensions: {spec['name']}.values.{key}: expected a number, found {value!r}")
        out[str(key)] = float(value)
    return spec["name"], out


def _check_values(name: str, values: Mapping[str, float], params: Sequence[str] | Sequence[Parameter]) -> None:
    names = [q.name if isinstance(q, Parameter) else q for q in params]
    for key, value in values.items():
        if key not in names:
            raise ConfigError(f"extensions: {name}.values.{key}: effect {name} has no parameter {key!r} {have(key, names)}")
    for q in params:
        if isinstance(q, Parameter) and q.name in values and not q.lower <= values[q.name] <= q.upper:
            raise ConfigError(
                f"extensions: {name}.values.{q.name}: expected within [{q.lower:g}, {q.upper:g}] {q.unit}, "
                f"found {values[q.name]:g}"
            )


def apply_effects(model: PlantModel, specs: Sequence[str | dict[str, Any]], *, lab: bool = False) -> PlantModel:
    """``model`` with the named effects applied in order (none: the model itself).

    Parameters
    ----------
    model : PlantModel
        Base model (or an already extended one).
    specs : sequence of str or dict
        Effect names (``coulomb_friction:arm``) or mappings
        ``{name: ..., values: {parameter: value}}``; ``values`` are checked
        against the effect's parameters and bounds but do not change the
        model (they are the true plant's values, see :func:`effect_values`).
    lab : bool
        The model is a virtual lab's true plant: its effects may include the
        lab-only ones (:mod:`pendid.lab.extra_effects`).

    Returns
    -------
    PlantModel
        A new model whose parameters end with the effects' parameters, at
        their neutral nominal values.

    Raises
    ------
    ConfigError
        Unknown effect, unknown joint / input / output, an effect given twice,
        a parameter name already in the model, or a bad ``values`` entry.
    """
    if not specs:
        return model
    if isinstance(specs, (str, Mapping)):
        raise ConfigError(f"extensions: expected a list of effects, found {specs!r}")
    seen = _applied_keys(model)
    for spec in specs:
        name, values = _parse_spec(spec)
        effect, target = _split(name)
        if getattr(effect, "lab_only", False) and not lab:
            raise ConfigError(
                f"extensions: effect {name} exists only in the virtual lab's true plant (record.truth.effects), "
                "not in a model to fit"
            )
        resolved = effect.resolve(model, target)
        key = (effect.kind, resolved)
        if key in seen:
            raise ConfigError(f"extensions: effect {name} given twice (already applied as {seen[key]})")
        _check_values(name, values, effect.parameters(model, target))
        # built once per model and effect, so its compiled functions are kept across refits
        model = model.cached(Derived.WITH_EFFECT, (effect.kind, target), lambda m=model: effect.apply(m, target))
        seen[key] = name
    return model


def _applied_keys(model: PlantModel) -> dict[tuple[str, str | None], str]:
    """``(kind, resolved target) -> name`` of the effects already on ``model``."""
    keys: dict[tuple[str, str | None], str] = {}
    others = _unsearched() if model.effects else {}
    for name in model.effects:
        kind, sep, target = name.partition(":")
        effect = _EFFECTS.get(kind, others.get(kind))
        if effect is None:
            continue
        target = target if sep else None
        if effect.target_type == "input" and target is None and model.nu == 1:
            target = model.input_names[0]
        keys[(kind, target)] = name
    return keys


def candidate_effects(model: PlantModel) -> list[str]:
    """Every full effect name applicable to ``model`` and not yet applied, in registry order.

    Joint effects on every joint, output effects on every output, input
    effects untargeted on a one-input model (``input_gain``) and per input
    otherwise (``input_gain:F``), and ``input_delay``.
    """
    applied = _applied_keys(model)
    out = []
    for effect in _EFFECTS.values():
        for target in effect.applies_to(model):
            if (effect.kind, effect.resolve(model, target)) in applied:
                continue
            out.append(effect.full_name(target))
    return out


@dataclass(frozen=True)
class EffectInfo:
    """What an effect is, for reports and ``pendid diagnose``.

    Attributes
    ----------
    name : str
        Full name as given (``coulomb_friction:arm``).
    kind : str
        ``coulomb_friction``.
    target : str or None
        Joint / input / output named after the colon.
    pattern : str
        ``coulomb_friction:<joint>``.
    sentence : str
        One-sentence physical explanation.
    smooth_form : str
        The expression used, with its fixed constants.
    parameter_names : tuple of str
        Names of the parameters the effect adds.
    smoothing : tuple of str
        Those of them that are smoothing widths (a friction's ``v_eps``),
        fixed unless freed.
    parameters : tuple of Parameter
        The parameters with neutral nominal values, bounds and units; empty
        when no model was given (bounds and units depend on the joint or signal).
    """

    name: str
    kind: str
    target: str | None
    pattern: str
    sentence: str
    smooth_form: str
    parameter_names: tuple[str, ...]
    parameters: tuple[Parameter, ...] = ()
    smoothing: tuple[str, ...] = ()


def effect_info(name: str, model: PlantModel | None = None) -> EffectInfo:
    """Sentence, smooth form and parameters of effect ``name`` (on ``model`` if given).

    Without ``model`` the target is not checked and only the parameter names
    are given; with it the target is checked and the full parameters (bounds,
    units) are filled in.
    """
    effect, target = _split(name)
    params: tuple[Parameter, ...] = ()
    if model is not None:
        effect.resolve(model, target)
        params = tuple(effect.parameters(model, target))
    elif effect.target_type in ("joint", "output") and target is None:
        article = "an" if effect.target_type == "output" else "a"
        raise ConfigError(f"extensions: effect {effect.kind} needs {article} {effect.target_type}: {effect.pattern}")
    elif effect.target_type is None and target is not None:
        raise ConfigError(f"extensions: effect {effect.kind} takes no target, found {name}")
    return EffectInfo(
        name=name,
        kind=effect.kind,
        target=target,
        pattern=effect.pattern,
        sentence=effect.sentence,
        smooth_form=effect.smooth_form,
        parameter_names=tuple(effect.parameter_names(target)),
        parameters=params,
        smoothing=tuple(effect.smoothing_names(target)),
    )


def effect_values(specs: Sequence[str | dict[str, Any]], model: PlantModel | None = None) -> dict[str, float]:
    """Parameter values the specs' ``values`` give (a virtual lab's true plant).

    Use with the extended model:
    ``apply_effects(base, specs).parameter_vector(preset, effect_values(specs))``;
    effect parameters not named keep their neutral value.

    Parameters
    ----------
    specs : sequence of str or dict
        As for :func:`apply_effects`.
    model : PlantModel, optional
        Base model; when given, targets and bounds are checked as well.

    Returns
    -------
    dict
        Parameter name -> value.
    """
    out: dict[str, float] = {}
    for spec in specs or ():
        name, values = _parse_spec(spec)
        effect, target = _split(name)
        if model is not None:
            effect.resolve(model, target)
            params: Sequence = effect.parameters(model, target)
        else:
            params = effect.parameter_names(target)
        _check_values(name, values, params)
        for key, value in values.items():
            if key in out:
                raise ConfigError(f"extensions: {name}.values.{key}: value given twice")
            out[key] = value
    return out
