"""Which parameters are estimated, and how they map onto the model's parameter vector.

Each model parameter is *free* (estimated), *fixed* (kept at its value) or
*tied* to a free parameter (shares its value).  The map from the free values
``q`` (one per free parameter, physical units) to the model's full vector is
affine: ``p = p_fixed + T q`` with ``T`` a 0/1 matrix (one 1 per free or tied
parameter).  Optimisers work on scaled values ``q_scaled = q / scale`` so that
parameters spanning 1e-4 to 1e2 all have magnitude about one; the scale of a
parameter is the magnitude of its initial value (else of its nominal value or
a bound, see :attr:`pendid.models.base.Parameter.scale`).

A free parameter marked ``per_run`` gets one value per training run (an
input offset or a gain that differs between experiments): the map above
then holds for each run with its own ``q`` (:class:`pendid.identify.problem.Problem`
places the copies in the decision vector); every copy has the parameter's
bounds and scale.

Bounds are the model's, overridden by the config's ``lower``/``upper``; a
tied parameter's bounds are intersected with those of the parameter it is
tied to.  No value or bound may cross the parameter's hard limits (a
positive inertia, a fraction for an efficiency: see
:class:`pendid.models.base.Parameter`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from pendid.config import ParameterConfig, per_run_tied
from pendid.errors import ConfigError
from pendid.models.base import PlantModel
from pendid.parameters import parameter_values

__all__ = ["ParameterEntries", "ParameterSet"]


def _as_config(name: str, spec: Any) -> ParameterConfig:
    if isinstance(spec, ParameterConfig):
        return spec
    if isinstance(spec, Mapping):
        try:
            return ParameterConfig(**spec)
        except Exception as exc:  # pydantic ValidationError -> one line
            first = str(exc).splitlines()
            raise ConfigError(f"parameters.{name}: {first[-1] if first else exc}") from None
    raise ConfigError(f"parameters.{name}: expected a mapping (value, lower, upper, free, tie, per_run), found {spec!r}")


class ParameterEntries:
    """Scale and bounds of a problem's parameter entries: ``self.params`` (:class:`ParameterSet`) at ``self.q_free``.

    The one definition for both objectives' problems
    (:class:`pendid.identify.problem.Problem`,
    :class:`pendid.identify.prediction_error.LikelihoodProblem`).
    """

    @property
    def q_scale(self) -> np.ndarray:
        """Scale of each parameter entry of ``z`` (that of its parameter), shape (n_q,)."""
        return self.params.scale[self.q_free]

    @property
    def q_lower(self) -> np.ndarray:
        return self.params.q_lower[self.q_free]

    @property
    def q_upper(self) -> np.ndarray:
        return self.params.q_upper[self.q_free]


@dataclass(frozen=True)
class ParameterSet:
    """Free, fixed and tied parameters of a model, with values, bounds and scales.

    Attributes
    ----------
    names : list of str
        All model parameter names, model order.
    values : ndarray, shape (np,)
        Initial (for fixed ones: final) values, physical units.
    nominal, lower, upper : ndarray, shape (np,)
        Nominal value and bounds of every parameter (config overrides applied).
    free : list of str
        Names of the estimated parameters, model order.
    tied : dict
        Tied parameter name -> name of the free parameter it follows.
    scale : ndarray, shape (n_free,)
        Scale of each free parameter (physical value = scale * scaled value).
    per_run : tuple of str
        Free parameters fitted with one value per training run (``free`` order).
    """

    names: tuple[str, ...]
    values: np.ndarray
    nominal: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    free: tuple[str, ...]
    tied: Mapping[str, str]
    scale: np.ndarray
    warnings: tuple[str, ...] = ()
    per_run: tuple[str, ...] = ()

    # ---------------------------------------------------------------- build
    @classmethod
    def build(
        cls,
        model: PlantModel,
        *,
        free: Sequence[str] | None = None,
        parameters: Mapping[str, Any] | None = None,
        preset: str | None = None,
        effects: Sequence = (),
    ) -> "ParameterSet":
        """Resolve values, bounds and the free/fixed/tied role of every parameter.

        Parameters
        ----------
        model : PlantModel
        free : sequence of str, optional
            Names of parameters to estimate (in addition to those marked
            ``free`` in ``parameters``).
        parameters : mapping of name -> ParameterConfig (or dict), optional
            Per-parameter value, bounds, ``free`` and ``tie``.
        preset : str, optional
            Preset giving the initial values (default: the model's default).
        effects : sequence, optional
            The config's ``extensions``: their ``values`` override the preset
            (:func:`pendid.parameters.parameter_values`, the one rule).
        """
        names = model.parameter_names
        specs = {k: _as_config(k, v) for k, v in (parameters or {}).items()}
        _check_names(model, list(specs) + list(free or []))
        values = parameter_values(model, preset=preset, effects=effects)
        lower = model.lower_bounds()
        upper = model.upper_bounds()
        # "nominal" in reports: the preset's value (the source's, with the effects'), before config overrides
        nominal = values.copy()
        is_free = np.zeros(len(names), dtype=bool)
        for name in free or []:
            is_free[names.index(name)] = True
        _apply_specs(model, specs, values, lower, upper, is_free)
        tied = _resolve_ties(model, specs, lower, upper, is_free)
        free_names = [n for n, f in zip(names, is_free) if f]
        warnings = _check_free(names, specs, free_names, values, lower, upper)
        for name, target in tied.items():
            values[names.index(name)] = values[names.index(target)]
        scale = np.array([cls._scale_of(model, names.index(n), values, lower, upper) for n in free_names])
        return cls(
            names=tuple(names),
            values=values,
            nominal=nominal,
            lower=lower,
            upper=upper,
            free=tuple(free_names),
            tied=tied,
            scale=scale,
            warnings=tuple(warnings),
            per_run=tuple(n for n in free_names if getattr(specs.get(n), "per_run", False)),
        )

    def refit(self, values: np.ndarray, free: Sequence[str] = ()) -> "ParameterSet":
        """The same parameters with ``values`` and only ``free`` estimated (shared, not per run); the rest fixed.

        Parameters tied to one of ``free`` stay tied.  For the validation
        runs: initial states and per-run parameters estimated with the
        identified ones fixed.
        """
        free = tuple(n for n in self.free if n in set(free))
        values = np.asarray(values, dtype=float).copy()
        return ParameterSet(
            names=self.names, values=values, nominal=self.nominal, lower=self.lower, upper=self.upper,
            free=free, tied={k: v for k, v in self.tied.items() if v in free},
            scale=np.array([self.scale[self.free.index(n)] for n in free]), warnings=(),
        )

    @staticmethod
    def _scale_of(model: PlantModel, i: int, values, lower, upper) -> float:
        for v in (values[i], model.parameters[i].nominal, upper[i], lower[i]):
            if v != 0.0 and np.isfinite(v):
                return abs(float(v))
        return 1.0

    # ------------------------------------------------------------ mapping
    def entries(self, run_series: Sequence[str]) -> tuple[np.ndarray, np.ndarray, tuple[str, ...], tuple[str, ...]]:
        """The estimated entries for runs of the given series: a shared parameter once, a per-run one per series.

        Parameters
        ----------
        run_series : sequence of str
            The series (a run's name, or the run a ``split`` piece belongs to) of every run.

        Returns
        -------
        columns : ndarray of int, shape (n_runs, n_free)
            The entry holding run ``r``'s value of free parameter ``j``.
        entry_free : ndarray of int, shape (n_entries,)
            The free parameter (index into :attr:`free`) of every entry.
        names : tuple of str
            ``name``, or ``name[series]`` for a per-run copy.
        series : tuple of str
            The series, in the order of the copies (empty without per-run parameters).

        Raises
        ------
        ConfigError
            A per-run parameter with fewer than two series.
        """
        series = tuple(dict.fromkeys(run_series))
        if self.per_run and len(series) < 2:
            raise ConfigError(
                f"parameters.{self.per_run[0]}.per_run: one value per training run needs at least two "
                f"training runs, found {len(series)} ({', '.join(series)}); make it shared (drop per_run)"
            )
        cols = np.zeros((len(run_series), self.n_free), dtype=int)
        entry_free: list[int] = []
        names: list[str] = []
        for j, name in enumerate(self.free):
            if name in self.per_run:
                first = len(entry_free)
                entry_free.extend([j] * len(series))
                names.extend(f"{name}[{g}]" for g in series)
                cols[:, j] = [first + series.index(g) for g in run_series]
            else:
                cols[:, j] = len(entry_free)
                entry_free.append(j)
                names.append(name)
        return cols, np.array(entry_free, dtype=int), tuple(names), series if self.per_run else ()

    @property
    def n_free(self) -> int:
        return len(self.free)

    @property
    def free_index(self) -> np.ndarray:
        """Model indices of the free parameters."""
        return np.array([self.names.index(n) for n in self.free], dtype=int)

    @property
    def free_mask(self) -> np.ndarray:
        """Boolean mask over all parameters: True where estimated."""
        mask = np.zeros(len(self.names), dtype=bool)
        mask[self.free_index] = True
        return mask

    @property
    def T(self) -> np.ndarray:
        """``(np, n_free)`` 0/1 matrix: ``p = p_fixed + T q``."""
        T = np.zeros((len(self.names), self.n_free))
        for j, name in enumerate(self.free):
            T[self.names.index(name), j] = 1.0
        for name, target in self.tied.items():
            T[self.names.index(name), self.free.index(target)] = 1.0
        return T

    @property
    def p_fixed(self) -> np.ndarray:
        """Full vector with the free and tied entries set to zero."""
        p = self.values.copy()
        p[self.T.sum(axis=1) > 0] = 0.0
        return p

    @property
    def q0(self) -> np.ndarray:
        """Initial values of the free parameters, physical units."""
        return self.values[self.free_index].copy()

    @property
    def q_lower(self) -> np.ndarray:
        return self.lower[self.free_index].copy()

    @property
    def q_upper(self) -> np.ndarray:
        return self.upper[self.free_index].copy()

    def full(self, q: np.ndarray) -> np.ndarray:
        """Full parameter vector for free values ``q`` (physical units)."""
        return self.p_fixed + self.T @ np.asarray(q, dtype=float)


def _check_names(model: PlantModel, named: Sequence[str]) -> None:
    """Every name given in ``parameters`` or ``free`` is a parameter of the model."""
    names = model.parameter_names
    for name in named:
        if name not in names:
            hint = (" (initial states are estimated per run with identify.estimate_initial_state)"
                    if name in model.state_names else "")
            raise ConfigError(
                f"parameters.{name}: model {model.name} has no such parameter (have: {', '.join(names)}){hint}"
            )


def _apply_specs(model: PlantModel, specs: dict, values, lower, upper, is_free) -> None:
    """The config's values, bounds and ``free`` flags, in place, within each parameter's hard limits."""
    names = model.parameter_names
    for name, spec in specs.items():
        i = names.index(name)
        par = model.parameters[i]
        for key in ("value", "lower", "upper"):  # hard limits no config may cross (Parameter.limits)
            if getattr(spec, key) is not None:
                par.check_limits(getattr(spec, key), key=f"parameters.{name}.{key}")
        if spec.lower is not None:
            lower[i] = spec.lower
        if spec.upper is not None:
            upper[i] = spec.upper
        if lower[i] > upper[i]:
            raise ConfigError(f"parameters.{name}: lower bound {lower[i]:g} > upper bound {upper[i]:g}")
        if spec.value is not None:
            values[i] = spec.value
        if spec.free:
            is_free[i] = True


def _resolve_ties(model: PlantModel, specs: dict, lower, upper, is_free) -> dict[str, str]:
    """Tied name -> the free parameter it follows; a tie narrows the target's bounds (in place)."""
    names = model.parameter_names
    tied: dict[str, str] = {}
    for name, spec in specs.items():
        if spec.tie is None:
            continue
        if spec.tie not in names:
            raise ConfigError(f"parameters.{name}.tie: model {model.name} has no parameter {spec.tie!r}")
        if not is_free[names.index(spec.tie)]:
            raise ConfigError(f"parameters.{name}.tie: expected a free parameter, {spec.tie!r} is not free")
        if is_free[names.index(name)]:
            raise ConfigError(f"parameters.{name}: a tied parameter cannot also be free")
        tied[name] = spec.tie
    for name, target in tied.items():
        i, j = names.index(name), names.index(target)
        lo, hi = max(lower[i], lower[j]), min(upper[i], upper[j])
        if lo > hi:
            raise ConfigError(
                f"parameters.{name}.tie: bounds [{lower[i]:g}, {upper[i]:g}] do not overlap those of "
                f"{target} [{lower[j]:g}, {upper[j]:g}]"
            )
        lower[j], upper[j] = lo, hi
    return tied


def _check_free(names, specs: dict, free_names: list[str], values, lower, upper) -> list[str]:
    """``per_run`` only on free, untied parameters; free ones need lower < upper; start values clipped (warnings)."""
    warnings: list[str] = []
    for name, spec in specs.items():
        if getattr(spec, "per_run", False) and spec.tie is not None:
            raise ConfigError(f"parameters.{name}.per_run: {per_run_tied(name, spec.tie)}")
        if getattr(spec, "per_run", False) and name not in free_names:
            raise ConfigError(f"parameters.{name}.per_run: a fixed parameter has one value for every run; "
                              "per_run: true needs free: true")
    for name in free_names:
        i = names.index(name)
        if lower[i] == upper[i]:
            raise ConfigError(
                f"parameters.{name}: a free parameter needs lower < upper, found both {lower[i]:g}"
            )
        if not lower[i] <= values[i] <= upper[i]:
            clipped = float(np.clip(values[i], lower[i], upper[i]))
            warnings.append(
                f"initial value of {name} ({values[i]:g}) is outside its bounds "
                f"[{lower[i]:g}, {upper[i]:g}]; starting from {clipped:g}"
            )
            values[i] = clipped
    return warnings
