"""The closed-loop harness and the swing-up metrics.

:func:`closed_loop` runs a swing-up controller against the virtual lab's
:class:`~pendid.lab.plant.TruePlant` through the lab's one closed loop
(:func:`pendid.lab.loop.closed_loop`): measure (quantised, noisy), estimate,
decide, hold the input over the sample (zero-order hold, delayed by the
plant's input delay), integrate the plant.

:func:`swingup_metrics` computes what the issue asks for, from the
trajectory alone (so it can be checked on a synthetic one):

* swing-up time: the first sample from which every pendulum angle stays
  within ``tolerance`` (wrapped, rad) of the target for ``hold`` s;
  ``None`` when it never does within the run; and the catch time, the
  first sample with every angle within ``catch_angle`` (seed 002's switching
  instant, comparable with its ``t_switch``);
* peak input, its extremes, and the time spent at the input limit (samples
  whose ``|u|`` is within 0.1 % of the bound, times the sampling period),
  against seed 002's spec of at most 0.1 s at 10 V (§4, Table 5.1);
* extremes of every state, the peak of the non-angle positions (arm angle,
  cart position), and state-bound violations (samples, time, largest excess);
* success: swung up, no state bound violated, no divergence;
* NMPC solve time per step: median, 95th percentile, maximum, the first
  (cold) solve apart, and how many solves exceeded the sampling period.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from pendid.lab.loop import closed_loop as lab_closed_loop
from pendid.nmpc.ocp import wrap_angle
from pendid.nmpc.policies import SolveRecord

__all__ = ["ClosedLoopResult", "closed_loop", "swingup_time", "swingup_metrics", "solver_statistics"]

LIMIT_FRACTION = 1e-3
"""An input counts as at its limit when ``|u| >= (1 - LIMIT_FRACTION) * limit``."""

VIOLATION_TOLERANCE = 1e-6
"""A state violates a bound when it is beyond it by more than this times ``max(1, |bound|)``
(the double pendulum's smooth current clamp reaches 8 A to within 3e-8 A)."""


@dataclass(frozen=True)
class ClosedLoopResult:
    """One closed-loop run.

    Attributes
    ----------
    controller : str
    t : ndarray, shape (N,)
        Sampling instants, s.
    x : ndarray, shape (N, nx)
        True plant states.
    y : ndarray, shape (N, ny)
        Measured (quantised, noisy) outputs.
    x_hat : ndarray, shape (N, nx)
        The state the controller acted on.
    u : ndarray, shape (N, nu)
        Input commanded at each instant, held to the next one.
    mode : ndarray of str, shape (N,)
        ``swing`` or ``balance`` (LQR catch engaged).
    solves : list of SolveRecord
        The NMPC's solves (empty for other controllers).
    plans : list of SolveRecord
        The NMPC's long-horizon plans (tracking mode; solved before the run
        starts and, with re-planning, along it).
    switch_times, release_times : list of float
        Hand-overs to and from the LQR catch, s.
    diverged : bool
        The plant state became non-finite (the run is cut there, NaN after).
    """

    controller: str
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    x_hat: np.ndarray
    u: np.ndarray
    mode: np.ndarray
    solves: list = field(default_factory=list)
    plans: list = field(default_factory=list)
    switch_times: list = field(default_factory=list)
    release_times: list = field(default_factory=list)
    diverged: bool = False


def closed_loop(plant, observer, controller, x0: Sequence[float], duration: float, *, seed: int = 0) -> ClosedLoopResult:
    """Run ``controller`` against ``plant`` from ``x0`` for ``duration`` s (the lab's :func:`pendid.lab.loop.closed_loop`).

    Parameters
    ----------
    plant : pendid.lab.plant.TruePlant
    observer : TrueStateObserver, EncoderObserver or EKFObserver
    controller : SwingupController
        A :class:`pendid.controllers.Policy`.
    x0 : array, shape (nx,)
        True initial state.
    duration : float
        s; the run has ``round(duration / dt) + 1`` samples.
    seed : int
        Seed of the measurement-noise draws.
    """
    model = plant.model
    n = int(round(duration / plant.dt)) + 1
    t = np.arange(n) * plant.dt
    noise = np.random.default_rng(seed).standard_normal(size=(n, model.ny))
    run = lab_closed_loop(plant, controller, x0, t, noise, observer=observer)
    return ClosedLoopResult(
        controller=controller.name,
        t=t,
        x=run.x,
        y=run.y,
        x_hat=run.x_hat,
        u=run.u,
        mode=run.mode,
        solves=list(getattr(controller.swing, "solves", [])),
        plans=list(getattr(controller.swing, "plans", [])),
        switch_times=list(controller.switch_times),
        release_times=list(controller.release_times),
        diverged=run.diverged,
    )


def swingup_time(t: np.ndarray, angle_error: np.ndarray, tolerance: float, hold: float) -> float | None:
    """First instant from which ``angle_error <= tolerance`` for ``hold`` s (None: never).

    Parameters
    ----------
    t : ndarray, shape (N,)
        Uniform sampling instants, s.
    angle_error : ndarray, shape (N,)
        Largest wrapped angle error at each instant, rad (NaN counts as outside).
    """
    t = np.asarray(t, dtype=float)
    inside = np.nan_to_num(np.asarray(angle_error, dtype=float), nan=np.inf) <= tolerance
    if t.size < 2:
        return None
    dt = float(np.median(np.diff(t)))
    m = int(round(hold / dt)) + 1  # samples spanning [t_k, t_k + hold]
    if m > inside.size:
        return None
    csum = np.concatenate([[0], np.cumsum(inside)])
    full = csum[m:] - csum[:-m] == m
    hits = np.flatnonzero(full)
    return float(t[hits[0]]) if hits.size else None


def solver_statistics(solves: Sequence[SolveRecord], period: float) -> dict:
    """Solve-time statistics of an NMPC run against its sampling period ``period`` (s)."""
    if not solves:
        return {}
    times = np.array([s.solve_time for s in solves])
    warm = np.array([s.solve_time for s in solves if not s.cold])
    statuses: dict[str, int] = {}
    for s in solves:
        statuses[s.status] = statuses.get(s.status, 0) + 1
    return {
        "solves": len(solves),
        "period": period,
        "median": float(np.median(times)),
        "p95": float(np.percentile(times, 95)),
        "max": float(np.max(times)),
        "first": float(times[0]),
        "median_warm": float(np.median(warm)) if warm.size else None,
        "max_warm": float(np.max(warm)) if warm.size else None,
        "over_period": int(np.sum(times > period)),
        "median_under_period": bool(np.median(times) < period),
        "iterations_median": float(np.median([s.iterations for s in solves])),
        "failures": int(sum(not s.success for s in solves)),
        "fallbacks": int(sum(s.fallback for s in solves)),
        "statuses": statuses,
    }


def swingup_metrics(
    t: np.ndarray,
    x: np.ndarray,
    u: np.ndarray,
    *,
    state_names: Sequence[str],
    input_names: Sequence[str],
    angles: Sequence[str],
    target: Sequence[float],
    tolerance: float,
    hold: float,
    u_limits: Sequence[float],
    state_bounds: Mapping[str, tuple[float, float]] | None = None,
    positions: Sequence[str] = (),
    limit_time_spec: float | None = 0.1,
    solves: Sequence[SolveRecord] = (),
    period: float | None = None,
    switch_times: Sequence[float] = (),
    diverged: bool = False,
    catch_angle: float = 0.3,
    plans: Sequence[SolveRecord] = (),
) -> dict:
    """The swing-up metrics of one trajectory (see the module docstring).

    Parameters
    ----------
    t : ndarray, shape (N,)
    x : ndarray, shape (N, nx)
        True states.
    u : ndarray, shape (N, nu)
        Inputs held from each instant to the next.
    angles : sequence of str
        Pendulum angles judged against the target modulo 2 pi.
    positions : sequence of str
        Non-angle position states whose peak is reported (arm angle, cart).
    catch_angle : float
        rad; ``catch_time`` is the first instant every angle is this close to
        the target (seed 002 §5.2.1 switches to its LQ controller at 0.3 rad).
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    dt = float(np.median(np.diff(t)))
    names = list(state_names)
    target = np.asarray(target, dtype=float)
    idx = [names.index(a) for a in angles]
    err = np.max(np.abs(wrap_angle(x[:, idx] - target[idx])), axis=1)
    t_up = swingup_time(t, err, tolerance, hold)
    finite = np.all(np.isfinite(x), axis=1)

    violations, respected = _constraint_violations(x[finite], names, state_bounds, dt)
    xf = x[finite]
    out = {
        "success": bool(t_up is not None and respected and not diverged),
        "swung_up": t_up is not None,
        "swingup_time": t_up,
        "tolerance": tolerance,
        "hold": hold,
        "final_angle_error": float(err[finite][-1]) if np.any(finite) else None,
        "catch_time": float(t[np.argmax(err <= catch_angle)]) if np.any(err <= catch_angle) else None,
        "catch_angle": catch_angle,
        "state_at_catch": (
            dict(zip(names, x[int(np.argmax(err <= catch_angle))].tolist())) if np.any(err <= catch_angle) else None
        ),
        "switch_time": float(switch_times[0]) if len(switch_times) else None,
        "hand_overs": len(switch_times),
        **_input_metrics(u, input_names, u_limits, dt, limit_time_spec),
        "peak_positions": {n: float(np.max(np.abs(xf[:, names.index(n)]))) for n in positions},
        "state_extremes": {n: [float(np.min(xf[:, i])), float(np.max(xf[:, i]))] for i, n in enumerate(names)},
        "constraint_violations": violations,
        "constraints_respected": bool(respected),
        "diverged": bool(diverged),
    }
    if solves:
        out["solver"] = solver_statistics(solves, period if period is not None else dt)
    if plans:
        out["planner"] = _planner_statistics(plans)
    return out


def _input_metrics(u: np.ndarray, input_names: Sequence[str], u_limits: Sequence[float], dt: float,
                   limit_time_spec: float | None) -> dict:
    """Peak, extremes and time at the limit of each input (s, samples held for ``dt`` s), in swingup.json's order."""
    u_limits = np.asarray(u_limits, dtype=float)
    at_limit = np.abs(u) >= (1.0 - LIMIT_FRACTION) * u_limits[None, :]
    time_at_limit = {n: float(np.sum(at_limit[:, j]) * dt) for j, n in enumerate(input_names)}
    return {
        "peak_input": {n: float(np.nanmax(np.abs(u[:, j]))) for j, n in enumerate(input_names)},
        "input_max": {n: float(np.nanmax(u[:, j])) for j, n in enumerate(input_names)},
        "input_min": {n: float(np.nanmin(u[:, j])) for j, n in enumerate(input_names)},
        "input_limit": dict(zip(input_names, u_limits.tolist())),
        "time_at_input_limit": time_at_limit,
        "limit_time_spec": limit_time_spec,
        "limit_time_spec_met": (
            None if limit_time_spec is None else bool(all(v <= limit_time_spec + 1e-12 for v in time_at_limit.values()))
        ),
    }


def _constraint_violations(xf: np.ndarray, names: Sequence[str], state_bounds: Mapping[str, tuple[float, float]] | None,
                           dt: float) -> tuple[dict, bool]:
    """Per bounded state of the finite samples ``xf``: samples, time (s) and largest excess outside its bounds."""
    names = list(names)
    violations = {}
    respected = True
    for name, (lo, hi) in (state_bounds or {}).items():
        v = xf[:, names.index(name)]
        excess = np.maximum(v - hi, lo - v)
        bad = excess > VIOLATION_TOLERANCE * max(1.0, abs(lo), abs(hi))
        violations[name] = {
            "bounds": [lo, hi],
            "samples": int(np.sum(bad)),
            "time": float(np.sum(bad) * dt),
            "max_excess": float(max(0.0, np.max(excess))) if v.size else 0.0,
        }
        respected &= not np.any(bad)
    return violations, respected


def _planner_statistics(plans: Sequence[SolveRecord]) -> dict:
    """Solve times (s) of the reference planner's solves."""
    times = [p.solve_time for p in plans]
    return {
        "plans": len(plans),
        "first": float(times[0]),
        "median": float(np.median(times)),
        "max": float(np.max(times)),
        "failures": int(sum(not p.success for p in plans)),
    }
