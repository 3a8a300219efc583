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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Callable, Hashable, Mapping, Sequence, TypeVar

import casadi as ca
import numpy as np

from pendid.errors import ConfigError, have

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

_T = TypeVar("_T")


class Derived(Enum):
    """Kinds of objects built from a model and kept on it (:meth:`PlantModel.cached`).

    One kind per builder; the key beside it says which variant (step size,
    horizon, discretisation, ...), so two builders never share a key.
    """

    MODEL_FUNCTION = "model function"  # f, f_tau, h, energy (pendid.models.base)
    LINEARIZATION = "linearization"  # Jacobians of f and h (pendid.linear)
    OUTPUT_STATE_MAP = "output state map"  # outputs that are one state (pendid.identify.problem)
    STEP = "step"  # F(x, u, p, h) (pendid.discretization.step_function)
    FIXED_STEP = "fixed step"  # F(x, u, p) over dt (pendid.discretization.fixed_step)
    PLANT_STEP = "plant step"  # step with the input-delay buffer (pendid.simulate.plant_step)
    ROLLOUT = "rollout"  # per-interval rollout (pendid.simulate.interval_rollout_function)
    FIXED_ROLLOUT = "fixed rollout"  # rollout at a fixed dt (pendid.simulate.rollout_function)
    CLOSED_LOOP_STEP = "closed loop step"  # plant and controller (pendid.simulate.closed_loop_step)
    IDENTIFY_CHUNKS = "identify chunks"  # residual/Jacobian chunk functions (pendid.identify.chunks)
    DIAGNOSE_STEP = "diagnose step"  # open-loop sensitivity step (pendid.diagnose.sensitivity)
    DIAGNOSE_SENSITIVITY = "diagnose sensitivity"  # rollout sensitivities (pendid.diagnose.sensitivity)
    RIG_SCALE = "rig scale"  # the model's own scale (pendid.effects.scale)
    WITH_EFFECT = "with effect"  # the model with one more effect (pendid.effects.apply_effects)


#: kind -> default hard limits (low, high, low_open, high_open) of a :class:`Parameter`
PARAMETER_KINDS: dict[str, tuple[float, float, bool, bool]] = {
    "real": (-math.inf, math.inf, False, False),
    "positive": (0.0, math.inf, True, False),
    "nonnegative": (0.0, math.inf, False, False),
    "fraction": (0.0, 1.0, True, False),
}
_KIND_WORDS = {"positive": "a positive quantity", "nonnegative": "a non-negative quantity",
               "fraction": "a fraction, like an efficiency"}


@dataclass(frozen=True)
class Signal:
    """A named state, input or output.

    Parameters
    ----------
    name : str
        Identifier used in configs and CSV mappings (``theta``, ``alpha_dot``).
    unit : str
        SI unit as text (``rad``, ``rad/s``, ``V``, ``m``).
    description : str
        One sentence for reports and ``pendid models``.
    """

    name: str
    unit: str
    description: str = ""


@dataclass(frozen=True)
class Parameter:
    """A physical parameter with its bounds and where its value comes from.

    Parameters
    ----------
    name : str
        Identifier (``Rm``, ``Jp``).
    nominal : float
        Default value, in ``unit``.
    lower, upper : float
        Box bounds used by identification; ``lower <= nominal <= upper``.
    unit : str
        SI unit as text.
    source : str
        Where the nominal value comes from (seed, section, table).
    description : str
        What the parameter is, in words.
    kind : {"real", "positive", "nonnegative", "fraction"}
        The physical kind, which sets the default hard limits: ``positive``
        (> 0: masses, inertias, lengths, resistances, gains), ``nonnegative``
        (>= 0: friction and damping coefficients, a current limit),
        ``fraction`` (in (0, 1]: efficiencies), ``real`` (none: offsets).
    hard_lower, hard_upper : float, optional
        Explicit hard limits (inclusive), replacing the kind's.  No config
        value or bound may cross the hard limits (see :meth:`limit_problem`),
        unlike ``lower``/``upper``, which a config may widen.
    """

    name: str
    nominal: float
    lower: float
    upper: float
    unit: str
    source: str
    description: str = ""
    kind: str = "real"
    hard_lower: float | None = None
    hard_upper: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.nominal) and math.isfinite(self.lower) and math.isfinite(self.upper)):
            raise ConfigError(f"parameter {self.name}: nominal and bounds must be finite numbers")
        if self.kind not in PARAMETER_KINDS:
            raise ConfigError(
                f"parameter {self.name}: unknown kind {self.kind!r} (have: {', '.join(PARAMETER_KINDS)})"
            )
        for key in ("lower", "upper", "nominal"):
            problem = self.limit_problem(getattr(self, key))
            if problem:
                raise ConfigError(f"parameter {self.name}: {key} {problem}")
        if self.lower > self.upper:
            raise ConfigError(
                f"parameter {self.name}: lower bound {self.lower:g} > upper bound {self.upper:g}"
            )
        if not (self.lower <= self.nominal <= self.upper):
            raise ConfigError(
                f"parameter {self.name}: nominal {self.nominal:g} outside its bounds "
                f"[{self.lower:g}, {self.upper:g}]"
            )

    @property
    def limits(self) -> tuple[float, float, bool, bool]:
        """Hard limits ``(low, high, low_open, high_open)``: explicit ones (inclusive), else the kind's."""
        low, high, low_open, high_open = PARAMETER_KINDS[self.kind]
        if self.hard_lower is not None:
            low, low_open = float(self.hard_lower), False
        if self.hard_upper is not None:
            high, high_open = float(self.hard_upper), False
        return low, high, low_open, high_open

    def limit_text(self) -> str:
        """The hard limits in words: ``> 0``, ``in (0, 1]``, or ``any finite number``."""
        low, high, low_open, high_open = self.limits
        if math.isinf(low) and math.isinf(high):
            return "any finite number"
        if math.isinf(high):
            return f"{'>' if low_open else '>='} {low:g}"
        if math.isinf(low):
            return f"{'<' if high_open else '<='} {high:g}"
        return f"in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"

    def limit_problem(self, value: float) -> str | None:
        """Why ``value`` crosses this parameter's hard limits, in words, or None when it does not."""
        low, high, low_open, high_open = self.limits
        value = float(value)
        ok = math.isfinite(value) and (value > low if low_open else value >= low) and (
            value < high if high_open else value <= high)
        if ok:
            return None
        if self.kind in _KIND_WORDS and self.hard_lower is None and self.hard_upper is None:
            why = f"{self.name} ({self.unit}) is {_KIND_WORDS[self.kind]}"
        else:
            why = f"the physical limit of {self.name} ({self.unit})"
        return f"expected {self.limit_text()} ({why}), found {value:g}"

    def check_limits(self, value: float, *, key: str) -> None:
        """Refuse a value or bound outside the hard limits (one ConfigError line naming ``key``)."""
        problem = self.limit_problem(value)
        if problem:
            raise ConfigError(f"{key}: {problem}")

    @property
    def scale(self) -> float:
        """Typical magnitude used to scale this parameter inside optimisers."""
        for value in (self.nominal, self.upper, self.lower):
            if value != 0.0:
                return abs(value)
        return 1.0


@dataclass(frozen=True)
class Joint:
    """A degree of freedom on which an external generalised force can act.

    Parameters
    ----------
    name : str
        Joint name used by effects (``coulomb_friction:arm``).
    position : str
        Name of the state holding the joint's position.
    velocity : str
        Name of the state holding the joint's velocity, or, for a model whose
        state holds a momentum-like variable instead (seed 004's cart
        pendulum), a descriptive name of the velocity; its expression is then
        given to :meth:`ModelBuilder.joint` as ``velocity_expr``.
    unit : str
        Unit of the generalised force (``N m`` or ``N``).
    description : str
        What the joint is.
    """

    name: str
    position: str
    velocity: str
    unit: str
    description: str = ""


@dataclass(frozen=True)
class Preset:
    """A named set of parameter values taken from a source."""

    name: str
    values: Mapping[str, float]
    source: str


@dataclass(frozen=True)
class Equilibrium:
    """A named equilibrium ``f(x_eq, u_eq, p, 0) = 0``."""

    name: str
    x: tuple[float, ...]
    u: tuple[float, ...]
    description: str = ""


@dataclass(frozen=True)
class PlantModel:
    """A rig's physics as CasADi SX expressions, shared by every consumer.

    Attributes
    ----------
    name : str
        Registry name (``furuta``).
    states, inputs, outputs : tuple of Signal
    parameters : tuple of Parameter
    joints : tuple of Joint
    x, u, p, tau : casadi.SX
        Column symbols of states, inputs, parameters and joint forces.
    xdot : casadi.SX
        Continuous dynamics ``f(x, u, p, tau)``.
    y : casadi.SX
        Outputs ``h(x, p)``.
    energy : casadi.SX or None
        Total mechanical energy ``E(x, p)`` in J, when the rig defines it.
    conservative : dict
        Parameter values that make the model conservative (friction and
        damping zero); used with zero input for energy checks.
    equilibria : dict of Equilibrium
    presets : dict of Preset
    input_delay : str or None
        Name of a parameter holding a continuous input delay in s, applied by
        the discrete-time simulator (set by the ``input_delay`` effect).
    effects : tuple of str
        Names of effects applied on top of the base model, in order.
    scale : pendid.effects.scale.RigScale or None
        Magnitudes of the recorded data (forces, speeds, ranges) from which
        the effect library derives its parameters' bounds; None: the model's
        own (see :mod:`pendid.effects.scale`).
    """

    name: str
    description: str
    states: tuple[Signal, ...]
    inputs: tuple[Signal, ...]
    outputs: tuple[Signal, ...]
    parameters: tuple[Parameter, ...]
    joints: tuple[Joint, ...]
    x: ca.SX
    u: ca.SX
    p: ca.SX
    tau: ca.SX
    xdot: ca.SX
    y: ca.SX
    energy: ca.SX | None
    conservative: Mapping[str, float]
    equilibria: Mapping[str, Equilibrium]
    presets: Mapping[str, Preset]
    default_preset: str
    joint_velocities: tuple = ()
    input_delay: str | None = None
    effects: tuple[str, ...] = ()
    stiff: bool = False
    scale: object = field(default=None, compare=False, repr=False)
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    # ----------------------------------------------------------------- names
    @property
    def nx(self) -> int:
        return len(self.states)

    @property
    def nu(self) -> int:
        return len(self.inputs)

    @property
    def ny(self) -> int:
        return len(self.outputs)

    @property
    def np_(self) -> int:
        return len(self.parameters)

    @property
    def state_names(self) -> list[str]:
        return [s.name for s in self.states]

    @property
    def input_names(self) -> list[str]:
        return [s.name for s in self.inputs]

    @property
    def output_names(self) -> list[str]:
        return [s.name for s in self.outputs]

    @property
    def parameter_names(self) -> list[str]:
        return [q.name for q in self.parameters]

    def _index(self, names: list[str], name: str, kind: str) -> int:
        try:
            return names.index(name)
        except ValueError:
            raise ConfigError(
                f"model {self.name}: no {kind} named {name!r} {have(name, names)}"
            ) from None

    def state_index(self, name: str) -> int:
        return self._index(self.state_names, name, "state")

    def input_index(self, name: str) -> int:
        return self._index(self.input_names, name, "input")

    def output_index(self, name: str) -> int:
        return self._index(self.output_names, name, "output")

    def parameter_index(self, name: str) -> int:
        return self._index(self.parameter_names, name, "parameter")

    def parameter(self, name: str) -> Parameter:
        return self.parameters[self.parameter_index(name)]

    def joint(self, name: str) -> Joint:
        names = [j.name for j in self.joints]
        return self.joints[self._index(names, name, "joint")]

    def joint_index(self, name: str) -> int:
        return self._index([j.name for j in self.joints], name, "joint")

    def joint_velocity(self, name: str) -> ca.SX:
        """SX expression (in ``x``, ``p`` and, for a velocity-steered rig, ``u``) of joint ``name``'s velocity."""
        return self.joint_velocities[self.joint_index(name)]

    def joint_position(self, name: str) -> ca.SX:
        """SX expression of the position of joint ``name``."""
        return self.x[self.state_index(self.joint(name).position)]

    # ------------------------------------------------------------ parameters
    @property
    def nominal(self) -> np.ndarray:
        """Nominal parameter vector, in the order of :attr:`parameters` (a fresh copy each time)."""
        return np.array([q.nominal for q in self.parameters], dtype=float)

    def parameter_vector(
        self,
        preset: str | None = None,
        overrides: Mapping[str, float] | None = None,
    ) -> np.ndarray:
        """Parameter vector from a preset (default: the model's default) and overrides.

        Parameters not named by the preset keep their nominal value.

        Raises
        ------
        ConfigError
            When an override crosses its parameter's hard limits
            (:meth:`Parameter.limit_problem`).
        """
        values = self.nominal
        name = preset or self.default_preset
        if name not in self.presets:
            raise ConfigError(
                f"model {self.name}: no preset {name!r} {have(name, self.presets)}"
            )
        for key, value in self.presets[name].values.items():
            values[self.parameter_index(key)] = float(value)
        for key, value in (overrides or {}).items():
            i = self.parameter_index(key)
            self.parameters[i].check_limits(value, key=f"parameters.{key}")
            values[i] = float(value)
        return values

    def lower_bounds(self) -> np.ndarray:
        return np.array([q.lower for q in self.parameters], dtype=float)

    def upper_bounds(self) -> np.ndarray:
        return np.array([q.upper for q in self.parameters], dtype=float)

    def equilibrium(self, name: str) -> Equilibrium:
        if name not in self.equilibria:
            raise ConfigError(
                f"model {self.name}: no equilibrium {name!r} {have(name, self.equilibria)}"
            )
        return self.equilibria[name]

    # ------------------------------------------------------ CasADi functions
    def cached(self, kind: Derived, key: Hashable, build: Callable[[], _T]) -> _T:
        """The object of ``kind`` and ``key`` built from this model: built once by ``build()``, then kept.

        Parameters
        ----------
        kind : Derived
            What is built (one member per builder).
        key : hashable
            Which variant of it (e.g. ``(discretization, dt)``).
        build : callable
            Builds the object when it is not kept yet.
        """
        if not isinstance(kind, Derived):
            raise TypeError(f"cached: expected a Derived kind, found {kind!r}")
        full = (kind, key)
        if full not in self._cache:
            self._cache[full] = build()
        return self._cache[full]

    def _function(self, key: str, build: Callable[[], ca.Function]) -> ca.Function:
        return self.cached(Derived.MODEL_FUNCTION, key, build)

    @property
    def f(self) -> ca.Function:
        """``f(x, u, p) -> xdot`` with zero external joint forces."""

        def build() -> ca.Function:
            xdot = ca.substitute(self.xdot, self.tau, ca.DM.zeros(self.tau.shape))
            return ca.Function("f", [self.x, self.u, self.p], [xdot], ["x", "u", "p"], ["xdot"])

        return self._function("f", build)

    @property
    def f_tau(self) -> ca.Function:
        """``f(x, u, p, tau) -> xdot`` with explicit joint forces."""
        return self._function(
            "f_tau",
            lambda: ca.Function(
                "f_tau", [self.x, self.u, self.p, self.tau], [self.xdot], ["x", "u", "p", "tau"], ["xdot"]
            ),
        )

    @property
    def h(self) -> ca.Function:
        """``h(x, p) -> y``."""
        return self._function(
            "h", lambda: ca.Function("h", [self.x, self.p], [self.y], ["x", "p"], ["y"])
        )

    @property
    def energy_function(self) -> ca.Function | None:
        """``E(x, p) -> energy`` in J, or None when the model defines none."""
        if self.energy is None:
            return None
        return self._function(
            "energy", lambda: ca.Function("E", [self.x, self.p], [self.energy], ["x", "p"], ["E"])
        )

    # ------------------------------------------------------------- derived
    def with_changes(self, **changes) -> "PlantModel":
        """A copy with some fields replaced (and a fresh function cache)."""
        from dataclasses import replace

        return replace(self, _cache={}, **changes)

    def describe(self) -> dict:
        """A JSON-ready description for ``pendid models --json``."""
        return {
            "name": self.name,
            "description": self.description,
            "states": [vars(s) for s in self.states],
            "inputs": [vars(s) for s in self.inputs],
            "outputs": [vars(s) for s in self.outputs],
            "joints": [vars(j) for j in self.joints],
            "parameters": [
                {
                    "name": q.name,
                    "nominal": q.nominal,
                    "lower": q.lower,
                    "upper": q.upper,
                    "unit": q.unit,
                    "kind": q.kind,
                    "hard_limits": q.limit_text(),
                    "source": q.source,
                    "description": q.description,
                }
                for q in self.parameters
            ],
            "presets": {
                name: {"source": pr.source, "values": dict(pr.values)} for name, pr in self.presets.items()
            },
            "default_preset": self.default_preset,
            "equilibria": {
                name: {"x": list(eq.x), "u": list(eq.u), "description": eq.description}
                for name, eq in self.equilibria.items()
            },
            "effects": list(self.effects),
        }


class ModelBuilder:
    """Declare a rig's symbols and equations, then :meth:`build` a :class:`PlantModel`.

    Example
    -------
    >>> b = ModelBuilder("pendulum", "a pendulum")
    >>> q = b.state("q", "rad"); w = b.state("w", "rad/s")
    >>> tau_in = b.input("tau", "N m")
    >>> m = b.parameter("m", 1.0, 0.1, 10.0, "kg", "example")
    >>> t_ext = b.joint("pivot", position="q", velocity="w", unit="N m")
    >>> b.ode(q=w, w=(tau_in + t_ext - m * 9.81 * ca.sin(q)) / m)
    >>> b.output("q", q, "rad")
    """

    def __init__(self, name: str, description: str):
        self.name = name
        self.description = description
        self._states: list[tuple[Signal, ca.SX]] = []
        self._inputs: list[tuple[Signal, ca.SX]] = []
        self._params: list[tuple[Parameter, ca.SX]] = []
        self._joints: list[tuple[Joint, ca.SX, ca.SX | None]] = []
        self._outputs: list[tuple[Signal, ca.SX]] = []
        self._ode: dict[str, ca.SX] = {}
        self._energy: ca.SX | None = None
        self._conservative: dict[str, float] = {}
        self._equilibria: dict[str, Equilibrium] = {}
        self._presets: dict[str, Preset] = {}
        self._default_preset: str | None = None
        self._stiff = False

    def state(self, name: str, unit: str, description: str = "") -> ca.SX:
        sym = ca.SX.sym(name)
        self._states.append((Signal(name, unit, description), sym))
        return sym

    def input(self, name: str, unit: str, description: str = "") -> ca.SX:
        sym = ca.SX.sym(name)
        self._inputs.append((Signal(name, unit, description), sym))
        return sym

    def parameter(
        self,
        name: str,
        nominal: float,
        lower: float,
        upper: float,
        unit: str,
        source: str,
        description: str = "",
        *,
        kind: str = "real",
        hard_lower: float | None = None,
        hard_upper: float | None = None,
    ) -> ca.SX:
        """Declare a parameter (see :class:`Parameter`); returns its symbol.

        ``kind`` (``positive``, ``nonnegative``, ``fraction``, ``real``) sets
        the hard limits no config may cross; ``hard_lower``/``hard_upper``
        replace them explicitly.
        """
        sym = ca.SX.sym(name)
        self._params.append((Parameter(name, float(nominal), float(lower), float(upper), unit, source, description,
                                       kind=kind, hard_lower=hard_lower, hard_upper=hard_upper), sym))
        return sym

    def joint(
        self,
        name: str,
        *,
        position: str,
        velocity: str,
        unit: str,
        description: str = "",
        velocity_expr: ca.SX | None = None,
    ) -> ca.SX:
        """Declare a joint; returns the symbol of the external generalised force on it.

        ``velocity`` names the state holding the joint velocity; when no state
        does, pass its expression in the declared states as ``velocity_expr``.
        """
        sym = ca.SX.sym(f"tau_{name}")
        self._joints.append((Joint(name, position, velocity, unit, description), sym, velocity_expr))
        return sym

    def ode(self, **derivatives: ca.SX) -> None:
        """Set ``d(state)/dt`` for named states."""
        for key, expr in derivatives.items():
            self._ode[key] = expr

    def output(self, name: str, expr: ca.SX, unit: str, description: str = "") -> None:
        self._outputs.append((Signal(name, unit, description), expr))

    def energy(self, expr: ca.SX, *, conservative: Mapping[str, float]) -> None:
        """Total energy in J and the parameter values that make the model conservative."""
        self._energy = expr
        self._conservative = dict(conservative)

    def equilibrium(self, name: str, x: Sequence[float], u: Sequence[float], description: str = "") -> None:
        self._equilibria[name] = Equilibrium(name, tuple(float(v) for v in x), tuple(float(v) for v in u), description)

    def preset(self, name: str, values: Mapping[str, float], source: str, *, default: bool = False) -> None:
        self._presets[name] = Preset(name, dict(values), source)
        if default or self._default_preset is None:
            self._default_preset = name

    def stiff(self, value: bool = True) -> None:
        """Mark the model stiff: the simulator then defaults to an implicit integrator."""
        self._stiff = value

    def build(self) -> PlantModel:
        state_names = [s.name for s, _ in self._states]
        missing = [n for n in state_names if n not in self._ode]
        extra = [n for n in self._ode if n not in state_names]
        if missing or extra:
            raise ValueError(f"model {self.name}: ODE missing for {missing}, unknown states {extra}")
        params = {q.name: q for q, _ in self._params}
        for pr in self._presets.values():
            unknown = set(pr.values) - set(params)
            if unknown:
                raise ValueError(f"model {self.name}: preset {pr.name} names unknown parameters {sorted(unknown)}")
            for key, value in pr.values.items():
                params[key].check_limits(value, key=f"model {self.name}: preset {pr.name}: {key}")
        x = ca.vertcat(*[s for _, s in self._states])
        u = ca.vertcat(*[s for _, s in self._inputs])
        p = ca.vertcat(*[s for _, s in self._params])
        tau = ca.vertcat(*[s for _, s, _ in self._joints]) if self._joints else ca.SX(0, 1)
        states = {sig.name: sym for sig, sym in self._states}
        joint_velocities = []
        for joint, _, expr in self._joints:
            if expr is None:
                if joint.velocity not in states:
                    raise ValueError(f"model {self.name}: joint {joint.name} velocity state {joint.velocity!r} unknown")
                expr = states[joint.velocity]
            if joint.position not in states:
                raise ValueError(f"model {self.name}: joint {joint.name} position state {joint.position!r} unknown")
            joint_velocities.append(expr)
        xdot = ca.vertcat(*[self._ode[n] for n in state_names])
        y = ca.vertcat(*[e for _, e in self._outputs])
        if self._default_preset is None:
            self._presets["nominal"] = Preset("nominal", {}, "parameter table")
            self._default_preset = "nominal"
        return PlantModel(
            name=self.name,
            description=self.description,
            states=tuple(s for s, _ in self._states),
            inputs=tuple(s for s, _ in self._inputs),
            outputs=tuple(s for s, _ in self._outputs),
            parameters=tuple(q for q, _ in self._params),
            joints=tuple(j for j, _, _ in self._joints),
            joint_velocities=tuple(joint_velocities),
            x=x,
            u=u,
            p=p,
            tau=tau,
            xdot=xdot,
            y=y,
            energy=self._energy,
            conservative=self._conservative,
            equilibria=dict(self._equilibria),
            presets=dict(self._presets),
            default_preset=self._default_preset,
            stiff=self._stiff,
        )
