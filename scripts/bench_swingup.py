"""Swing-up benchmark: every rig's NMPC on its true plant, and SRV02 robustness grids.

Part 1 (``rigs``): each ``configs/swingup_*.yaml`` controller on its true plant: success,
swing-up time, peak input, time at the input limit, peak arm/cart position, and the NMPC's
solve time per step (median, 95th percentile, maximum) against its sampling period.

Part 2 (``robustness``, Furuta SRV02: ``configs/swingup_furuta_srv02.yaml``, the true plant
with friction and encoders seen through the EKF, and ``..._seedsim.yaml``, seed 002's
simulation conditions): the NMPC and seed 002's energy baseline on the same plant

* from a grid of initial states (arm angle, pendulum angle, pendulum velocity), and
* with the controller's model parameters off by -20 % and +20 %, one parameter at a time,
  and all at once in random corners (each parameter x0.8 or x1.2, a fixed seed);

the success rate of each.

Part 3 (``double``, seed 001's double pendulum on a cart, issue #18): each ``--double`` config's
NMPC on a true plant whose m1, m2, I1, I2, l1cm, l2cm, Kdm, Kref are off by -10 % and +10 %, one
at a time, and all at once in 20 seeded random draws (each factor uniform in [0.9, 1.1]); the
controller keeps the preset's values (``--oracle``: the controller and its observer get each case's
true factors, the plan stays the config's).  Per run: success, swing-up time, peak motor current, peak
|x| (track use), the solve times per step against the 50 ms period.

Usage::

    python scripts/bench_swingup.py [--out results/bench_swingup] [--quick] [--parts rigs robustness double]
        [--double CONFIG ...] [--cases nominal m1=0.9 draw=4 ...] [--oracle] [--replan-after S] [--draw-seed N]

Writes ``bench_swingup.json`` and ``bench_swingup.md`` into ``--out`` and prints the tables.
Timings depend on the machine and its load; the 2-core CI machine is the reference.
"""

from __future__ import annotations

import argparse
import itertools
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np

from pendid.config import load_config
from pendid.io import to_jsonable
from pendid.nmpc import parse_swingup_config, run_controller, setup_swingup
from pendid.nmpc.experiment import build_controller

ROOT = Path(__file__).resolve().parents[1]
RIGS = [
    "swingup_furuta_srv02.yaml",
    "swingup_furuta_srv02_seedsim.yaml",
    "swingup_furuta_qube.yaml",
    "swingup_simple_pendulum.yaml",
    "swingup_cartpole.yaml",
    "swingup_double_pendulum_cart.yaml",
]
# Furuta parameters perturbed by +-20 %: the physical ones the lab would have to know.  Kg (a gear
# ratio, known exactly) and eta_g (x1.2 would exceed 1; it enters only multiplied by eta_m kt / Rm,
# which are perturbed) are left out.
PERTURBED = ["mp", "lp", "r", "Jp", "Jarm", "Br", "Bp", "Rm", "kt", "km", "eta_m"]
# Double pendulum on a cart (issue #18): the true plant's parameters off by +-10 %.
DOUBLE = ["swingup_double_pendulum_cart.yaml", "swingup_double_pendulum_cart_robust.yaml",
          "swingup_double_pendulum_cart_margin.yaml",
          "swingup_double_pendulum_cart_margin_funnel.yaml",  # the TVLQR funnel catch, the most with the true state
          "swingup_double_pendulum_cart_adaptive.yaml"]  # the funnel through the EKF estimating the parameters: the most
# with --double: _margin_catch, _margin_riccati, _margin_tvlqr (the pure TVLQR check), and the EKF's
# _margin_ekf, _margin_catch_ekf, _margin_funnel_ekf (1.5-5 times slower a run; _adaptive twice as slow)
DOUBLE_PERTURBED = ["m1", "m2", "I1", "I2", "l1cm", "l2cm", "Kdm", "Kref"]
DOUBLE_SEED = 18


def _summary(m: dict) -> dict:
    sv = m.get("solver") or {}
    return {
        "success": m["success"],
        "swingup_time": m["swingup_time"],
        "catch_time": m["catch_time"],
        "peak_input": m["peak_input"],
        "time_at_input_limit": m["time_at_input_limit"],
        "peak_positions": m["peak_positions"],
        "constraints_respected": m["constraints_respected"],
        "final_angle_error": m["final_angle_error"],
        "solve_median": sv.get("median"),
        "solve_p95": sv.get("p95"),
        "solve_max": sv.get("max"),
        "solve_first": sv.get("first"),
        "period": sv.get("period"),
        "over_period": sv.get("over_period"),
        "failures": sv.get("failures"),
        "plan_first": (m.get("planner") or {}).get("first"),
        "plan_max": (m.get("planner") or {}).get("max"),
        "state_extremes": m["state_extremes"],
    }


def run_rigs(names: list[str]) -> list[dict]:
    rows = []
    for name in names:
        cfg = load_config(ROOT / "configs" / name)
        sw = parse_swingup_config(cfg)
        setup = setup_swingup(cfg, sw)
        for run in cfg.runs:
            t0 = time.perf_counter()
            res, m = run_controller(setup, run.display_name)
            wall = time.perf_counter() - t0
            row = {"config": name, "controller": run.display_name, "wall": wall, **_summary(m)}
            rows.append(row)
            print(_rig_line(row), flush=True)
    return rows


def _ms(v) -> str:
    return "-" if v is None else f"{1e3 * v:.1f}"


def _s(v, fmt=".3g") -> str:
    return "-" if v is None else format(v, fmt)


def _rig_line(r: dict) -> str:
    pk = ", ".join(f"{k} {v:.3g}" for k, v in r["peak_input"].items())
    lim = ", ".join(f"{v:.3g}" for v in r["time_at_input_limit"].values())
    pos = ", ".join(f"|{k}| {v:.3g}" for k, v in r["peak_positions"].items()) or "-"
    return (f"| {r['config']} | {r['controller']} | {'yes' if r['success'] else 'NO'} | {_s(r['swingup_time'])} | "
            f"{_s(r['catch_time'])} | {pk} | {lim} | {pos} | {_ms(r['solve_median'])} | {_ms(r['solve_p95'])} | "
            f"{_ms(r['solve_max'])} | {_ms(r['period'])} | {r['wall']:.1f} |")


RIG_HEADER = ("| config | controller | success | swing-up time [s] | catch time [s] | peak input | time at limit [s] | "
              "peak position | solve median [ms] | p95 [ms] | max [ms] | period [ms] | wall [s] |\n"
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|")


def run_robustness(config: str, quick: bool) -> dict:
    cfg = load_config(ROOT / "configs" / config)
    sw = parse_swingup_config(cfg)
    base = setup_swingup(cfg, sw)
    controllers = [r.display_name for r in cfg.runs]
    out: dict = {"initial_states": [], "one_at_a_time": [], "random_corners": []}

    # initial states: arm angle, pendulum angle (from hanging), pendulum velocity
    thetas = [-0.5, 0.0, 0.5]
    alphas = [np.pi - 0.3, np.pi, np.pi + 0.3]
    alpha_dots = [-2.0, 0.0, 2.0]
    grid = list(itertools.product(thetas, alphas, alpha_dots))
    if quick:
        grid = grid[::4]
    for th, al, ald in grid:
        x0 = np.array([th, al, 0.0, ald])
        s = setup_swingup(cfg, sw, x0=x0)
        for name in controllers:
            _, m = run_controller(s, name)
            out["initial_states"].append({"x0": x0.tolist(), "controller": name, **_summary(m)})
            print(f"x0 {np.round(x0, 3).tolist()} {name}: {'ok' if m['success'] else 'FAIL'} "
                  f"t={_s(m['swingup_time'])}", flush=True)

    params = PERTURBED[:4] if quick else PERTURBED
    for pname in params:
        for factor in (0.8, 1.2):
            s = setup_swingup(cfg, sw, scale={pname: factor})
            for name in controllers:
                _, m = run_controller(s, name)
                out["one_at_a_time"].append({"parameter": pname, "factor": factor, "controller": name, **_summary(m)})
                print(f"{pname} x{factor} {name}: {'ok' if m['success'] else 'FAIL'} t={_s(m['swingup_time'])}",
                      flush=True)

    rng = np.random.default_rng(2024)
    for k in range(4 if quick else 20):
        scale = {p: float(rng.choice([0.8, 1.2])) for p in PERTURBED}
        s = setup_swingup(cfg, sw, scale=scale)
        for name in controllers:
            _, m = run_controller(s, name)
            out["random_corners"].append({"draw": k, "scale": scale, "controller": name, **_summary(m)})
            print(f"corner {k} {name}: {'ok' if m['success'] else 'FAIL'} t={_s(m['swingup_time'])}", flush=True)

    rates = {}
    for part in ("initial_states", "one_at_a_time", "random_corners"):
        for name in controllers:
            rows = [r for r in out[part] if r["controller"] == name]
            swung = [r for r in rows if r["swingup_time"] is not None]
            rates[f"{part}/{name}"] = {
                "runs": len(rows),
                "success": sum(r["success"] for r in rows),
                "swung_up": len(swung),
                "success_rate": sum(r["success"] for r in rows) / max(1, len(rows)),
                "median_swingup_time": float(np.median([r["swingup_time"] for r in swung])) if swung else None,
            }
    out["rates"] = rates
    out["nominal_controller_parameters"] = dict(zip(base.model.parameter_names, base.p.tolist()))
    return out


def _robust_table(rates: dict) -> str:
    lines = ["| study | controller | runs | success | swung up (arm bound aside) | success rate | median swing-up time [s] |",
             "|---|---|---|---|---|---|---|"]
    for key, r in rates.items():
        part, name = key.split("/")
        lines.append(f"| {part} | {name} | {r['runs']} | {r['success']} | {r['swung_up']} | "
                     f"{100 * r['success_rate']:.0f} % | {_s(r['median_swingup_time'])} |")
    return "\n".join(lines)


def _double_row(s, name: str, controller=None, until: float | None = None) -> dict:
    """One double-pendulum run: the summary plus peak current and track use (``until``: also up to that time, s)."""
    if controller is not None:  # a controller reused: its solve records are per run
        controller.swing.solves.clear()
        controller.swing.plans.clear()
        getattr(controller.swing, "adapted", []).clear()
    t0 = time.perf_counter()
    res, m = run_controller(s, name, controller=controller)
    i = res.x[:, s.model.state_index("i")]
    x = res.x[:, s.model.state_index("x")]
    row = {**_summary(m), "wall": time.perf_counter() - t0, "peak_current": float(np.max(np.abs(i))),
           "track_use": float(np.max(np.abs(x))), "parameter_estimates": m.get("parameter_estimates"),
           "identify_then_swing": m.get("identify_then_swing"),
           "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}
    if until is not None:
        row["track_use_until"] = float(np.nanmax(np.abs(x[res.t <= until + 1e-9])))
    return row


# the re-plan of a failed run (--replan-after): Gauss-Newton iterations from the config's plan (the README's
# re-plans for another model: 150 iterations, about a minute, gaps below 1e-6)
REPLAN_ITERATIONS = 150


def replan_row(cfg, sw, case: dict, controller, after: float, out_dir: Path) -> dict:
    """A failed adaptive run again, re-planned for the model its EKF had estimated ``after`` s into it.

    The estimates are the adaptive NMPC's values at its last solve by ``after`` s (the cart still on the
    track, ``track_use_until`` of the first run says so): they become the controller model, the plan is
    re-made for it by Gauss-Newton from the config's plan (:func:`pendid.nmpc.dual.replan_for`, the same
    re-plan as ``controllers.nmpc.identify``'s) and written to ``out_dir``, and the second run tracks it,
    adapting again.
    """
    import dataclasses

    from pendid.nmpc.dual import estimate_factors, replan_for
    from pendid.nmpc.plans import write_plan

    nominal = setup_swingup(cfg, sw, plant_scale=case["plant_scale"])
    p_hat = [p for t, p in controller.swing.adapted if t <= after + 1e-9][-1]
    factors = estimate_factors(nominal, p_hat)
    s = dataclasses.replace(nominal, p=np.asarray(p_hat, dtype=float).copy())
    second, info, (X, U) = replan_for(s, p_hat, REPLAN_ITERATIONS)
    csv = out_dir / f"replan_{case_label(case).replace('=', '_')}.csv"
    write_plan(csv, s, X, U, [f"re-planned for the model estimated by {after:g} s: {factors}",
                              f"{info['status']} after {info['iterations']} iterations, largest gap {info['gap']:.1e}"])
    row = _double_row(s, "nmpc", second)
    return {**row, "replan_factors": factors, "replan_time": info["plan_time"], "replan_gap": info["gap"],
            "replan_iterations": info["iterations"]}


def case_label(case: dict) -> str:
    """A part 3 case's name for ``--cases``: ``nominal``, ``m1=0.9``, ``draw=4``."""
    if case["case"] == "all_at_once":
        return f"draw={case['draw']}"
    return ",".join(f"{k}={v:g}" for k, v in case["plant_scale"].items()) or "nominal"


def double_cases(quick: bool, only: list[str] | None = None, seed: int = DOUBLE_SEED) -> list[dict]:
    """The plant factors of part 3: nominal, one at a time +-10 %, and the random draws of ``seed``.

    ``only``: keep the cases of these :func:`case_label` names (the draws keep their seeded factors).
    """
    cases = [{"case": "nominal", "plant_scale": {}}]
    for pname in (DOUBLE_PERTURBED[:2] if quick else DOUBLE_PERTURBED):
        for factor in (0.9, 1.1):
            cases.append({"case": "one_at_a_time", "plant_scale": {pname: factor}})
    rng = np.random.default_rng(seed)
    for k in range(2 if quick else 20):
        cases.append({"case": "all_at_once", "draw": k,
                      "plant_scale": {p: float(rng.uniform(0.9, 1.1)) for p in DOUBLE_PERTURBED}})
    return [c for c in cases if case_label(c) in only] if only else cases


def run_double(config: str, quick: bool, only: list[str] | None = None, oracle: bool = False,
               replan_after: float | None = None, out_dir: Path | None = None, seed: int = DOUBLE_SEED) -> dict:
    """Part 3 for one config: every case of :func:`double_cases`, rows and rates.

    ``oracle``: the controller's model gets the true plant's factors of each case (the
    controller rebuilt per case; the plan stays the config's): is the plan trackable with the
    right model in the tracker?  ``replan_after`` (an adaptive config): each failed case once
    more, re-planned for its first run's estimates at that time (:func:`replan_row`; rows
    ``<part>_replanned``, a success of the first run counted as it is).  ``seed``: the draws' (a
    seed other than :data:`DOUBLE_SEED` gives draws no config was chosen on).
    """
    cfg = load_config(ROOT / "configs" / config)
    sw = parse_swingup_config(cfg)
    rows = []
    controller = None  # built once: only the plant changes from case to case (each run starts it afresh)
    for case in double_cases(quick, only, seed):
        s = setup_swingup(cfg, sw, plant_scale=case["plant_scale"], scale=case["plant_scale"] if oracle else None)
        controller = build_controller(s, "nmpc") if oracle or controller is None else controller
        row = {**case, "controller": "nmpc", **_double_row(s, "nmpc", controller, until=replan_after)}
        rows.append(row)
        _double_line(config, row)
        if replan_after is not None:
            again = row if row["success"] else {**case, "controller": "nmpc", "first_run": row,
                                                **replan_row(cfg, sw, case, controller, replan_after, out_dir)}
            rows.append({**again, "case": f"{case['case']}_replanned"})
            if again is not row:
                _double_line(config, rows[-1])
    rates = {}
    parts = ("nominal", "one_at_a_time", "all_at_once")
    for part in parts + tuple(f"{p}_replanned" for p in parts):
        sel = [r for r in rows if r["case"] == part]
        if not sel:  # --cases left the part out
            continue
        ok = [r for r in sel if r["success"]]
        rates[part] = {
            "runs": len(sel),
            "success": len(ok),
            "median_swingup_time": float(np.median([r["swingup_time"] for r in ok])) if ok else None,
            "max_peak_current": max(r["peak_current"] for r in sel),
            "max_track_use": max(r["track_use"] for r in sel),
            "solve_median": float(np.median([r["solve_median"] for r in sel if r["solve_median"] is not None])),
            "solve_p95_max": max(r["solve_p95"] or 0.0 for r in sel),
            "solve_max": max(r["solve_max"] or 0.0 for r in sel),
        }
    return {"rows": rows, "rates": rates, "perturbed": DOUBLE_PERTURBED, "seed": seed, "oracle": oracle}


def _double_line(config: str, row: dict) -> None:
    case = row["draw"] if "draw" in row else row["plant_scale"]
    extra = ""
    ident = row.get("identify_then_swing")
    if ident and ident.get("swing_start") is not None:
        extra = (f" [swing from {ident['swing_start']:.2f} s (at rest: {ident['at_rest']}), swing-up "
                 f"{_s(ident['swingup_time_from_swing_start'])} s after it; re-plan {ident['iterations']} iterations, "
                 f"{ident['replan_wall_time']:.0f} s, gap {ident['gap']:.1e}]")
    if "replan_time" in row:
        extra = (f" [re-planned: {row['replan_iterations']} iterations, {row['replan_time']:.0f} s, gap "
                 f"{row['replan_gap']:.1e}; first run |x| {row['first_run']['track_use_until']:.2f} m until then]")
    print(f"{config} {row['case']} {case}: {'ok' if row['success'] else 'FAIL'} t={_s(row['swingup_time'])} "
          f"|i| {row['peak_current']:.2f} A |x| {row['track_use']:.3f} m solve {_ms(row['solve_median'])}/"
          f"{_ms(row['solve_p95'])}/{_ms(row['solve_max'])} ms ({row['wall']:.0f} s){extra}", flush=True)


def _double_table(results: dict) -> str:
    lines = ["| config | study | success | median swing-up time [s] | max peak current [A] | max track use [m] | "
             "solve median / worst p95 / max [ms] |", "|---|---|---|---|---|---|---|"]
    for config, doc in results.items():
        for part, r in doc["rates"].items():
            lines.append(f"| {config} | {part} | {r['success']}/{r['runs']} | {_s(r['median_swingup_time'])} | "
                         f"{r['max_peak_current']:.2f} | {r['max_track_use']:.3f} | {_ms(r['solve_median'])} / "
                         f"{_ms(r['solve_p95_max'])} / {_ms(r['solve_max'])} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "results" / "bench_swingup"))
    parser.add_argument("--quick", action="store_true", help="a few grid points only")
    parser.add_argument("--parts", nargs="+", default=["rigs", "robustness"], choices=["rigs", "robustness", "double"])
    parser.add_argument("--rigs", nargs="+", default=RIGS, help="config file names under configs/")
    parser.add_argument("--robust", nargs="+", default=["swingup_furuta_srv02.yaml", "swingup_furuta_srv02_seedsim.yaml"],
                        help="Furuta configs for the robustness grids")
    parser.add_argument("--double", nargs="+", default=DOUBLE, help="double-pendulum configs for part 3")
    parser.add_argument("--cases", nargs="+", help="part 3: only these cases (nominal, m1=0.9, draw=4, ...)")
    parser.add_argument("--oracle", action="store_true",
                        help="part 3: the controller's model gets each case's true factors (the plan stays nominal)")
    parser.add_argument("--replan-after", type=float, metavar="S",
                        help="part 3, adaptive configs: run each failed case again, re-planned for the model its "
                        "EKF had estimated S s into the first run")
    parser.add_argument("--draw-seed", type=int, default=DOUBLE_SEED,
                        help=f"part 3: the random draws' seed (default {DOUBLE_SEED}; another gives held-out draws)")
    args = parser.parse_args(argv)
    unknown = set(args.cases or ()) - {case_label(c) for c in double_cases(args.quick, seed=args.draw_seed)}
    if unknown:
        print(f"--cases: expected case names such as nominal, m1=0.9, draw=4, found {', '.join(sorted(unknown))}",
              file=sys.stderr)
        return 2
    if args.replan_after is not None and "double" in args.parts:
        for config in args.double:
            nc = parse_swingup_config(load_config(ROOT / "configs" / config)).controllers.nmpc
            if nc is None or not nc.adapt:
                print(f"--replan-after: expected adaptive configs (controllers.nmpc.adapt: true), found {config} "
                      "without it", file=sys.stderr)
                return 2
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    doc: dict = {"machine_note": "timings on the machine that ran this script"}
    md = []
    if "rigs" in args.parts:
        print(RIG_HEADER)
        rows = run_rigs(args.rigs)
        doc["rigs"] = rows
        md += ["## Rigs", "", RIG_HEADER, *(_rig_line(r) for r in rows), ""]
    if "robustness" in args.parts:
        doc["robustness"] = {}
        for config in args.robust:
            rob = run_robustness(config, args.quick)
            doc["robustness"][config] = rob
            table = _robust_table(rob["rates"])
            print(table)
            md += [f"## Robustness: configs/{config}", "", table, ""]
    if "double" in args.parts:
        doc["double"] = {config: run_double(config, args.quick, args.cases, args.oracle, args.replan_after, out_dir,
                                             args.draw_seed)
                         for config in args.double}
        table = _double_table(doc["double"])
        print(table)
        md += ["## Double pendulum on a cart: true plant off by +-10 %", "", table, ""]
    (out_dir / "bench_swingup.json").write_text(json.dumps(to_jsonable(doc), indent=2) + "\n")
    (out_dir / "bench_swingup.md").write_text("\n".join(md) + "\n")
    print(f"wrote {out_dir / 'bench_swingup.json'} and bench_swingup.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
