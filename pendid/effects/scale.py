"""The rig's own scale, from which the effect library derives its parameters' bounds.

An effect's bounds must fit the rig it is added to: 20 N of Coulomb friction
is a lot on a bench-top cart and nothing on a positioning axis of 100 kg
(whose friction refits all ended at such a bound).  The scale of each joint
comes from the model itself, by CasADi's AD at the default preset and the
model's first equilibrium (zero state otherwise), and, when recorded runs are
given, from the data:

``inertia``
    ``m_j = 1 / (d a_j / d tau_j)``, ``a_j`` the joint's acceleration and
    ``tau_j`` the external force on it (kg on a prismatic joint, kg m^2 on a
    revolute one).
``force``
    The largest of: the force the recorded inputs can exert on the joint,
    ``m_j sum_i |d a_j / d u_i| max|u_i|`` (the input's range times its gain
    onto the joint); on a revolute joint the gravity moment a quarter turn
    away from the equilibrium, ``m_j max |a_j(q_eq +- pi/2)|`` (``m g l`` for a
    pendulum); on a prismatic joint the moving mass's weight ``m_j g`` (dry
    friction ``mu N`` with a friction coefficient ``mu <= 1`` under that
    normal force).
``velocity``, ``travel``
    The 99th percentile of the joint's speed and half the range of its
    position in the runs where an output measures the joint's position
    directly (speed by a central difference over 10 ms); unknown without data.

Each effect's upper bound is the larger of its bench-top bound (the library's
bounds before the scale existed, so the shipped rigs keep theirs) and
:data:`MARGIN` times the bound the scale gives: Coulomb and stiction force
``F``, viscous coefficient ``F / v`` (``v`` the speed, at least
:data:`MIN_SPEED`, or ``1`` unit/s when unknown), spring stiffness ``F / d``
(``d`` the half travel, at least :data:`MIN_TRAVEL`, or ``1`` unit when
unknown), input offsets and dead zones the input's range, output offsets the
output's range.  A config overrides any of them with ``parameters.<name>.lower``
/ ``upper`` for an effect in ``extensions``.

:func:`with_scale` attaches the data's scale to a base model
(``PlantModel.scale``); effects applied afterwards, also by ``pendid
diagnose``, read it through :func:`scale_of`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from pendid.models.base import Derived, PlantModel

__all__ = [
    "GRAVITY",
    "MARGIN",
    "MIN_SPEED",
    "MIN_TRAVEL",
    "JointScale",
    "RigScale",
    "rig_scale",
    "with_scale",
    "scale_of",
    "scaled_upper",
]

GRAVITY = 9.81
"""m/s^2, for the weight on a prismatic joint."""
MARGIN = 2.0
"""Upper bounds are this many times the scale: a friction force at the bound would hold the joint still."""
MIN_SPEED = 0.1
"""rad/s or m/s: the smallest speed a viscous bound ``F / v`` divides by."""
MIN_TRAVEL = 0.1
"""rad or m: the smallest half travel a spring bound ``F / d`` divides by."""
_DIFF_SPAN = 0.01
"""s: half width of the central difference giving joint speeds from measured positions."""


@dataclass(frozen=True)
class JointScale:
    """Magnitudes of one joint (NaN: unknown), in the joint's units.

    Attributes
    ----------
    inertia : float
        kg (prismatic) or kg m^2 (revolute).
    force : float
        N or N m; the largest force acting on the joint, see the module docstring.
    velocity : float
        m/s or rad/s, 99th percentile of the recorded speed.
    travel : float
        m or rad, half the recorded range of the position.
    basis : str
        What gave ``force``, in words.
    """

    inertia: float
    force: float
    velocity: float = math.nan
    travel: float = math.nan
    basis: str = ""


@dataclass(frozen=True)
class RigScale:
    """Scales of every joint, and the ranges of the recorded inputs and outputs (NaN: unknown)."""

    joints: Mapping[str, JointScale]
    inputs: Mapping[str, float] = field(default_factory=dict)
    outputs: Mapping[str, float] = field(default_factory=dict)
    from_data: bool = False

    def to_json(self) -> dict:
        def num(v):
            return float(v) if np.isfinite(v) else None

        return {
            "from_data": self.from_data,
            "joints": {
                n: {"inertia": num(j.inertia), "force": num(j.force), "velocity": num(j.velocity),
                    "travel": num(j.travel), "basis": j.basis}
                for n, j in self.joints.items()
            },
            "inputs": {n: num(v) for n, v in self.inputs.items()},
            "outputs": {n: num(v) for n, v in self.outputs.items()},
        }


def _reference(model: PlantModel) -> tuple[np.ndarray, np.ndarray]:
    if model.equilibria:
        eq = next(iter(model.equilibria.values()))
        return np.array(eq.x, dtype=float), np.array(eq.u, dtype=float)
    return np.zeros(model.nx), np.zeros(model.nu)


def _acceleration_function(model: PlantModel) -> ca.Function:
    """``(x, u, p) -> [a, da/dtau (diagonal), da/du]`` of every joint, at zero joint forces."""
    nj = len(model.joints)
    acc = []
    for v in model.joint_velocities:
        acc.append(ca.mtimes(ca.jacobian(v, model.x), model.xdot))
    a = ca.vertcat(*acc) if acc else ca.SX(0, 1)
    da_dtau = ca.jacobian(a, model.tau)
    diag = ca.vertcat(*[da_dtau[j, j] for j in range(nj)]) if nj else ca.SX(0, 1)
    da_du = ca.jacobian(a, model.u)
    zero = ca.DM.zeros(model.tau.shape)
    outs = [ca.substitute(e, model.tau, zero) for e in (a, diag, da_du)]
    return ca.Function("joint_acc", [model.x, model.u, model.p], outs)


def _position_outputs(model: PlantModel, p: np.ndarray) -> dict[str, tuple[int, float]]:
    """Joint -> (output index, factor) for outputs that measure a joint's position directly (``y = c q``)."""
    J = ca.Function("dy", [model.x, model.p], [ca.jacobian(model.y, model.x)])
    x_ref, _ = _reference(model)
    probe = np.asarray(J(x_ref, p)), np.asarray(J(x_ref + 0.3, p))
    out: dict[str, tuple[int, float]] = {}
    for joint in model.joints:
        i = model.state_index(joint.position)
        for k in range(model.ny):
            rows = [row[k] for row in probe]
            c = rows[0][i]
            if c != 0 and all(np.count_nonzero(r) == 1 and r[i] == c for r in rows):
                out[joint.name] = (k, float(c))
                break
    return out


def _joint_motion(runs, index: int, factor: float) -> tuple[float, float]:
    speeds, lows, highs = [], [], []
    for run in runs:
        q = run.y[:, index] / factor
        ok = np.isfinite(q)
        if ok.sum() < 3:
            continue
        q = q[ok]
        w = max(1, int(round(_DIFF_SPAN / run.dt)))
        if q.size > 2 * w:
            speeds.append(np.abs(q[2 * w:] - q[: -2 * w]) / (2 * w * run.dt))
        lows.append(q.min())
        highs.append(q.max())
    v = float(np.percentile(np.concatenate(speeds), 99)) if speeds else math.nan
    d = 0.5 * float(max(highs) - min(lows)) if lows else math.nan
    return v, d


def _ranges(runs, width: int, attr: str) -> list[float]:
    out = []
    for k in range(width):
        vals = [np.nanmax(np.abs(getattr(r, attr)[:, k])) for r in runs
                if getattr(r, attr).size and np.isfinite(getattr(r, attr)[:, k]).any()]
        out.append(float(max(vals)) if vals else math.nan)
    return out


def rig_scale(model: PlantModel, runs: Sequence | None = None, p: np.ndarray | None = None) -> RigScale:
    """The scale of ``model``'s joints, inputs and outputs (see the module docstring).

    Parameters
    ----------
    model : PlantModel
    runs : sequence of pendid.data.Run, optional
        Recorded runs on the model's signals; without them only the model's
        own magnitudes (inertia, gravity, weight) are known.
    p : ndarray, optional
        Parameter vector (default: the model's default preset).
    """
    from pendid.effects.base import joint_kind

    runs = list(runs or ())
    p = model.parameter_vector() if p is None else np.asarray(p, dtype=float)
    u_range = _ranges(runs, model.nu, "u") if runs else [math.nan] * model.nu
    y_range = _ranges(runs, model.ny, "y") if runs else [math.nan] * model.ny
    fun = _acceleration_function(model)
    x_ref, u_ref = _reference(model)
    _, diag, da_du = (np.asarray(v, dtype=float) for v in fun(x_ref, u_ref, p))
    measured = _position_outputs(model, p) if runs else {}
    joints: dict[str, JointScale] = {}
    for j, joint in enumerate(model.joints):
        try:
            kind = joint_kind(model, joint.name).name
        except Exception:  # noqa: BLE001 - a joint unit effects do not know: no scale
            kind = ""
        inv = float(diag[j, 0]) if diag.size else math.nan
        inertia = 1.0 / inv if np.isfinite(inv) and inv > 0 else math.nan
        forces: list[tuple[float, str]] = []
        if np.isfinite(inertia):
            gains = np.abs(da_du[j, :]) if da_du.size else np.zeros(0)
            f_in = inertia * float(np.nansum(gains * np.asarray(u_range))) if runs else math.nan
            if np.isfinite(f_in) and f_in > 0:
                forces.append((f_in, "the recorded inputs' range times their gain onto the joint"))
            if kind == "prismatic":
                forces.append((inertia * GRAVITY, "the weight of the moving mass"))
            elif kind == "revolute":
                i = model.state_index(joint.position)
                g = 0.0
                for d in (math.pi / 2, -math.pi / 2):
                    x = x_ref.copy()
                    x[i] += d
                    g = max(g, abs(float(np.asarray(fun(x, u_ref, p)[0])[j, 0])))
                if inertia * g > 0:
                    forces.append((inertia * g, "the gravity moment a quarter turn from the equilibrium"))
        force, basis = max(forces) if forces else (math.nan, "")
        v, d = _joint_motion(runs, *measured[joint.name]) if joint.name in measured else (math.nan, math.nan)
        joints[joint.name] = JointScale(inertia, force, v, d, basis)
    return RigScale(
        joints=joints,
        inputs=dict(zip(model.input_names, u_range)),
        outputs=dict(zip(model.output_names, y_range)),
        from_data=bool(runs),
    )


def with_scale(model: PlantModel, runs: Sequence | None = None, preset: str | None = None) -> PlantModel:
    """``model`` carrying the scale of the training runs among ``runs`` at ``preset`` (no runs: ``model``)."""
    if not runs:
        return model
    train = [r for r in runs if getattr(r, "role", "train") == "train"] or list(runs)
    return model.with_changes(scale=rig_scale(model, train, model.parameter_vector(preset)))


def scale_of(model: PlantModel) -> RigScale:
    """The model's scale: the one attached by :func:`with_scale`, else the model's own (cached)."""
    if getattr(model, "scale", None) is not None:
        return model.scale
    return model.cached(Derived.RIG_SCALE, None, lambda: rig_scale(model))


def scaled_upper(floor: float, value: float) -> float:
    """``max(floor, MARGIN * value)``, ``floor`` when ``value`` is unknown."""
    if value is None or not np.isfinite(value) or value <= 0:
        return floor
    return max(floor, MARGIN * float(value))
