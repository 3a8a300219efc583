"""Declare a rig's symbols and equations, then build its :class:`~pendid.models.plant.PlantModel`.

Every rig shipped with pendid (:mod:`pendid.models.furuta`, ...) and a
user's own rig file are written with the same public :class:`ModelBuilder`.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import casadi as ca

from pendid.models.plant import PlantModel
from pendid.models.specs import Equilibrium, Joint, Parameter, Preset, Signal

__all__ = ["ModelBuilder"]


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
