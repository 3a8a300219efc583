"""What a rig declares: its signals, parameters (with their hard limits), joints, presets, equilibria.

These are the frozen records a :class:`~pendid.models.builder.ModelBuilder`
collects and a :class:`~pendid.models.plant.PlantModel` carries.  A
:class:`Parameter` knows its physical kind (``positive``, ``nonnegative``,
``fraction``, ``real``) and from it the hard limits no config value or bound
may cross (:meth:`Parameter.limit_problem`), unlike its identification
bounds ``lower``/``upper``, which a config may widen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

from pendid.errors import ConfigError

__all__ = ["Signal", "Parameter", "Joint", "Preset", "Equilibrium", "PARAMETER_KINDS"]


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
