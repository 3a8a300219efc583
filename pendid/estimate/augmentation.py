"""What a Kalman filter estimates and with which noise: the augmented state and its covariances.

The filtered state ``z`` is the model state, optionally augmented (seed 004
section 2 and seed 002 section 4.3.2 build the plain linear filter; the
augmentation is the usual one of the EKF literature) with

* an *input disturbance* ``d`` per chosen input: the plant is driven by
  ``u + d``; ``d`` is a random walk (``d[k+1] = d[k] + w``);
* *parameters* ``p_j``: random walks too (``random_walk = 0``: a constant
  that the filter learns), replacing the fixed value in ``F`` and ``h``;
* a *generalised force* ``force_<joint>`` per chosen joint (N m on a
  revolute joint, N on a prismatic one): the force the model lacks, a
  random walk added to the joint's external force exactly as an effect adds
  friction or a spring (:func:`pendid.effects.base.add_joint_force`).  The
  filter's model is the rig with one neutral parameter per force
  (:func:`forced_model`), and each force is filtered as an augmented
  parameter of that model, so the step, its Jacobians and the noise are the
  ones above.  Smoothed (:meth:`pendid.estimate.ekf.KalmanFilter.smooth`)
  it is the model error along a run, expressed as a force on the joint.

Noise
-----
``R = diag(measurement variances)``.  From an encoder of ``counts`` counts per
revolution, seed 004 section 2 takes the variance ``(0.5 * 2 pi / counts)^2``
(half a count is the largest error; its eq. 27 gives ``9.4124e-6 rad^2`` for
1024 counts); :func:`pendid.estimate.noise.encoder_variance`.
``Q = diag(process variances)`` per sample on the model states, plus
``G Sigma_u G'`` for white zero-order-hold noise on the inputs (variance per
sample ``Sigma_u``; ``G = dF/du`` at the current estimate, from AD), plus
``random_walk^2 * dt`` on the augmented states (``random_walk`` in unit/sqrt(s)).

:func:`augmented_model` builds the augmented step ``F_aug`` and output map
``h_aug`` with their Jacobians (CasADi AD); :func:`process_covariance`,
:func:`input_variances` and :func:`prior_variances` turn the settings into
the filter's ``Q``, ``Sigma_u`` and ``P0``.  The filter itself is
:class:`pendid.estimate.ekf.KalmanFilter`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from pendid.errors import ConfigError
from pendid.estimate.noise import nonnegative_variance
from pendid.models.base import PlantModel

__all__ = [
    "AugmentedParameter",
    "InputDisturbance",
    "JointForce",
    "force_name",
    "forced_model",
    "force_parameters",
    "check_augmentation",
    "augmented_names",
    "augmented_model",
    "process_covariance",
    "input_variances",
    "direct_states",
    "prior_variances",
]


@dataclass(frozen=True)
class AugmentedParameter:
    """A model parameter estimated by the filter as a random-walk state.

    Parameters
    ----------
    name : str
        Model parameter name.
    std : float
        Initial standard deviation, in the parameter's unit.
    initial : float, optional
        Initial estimate (default: the filter's parameter value).
    random_walk : float
        Standard deviation of the random walk in unit/sqrt(s)
        (0: a constant the filter learns).
    """

    name: str
    std: float
    initial: float | None = None
    random_walk: float = 0.0


@dataclass(frozen=True)
class InputDisturbance:
    """An additive disturbance ``d`` on one input (the plant sees ``u + d``), a random walk.

    Parameters
    ----------
    input : str
        Model input name.
    std : float
        Initial standard deviation, in the input's unit.
    initial : float
        Initial estimate, in the input's unit.
    random_walk : float
        Standard deviation of the random walk in unit/sqrt(s).
    """

    input: str
    std: float
    initial: float = 0.0
    random_walk: float = 0.0


#: bounds of a filtered force's parameter (N m or N): a parameter needs finite bounds; the filter uses none
_UNBOUNDED = 1e9


@dataclass(frozen=True)
class JointForce:
    """A generalised force on one joint, estimated by the filter as a random walk.

    The plant's joint sees the model's forces plus ``force_<joint>``
    (:func:`forced_model`): the force the model lacks there.

    Parameters
    ----------
    joint : str
        Joint name of the model.
    std : float
        Initial standard deviation, N m (revolute) or N (prismatic).
    random_walk : float
        Standard deviation of the random walk in N m/sqrt(s) (N/sqrt(s)):
        how fast the missing force may change along the run.
    initial : float
        Initial estimate, N m or N.
    """

    joint: str
    std: float
    random_walk: float
    initial: float = 0.0


def force_name(joint: str) -> str:
    """Name of the filtered force on ``joint``: ``force_<joint>``."""
    return f"force_{joint}"


def forced_model(model: PlantModel, forces: Sequence[JointForce]) -> PlantModel:
    """``model`` with a parameter ``force_<joint>`` (neutral 0) added to each named joint's external force.

    The force enters the dynamics as every joint effect's does
    (:func:`pendid.effects.base.add_joint_force`: ``tau -> tau + force``);
    at zero force the model is the given one.  Built once per model and set
    of joints (:meth:`PlantModel.cached`), so its compiled step is kept.

    Raises
    ------
    ConfigError
        An unknown joint, a joint given twice, a non-positive ``std`` or a
        negative ``random_walk``.
    """
    from pendid.effects.base import SOURCE, Extension, add_joint_force, joint_kind
    from pendid.models.base import Derived, Parameter

    joints = [f.joint for f in forces]
    for f in forces:
        model.joint(f.joint)
        if joints.count(f.joint) > 1:
            raise ConfigError(f"forces: joint {f.joint} given twice")
        if not f.std > 0 or not f.random_walk >= 0:
            raise ConfigError(f"forces.{f.joint}: expected std > 0 and random_walk >= 0")

    def build() -> PlantModel:
        params = [
            Parameter(force_name(j), 0.0, -_UNBOUNDED, _UNBOUNDED, joint_kind(model, j).force_unit, SOURCE,
                      f"generalised force the model lacks on joint {j} (filtered)")
            for j in joints
        ]
        ext = Extension(model, params)
        forced = model
        for j in joints:  # tau -> tau + e_j force_j, one joint after the other
            forced = forced.with_changes(xdot=add_joint_force(forced, j, ext[force_name(j)]))
        return ext.build("forces:" + ",".join(joints), xdot=forced.xdot)

    return model.cached(Derived.WITH_EFFECT, ("joint_forces", tuple(joints)), build)


def force_parameters(forces: Sequence[JointForce]) -> tuple[AugmentedParameter, ...]:
    """The forces as augmented parameters of :func:`forced_model`'s model."""
    return tuple(AugmentedParameter(force_name(f.joint), f.std, f.initial, f.random_walk) for f in forces)


def check_augmentation(
    model: PlantModel, parameters: Sequence[AugmentedParameter], disturbances: Sequence[InputDisturbance]
) -> None:
    """Refuse unknown or repeated augmented parameters and disturbances, and non-positive spreads."""
    seen: set[str] = set()
    for ap in parameters:
        model.parameter_index(ap.name)
        if ap.name in seen:
            raise ConfigError(f"parameters: {ap.name} augmented twice")
        seen.add(ap.name)
        if not ap.std > 0 or ap.random_walk < 0:
            raise ConfigError(f"parameters.{ap.name}: expected std > 0 and random_walk >= 0")
        if model.input_delay is not None and ap.name == model.input_delay:
            raise ConfigError(f"parameters.{ap.name}: the input delay cannot be an augmented state")
    for dist in disturbances:
        model.input_index(dist.input)
        if f"d_{dist.input}" in seen:
            raise ConfigError(f"disturbances: input {dist.input} given twice")
        seen.add(f"d_{dist.input}")
        if not dist.std > 0 or dist.random_walk < 0:
            raise ConfigError(f"disturbances.{dist.input}: expected std > 0 and random_walk >= 0")


def augmented_names(
    model: PlantModel, parameters: Sequence[AugmentedParameter], disturbances: Sequence[InputDisturbance]
) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Names and units of the filtered states: model states, ``d_<input>`` disturbances, augmented parameters."""
    names = tuple(model.state_names) + tuple(f"d_{d.input}" for d in disturbances) + tuple(
        ap.name for ap in parameters
    )
    units = (
        tuple(s.unit for s in model.states)
        + tuple(model.inputs[model.input_index(d.input)].unit for d in disturbances)
        + tuple(model.parameter(ap.name).unit for ap in parameters)
    )
    return names, units


def process_covariance(
    model: PlantModel,
    dt: float,
    process_variance: Mapping[str, float] | None,
    parameters: Sequence[AugmentedParameter],
    disturbances: Sequence[InputDisturbance],
) -> np.ndarray:
    """Constant per-sample process covariance ``Q`` (nz x nz, diagonal).

    The model states' ``process_variance`` (unit^2 per sample), and
    ``random_walk^2 * dt`` on the disturbances and augmented parameters.
    """
    nx = model.nx
    q = np.zeros(nx + len(disturbances) + len(parameters))
    for name, var in (process_variance or {}).items():
        q[model.state_index(name)] = nonnegative_variance(var, f"process_variance.{name}")
    for j, dist in enumerate(disturbances):
        q[nx + j] = dist.random_walk**2 * dt
    for j, ap in enumerate(parameters):
        q[nx + len(disturbances) + j] = ap.random_walk**2 * dt
    return np.diag(q)


def input_variances(model: PlantModel, input_variance: Mapping[str, float] | None) -> np.ndarray:
    """Per-sample variance ``Sigma_u`` of white zero-order-hold noise on each input, shape (nu,), unit^2."""
    out = np.zeros(model.nu)
    for name, var in (input_variance or {}).items():
        out[model.input_index(name)] = nonnegative_variance(var, f"input_variance.{name}")
    return out


def augmented_model(
    model: PlantModel,
    F: ca.Function,
    h: ca.Function,
    nz: int,
    parameters: Sequence[AugmentedParameter],
    disturbances: Sequence[InputDisturbance],
    output_rows: Sequence[int],
) -> dict:
    """Augmented step, output map and their Jacobians, as CasADi functions.

    Parameters
    ----------
    F : casadi.Function
        ``F(x, u, p) -> x_next`` over one sample.
    h : casadi.Function
        ``h(x, p) -> y``.
    nz : int
        Number of filtered states.
    output_rows : sequence of int
        Rows of ``h`` the filter measures.

    Returns
    -------
    dict
        ``F``: ``F_aug(z, u, p) -> (z_next, A = dz_next/dz, G = dz_next/du)``;
        ``h``: ``h_aug(z, p) -> (y, H = dy/dz)``; ``sym``: ``casadi.SX`` or
        ``casadi.MX``, the symbol type of ``F``.
    """
    sym = ca.SX if F.is_a("SXFunction") else ca.MX
    z = sym.sym("z", nz)
    u = sym.sym("u", model.nu)
    p = sym.sym("p", model.np_)
    nx, nd = model.nx, len(disturbances)
    x = z[:nx]
    u_eff = [u[i] for i in range(model.nu)]
    for j, dist in enumerate(disturbances):
        i = model.input_index(dist.input)
        u_eff[i] = u_eff[i] + z[nx + j]
    p_eff = [p[i] for i in range(model.np_)]
    for j, ap in enumerate(parameters):
        p_eff[model.parameter_index(ap.name)] = z[nx + nd + j]
    u_eff = ca.vertcat(*u_eff)
    p_eff = ca.vertcat(*p_eff)
    x_next = F(x, u_eff, p_eff)
    z_next = ca.vertcat(x_next, z[nx:])
    y_full = h(x, p_eff)
    y = ca.vertcat(*[y_full[i] for i in output_rows])
    f_aug = ca.Function(
        "F_aug", [z, u, p], [z_next, ca.jacobian(z_next, z), ca.jacobian(z_next, u)],
        ["z", "u", "p"], ["z_next", "A", "G"],
    )
    h_aug = ca.Function("h_aug", [z, p], [y, ca.jacobian(y, z)], ["z", "p"], ["y", "H"])
    return {"F": f_aug, "h": h_aug, "sym": sym}


def direct_states(model: PlantModel, p: np.ndarray, measured: Sequence[str], output_rows: Sequence[int]) -> dict[str, str]:
    """Measured output name -> name of the model state it reads directly (``y_i = x_j``).

    Outputs that are not a single state (a sum, a sine, a scaled state) are
    left out.  Checked on the output Jacobian and value at a random point.
    """
    fun = ca.Function("h_direct", [model.x, model.p], [model.y, ca.jacobian(model.y, model.x)])
    x_r = np.random.default_rng(0).normal(size=model.nx)
    y_r, J = (np.array(v, dtype=float) for v in fun(x_r, p))
    out = {}
    for name, row in zip(measured, output_rows):
        nonzero = np.flatnonzero(np.abs(J[row]) > 1e-12)
        if nonzero.size == 1 and abs(J[row, nonzero[0]] - 1.0) < 1e-12 and abs(y_r[row, 0] - x_r[nonzero[0]]) < 1e-9:
            out[name] = model.state_names[nonzero[0]]
    return out


def prior_variances(
    model: PlantModel,
    names: Sequence[str],
    R: np.ndarray,
    measured: Sequence[str],
    direct: Mapping[str, str],
    parameters: Sequence[AugmentedParameter],
    disturbances: Sequence[InputDisturbance],
    overrides: Mapping[str, float] | None = None,
) -> np.ndarray:
    """Diagonal prior covariance ``P0`` of the filtered states ``names``.

    Default variances: a state that a measured output reads directly
    (``direct``, :func:`direct_states`) gets that output's measurement
    variance (``R``); any other model state ``1`` (unit^2); disturbances and
    parameters their ``std^2``.  ``overrides`` maps names of ``names`` to variances.
    """
    var = np.ones(len(names))
    for r, name in enumerate(measured):
        if name in direct:
            var[model.state_index(direct[name])] = R[r, r]
    nx, nd = model.nx, len(disturbances)
    for j, dist in enumerate(disturbances):
        var[nx + j] = dist.std**2
    for j, ap in enumerate(parameters):
        var[nx + nd + j] = ap.std**2
    for name, value in (overrides or {}).items():
        if name not in names:
            raise ConfigError(f"initial_covariance.{name}: no filtered state {name!r} (have: {', '.join(names)})")
        var[list(names).index(name)] = nonnegative_variance(value, f"initial_covariance.{name}")
    return np.diag(var)
