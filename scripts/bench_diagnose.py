"""Benchmark of ``pendid diagnose``: detection and false-alarm rates over effects, sizes and noise, and its time.

For every effect of the library on a shipped rig, at a small and a realistic
size, at two sensor noise levels and over several noise draws, the virtual lab
records the runs with that one hidden effect and ``diagnose`` runs with its
default options.  The rigs (``--rig``) and their experiments
(``tests/diagnose/lab.py``, the diagnosis tests' virtual lab):

``furuta`` (default)
    the SRV02 Furuta pendulum (:func:`~tests.diagnose.lab.furuta_spec`:
    5 s + 4 s of pulses and PRBS at 200 Hz, 4096-count encoders); noise in rad.
``cart_pendulum``
    seed 004's pendulum on a velocity-steered cart
    (:func:`~tests.diagnose.lab.cart_spec`: 6 s + 5 s of a release and
    cart-velocity steps at 100 Hz); noise as a factor on seed 004's sensors.
``double_pendulum_cart``
    seed 001's double pendulum on a motor-driven cart
    (:func:`~tests.diagnose.lab.double_pendulum_spec`: 1.5 s + 1 s of
    command chirps at 500 Hz, arms hanging); noise as a factor on seed 001's
    sensors.

A draw is a *detection* when the cause is exactly that effect, and *covered*
when every planted parameter lies in the reported 95 % interval; *other cause
named* counts the draws whose cause holds an effect that was not planted (a
misattribution, worse than naming nothing).  *Confounded, named as a pair*:
of the draws where these runs cannot tell the planted effect from a base
parameter or another candidate (its score test a duplicate, confounded or a
twin, :mod:`pendid.diagnose.score`), those whose diagnosis names it with its
partner (in the verdict's "cannot show" list, as the step's confounded lead,
or chosen with its likeness said).  *Refits at the iteration limit*: of all
refits (friction widths included), those that stopped there.  Clean runs
(no effect) over many draws give the false-alarm rate (any cause at all),
with the whiteness stop on (the default) and off (every score test runs).

Usage::

    python scripts/bench_diagnose.py                 # the full Furuta grid (about 15 minutes on 2 cores)
    python scripts/bench_diagnose.py --quick         # one seed, realistic sizes, one noise level
    python scripts/bench_diagnose.py --seeds 5 --jobs 2 --json bench.json
    python scripts/bench_diagnose.py --rig cart_pendulum --seeds 3 --clean 10      # about 4 minutes
    python scripts/bench_diagnose.py --rig double_pendulum_cart --seeds 3 --clean 10 --jobs 2
    python scripts/bench_diagnose.py --rig double_pendulum_cart --realistic --nominal-noise --only input_delay clean
    python scripts/bench_diagnose.py --jobs 1 --log outcomes.jsonl --spread   # one JSON line per diagnosis as it ends
    python scripts/bench_diagnose.py --table-from outcomes.jsonl      # the table of what finished (a run cut short)

Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

# the virtual-lab experiments are the diagnosis tests' scaffolding (tests/diagnose/lab.py): the repo root on the
# path makes them importable as tests.diagnose.lab (here and in the worker processes, which import this module)
REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

#: effect -> (small values, realistic values, base free parameters or None, base fixed values or None): the Furuta
GRID = {
    "coulomb_friction:arm": ({"Fc_arm": 0.002}, {"Fc_arm": 0.01}, None, None),
    "viscous_friction:pendulum": ({"B_pendulum": 2e-4}, {"B_pendulum": 1e-3},
                                  ("Jarm", "Jp", "lp", "Br", "Rm", "km"), {"Bp": 5e-4}),
    "stiction:arm": ({"Fst_arm": 0.003, "vs_arm": 0.1}, {"Fst_arm": 0.01, "vs_arm": 0.1}, None, None),
    "spring:arm": ({"k_spring_arm": 0.005, "q_rest_arm": 0.3}, {"k_spring_arm": 0.02, "q_rest_arm": 0.3}, None, None),
    "input_saturation": ({"u_sat_inv": 1 / 4.5}, {"u_sat_inv": 1 / 3.0}, None, None),
    "input_deadzone": ({"u_dz": 0.05}, {"u_dz": 0.3}, None, None),
    "input_delay": ({"tau_delay": 0.005}, {"tau_delay": 0.02}, None, None),
    "input_gain": ({"u_gain": 0.95}, {"u_gain": 0.8}, ("Jarm", "Jp", "lp", "Br", "Bp"), None),
    "input_offset": ({"u_offset": 0.02}, {"u_offset": 0.2}, None, None),
    "input_sign": ({"u_sign": -1.0}, {"u_sign": -1.0}, ("Jarm", "Jp", "lp", "Br", "Bp"), None),
    "output_offset:alpha": ({"y_offset_alpha": 0.005}, {"y_offset_alpha": 0.05}, None, None),
    "output_sign:theta": ({"y_sign_theta": -1.0}, {"y_sign_theta": -1.0}, None, None),
}
NOISE = (0.001, 0.005)

#: seed 004's cart pendulum (cart_spec: base free L, zeta; truth L = 0.1258 m, zeta = 0.0327, m = 0.05 kg, so
#: m g L = 0.0617 N m and the seed's own damping c = 2 zeta omega_n m L^2 = 4.6e-4 N m s).  Sizes: seed 004 measured
#: the free swing's decay (zeta, eq. 16: 19 % of the amplitude per period, 0.057 rad from 0.3 rad), so a hidden
#: friction of realistic size accounts for about half of that decay: a Coulomb torque losing 4 Fc / (m g L) =
#: 0.032 rad per period, a viscous one of half the seed's c.  Stiction: a breakaway excess of 1e-3-2e-3 N m (2-3 %
#: of m g L) over a Stribeck velocity of 0.3 rad/s (1.5 mm/s at a 5 mm bearing radius).  The 0.1 rad/s variant is
#: not found: the swing crosses |v| < 0.1 rad/s within 1-3 samples at 100 Hz, so at Fst = 0 (where the score test
#: linearises) the hump changes almost nothing (p = 0.79 at Fst = 5e-3), while the planted stiction acts by a
#: threshold, sticking the pendulum once its swing falls below Fst / (m g L) = 0.08 rad.  A cable on the pendulum:
#: 8 % of the gravity stiffness.  The velocity command (0.1-0.3 m/s in the runs): wheel speed loops that top out
#: at 0.25 m/s, need 0.02 m/s to start turning, deliver 10 % less speed than asked (a proportional speed loop), or
#: drift at 5 mm/s with zero command; a 25 ms (2.5 sample) communication latency; a motor or an encoder wired the
#: other way round.  The angle encoder's zero: the 0.0046 rad seed 004 §2 measured when setting the pendulum to
#: theta = 0 by hand.  output_offset:x is listed to show that it cannot be found: the cart's dynamics do not depend
#: on x and the first cart position is estimated, so an offset of x is that estimate (the score test reports it as
#: a duplicate of x(0)).  "name#label" keys run the effect "name" in a second variant.
CART_GRID = {
    "coulomb_friction:pendulum": ({"Fc_pendulum": 2e-4}, {"Fc_pendulum": 5e-4}, None, None),
    "viscous_friction:pendulum": ({"B_pendulum": 1e-4}, {"B_pendulum": 2.3e-4}, ("L",), {"zeta": 0.0327}),
    "stiction:pendulum": ({"Fst_pendulum": 1e-3, "vs_pendulum": 0.3}, {"Fst_pendulum": 2e-3, "vs_pendulum": 0.3},
                          None, None),
    "stiction:pendulum#vs=0.1": ({"Fst_pendulum": 2e-3, "vs_pendulum": 0.1}, {"Fst_pendulum": 5e-3, "vs_pendulum": 0.1},
                                 None, None),
    "spring:pendulum": ({"k_spring_pendulum": 1e-3, "q_rest_pendulum": 0.1},
                        {"k_spring_pendulum": 5e-3, "q_rest_pendulum": 0.1}, None, None),
    "input_saturation": ({"u_sat_inv": 1 / 0.35}, {"u_sat_inv": 1 / 0.25}, None, None),
    "input_deadzone": ({"u_dz": 0.005}, {"u_dz": 0.02}, None, None),
    "input_delay": ({"tau_delay": 0.005}, {"tau_delay": 0.025}, None, None),
    "input_gain": ({"u_gain": 0.97}, {"u_gain": 0.9}, None, None),
    "input_offset": ({"u_offset": 0.001}, {"u_offset": 0.005}, None, None),
    "input_sign": ({"u_sign": -1.0}, {"u_sign": -1.0}, None, None),
    "output_offset:theta": ({"y_offset_theta": 0.002}, {"y_offset_theta": 0.0046}, None, None),
    "output_offset:x": ({"y_offset_x": 0.002}, {"y_offset_x": 0.01}, None, None),
    "output_sign:theta": ({"y_sign_theta": -1.0}, {"y_sign_theta": -1.0}, None, None),
    "output_sign:x": ({"y_sign_x": -1.0}, {"y_sign_x": -1.0}, None, None),
}

#: seed 001's double pendulum on a cart (double_pendulum_spec: base free I1, I2, Kref; chirps of the command that
#: keep the current mostly inside the amplifier's 8 A limit).  Friction: seed 001 §1.3 warns that the rig's
#: "friction constants are very sensitive to dirt", so the realistic hidden friction doubles the seed's own
#: (Appendix B): the drive's K_dm = 0.0606 N m is 10 N on the cart (times N / r_c3 = 165 1/m), the lower joint's
#: K_d1 = 4e-4 N m.  Viscous friction (the seed sets every K_v = 0): on link1 a damping ratio of 0.1 %-0.35 %
#: of the hanging arm; on the cart 5-20 N s/m, under 1 % of the tacho loop's own 2900 N s/m.  Stiction in the
#: drive: half its Coulomb torque below 0.02 m/s.  A cable on the lower joint: 1.6 % of the arm's gravity stiffness
#: (g h1 = 3.1 N m/rad), relaxed 0.14 rad off hanging.  The command: an input clip at 1.2 V (no value in the seed;
#: the chirp's 1.5 V peaks lose about a quarter), a 0.1 V dead zone, K_ref off by 10 % (seed 001 §3.7.2 tuned it "by
#: inspection"; Kref is then fixed at its nominal, else it is the gain), a 20 mV zero error (§3.7.2: the amplifier's
#: offset was trimmed by hand), a 5 ms latency (2.5 samples), reversed wiring.  Sensors: a 0.01 rad zero error of the
#: lower-arm potentiometer (calibrated by hand, Appendix C.1), a reversed potentiometer (§3.8: the rig's angles
#: came out mirrored against the model and were compensated "by inverting the signs on the angle measurements").
DOUBLE_GRID = {
    "coulomb_friction:cart": ({"Fc_cart": 2.0}, {"Fc_cart": 10.0}, None, None),
    "coulomb_friction:link1": ({"Fc_link1": 2e-4}, {"Fc_link1": 4e-4}, None, None),
    # Kref fixed: through the speed loop B_cart lowers the cart's speed by B / 2900 at every command, as a smaller
    # Kref would (with Kref free the training residuals stay white)
    "viscous_friction:cart": ({"B_cart": 5.0}, {"B_cart": 20.0}, ("I1", "I2"), None),
    "viscous_friction:link1": ({"B_link1": 1.4e-3}, {"B_link1": 5e-3}, None, None),
    "stiction:cart": ({"Fst_cart": 2.0, "vs_cart": 0.02}, {"Fst_cart": 5.0, "vs_cart": 0.02}, None, None),
    "stiction:link1": ({"Fst_link1": 2e-4, "vs_link1": 0.1}, {"Fst_link1": 4e-4, "vs_link1": 0.1}, None, None),
    "spring:link1": ({"k_spring_link1": 0.01, "q_rest_link1": 3.0}, {"k_spring_link1": 0.05, "q_rest_link1": 3.0},
                     None, None),
    "input_saturation": ({"u_sat_inv": 1 / 2.0}, {"u_sat_inv": 1 / 1.2}, None, None),
    "input_deadzone": ({"u_dz": 0.02}, {"u_dz": 0.1}, None, None),
    "input_delay": ({"tau_delay": 0.001}, {"tau_delay": 0.005}, None, None),
    "input_gain": ({"u_gain": 0.97}, {"u_gain": 0.9}, ("I1", "I2"), None),
    "input_offset": ({"u_offset": 0.005}, {"u_offset": 0.02}, None, None),
    "input_sign": ({"u_sign": -1.0}, {"u_sign": -1.0}, ("I1", "I2"), None),
    "output_offset:theta1": ({"y_offset_theta1": 0.002}, {"y_offset_theta1": 0.01}, None, None),
    "output_sign:theta1": ({"y_sign_theta1": -1.0}, {"y_sign_theta1": -1.0}, None, None),
    "output_sign:x": ({"y_sign_x": -1.0}, {"y_sign_x": -1.0}, None, None),
}

#: rig -> (spec function of tests.diagnose.lab, grid, noise levels, unit of the noise levels)
RIGS = {
    "furuta": ("furuta_spec", GRID, NOISE, "rad"),
    "cart_pendulum": ("cart_spec", CART_GRID, (1.0, 3.0), "x nominal"),
    "double_pendulum_cart": ("double_pendulum_spec", DOUBLE_GRID, (1.0, 3.0), "x nominal"),
}


def one(task: dict) -> dict:
    """Record and diagnose one draw; returns the outcome."""
    from pendid.diagnose import DiagnoseConfig, diagnose
    from tests.diagnose import lab
    from tests.diagnose.lab import virtual_experiment

    effect, values, free, fixed = task["effect"], task["values"], task["free"], task["fixed"]
    if effect is not None:
        effect = effect.split("#")[0]  # "name#label": a variant of the effect "name"
    effects = [] if effect is None else [{"name": effect, "values": values}]
    kw = {"free": tuple(free)} if free else {}
    spec_of = getattr(lab, RIGS[task.get("rig", "furuta")][0])
    spec = spec_of(effects, fixed=fixed, seed=task["seed"], noise=task["noise"], **kw)
    options = DiagnoseConfig(jit=False, stop_when_white=task.get("stop_when_white", True))
    with tempfile.TemporaryDirectory() as tmp:
        ex = virtual_experiment(Path(tmp), spec)
        t0, c0 = time.perf_counter(), time.process_time()
        dg = diagnose(ex.cfg, ex.model, ex.runs, options)
        seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    out = {**task, "cause": dg.cause, "seconds": seconds, "cpu_seconds": cpu, "verdict": dg.verdict,
           "delta_criterion": [s.chosen.delta_criterion for s in dg.steps if s.chosen is not None]}
    out.update(honesty(dg, effect))
    if effect is not None:
        out["detected"] = dg.cause == [effect]
        out["first"] = bool(dg.cause) and dg.cause[0] == effect
        covered = None
        if effect in dg.cause:
            est = dg.parameter_estimate(effect)
            covered = all(
                est[k]["ci95"] is not None and est[k]["ci95"][0] <= v <= est[k]["ci95"][1] for k, v in values.items()
            )
        out["covered"] = covered
    return out


def honesty(dg, effect: str | None) -> dict:
    """Whether a confounded planted effect was named as a pair, and how many refits stopped at their iteration limit."""
    fits = [c.fit for s in dg.steps for c in s.candidates if c.fit is not None]
    fits += [s.width.fit for s in dg.steps if s.width is not None and s.width.fit is not None]
    out = {"refits": len(fits), "refits_at_limit": sum(f.status == "iteration limit" for f in fits),
           "confounded": None, "named_as_pair": None}
    first = {c.name: c for c in dg.steps[0].candidates} if dg.steps else {}
    cand = first.get(effect)
    if cand is not None and (cand.score.status == "duplicate" or cand.score.confounded_with or cand.score.twins):
        out["confounded"] = True
        unseen = {i["name"] for i in dg.unseen}
        out["named_as_pair"] = (effect in unseen or any(s.confounded is cand for s in dg.steps)
                                or (cand.chosen and bool(cand.score.confounded_with or cand.score.twins)))
    return out


def tasks(seeds: int, quick: bool, clean_draws: int, rig: str = "furuta", *, realistic: bool = False,
          nominal_noise: bool = False) -> list[dict]:
    out = []
    _, grid, levels, _ = RIGS[rig]
    noises = levels[:1] if quick or nominal_noise else levels
    for effect, (small, real, free, fixed) in grid.items():
        sizes = [("realistic", real)] if quick or realistic else [("small", small), ("realistic", real)]
        for size, values in sizes:
            if size == "small" and small == real:
                continue  # a sign has one size
            for noise in noises:
                for seed in range(1, seeds + 1):
                    out.append({"rig": rig, "effect": effect, "size": size, "values": values, "free": free,
                                "fixed": fixed, "noise": noise, "seed": seed})
    for noise in noises:
        for stop in (True, False):
            for seed in range(1, clean_draws + 1):
                out.append({"rig": rig, "effect": None, "size": "-", "values": {}, "free": None, "fixed": None,
                            "noise": noise, "seed": 100 + seed, "stop_when_white": stop})
    return out


def spread(todo: list[dict]) -> list[dict]:
    """``todo`` reordered by each task's rank within its cell over the cell's size (stable): draw 1 of every cell first."""
    cells: dict[tuple, list[int]] = {}
    for i, t in enumerate(todo):
        cells.setdefault((t["effect"], t["size"], t["noise"], t.get("stop_when_white")), []).append(i)
    rank = {i: k / len(members) for members in cells.values() for k, i in enumerate(members)}
    return [todo[i] for i in sorted(range(len(todo)), key=lambda i: rank[i])]


def table(results: list[dict], unit: str = "rad") -> str:
    lines = [f"| effect | size | noise ({unit}) | draws | detected (exact) | found first | 95 % interval covers "
             "| other cause named | confounded, named as a pair | refits at the iteration limit | s per diagnosis |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    keys = []
    for r in results:
        if r["effect"] is None:
            continue
        k = (r["effect"], r["size"], r["noise"])
        if k not in keys:
            keys.append(k)
    for k in keys:
        rs = [r for r in results if (r["effect"], r["size"], r["noise"]) == k]
        det = sum(r["detected"] for r in rs)
        first = sum(r["first"] for r in rs)
        cov = [r["covered"] for r in rs if r["covered"] is not None]
        name = k[0].split("#")[0]
        other = sorted({c for r in rs for c in r["cause"] if c != name})
        n_other = sum(1 for r in rs if any(c != name for c in r["cause"]))
        values = ", ".join(f"{a} = {b:.4g}" for a, b in rs[0]["values"].items())
        conf = [r for r in rs if r.get("confounded")]
        pairs = f"{sum(bool(r['named_as_pair']) for r in conf)}/{len(conf)}" if conf else "–"
        limit = f"{sum(r.get('refits_at_limit', 0) for r in rs)}/{sum(r.get('refits', 0) for r in rs)}"
        lines.append(
            f"| `{k[0]}` | {k[1]} ({values}) | {k[2]:g} | {len(rs)} | {det}/{len(rs)} | {first}/{len(rs)} "
            f"| {sum(cov)}/{len(cov)} | {n_other}/{len(rs)}{' (' + ', '.join(other) + ')' if other else ''} "
            f"| {pairs} | {limit} | {statistics.median(r['seconds'] for r in rs):.1f} |"
        )
    if not any(r["effect"] is None for r in results):
        return "\n".join(lines)
    lines += ["", f"| clean runs | noise ({unit}) | draws | false alarms | causes named | refits at the iteration limit "
              "| s per diagnosis |", "|---|---|---|---|---|---|---|"]
    for noise in sorted({r["noise"] for r in results if r["effect"] is None}):
        for stop in (True, False):
            rs = [r for r in results if r["effect"] is None and r["noise"] == noise and r.get("stop_when_white") == stop]
            if not rs:
                continue
            alarms = [r for r in rs if r["cause"]]
            named = sorted({c for r in alarms for c in r["cause"]})
            limit = f"{sum(r.get('refits_at_limit', 0) for r in rs)}/{sum(r.get('refits', 0) for r in rs)}"
            lines.append(
                f"| whiteness stop {'on' if stop else 'off'} | {noise:g} | {len(rs)} | {len(alarms)}/{len(rs)} "
                f"| {', '.join(named) or '–'} | {limit} | {statistics.median(r['seconds'] for r in rs):.1f} |"
            )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="noise draws per effect, size and noise level")
    parser.add_argument("--clean", type=int, default=20, help="clean draws per noise level and whiteness setting")
    parser.add_argument("--quick", action="store_true", help="one seed, one noise level, realistic sizes only")
    parser.add_argument("--rig", choices=list(RIGS), default="furuta", help="the rig whose grid runs")
    parser.add_argument("--realistic", action="store_true", help="realistic sizes only")
    parser.add_argument("--nominal-noise", action="store_true", help="the first (nominal) noise level only")
    parser.add_argument("--only", nargs="*", help="only these effects of the grid (and no clean runs unless 'clean')")
    parser.add_argument("--jobs", type=int, default=1, help="parallel processes")
    parser.add_argument("--json", help="also write every outcome to this JSON file")
    parser.add_argument("--spread", action="store_true",
                        help="run the first draw of every cell (effect, size, noise; clean setting) first, then the "
                        "second...: a run cut short covers the whole grid evenly")
    parser.add_argument("--log", help="append each outcome to this JSON-lines file as soon as it is known (a run cut "
                        "short keeps what finished; must not exist)")
    parser.add_argument("--table-from", metavar="JSONL", help="print the table of the outcomes in this --log file and exit")
    args = parser.parse_args(argv)
    if args.table_from:
        results = [json.loads(line) for line in Path(args.table_from).read_text().splitlines() if line.strip()]
        print(table(results, RIGS[results[0].get("rig", "furuta")][3] if results else "rad"))
        cpu = sum(r.get("cpu_seconds", 0.0) for r in results)
        print(f"\n{len(results)} diagnoses in {args.table_from}, {cpu:.0f} s CPU in the diagnoses.")
        return 0
    if args.log and Path(args.log).exists():
        print(f"bench_diagnose: --log {args.log}: expected a new file, found an existing one", file=sys.stderr)
        return 2
    todo = tasks(1 if args.quick else args.seeds, args.quick, 5 if args.quick else args.clean, args.rig,
                 realistic=args.realistic, nominal_noise=args.nominal_noise)
    if args.only is not None:
        todo = [t for t in todo if t["effect"] in args.only or (t["effect"] is None and "clean" in args.only)]
    if args.spread:
        todo = spread(todo)
    t0 = time.perf_counter()
    results = []

    def logged(r: dict) -> dict:
        if args.log:
            with open(args.log, "a") as fh:
                fh.write(json.dumps(r, default=str) + "\n")
        return r

    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            for k, r in enumerate(pool.map(one, todo), 1):
                results.append(logged(r))
                print(f"[{k}/{len(todo)}] {r['effect']} {r['size']} noise {r['noise']} seed {r['seed']}: {r['cause']}",
                      file=sys.stderr, flush=True)
    else:
        for k, task in enumerate(todo, 1):
            r = one(task)
            results.append(logged(r))
            print(f"[{k}/{len(todo)}] {r['effect']} {r['size']} noise {r['noise']} seed {r['seed']}: {r['cause']} "
                  f"({r['seconds']:.1f} s)", file=sys.stderr, flush=True)
    print(table(results, RIGS[args.rig][3]))
    cpu = sum(r["cpu_seconds"] for r in results)
    print(f"\n{len(results)} diagnoses in {time.perf_counter() - t0:.0f} s wall time ({args.jobs} process(es)), "
          f"{cpu:.0f} s CPU in the diagnoses.")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
