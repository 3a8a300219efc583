"""Benchmark of ``pendid diagnose``: detection and false-alarm rates over effects, sizes and noise, and its time.

For every effect of the library on the SRV02 Furuta pendulum
(:func:`pendid.diagnose.lab.furuta_spec`: 5 s + 4 s of pulses and PRBS at
200 Hz, 4096-count encoders), at a small and a realistic size, at two sensor
noise levels and over several noise draws, the virtual lab records the runs
with that one hidden effect and ``diagnose`` runs with its default options.
A draw is a *detection* when the cause is exactly that effect, and *covered*
when every planted parameter lies in the reported 95 % interval; *other cause
named* counts the draws whose cause holds an effect that was not planted (a
misattribution, worse than naming nothing).  Clean runs
(no effect) over many draws give the false-alarm rate (any cause at all),
with the whiteness stop on (the default) and off (every score test runs).

Usage::

    python scripts/bench_diagnose.py                 # the full grid (about 15 minutes on 2 cores)
    python scripts/bench_diagnose.py --quick         # one seed, realistic sizes, one noise level
    python scripts/bench_diagnose.py --seeds 5 --jobs 2 --json bench.json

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

#: effect -> (small values, realistic values, base free parameters or None, base fixed values or None)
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


def one(task: dict) -> dict:
    """Record and diagnose one draw; returns the outcome."""
    from pendid.diagnose import DiagnoseConfig, diagnose
    from pendid.diagnose.lab import furuta_spec, virtual_experiment

    effect, values, free, fixed = task["effect"], task["values"], task["free"], task["fixed"]
    effects = [] if effect is None else [{"name": effect, "values": values}]
    kw = {"free": tuple(free)} if free else {}
    spec = furuta_spec(effects, fixed=fixed, seed=task["seed"], noise=task["noise"], **kw)
    options = DiagnoseConfig(jit=False, stop_when_white=task.get("stop_when_white", True))
    with tempfile.TemporaryDirectory() as tmp:
        ex = virtual_experiment(Path(tmp), spec)
        t0 = time.perf_counter()
        dg = diagnose(ex.cfg, ex.model, ex.runs, options)
        seconds = time.perf_counter() - t0
    out = {**task, "cause": dg.cause, "seconds": seconds, "verdict": dg.verdict,
           "delta_criterion": [s.chosen.delta_criterion for s in dg.steps if s.chosen is not None]}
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


def tasks(seeds: int, quick: bool, clean_draws: int) -> list[dict]:
    out = []
    noises = NOISE[:1] if quick else NOISE
    for effect, (small, real, free, fixed) in GRID.items():
        sizes = [("realistic", real)] if quick else [("small", small), ("realistic", real)]
        for size, values in sizes:
            if size == "small" and small == real:
                continue  # a sign has one size
            for noise in noises:
                for seed in range(1, seeds + 1):
                    out.append({"effect": effect, "size": size, "values": values, "free": free, "fixed": fixed,
                                "noise": noise, "seed": seed})
    for noise in noises:
        for stop in (True, False):
            for seed in range(1, clean_draws + 1):
                out.append({"effect": None, "size": "-", "values": {}, "free": None, "fixed": None, "noise": noise,
                            "seed": 100 + seed, "stop_when_white": stop})
    return out


def table(results: list[dict]) -> str:
    lines = ["| effect | size | noise (rad) | draws | detected (exact) | found first | 95 % interval covers "
             "| other cause named | s per diagnosis |",
             "|---|---|---|---|---|---|---|---|---|"]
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
        other = sorted({c for r in rs for c in r["cause"] if c != k[0]})
        n_other = sum(1 for r in rs if any(c != k[0] for c in r["cause"]))
        values = ", ".join(f"{a} = {b:.4g}" for a, b in rs[0]["values"].items())
        lines.append(
            f"| `{k[0]}` | {k[1]} ({values}) | {k[2]:g} | {len(rs)} | {det}/{len(rs)} | {first}/{len(rs)} "
            f"| {sum(cov)}/{len(cov)} | {n_other}/{len(rs)}{' (' + ', '.join(other) + ')' if other else ''} "
            f"| {statistics.median(r['seconds'] for r in rs):.1f} |"
        )
    lines += ["", "| clean runs | noise (rad) | draws | false alarms | causes named | s per diagnosis |", "|---|---|---|---|---|---|"]
    for noise in sorted({r["noise"] for r in results if r["effect"] is None}):
        for stop in (True, False):
            rs = [r for r in results if r["effect"] is None and r["noise"] == noise and r.get("stop_when_white") == stop]
            if not rs:
                continue
            alarms = [r for r in rs if r["cause"]]
            named = sorted({c for r in alarms for c in r["cause"]})
            lines.append(
                f"| whiteness stop {'on' if stop else 'off'} | {noise:g} | {len(rs)} | {len(alarms)}/{len(rs)} "
                f"| {', '.join(named) or '–'} | {statistics.median(r['seconds'] for r in rs):.1f} |"
            )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="noise draws per effect, size and noise level")
    parser.add_argument("--clean", type=int, default=20, help="clean draws per noise level and whiteness setting")
    parser.add_argument("--quick", action="store_true", help="one noise level, realistic sizes only")
    parser.add_argument("--jobs", type=int, default=1, help="parallel processes")
    parser.add_argument("--json", help="also write every outcome to this JSON file")
    args = parser.parse_args(argv)
    todo = tasks(1 if args.quick else args.seeds, args.quick, 5 if args.quick else args.clean)
    t0 = time.perf_counter()
    results = []
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            for k, r in enumerate(pool.map(one, todo), 1):
                results.append(r)
                print(f"[{k}/{len(todo)}] {r['effect']} {r['size']} noise {r['noise']} seed {r['seed']}: {r['cause']}",
                      file=sys.stderr, flush=True)
    else:
        for k, task in enumerate(todo, 1):
            r = one(task)
            results.append(r)
            print(f"[{k}/{len(todo)}] {r['effect']} {r['size']} noise {r['noise']} seed {r['seed']}: {r['cause']} "
                  f"({r['seconds']:.1f} s)", file=sys.stderr, flush=True)
    print(table(results))
    print(f"\n{len(results)} diagnoses in {time.perf_counter() - t0:.0f} s wall time ({args.jobs} process(es)).")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
