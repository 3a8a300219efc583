"""The swing-up's long-horizon plan: built from the config, read, written and checked.

A tracking NMPC follows a plan (``controllers.nmpc.plan``): solved when the run
starts, or read from a CSV planned offline by ``scripts/plan_swingup.py``
(``plan.reference``).  :func:`build_planner` makes the plan's problem (IPOPT, or the
structured Gauss-Newton SQP) with the settings the tracking NMPC shares
(:func:`nmpc_settings`); :func:`read_trajectory_guess` and :func:`read_plan_reference`
read a plan at the nodes, :func:`write_plan` writes one, :func:`reference_gap` is its
largest continuity gap under the NMPC's own step, and :func:`delay_trajectory` starts
a plan late (a longer plan's guess from a shorter one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from pendid.errors import ConfigError
from pendid.linear import linearize
from pendid.models.base import PlantModel
from pendid.nmpc.ocp import NMPC

if TYPE_CHECKING:
    from pendid.nmpc.experiment import SwingupSetup

__all__ = [
    "nmpc_settings",
    "plan_values",
    "read_trajectory_guess",
    "read_plan_reference",
    "build_planner",
    "write_plan",
    "reference_gap",
    "delay_trajectory",
]


def _hanging_frequency(model: PlantModel, p: np.ndarray, start: str) -> float:
    """Largest oscillation frequency (Hz) of the model linearised at ``start`` (1 Hz if none)."""
    eig = linearize(model, p, at=start).eigenvalues
    omega = float(np.max(np.abs(eig.imag))) if eig.size else 0.0
    return omega / (2 * math.pi) if omega > 1e-6 else 1.0


def read_trajectory_guess(path, nmpc: NMPC, key: str = "guess") -> tuple[np.ndarray, np.ndarray]:
    """States and inputs of a trajectory CSV at ``nmpc``'s nodes (linear interpolation, ends held).

    ``nmpc`` is an :class:`NMPC` or anything with its ``N``, ``dt``, ``dyn.names``
    and ``model.input_names``.  A ``reference`` must reach the last node.

    The CSV has a header line with ``t`` and the planned states and inputs by name
    (``#`` lines skipped), as the trajectories ``pendid swingup`` writes.  ``key``
    names the config key in error messages (``guess`` or ``reference``).
    """
    where = f"swingup.controllers.nmpc.plan.{key}: {path}"
    try:
        lines = [ln for ln in open(path).read().splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
        header = [h.strip() for h in lines[0].split(",")]
        table = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]], dtype=float)
    except (OSError, ValueError, IndexError) as exc:
        raise ConfigError(f"{where}: cannot read the trajectory ({exc})") from None
    names = nmpc.dyn.names + nmpc.model.input_names
    missing = [n for n in ["t", *names] if n not in header]
    if missing:
        raise ConfigError(f"{where}: column(s) {', '.join(missing)} missing (have: {', '.join(header)})")
    t = table[:, header.index("t")]
    nodes = np.arange(nmpc.N + 1) * nmpc.dt
    if key == "reference" and t[-1] < nodes[-1] - 1e-9:
        raise ConfigError(f"{where}: ends at {t[-1]:g} s, before the plan's duration {nodes[-1]:g} s")
    col = {n: np.interp(nodes, t, table[:, header.index(n)]) for n in names}
    X = np.stack([col[n] for n in nmpc.dyn.names], axis=1)
    U = np.stack([col[n][:-1] for n in nmpc.model.input_names], axis=1)
    return X, U


def nmpc_settings(s: SwingupSetup, nc) -> dict:
    """The NMPC keywords the tracking NMPC and its planner share."""
    sw = s.sw
    guess = nc.initial_guess
    return dict(
        dt=nc.dt,
        substeps=nc.substeps,
        weights=nc.weights,
        x_ref=s.x_ref,
        u_ref=s.u_ref,
        angles=sw.angles,
        u_limits=s.u_limits,
        state_bounds=sw.state_bounds,
        terminal=nc.terminal.type,
        terminal_weights=nc.terminal.weights,
        fast_states=sw.controller_model.fast_states,
        qp_solver=nc.solver.qp_solver,
        tol=nc.solver.tol,
        constraint_margin=nc.constraint_margin,
        guess=guess.type,
        guess_amplitude=guess.amplitude,
        guess_frequency=guess.frequency or _hanging_frequency(s.model, s.p, sw.start),
        energy_weight=nc.energy_weight,
    )


def _plan_intervals(nc) -> int:
    intervals = int(round(nc.plan.duration / nc.dt))
    if intervals < nc.horizon:
        raise ConfigError(
            f"swingup.controllers.nmpc.plan.duration: expected at least the horizon "
            f"({nc.horizon * nc.dt:g} s), found {nc.plan.duration:g}"
        )
    return intervals


def plan_values(s: SwingupSetup, nc) -> np.ndarray:
    """The plan's model values: the controller's with ``plan.parameters`` put in."""
    p = s.p.copy()
    for name, value in nc.plan.parameters.items():
        if name not in s.model.parameter_names:
            raise ConfigError(f"swingup.controllers.nmpc.plan.parameters.{name}: model {s.model.name} has no such "
                              f"parameter")
        p[s.model.parameter_index(name)] = float(value)
    return p


def build_planner(s: SwingupSetup, nc=None) -> NMPC:
    """The long-horizon problem of ``nmpc.plan``: IPOPT with the plan's Hessian, or Gauss-Newton SQP.

    ``plan.solver: gauss-newton`` transcribes the plan structured (MX, the step called
    per interval, :class:`~pendid.nmpc.ocp.NMPC`'s ``structured``) and iterates full
    Gauss-Newton steps to ``plan.tol`` (``converge``) when given a guess; without one its
    cold solve is IPOPT's on the same structured problem.  ``plan.parameters`` replace the
    controller model's values in the plan only (the tracking NMPC keeps the rig's).
    """
    nc = nc or s.sw.controllers.nmpc
    if nc is None or nc.plan is None:
        raise ConfigError("swingup.controllers.nmpc.plan: not in the config")
    settings = nmpc_settings(s, nc)
    if nc.plan.input_limit is not None:
        limit = nc.plan.input_limit
        settings["u_limits"] = list(limit) if isinstance(limit, list) else [float(limit)] * s.model.nu
    if nc.plan.constraint_margin is not None:
        settings["constraint_margin"] = nc.plan.constraint_margin
    gn = nc.plan.solver == "gauss-newton"
    if gn:
        settings["tol"] = nc.plan.tol
    p = plan_values(s, nc)
    return NMPC(
        s.model,
        p,
        horizon=_plan_intervals(nc),
        terminal_scale=nc.plan.terminal_scale,
        solver="rti" if gn else "ipopt",
        max_iter=nc.plan.max_iter,
        first_max_iter=nc.plan.max_iter,
        hessian="gauss-newton" if gn else nc.plan.hessian,
        structured=gn,
        converge=gn,
        **settings,
    )


@dataclass(frozen=True)
class _Nodes:
    """What :func:`read_trajectory_guess` needs of an NMPC: its nodes and names."""

    N: int
    dt: float
    dyn: object
    model: PlantModel


def read_plan_reference(s: SwingupSetup, nc=None) -> tuple[np.ndarray, np.ndarray]:
    """The offline plan ``nmpc.plan.reference`` at the plan's nodes (reduced states, inputs)."""
    from pendid.nmpc.ocp import ReducedDynamics

    nc = nc or s.sw.controllers.nmpc
    dyn = ReducedDynamics(s.model, s.sw.controller_model.fast_states)
    nodes = _Nodes(_plan_intervals(nc), nc.dt, dyn, s.model)
    return read_trajectory_guess(s.cfg.resolve(nc.plan.reference), nodes, key="reference")


def write_plan(path, s: SwingupSetup, X: np.ndarray, U: np.ndarray, comments: Sequence[str] = ()) -> None:
    """Write a plan (reduced states ``X`` at its N + 1 nodes, inputs ``U`` over its N intervals) as a CSV.

    The columns are ``t``, the NMPC's states and the inputs, which
    :func:`read_trajectory_guess` reads back; the last row's inputs (no interval
    follows) are the target's.  ``comments`` become ``#`` lines at the top.
    """
    from pendid.nmpc.ocp import ReducedDynamics

    nc = s.sw.controllers.nmpc
    dyn = ReducedDynamics(s.model, s.sw.controller_model.fast_states)
    X = np.asarray(X, dtype=float)
    U = np.vstack([np.asarray(U, dtype=float), s.u_ref[None, :]])
    t = np.arange(X.shape[0]) * nc.dt
    header = ", ".join(["t", *dyn.names, *s.model.input_names])
    lines = [f"# {c}" for c in comments] + [header]
    lines += [", ".join(f"{v:.17g}" for v in row) for row in np.hstack([t[:, None], X, U])]  # exact round trip
    Path(path).write_text("\n".join(lines) + "\n")


def reference_gap(nmpc: NMPC, X: np.ndarray, U: np.ndarray) -> float:
    """Largest continuity gap ``|F(x_k, u_k) - x_{k+1}|`` of a plan under the NMPC's own step ``F``."""
    gaps = [np.max(np.abs(np.array(nmpc.F(X[k], U[k], nmpc.p)).ravel() - X[k + 1])) for k in range(U.shape[0])]
    return float(max(gaps)) if gaps else 0.0


def delay_trajectory(X: np.ndarray, U: np.ndarray, intervals: int, u_rest: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """A trajectory started ``intervals`` steps late: its first state held at rest before it.

    A guess for a longer plan from a shorter one (a 5 s swing-up from a 4 s plan read at
    the 5 s plan's nodes, which holds its upright end): the first ``intervals`` nodes are
    the start ``X[0]`` with input ``u_rest`` (the start's equilibrium input, so the prefix
    has no continuity gap when the start is an equilibrium), then the trajectory, cut to
    the same number of nodes (the part cut off must be its held end).

    Parameters
    ----------
    X : ndarray, shape (N + 1, nx)
        States at the nodes.
    U : ndarray, shape (N, nu)
        Inputs over the intervals.
    intervals : int
        Intervals of rest before the trajectory, ``0 <= intervals <= N``.
    u_rest : array, shape (nu,)
        Input during the rest.
    """
    X = np.asarray(X, dtype=float)
    U = np.asarray(U, dtype=float)
    n = int(intervals)
    if not 0 <= n <= U.shape[0]:
        raise ConfigError(f"delay: expected 0 to {U.shape[0]} intervals, found {n}")
    Xd = np.vstack([np.repeat(X[:1], n, axis=0), X[: X.shape[0] - n]])
    Ud = np.vstack([np.repeat(np.asarray(u_rest, dtype=float)[None, :], n, axis=0), U[: U.shape[0] - n]])
    return Xd, Ud
