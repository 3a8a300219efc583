"""The generalised force a fitted model lacks on each joint, along each recorded run, with its uncertainty.

Method
------
The fitted model (a rung of the diagnosis ladder: its parameters and each
run's initial state) is filtered with one random-walk force per joint
(:class:`pendid.estimate.JointForce`, entering the dynamics as an effect's
joint force does) and smoothed by the Rauch-Tung-Striebel pass
(:meth:`pendid.estimate.ekf.KalmanFilter.smooth`), as grey-box practice
does (CTSM's stochastic differential equations with a random-walk state).
What the smoothed force shows is the model's error expressed as a force on
the joint: zero within its band on a model that explains the runs.

Noise
-----
* measurement variance of each measured output: from the run itself, the
  robust spread (median absolute deviation) of its third differences,
  ``var(Delta^3 y) = 20 sigma^2`` for white noise, where the motion of a
  sampled mechanical signal hardly shows (jerk times ``dt^3``);
* each force's random walk :data:`RANDOM_WALK` times the joint's force scale
  ``F`` (:mod:`pendid.effects.scale`) per sqrt(s): the force may change by
  its whole scale in about a tenth of a second; its prior standard
  deviation ``F``.

What a refit of the model would absorb
--------------------------------------
A force that a free parameter of the model already makes (a viscous term
when the damping is free) is not missing: a refit moves the parameter.
:func:`parameter_forces` gives, per free parameter ``theta``, the force on
the joint that a unit change of it is equivalent to,
``(d a_j / d theta) / (d a_j / d tau_j)`` along the smoothed motion
(``a_j`` the joint's acceleration, ``tau_j`` the external force on it; by
AD): the sparse regression always includes these columns
(:mod:`pendid.discover.sparse`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from pendid.data import Run
from pendid.effects.scale import rig_scale
from pendid.errors import DataError
from pendid.estimate import ExtendedKalmanFilter, JointForce
from pendid.models.base import PlantModel

__all__ = ["RANDOM_WALK", "RunForces", "estimate_forces", "noise_variance", "joint_motion", "parameter_forces",
           "force_scales"]

#: random walk of each force, in joint force scales per sqrt(s)
RANDOM_WALK = 0.3

#: smallest measurement standard deviation, in the output's unit (a noiseless signal still rounds)
_MIN_STD = 1e-7


@dataclass
class RunForces:
    """The smoothed forces of one run.

    Attributes
    ----------
    run : str
    role : str
    t : ndarray, shape (N,)
        s.
    joints : tuple of str
    force, std : ndarray, shape (N, nj)
        Smoothed force ``force_<joint>`` and its standard deviation, N m or N.
    x : ndarray, shape (N, nx)
        Smoothed model states.
    u : ndarray, shape (N, nu)
        Recorded inputs.
    nis_mean : float
        Mean normalised innovation squared of the filter (the number of
        measured outputs when it is consistent).
    series : str
        The recorded run it belongs to (the pieces of a ``split`` run share it).
    """

    run: str
    role: str
    t: np.ndarray
    joints: tuple[str, ...]
    force: np.ndarray
    std: np.ndarray
    x: np.ndarray
    u: np.ndarray
    nis_mean: float
    series: str = ""


def noise_variance(y: np.ndarray) -> float:
    """Measurement variance of one output from its third differences (module docstring), unit^2."""
    y = np.asarray(y, dtype=float)
    y = y[np.isfinite(y)]
    if y.size < 8:
        return _MIN_STD**2
    d3 = np.diff(y, 3)
    mad = float(np.median(np.abs(d3 - np.median(d3))))
    sigma = 1.4826 * mad / np.sqrt(20.0)
    if sigma <= 0:  # a quantised, slow signal: most third differences are 0; take their RMS instead
        sigma = float(np.sqrt(np.mean(d3**2) / 20.0))
    return max(sigma, _MIN_STD) ** 2


def force_scales(model: PlantModel, p: np.ndarray, runs: Sequence[Run]) -> dict[str, float]:
    """Each joint's force scale ``F`` on these runs (N m or N; :func:`pendid.effects.scale.rig_scale`), 1 when unknown.

    The largest force the recorded inputs, gravity or the moving weight exert
    on the joint, at the fitted parameters ``p``.
    """
    sc = rig_scale(model, list(runs), np.asarray(p, dtype=float))
    return {j: float(s.force) if np.isfinite(s.force) and s.force > 0 else 1.0 for j, s in sc.joints.items()}


def estimate_forces(
    model: PlantModel,
    p: np.ndarray,
    runs: Sequence[Run],
    x0: Mapping[str, np.ndarray],
    *,
    joints: Sequence[str] | None = None,
    random_walk: float = RANDOM_WALK,
    substeps: int = 4,
    method: str | None = None,
) -> list[RunForces]:
    """Smoothed force on each joint along each run (module docstring).

    Parameters
    ----------
    model : PlantModel
        The fitted model (with its effects).
    p : ndarray
        Its parameter values.
    runs : sequence of Run
        Regularly sampled runs (an irregular run is refused).
    x0 : mapping run name -> initial state
        The fit's initial states (a missing run: its ``x0``).
    joints : sequence of str, optional
        Default: every joint.
    random_walk : float
        In joint force scales per sqrt(s).
    substeps, method
        The filter's integrator (as the identification's ``simulation``).

    Returns
    -------
    list of RunForces

    Raises
    ------
    DataError
        An irregularly sampled run, or a filter that diverged.
    """
    joints = tuple(joints or [j.name for j in model.joints])
    scales = force_scales(model, p, runs)
    forces = [JointForce(j, std=scales[j], random_walk=random_walk * scales[j]) for j in joints]
    out: list[RunForces] = []
    for run in runs:
        if run.irregular:
            raise DataError(f"{run.file}: the force estimate needs a regularly sampled run; run {run.name} is not "
                            "(give it a dt)")
        measured = [n for n in model.output_names if n in run.measured]
        rows = [model.output_index(n) for n in measured]
        R = {n: noise_variance(run.y[:, i]) for n, i in zip(measured, rows)}
        # one filter per run: R, this run's noise, is part of the step (the discretised model is cached)
        ekf = ExtendedKalmanFilter(model, p, run.dt, measurement_variance=R, forces=forces, substeps=substeps,
                                   method=method)
        y = run.y[:, rows]
        _, sm = ekf.smooth(y, run.u, x0=np.asarray(x0.get(run.name, run.x0), dtype=float), t=run.t)
        if sm.diverged:
            raise DataError(f"{run.file}: the force estimate diverged on run {run.name}")
        idx = [sm.index(f"force_{j}") for j in joints]
        out.append(RunForces(run=run.name, role=run.role, t=run.t, joints=joints, force=sm.x[:, idx],
                             std=sm.std[:, idx], x=sm.x[:, :model.nx], u=np.asarray(run.u, dtype=float),
                             nis_mean=sm.mean_nis(), series=run.series or run.name))
    return out


def _acceleration(model: PlantModel, joint: str) -> ca.SX:
    """The joint's acceleration ``d v_j / dt`` along the dynamics (the input held), with the external forces."""
    v = model.joint_velocity(joint)
    return ca.jacobian(v, model.x) @ model.xdot


def joint_motion(model: PlantModel, joint: str, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``(q, v, a)`` of ``joint`` at states ``x`` (N, nx) and inputs ``u`` (N, nu), shape (N, 3).

    ``a`` is the model's acceleration of the joint with no external force.
    """
    q = model.joint_position(joint)
    v = model.joint_velocity(joint)
    a = ca.substitute(_acceleration(model, joint), model.tau, ca.DM.zeros(model.tau.shape))
    fun = ca.Function("motion", [model.x, model.u, model.p], [ca.vertcat(q, v, a)]).map(x.shape[0])
    return np.array(fun(x.T, u.T, np.repeat(p[:, None], x.shape[0], axis=1)), dtype=float).T


def parameter_forces(model: PlantModel, joint: str, free: Sequence[str], x: np.ndarray, u: np.ndarray,
                     p: np.ndarray) -> np.ndarray:
    """Force on ``joint`` equivalent to a unit change of each free parameter, shape (N, len(free)), by AD."""
    if not free:
        return np.zeros((x.shape[0], 0))
    a = _acceleration(model, joint)
    idx = [model.parameter_index(n) for n in free]
    da_dp = ca.jacobian(a, model.p)[:, idx]
    da_dtau = ca.jacobian(a, model.tau)[:, model.joint_index(joint)]
    zero = ca.DM.zeros(model.tau.shape)
    cols = ca.substitute(da_dp / da_dtau, model.tau, zero)
    fun = ca.Function("parameter_forces", [model.x, model.u, model.p], [cols.T]).map(x.shape[0])
    return np.array(fun(x.T, u.T, np.repeat(p[:, None], x.shape[0], axis=1)), dtype=float).T
