"""Where the quickstart's wall and CPU time go: ``pendid identify`` split into its phases.

Runs ``pendid identify CONFIG --out DIR`` in this process, the same code
path as the command line (:func:`pendid.cli.main`), with a clock around
each phase, and prints one line per phase: wall time and CPU time (this
process and its children, s).  Phases: imports of the command's modules,
config and data load, build, each JIT compile (``pendid.compile``), the fit,
intervals and validation, the starting model's simulation, the residual
tests and chirp checks, each figure (drawn, then saved as PNG; in this
process unless ``--pool``) and the reports.  A phase inside another (a
compile inside the fit, a figure's draw inside its job) is counted in both.

Usage::

    PENDID_JIT_CACHE=$(mktemp -d) python scripts/profile_quickstart.py            # cold: compiles
    python scripts/profile_quickstart.py --cache DIR --repeat 3                   # warm, best of 3
    python scripts/profile_quickstart.py --no-figures

The machine may be shared: ``--repeat N`` runs the command N times in fresh
processes and keeps, per phase, the least wall and CPU time; the load
average before the first run is printed.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _clock() -> tuple[float, float]:
    """(wall, CPU of this process and its finished children), s."""
    t = os.times()
    return time.perf_counter(), t.user + t.system + t.children_user + t.children_system


class _Phases:
    """Wall and CPU time per phase name, summed over the phase's calls."""

    def __init__(self) -> None:
        self.times: dict[str, list[float]] = {}

    def add(self, name: str, start: tuple[float, float]) -> None:
        wall, cpu = _clock()
        entry = self.times.setdefault(name, [0.0, 0.0])
        entry[0] += wall - start[0]
        entry[1] += cpu - start[1]

    def wrap(self, owner, attr: str, name) -> None:
        """Time every call of ``owner.attr`` as the phase ``name`` (a str, or a function of the call's args)."""
        original = getattr(owner, attr)

        def timed(*args, **kwargs):
            start = _clock()
            try:
                return original(*args, **kwargs)
            finally:
                self.add(name(*args, **kwargs) if callable(name) else name, start)

        setattr(owner, attr, timed)


def _one(config: str, out: str, no_figures: bool) -> dict[str, list[float]]:
    """One in-process ``pendid identify``: the phase times."""
    phases = _Phases()
    t0 = _clock()
    import pendid.cli as cli
    import pendid.commands.identify as command
    from pendid import compile as jit
    from pendid.identify import estimator, writer

    phases.add("imports (pendid.cli, pendid.commands.identify)", t0)
    for attr in ("load_config", "config_model", "load_runs"):
        phases.wrap(command, attr, "config and data load")
    phases.wrap(estimator.Identifier, "_build", "build (problem, chunks)")
    phases.wrap(jit, "machine_code", lambda fun, **_: f"compile {fun.name()}")
    phases.wrap(jit, "cached_machine_code", lambda fun, **_: f"JIT cache look-up {fun.name()}")
    phases.wrap(estimator, "gauss_newton", "fit (Gauss-Newton)")
    phases.wrap(estimator.Identifier, "_result", "intervals and validation")
    phases.wrap(writer, "residual_tests", "residual tests")
    phases.wrap(writer, "_chirp_checks", "chirp checks")
    phases.wrap(writer, "write_reports", "reports (md, html)")
    from pendid.identify.result import IdentificationResult

    phases.wrap(IdentificationResult, "simulate_start", "starting model's simulation")
    _wrap_figures(phases)
    argv = ["identify", config, "--out", out] + (["--no-figures"] if no_figures else [])
    start = _clock()
    code = cli.main(argv)
    phases.add("command (total after imports)", start)
    phases.add("process (total)", t0)
    if code:
        raise SystemExit(f"pendid identify exited {code}")
    return phases.times


def _wrap_figures(phases: _Phases) -> None:
    """Time each figure: drawn (its plotting function) and saved as PNG; importing matplotlib is its own phase.

    The figures are drawn in this process (``PENDID_FIGURE_WORKERS=0``, set by
    :func:`main` unless ``--pool``): a pool's workers are not timed here, only
    the wait for them (the ``figures`` phase of the command's progress).
    """
    if os.environ.get("PENDID_FIGURE_WORKERS") != "0":  # drawn by worker processes, not timed here
        from pendid.plotting import pool  # no matplotlib in this process then

        submit = pool.submit_jobs

        def submitted(jobs, figure_pool=None):
            wait = submit(jobs, figure_pool)

            def timed():
                start = _clock()
                try:
                    return wait()
                finally:
                    phases.add("figures: waiting for the workers", start)

            return timed

        pool.submit_jobs = submitted
        return
    start = _clock()
    import pendid.plotting as plotting
    import pendid.plotting.identification  # noqa: F401  (pendid.plotting imports its figure modules on first use)
    from pendid.plotting import jobs

    phases.add("import pendid.plotting (matplotlib)", start)
    for attr in ("plot_measured_vs_simulated", "plot_residuals", "plot_correlations", "plot_correlation_matrix",
                 "plot_frequency_response"):
        phases.wrap(plotting, attr, f"figure draw: {attr}")
    phases.wrap(plotting, "save", lambda fig, path, **_: f"figure save: {Path(path).name}")
    for attr in jobs.__all__:  # a figure's whole job: its residual correlations or chirp check, draw and save
        phases.wrap(jobs, attr, "figures (all jobs)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", default=str(ROOT / "configs" / "identify_furuta_srv02.yaml"))
    ap.add_argument("--repeat", type=int, default=1, help="runs in fresh processes; the least time per phase kept")
    ap.add_argument("--cache", help="PENDID_JIT_CACHE for every run (default: the environment's)")
    ap.add_argument("--no-figures", action="store_true")
    ap.add_argument("--pool", action="store_true",
                    help="figures drawn by a FigurePool as the command decides (default: in the process, timed)")
    ap.add_argument("--child", help=argparse.SUPPRESS)  # one run: write its phases as JSON here
    args = ap.parse_args(argv)
    if args.child:
        with tempfile.TemporaryDirectory() as tmp:
            times = _one(args.config, str(Path(tmp) / "out"), args.no_figures)
        Path(args.child).write_text(json.dumps(times))
        return 0
    env = dict(os.environ, **({"PENDID_JIT_CACHE": args.cache} if args.cache else {}))
    if not args.pool:
        env["PENDID_FIGURE_WORKERS"] = "0"
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    best: dict[str, list[float]] = {}
    for _ in range(args.repeat):
        with tempfile.NamedTemporaryFile(suffix=".json") as f:
            cmd = [sys.executable, __file__, args.config, "--child", f.name] + (["--no-figures"] if args.no_figures else [])
            subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL)
            for name, (wall, cpu) in json.loads(Path(f.name).read_text()).items():
                b = best.setdefault(name, [wall, cpu])
                b[0], b[1] = min(b[0], wall), min(b[1], cpu)
    print(f"load average after:  {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(f"{'phase':<58} {'wall s':>7} {'CPU s':>7}")
    for name, (wall, cpu) in best.items():
        print(f"{name:<58} {wall:7.2f} {cpu:7.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
