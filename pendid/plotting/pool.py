"""Figures drawn in worker processes, started before the work whose results they show.

A command that will draw several figures opens a :class:`FigurePool` before
its long computation (``pendid identify``: before building and fitting):
the workers start at once and import matplotlib and pendid's figure
modules on the cores the computation leaves free, so when the figures are
asked for (:meth:`FigurePool.draw`) they are drawn side by side by warm
processes.  Each figure is a job of plain, picklable data (arrays and
names): a module-level function and its arguments, which draws one figure
and saves it (:func:`pendid.plotting.save`) and returns its file name.

The workers come from one ``forkserver`` process that imports the figure
modules once (``set_forkserver_preload``), so each worker is a fork of a
process that already has them.  A pool is only started when at least
:data:`MIN_FREE_CORES` cores are free (the number of usable cores less the
1-minute load average): on a busy machine a worker would only take turns
with the computation, and the figures are drawn in the calling process as
before.  Half a core is enough: while the workers draw, the calling process
only waits, so they have its core as well; and the command's own previous
run leaves the load average near 1 on an otherwise idle machine for a
minute (``pendid identify`` run twice in a row drew its figures in the
calling process at 5.4 s, in two workers at 4.3 s, load 1.0-1.1 on 2 cores).
``PENDID_FIGURE_WORKERS=N`` sets the number of workers (0: none).  Figures, their
files and their order are the same either way.
"""

from __future__ import annotations

import logging
import os
from typing import Callable, Sequence

from pendid import progress

__all__ = ["FigurePool", "MIN_FREE_CORES", "default_workers", "free_cores", "run_jobs", "submit_jobs", "Job"]

log = logging.getLogger("pendid.plotting")

#: one figure: ``(function, args)``; ``function(*args)`` draws and saves it and returns its file name (or None)
Job = tuple[Callable, tuple]

#: free cores (usable cores less the 1-minute load average) from which a pool is started
MIN_FREE_CORES = 0.5

#: modules a worker imports before its first job: what the identification figures use (not scipy.signal and
#: scipy.stats, 0.6 s: the chirp check comes computed with its job, :func:`pendid.plotting.jobs.frequency_figure`)
_PRELOAD = ["pendid.plotting.identification", "pendid.plotting.jobs", "pendid.metrics"]


def free_cores() -> float:
    """Usable cores less the 1-minute load average (0 where the load average is unknown: no pool then)."""
    from pendid.executor import idle_cores

    idle = idle_cores()
    return 0.0 if idle is None else idle


def default_workers() -> int:
    """``$PENDID_FIGURE_WORKERS`` when set, else 2 when at least :data:`MIN_FREE_CORES` cores are free, else 0."""
    env = os.environ.get("PENDID_FIGURE_WORKERS", "").strip()
    return int(env) if env.isdigit() else (2 if free_cores() >= MIN_FREE_CORES else 0)


def _warm() -> int:
    """A worker's first job: import what the figures need (already there in a forked worker)."""
    import importlib

    for name in _PRELOAD:
        importlib.import_module(name)
    return os.getpid()


class FigurePool:
    """Worker processes for figures, or none (figures then drawn in the calling process).

    Parameters
    ----------
    workers : int or None
        Processes; None: :func:`default_workers` (``$PENDID_FIGURE_WORKERS`` when set, else 2
        when at least :data:`MIN_FREE_CORES` cores are free); 0 or 1: none.
    """

    def __init__(self, workers: int | None = None):
        if workers is None:
            workers = default_workers()
        self.workers = int(workers) if workers and workers > 1 else 0
        self._executor = None
        if self.workers:
            from concurrent.futures import ProcessPoolExecutor

            from pendid.executor import worker_context

            try:
                context = worker_context(_PRELOAD)
                method = context.get_start_method()
                self._executor = ProcessPoolExecutor(max_workers=self.workers, mp_context=context)
                for _ in range(self.workers):  # start every worker now, importing while the caller computes
                    self._executor.submit(_warm)
            except OSError as exc:  # no processes to be had (limits, no /dev/shm): the figures are drawn here
                log.info("figure pool not started (%s); figures drawn in this process", exc)
                self.close()
                self.workers = 0
            else:
                log.info("figure pool: %d %s workers", self.workers, method)

    def __enter__(self) -> "FigurePool":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop the workers (a job still running is finished first)."""
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None

    def draw(self, jobs: Sequence[Job]) -> list:
        """Each job's result (file name or None), in the jobs' order; drawn by the workers when there are any."""
        return submit_jobs(jobs, self)()


def run_jobs(jobs: Sequence[Job], pool: FigurePool | None = None) -> list:
    """Run figure jobs in ``pool``'s workers, or here without a pool; results in the jobs' order.

    Each finished figure is one more unit of the open ``figures`` phase
    (:func:`pendid.progress.update`), here in the calling process.  A job that
    fails raises its exception here.
    """
    return submit_jobs(jobs, pool)()


def submit_jobs(jobs: Sequence[Job], pool: FigurePool | None = None) -> Callable[[], list]:
    """Hand figure jobs to ``pool``'s workers now; the returned function waits for them (:func:`run_jobs`).

    Without workers nothing starts until the returned function is called,
    which then draws the figures here.  Between the two calls the caller
    computes on (the arrays the jobs were given must not change meanwhile).
    A pool whose worker dies has the figures not yet drawn drawn here.
    """
    jobs = list(jobs)
    executor = pool._executor if pool is not None else None
    if executor is None:
        return lambda: [function(*args) for function, args in jobs]  # save() counts each figure itself
    futures = {executor.submit(function, *args): k for k, (function, args) in enumerate(jobs)}

    def collect() -> list:
        from concurrent.futures import as_completed
        from concurrent.futures.process import BrokenProcessPool

        out: list = [None] * len(jobs)
        done: set[int] = set()
        try:
            for future in as_completed(futures):
                k = futures[future]
                out[k] = name = future.result()
                done.add(k)
                if name:
                    progress.update(info=name, unit="figures")
        except BrokenProcessPool:  # a worker died (killed, out of memory): the figures not yet drawn, here
            log.info("figure pool broke; the remaining figures drawn in this process")
            for k, (function, args) in enumerate(jobs):
                if k not in done:
                    out[k] = function(*args)
        return out

    return collect
