"""Speed-up of identify's parallel jobs (multi-start, bootstrap, fleets) with 1 and 2 workers (and a Dask LocalCluster).

**Run it on an idle machine** if you can (the README's speed-up tables come
from it): on a machine shared with other jobs the times say less about the
executor, so the script prints the load average beside each.

The problem: ``configs/identify_furuta_srv02.yaml`` (the shipped Furuta
virtual-lab runs, 7 free parameters) with ``identify.starts`` and
``identify.bootstrap`` set from the command line, fitted by
``pendid identify`` (:func:`pendid.commands.identify.run_identify`, the
whole command: loading, fits, result and report) once per backend.  Every
backend must give the same parameters to the last bit (the script exits
non-zero when they differ); the table gives the wall time of each and its
ratio to one worker.  How the cost grows with starts: run with several
``--starts`` (each start is one fit, so the work is linear in the starts;
the speed-up is bounded by ``min(workers, starts)``).

``--config`` times another config as it stands (a fleet:
``configs/fleet_cartpole_physical.yaml``; its ``files:`` globs expanded
to absolute paths), ``--runs N`` keeps its first N runs (how a fleet's
cost grows with its runs), ``--no-figures`` leaves the figures out of the
time (they are drawn in this process whatever the workers).  The bits
compared are the parameter values and, for a fleet, every run's refitted
values and intervals.  The load average (1 min) is printed beside each
time: on a machine others use, run it under ``nice`` and read the times
with it.

The first run of each backend compiles the model's functions (or loads them
from the JIT cache, :func:`pendid.compile.cache_dir`); ``--warm`` runs every
backend once untimed first, so the timed runs load them from the cache.

Usage::

    python scripts/bench_parallel.py                       # 8 starts, 1 and 2 workers
    python scripts/bench_parallel.py --starts 4 --bootstrap 8 --dask --warm
    nice python scripts/bench_parallel.py --config configs/fleet_cartpole_physical.yaml --runs 30 --no-figures --warm
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "configs" / "identify_furuta_srv02.yaml"


def _entries(config: Path, doc: dict) -> list[dict]:
    """The config's runs with absolute paths, a ``files:`` glob expanded into one entry per file (natural order)."""
    from pendid.config_runs import matching_files

    out = []
    for run in doc["runs"]:
        if "files" in run:
            matches = matching_files(run["files"], config.parent)
            out.extend({**{k: v for k, v in run.items() if k != "files"}, "file": str(m.resolve())} for m in matches)
        else:
            out.append({**run, "file": str((config.parent / run["file"]).resolve())})
    return out


def write_config(folder: Path, starts: int | None, bootstrap: int | None, config: Path = CONFIG,
                 runs: int | None = None) -> Path:
    """The config with absolute run paths, its first ``runs`` runs, and the asked starts and bootstrap refits."""
    doc = yaml.safe_load(config.read_text())
    doc["runs"] = _entries(config, doc)[:runs]
    doc.setdefault("identify", {})
    if starts is not None:
        doc["identify"]["starts"] = starts
    if bootstrap is not None:
        doc["identify"]["bootstrap"] = bootstrap
    path = folder / "bench_parallel.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def timed(path: Path, out: Path, workers: int, scheduler: str | None, figures: bool = True):
    """Wall time of one ``pendid identify``, the bits it is compared on, and the load average after it."""
    from pendid.commands.identify import run_identify

    t0 = time.perf_counter()
    data = run_identify(path, out, overwrite=True, workers=workers, scheduler=scheduler, figures=figures)
    wall = time.perf_counter() - t0
    bits = [np.array([p["value"] for p in data["parameters"].values()], dtype=float)]
    for m in (data.get("fleet") or {}).get("members", []):
        bits.append(np.array([m["values"].get(n, np.nan) for n in data["fleet"]["parameters"]]
                             + [c if c is not None else np.nan for n in data["fleet"]["parameters"]
                                for c in m["ci95"].get(n, [None, None])], dtype=float))
    return wall, np.concatenate(bits), os.getloadavg()[0]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=CONFIG, help="the config to time (default: the shipped Furuta)")
    parser.add_argument("--starts", type=int, default=None, help="identify.starts (default: 8 on the Furuta config, "
                        "else the config's)")
    parser.add_argument("--bootstrap", type=int, default=None, help="identify.bootstrap (default: the config's)")
    parser.add_argument("--runs", type=int, default=None, help="keep the config's first N runs")
    parser.add_argument("--no-figures", action="store_true", help="time the command without its figures")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--dask", action="store_true", help="also a Dask LocalCluster of the largest --workers")
    parser.add_argument("--warm", action="store_true", help="run each backend once untimed first")
    args = parser.parse_args(argv)
    if args.starts is None and args.config == CONFIG:
        args.starts = 8
    figures = not args.no_figures
    backends = [(w, None) for w in args.workers] + ([(max(args.workers), "local")] if args.dask else [])
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = write_config(folder, args.starts, args.bootstrap, args.config, args.runs)
        doc = yaml.safe_load(path.read_text())
        if args.warm:
            for workers, scheduler in backends:
                timed(path, folder / "warm", workers, scheduler, figures)
        rows = []
        for workers, scheduler in backends:
            before = os.getloadavg()[0]
            wall, values, after = timed(path, folder / f"out{workers}{scheduler or ''}", workers, scheduler, figures)
            rows.append((workers, scheduler, wall, values, before, after))
    base = rows[0][2]
    ident = doc.get("identify", {})
    print(f"{args.config.stem}: {len(doc['runs'])} runs, {ident.get('starts', 1)} starts, "
          f"{ident.get('bootstrap', 0)} bootstrap refits, fleet {'yes' if ident.get('fleet') else 'no'}, "
          f"figures {'yes' if figures else 'no'}; {platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    print("\n| backend | workers | wall time (s) | speed-up | same bits as 1 worker | load before / after |")
    print("|---|---:|---:|---:|---|---|")
    same_all = True
    for workers, scheduler, wall, values, before, after in rows:
        same = bool(np.array_equal(values, rows[0][3], equal_nan=True))
        same_all &= same
        kind = "Dask LocalCluster" if scheduler else ("this process" if workers == 1 else "process pool")
        print(f"| {kind} | {workers} | {wall:.2f} | {base / wall:.2f} | {'yes' if same else 'NO'} | "
              f"{before:.1f} / {after:.1f} |")
    return 0 if same_all else 1


if __name__ == "__main__":
    sys.exit(main())
