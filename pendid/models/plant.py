"""The plant model: one CasADi model object that every consumer takes.

:class:`PlantModel` holds a rig's named signals, parameter table and joints
(:mod:`pendid.models.specs`), its symbols and SX expressions ``xdot = f(x, u,
p, tau)`` and ``y = h(x, p)``, and the objects built from it once and kept
on it (:meth:`PlantModel.cached`, one :class:`Derived` kind per builder).
It is made by :class:`~pendid.models.builder.ModelBuilder`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Callable, Hashable, Mapping, TypeVar

import casadi as ca
import numpy as np

from pendid.errors import ConfigError, have
from pendid.models.specs import Equilibrium, Joint, Parameter, Preset, Signal

__all__ = ["Derived", "PlantModel"]

_T = TypeVar("_T")


class Derived(Enum):
    """Kinds of objects built from a model and kept on it (:meth:`PlantModel.cached`).

    One kind per builder; the key beside it says which variant (step size,
    horizon, discretisation, ...), so two builders never share a key.
    """

    MODEL_FUNCTION = "model function"  # f, f_tau, h, energy (pendid.models.plant)
    LINEARIZATION = "linearization"  # Jacobians of f and h (pendid.linear)
    OUTPUT_STATE_MAP = "output state map"  # outputs that are one state (pendid.identify.problem)
    STEP = "step"  # F(x, u, p, h) (pendid.discretization.step_function)
    FIXED_STEP = "fixed step"  # F(x, u, p) over dt (pendid.discretization.fixed_step)
    PLANT_STEP = "plant step"  # step with the input-delay buffer (pendid.simulate.plant_step)
    ROLLOUT = "rollout"  # per-interval rollout (pendid.simulate.interval_rollout_function)
    FIXED_ROLLOUT = "fixed rollout"  # rollout at a fixed dt (pendid.simulate.rollout_function)
    CLOSED_LOOP_STEP = "closed loop step"  # plant and controller (pendid.simulate.closed_loop_step)
    IDENTIFY_CHUNKS = "identify chunks"  # residual/Jacobian chunk functions (pendid.identify.chunks)
    RIG_SCALE = "rig scale"  # the model's own scale (pendid.effects.scale)
    WITH_EFFECT = "with effect"  # the model with one more effect (pendid.effects.apply_effects)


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
