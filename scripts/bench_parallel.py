"""Speed-up of identify's parallel jobs (multi-start, bootstrap) with 1 and 2 workers (and a Dask LocalCluster).

**Run it on an idle machine** (the README's speed-up table comes from it): on
a machine shared with other jobs the times say nothing about the executor.
Nothing here was measured on the loaded 2-core development machine.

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

The first run of each backend compiles the model's functions (or loads them
from the JIT cache, :func:`pendid.compile.cache_dir`); ``--warm`` runs every
backend once untimed first, so the timed runs load them from the cache.

Usage::

    python scripts/bench_parallel.py                       # 8 starts, 1 and 2 workers
    python scripts/bench_parallel.py --starts 4 --bootstrap 8 --dask --warm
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


def write_config(folder: Path, starts: int, bootstrap: int) -> Path:
    """The shipped config with absolute run paths and the asked starts and bootstrap refits."""
    doc = yaml.safe_load(CONFIG.read_text())
    for run in doc["runs"]:
        run["file"] = str((CONFIG.parent / run["file"]).resolve())
    doc["identify"].update(starts=starts, bootstrap=bootstrap)
    path = folder / "bench_parallel.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def timed(path: Path, out: Path, workers: int, scheduler: str | None) -> tuple[float, np.ndarray]:
    """Wall time of one ``pendid identify`` and its parameter values."""
    from pendid.commands.identify import run_identify

    t0 = time.perf_counter()
    data = run_identify(path, out, overwrite=True, workers=workers, scheduler=scheduler)
    wall = time.perf_counter() - t0
    return wall, np.array([p["value"] for p in data["parameters"].values()], dtype=float)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=8)
    parser.add_argument("--bootstrap", type=int, default=0)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--dask", action="store_true", help="also a Dask LocalCluster of the largest --workers")
    parser.add_argument("--warm", action="store_true", help="run each backend once untimed first")
    args = parser.parse_args(argv)
    backends = [(w, None) for w in args.workers] + ([(max(args.workers), "local")] if args.dask else [])
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = write_config(folder, args.starts, args.bootstrap)
        if args.warm:
            for workers, scheduler in backends:
                timed(path, folder / "warm", workers, scheduler)
        rows = []
        for workers, scheduler in backends:
            wall, values = timed(path, folder / f"out{workers}{scheduler or ''}", workers, scheduler)
            rows.append((workers, scheduler, wall, values))
    base = rows[0][2]
    print(f"identify_furuta_srv02: {args.starts} starts, {args.bootstrap} bootstrap refits; "
          f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    print("\n| backend | workers | wall time (s) | speed-up | same bits as 1 worker |")
    print("|---|---:|---:|---:|---|")
    same_all = True
    for workers, scheduler, wall, values in rows:
        same = bool(np.array_equal(values, rows[0][3]))
        same_all &= same
        kind = "Dask LocalCluster" if scheduler else ("this process" if workers == 1 else "process pool")
        print(f"| {kind} | {workers} | {wall:.2f} | {base / wall:.2f} | {'yes' if same else 'NO'} |")
    return 0 if same_all else 1


if __name__ == "__main__":
    sys.exit(main())
