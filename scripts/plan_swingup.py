"""Plan a swing-up offline: the planner of a config's ``nmpc.plan`` section, solved once, written as a CSV.

A tracking NMPC whose ``plan:`` names a ``reference:`` file follows that plan instead of solving
one when the run starts (for a rig whose plan takes minutes: the double pendulum on a cart).
This script makes the file: it builds the planner exactly as ``pendid swingup`` would (the
section's ``duration``, ``hessian``, ``max_iter``, ``terminal_scale``, ``input_limit``,
``constraint_margin``, the NMPC's weights, step and bounds, the controller model), solves it
from the config's initial state, starting from ``plan.guess`` (or ``--guess``), and writes the
states and inputs at the plan's nodes with the solver's status in ``#`` lines.

``plan.solver: gauss-newton`` solves it by Gauss-Newton SQP on the structured problem
(:func:`pendid.nmpc.plans.build_planner`): the double pendulum's 80 intervals of 40 RK4
steps in about 130 MB (IPOPT on the inlined problem: 12 GB with the exact Hessian, 2.3 GB
with Gauss-Newton's).  It converges from a nearby plan, e.g. the earlier plan of a rig
re-identified since (``swingup.controller_model.result``; ``--guess`` the old reference), not
from a poor guess.  The peak memory (RSS) of the run is printed.

Usage::

    python scripts/plan_swingup.py configs/swingup_double_pendulum_cart.yaml [--out FILE] [--guess CSV]
        [--continuation NAME=V1,V2,...] [--delay S]

``--continuation`` plans first with the plan model's parameter ``NAME`` at ``V1``, then at
``V2`` from that plan, and so on, before the config's own value (a homotopy: a plan inside a
current limit 1.5 A lower than the one of the plan it starts from is too far for Gauss-Newton,
0.25 A steps are not).  An intermediate plan is kept when its continuity gaps are below 1e-3.

``--delay S`` starts the guess S s late, the initial state held at rest before it: a longer plan
(``plan.duration``) from a shorter one, e.g. a 5 s plan inside 6 A from the 4 s plan inside 8 A
(:func:`pendid.nmpc.plans.delay_trajectory`).

Without ``--out`` the file is the config's ``plan.reference``.  Exits 1 (writing nothing) when
the solver does not converge, unless ``--keep-unconverged``.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np

from pendid.config import load_config
from pendid.errors import ConfigError
from pendid.nmpc import parse_swingup_config, setup_swingup
from pendid.nmpc.plans import build_planner, delay_trajectory, read_trajectory_guess, reference_gap, write_plan


def _continue(planner, setup, guess, spec: str):
    """The plans of ``--continuation NAME=V1,V2,...`` in turn; returns the last usable one as the next guess.

    A plan is usable (the next one starts from it) when its continuity gaps are below 1e-3.
    The planner's own value of ``NAME`` is put back at the end.
    """
    name, values = spec.split("=")
    index = setup.model.parameter_index(name.strip())
    values = [float(v) for v in values.split(",")]
    final = float(planner.p[index])
    for value in values:
        planner.p[index] = value
        planner.reset()
        step = planner.solve(setup.x0, guess=guess)
        gap = reference_gap(planner, step.X, step.U)
        print(f"continuation {name} = {value:g}: {step.status}, {step.iterations} iterations, "
              f"{step.solve_time:.1f} s, largest gap {gap:.1e}", flush=True)
        if gap < 1e-3 and not step.used_fallback:
            guess = (step.X, step.U)
    planner.p[index] = final
    planner.reset()
    return guess


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("--out", help="CSV to write (default: the config's plan.reference)")
    parser.add_argument("--guess", help="CSV to start from (default: the config's plan.guess)")
    parser.add_argument("--keep-unconverged", action="store_true", help="write the last iterate even if not converged")
    parser.add_argument("--force", action="store_true", help="replace an existing output file")
    parser.add_argument("--continuation", help="NAME=V1,V2,...: plan at these values of NAME first (see above)")
    parser.add_argument("--delay", type=float, default=0.0,
                        help="S: start the guess S s late, the initial state held at rest before it")
    args = parser.parse_args(argv)
    cfg = load_config(args.config)
    sw = parse_swingup_config(cfg)
    nc = sw.controllers.nmpc
    if nc is None or nc.plan is None:
        print(f"{args.config}: no swingup.controllers.nmpc.plan section", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else (cfg.resolve(nc.plan.reference) if nc.plan.reference else None)
    if out is None:
        print(f"{args.config}: give --out (the plan section names no reference file)", file=sys.stderr)
        return 2
    if out.exists() and not args.force:
        print(f"{out}: exists (an earlier plan); give another --out, or --force to replace it", file=sys.stderr)
        return 2
    setup = setup_swingup(cfg, sw)
    t0 = time.perf_counter()
    planner = build_planner(setup, nc)
    guess_path = args.guess or (str(cfg.resolve(nc.plan.guess)) if nc.plan.guess else None)
    guess = read_trajectory_guess(guess_path, planner) if guess_path else None
    if args.delay:
        if guess is None:
            print("--delay: needs a guess (--guess or plan.guess)", file=sys.stderr)
            return 2
        try:
            u_rest = np.array(setup.model.equilibrium(sw.start).u, dtype=float)
            guess = delay_trajectory(*guess, int(round(args.delay / nc.dt)), u_rest)
        except ConfigError as exc:
            print(f"--delay {args.delay:g}: {exc}", file=sys.stderr)
            return 2
    if args.continuation:
        try:
            guess = _continue(planner, setup, guess, args.continuation)
        except (ValueError, ConfigError) as exc:
            print(f"--continuation: expected NAME=V1,V2,... of a model parameter, found {args.continuation!r} "
                  f"({exc})", file=sys.stderr)
            return 2
    step = planner.solve(setup.x0, guess=guess)
    total = time.perf_counter() - t0
    gap = reference_gap(planner, step.X, step.U)
    solver = "Gauss-Newton SQP" if nc.plan.solver == "gauss-newton" else "IPOPT"
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux
    print(f"plan: {step.status}, {step.iterations} iterations, {solver} {step.solve_time:.1f} s ({total:.1f} s with "
          f"building the problem), largest continuity gap {gap:.2e}, peak memory {rss:.0f} MB")
    if not step.success and not args.keep_unconverged:
        print("not converged: nothing written (--keep-unconverged writes the last iterate)", file=sys.stderr)
        return 1
    limits = ", ".join(f"{v:g}" for v in planner.u_limits)
    margin = nc.plan.constraint_margin if nc.plan.constraint_margin is not None else nc.constraint_margin
    comments = [
        f"{cfg.model} swing-up planned offline by scripts/plan_swingup.py {Path(args.config).name}",
        f"planner: {solver}" + (f", hessian {nc.plan.hessian}" if solver == "IPOPT" else f", tol {nc.plan.tol:g}") +
        f", {planner.N} intervals of {nc.dt:g} s, {nc.substeps} RK4 steps each, "
        f"input bound {limits}, state margin {margin:g}",
        f"start: {Path(guess_path).name if guess_path else 'the planner own cold guess'}"
        + (f", delayed {args.delay:g} s" if args.delay else "")
        + (f", continued through {args.continuation}" if args.continuation else ""),
        f"result: {step.status} after {step.iterations} iterations ({step.solve_time:.0f} s); largest continuity gap {gap:.1e}",
    ]
    write_plan(out, setup, step.X, step.U, comments)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
