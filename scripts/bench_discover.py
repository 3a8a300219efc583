"""Benchmark of diagnosis beyond the library (:mod:`pendid.discover`): detection, right form and false alarms.

For each true-plant effect the library does not have (:mod:`pendid.lab.extra_effects`)
on a rig of the diagnosis tests' virtual lab (``tests/diagnose/lab.py``), over
several noise draws, the base model is identified without the effect and
:func:`pendid.discover.discover` runs from that fit with the default options:

``pendulum``
    the DFKI simple pendulum (:func:`~tests.diagnose.lab.pendulum_spec`,
    4 s + 3 s at 100 Hz): quadratic drag on its joint, ``Cd = 0.1`` N m s^2/rad^2.
``furuta``
    the SRV02 Furuta pendulum (:func:`~tests.diagnose.lab.furuta_spec`,
    5 s + 4 s at 200 Hz): quadratic drag on the pendulum joint
    (``Cd = 3e-4``: 0.015 N m at 7 rad/s, four times the viscous ``Bp v``),
    a torque ``-A sin(theta)`` on the arm (``A = 0.02`` N m), a hardening
    cable ``-k3 theta^3`` on the arm (``k3 = 0.01`` N m/rad^3).
``cart``
    seed 004's pendulum on a velocity-steered cart (:func:`~tests.diagnose.lab.cart_spec`,
    6 s + 5 s at 100 Hz; the cart is the input, so the pendulum is its only
    joint): quadratic drag on the pendulum joint (``Cd = 4e-4`` N m s^2/rad^2),
    a hardening cable on it (``k3 = 0.04`` N m/rad^3) and a torque
    ``-A sin(theta - q0)`` (``A = 0.006`` N m, ``q0 = 0.1`` rad), whose
    ``sin(theta)`` part is gravity's and only its ``cos(theta)`` part can be
    named; sizes in :data:`CASES`.
``double``
    seed 001's double pendulum on a motor-driven cart
    (:func:`~tests.diagnose.lab.double_pendulum_spec`, 1.5 s + 1 s at 500 Hz):
    quadratic drag on the upper arm (``link2``, ``Cd = 5e-4`` and ``5e-3`` N m s^2/rad^2)
    and a hardening cable on the cart (``k3 = 1000`` N/m^3).

A draw is a *detection* when a discovered term is kept on the planted joint,
of the *right form* when it is exactly the planted term, *covered* when the
planted coefficient lies in its 95 % interval, *located* when nothing was
kept but the verdict locates a force on the planted joint.  Clean runs give
the false alarms: a kept term or a located force on any joint.

Usage::

    python scripts/bench_discover.py --quick            # one seed per case (the simple pendulum and the
                                                        # Furuta about 1 minute on 2 cores, the cart and the
                                                        # double pendulum 1 s and 3-9 s a draw)
    python scripts/bench_discover.py --seeds 5 --clean 10
    python scripts/bench_discover.py --rigs cart --seeds 3 --clean 5   # one rig only

Prints a Markdown table.  Measured (2026-12-17, by hand over seeds 1 to 3 for
the pendulum drag, the arm torque and the cable, seed 1 for the Furuta drag;
clean: 8 pendulum and 5 Furuta draws): every planted case detected, of the
right form and covered; no false alarm and nothing located on clean runs.  A
Furuta pendulum drag of ``Cd = 1e-4`` is not seen (its terms predict nothing
of the estimated force on the left-out run).  Measured 2026-12-18 with
``--rigs cart --seeds 3 --clean 5`` and ``--rigs double --seeds 3 --clean 5``:
the cart's drag 3 of 3 named and covered, its cable 2 of 3 (one located),
its torque's ``cos(theta)`` part 1 of 3 (``const`` in the others), no false
alarm on 5 clean draws; the double pendulum's arm drag ``5e-4`` and cart
cable not seen, the drag ``5e-3`` 3 of 3 named and covered, no term kept on
5 clean draws but a force located on the cart in 2 (README, "Beyond the
library").
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pendid.diagnose import DiagnoseConfig  # noqa: E402
from pendid.diagnose.diagnosis import make_context  # noqa: E402
from pendid.diagnose.refit import fit_from_result  # noqa: E402
from pendid.discover import discover  # noqa: E402
from pendid.identify import Identifier  # noqa: E402
from tests.diagnose.lab import (cart_spec, double_pendulum_spec, furuta_spec, pendulum_spec,  # noqa: E402
                                 virtual_experiment)

#: (rig, effect, values, planted joint, planted term, planted coefficient)
CASES = [
    ("pendulum", "quadratic_drag:pendulum", {"Cd_pendulum": 0.1}, "pendulum", "v_abs_v", -0.1),
    ("furuta", "quadratic_drag:pendulum", {"Cd_pendulum": 3e-4}, "pendulum", "v_abs_v", -3e-4),
    ("furuta", "angle_torque:arm", {"A_arm": 0.02}, "arm", "sin_q", -0.02),
    ("furuta", "hardening_cable:arm", {"k3_arm": 0.01}, "arm", "q3", -0.01),
    # the cart pendulum (m = 0.05 kg, L = 0.1258 m, zeta = 0.0327) swings at up to about 3 rad/s; its viscous
    # damping 2 zeta omega_n m L^2 = 4.6e-4 N m s gives 1.4e-3 N m there, Cd = 4e-4 twice that (a vane on the
    # bob: the bare bob's air drag is a hundred times smaller); half these three sizes is found in 2 of 3 seeds
    ("cart", "quadratic_drag:pendulum", {"Cd_pendulum": 4e-4}, "pendulum", "v_abs_v", -4e-4),
    # gravity gives m g L sin(theta) = 0.062 N m/rad near hanging; at the runs' 0.3 rad a cable with k3 = 0.04
    # adds 1.1e-3 N m, 6 % of gravity's 0.018 N m (a stiff encoder cable over the pivot)
    ("cart", "hardening_cable:pendulum", {"k3_pendulum": 0.04}, "pendulum", "q3", -0.04),
    # a cable pulling towards q0 = 0.1 rad with A = 0.006 N m (10 % of m g L): -A sin(theta - q0) is
    # -A cos(q0) sin(theta), a change of g that the free length L absorbs (measured: with q0 = 0 and A = 0.003
    # nothing is found, seed 1), plus A sin(q0) cos(theta) = 6.0e-4 N m, the part a model without it cannot make
    # (over the runs' +-0.3 rad cos(theta) is within 5 % of a constant)
    ("cart", "angle_torque:pendulum", {"A_pendulum": 0.006, "q0_pendulum": 0.1}, "pendulum", "cos_q",
     0.006 * math.sin(0.1)),
    # the double pendulum on a cart (seed 001, chirps of the command): the upper arm turns at up to 1.7 rad/s, its
    # joint's dry friction Kd2 = 4e-4 N m; drag Cd = 5e-4 gives 1.4e-3 N m there, 3.6 times that friction
    ("double", "quadratic_drag:link2", {"Cd_link2": 5e-4}, "link2", "v_abs_v", -5e-4),
    # ten times that, 0.0145 N m at 1.7 rad/s (a paddle on the arm, not air drag): the smallest size named at seed 1
    # (2.5e-3 is not), to show where the double pendulum's 2.5 s of runs start to see a drag
    ("double", "quadratic_drag:link2", {"Cd_link2": 5e-3}, "link2", "v_abs_v", -5e-3),
    # the cart moves up to 7 cm; a cable chain with k3 = 1000 N/m^3 pulls 0.34 N there, a tenth of the about
    # 4 N that accelerates the cart, arms and reflected motor inertia (2.5 kg) at 1.5 m/s^2
    ("double", "hardening_cable:cart", {"k3_cart": 1000.0}, "cart", "q3", -1000.0),
    # no angle torque: about the hanging arms (theta = pi) a torque -A sin(theta - q0) is a torsion spring, which
    # the library has (spring:<joint>)
]
SPECS = {"pendulum": pendulum_spec, "furuta": furuta_spec, "cart": cart_spec, "double": double_pendulum_spec}
OPTIONS = DiagnoseConfig(jit=False)


def run_case(rig: str, effects: list, seed: int):
    """The Discovery of one recorded draw, and the seconds it took."""
    t0 = time.perf_counter()
    ex = virtual_experiment(Path(tempfile.mkdtemp()) / "lab", SPECS[rig](effects, seed=seed))
    ctx = make_context(ex.cfg, ex.model, ex.runs, OPTIONS)
    est = Identifier(ex.model, parameters=ex.cfg.parameters, preset=ex.cfg.preset, options=ex.cfg.identify,
                     simulation=ex.cfg.simulation, jit=False)
    fit = fit_from_result(ctx, ex.model, est.fit(ex.runs).result_)
    return discover(ctx, fit, OPTIONS), time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="noise draws per planted case")
    ap.add_argument("--clean", type=int, default=5, help="clean draws per rig")
    ap.add_argument("--quick", action="store_true", help="one draw per case and rig")
    ap.add_argument("--rigs", nargs="+", choices=sorted(SPECS), default=list(SPECS),
                    help="rigs to run (default: all)")
    args = ap.parse_args(argv)
    seeds = 1 if args.quick else args.seeds
    clean = 1 if args.quick else args.clean
    print("| rig | planted | draws | detected | right form | covered | located | other joint | first named: seed, "
          "value [95 %] | s per draw |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for rig, effect, values, joint, term, truth in CASES:
        if rig not in args.rigs:
            continue
        counts = dict(detected=0, form=0, covered=0, located=0, other=0)
        first = ""
        seconds = 0.0
        for seed in range(1, seeds + 1):
            dg, s = run_case(rig, [{"name": effect, "values": values}], seed)
            seconds += s
            if dg.chosen is not None:
                found_joint = dg.chosen.name.split(":")[1]
                counts["detected"] += found_joint == joint
                counts["other"] += found_joint != joint
                if dg.chosen.name == f"discovered_term:{joint}:{term}":
                    counts["form"] += 1
                    co = dg.coefficient(term)
                    lo, hi = co["ci95"]
                    first = first or f"{seed}: {co['value']:.4g} [{lo:.4g}, {hi:.4g}]"
                    counts["covered"] += lo <= truth <= hi
            elif any(loc.joint == joint for loc in dg.located):
                counts["located"] += 1
        print(f"| {rig} | {effect} {values} | {seeds} | {counts['detected']} | {counts['form']} | {counts['covered']} "
              f"| {counts['located']} | {counts['other']} | {first} | {seconds / seeds:.1f} |", flush=True)
    print()
    print("| rig | clean draws | false alarms (term kept) | force located | s per draw |")
    print("|---|---|---|---|---|")
    for rig in args.rigs:
        kept = located = 0
        seconds = 0.0
        for seed in range(1, clean + 1):
            dg, s = run_case(rig, [], seed)
            seconds += s
            kept += dg.chosen is not None
            located += bool(dg.located)
        print(f"| {rig} | {clean} | {kept} | {located} | {seconds / clean:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
