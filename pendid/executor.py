"""One way to run many independent jobs: in this process, on a process pool, or on a Dask cluster.

Every embarrassingly parallel job of pendid (identify's multi-start and
bootstrap fits, :mod:`pendid.identify.multistart`) goes through
:meth:`Executor.map`: a function and a list of *jobs*, each a plain
picklable description (a config path, run names, a start vector, options:
dicts, strings and numbers).  A worker rebuilds what it needs from the job
(the config, the model, the runs); the compiled functions come from the
on-disk JIT cache (:func:`pendid.compile.machine_code`), so a worker that
builds a model the main process built compiles nothing.  No CasADi object
crosses a process boundary.

Backends
--------
- ``workers: 1`` (the default): the jobs run one after the other in this
  process.
- ``workers: N``: a :class:`concurrent.futures.ProcessPoolExecutor` of ``N``
  processes (:func:`worker_context`): forks of one ``forkserver`` process
  that imported pendid once (no copy of the calling process's CasADi or
  BLAS state; ``spawn`` where there is no forkserver), each with the calling
  process's environment and one BLAS thread (``OPENBLAS_NUM_THREADS`` and
  friends set to 1 in the environment the server starts with, which is
  when numpy reads them, and again in the worker's initializer).  A worker
  forked from the server starts in milliseconds: a spawned one imported
  scipy, pandas, CasADi and pendid itself, 2 s of CPU (the suite's tests
  with pools: 65 s of CPU with spawn, 32 s with the forkserver).
- ``scheduler: ADDRESS``: a Dask cluster (``dask.distributed``, the optional
  dependency ``pip install "pendid[dask]"``); ``scheduler: local`` starts a
  ``LocalCluster`` of ``workers`` single-threaded processes on this machine.

Results come back in the order of the jobs, whatever order they finish in,
so a caller's result does not depend on the backend or the number of
workers.  A worker process that dies (killed, out of memory) is replaced
and the jobs it lost are run again, once (:data:`RETRIES`); a job that
raises an exception is not retried: its exception is raised here.
"""

from __future__ import annotations

import contextlib
import os
from typing import Any, Callable, Iterator, Sequence

from pydantic import BaseModel, ConfigDict, Field

from pendid.errors import ConfigError, PendidError

__all__ = ["ExecutorConfig", "Executor", "WorkerLost", "RETRIES", "BLAS_THREAD_VARIABLES", "usable_cores", "idle_cores"]

def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity; the CPU count where there is none)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        return os.cpu_count() or 1


def idle_cores() -> float | None:
    """:func:`usable_cores` less the 1-minute load average; None where the load average is unknown.

    How many more busy threads or processes this machine takes without one
    only taking turns with another (a fit's ``identify.threads``, the figure
    workers of :mod:`pendid.plotting.pool`).
    """
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):
        return None
    return usable_cores() - load


#: times a job lost with its worker process is run again
RETRIES = 1
#: environment variables that set the number of BLAS / OpenMP threads, and of the threads one fit
#: evaluates its chunks with (``identify.threads``); each worker gets 1
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
                         "PENDID_THREADS")
DASK_HINT = 'pip install "pendid[dask]"'


class ExecutorConfig(BaseModel):
    """Where parallel jobs run: ``identify.executor`` in a config (the CLI's ``--workers``/``--scheduler`` win)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    workers: int = Field(1, ge=1, description="worker processes (1: in this process)")
    scheduler: str | None = Field(
        None, description="address of a Dask scheduler (tcp://host:8786), or 'local' for a Dask LocalCluster"
    )


class WorkerLost(PendidError, RuntimeError):
    """A job's worker process died on every attempt."""


#: what the server process that forks the pool's workers imports once (``forkserver``), so that a worker
#: starts with them: a ``spawn`` worker imported them itself, 2 s of CPU each (scipy, pandas, CasADi, pendid)
WORKER_PRELOAD = ("pendid.identify", "pendid.diagnose")


def worker_context(preload: Sequence[str] = WORKER_PRELOAD):
    """How pendid starts worker processes: ``forkserver`` on Linux, else ``spawn``.

    The forkserver is one process per calling process, started here (once)
    from a clean interpreter with one BLAS thread and the calling process's
    ``sys.path`` (so it imports the same pendid), importing ``preload``;
    each worker is a fork of it, so no CasADi or BLAS state of the calling
    process is copied.  Its first starter's ``preload`` is the one it has:
    when a figure pool (:mod:`pendid.plotting.pool`, which preloads only the
    figure modules so as not to hold up the command that opens it) started
    it, an executor's worker imports pendid's fitting modules itself, as a
    spawned one did.  When something else started this process's forkserver
    (its BLAS threads unknown), and off Linux (macOS forks badly after its
    BLAS is loaded), workers are spawned.  A worker takes its environment
    from the calling process at its start (:func:`_init_worker`), as a
    spawned one does.
    """
    import multiprocessing
    import multiprocessing.forkserver
    import sys

    if not sys.platform.startswith("linux") or "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    if not _SERVER:
        server = getattr(multiprocessing.forkserver, "_forkserver", None)
        if getattr(server, "_forkserver_pid", None) is not None:  # started by someone else, not with one BLAS thread
            _SERVER.append(False)
        else:
            path = os.pathsep.join(p for p in sys.path if p)
            with _one_blas_thread(), _environment(PYTHONPATH=path):
                multiprocessing.set_forkserver_preload(list(preload))
                multiprocessing.forkserver.ensure_running()
            _SERVER.append(True)
    return multiprocessing.get_context("forkserver" if _SERVER[0] else "spawn")


#: whether this process's forkserver is the one :func:`worker_context` started (empty: not asked yet)
_SERVER: list[bool] = []


def _init_worker(environment: dict[str, str] | None = None) -> None:
    """A pool worker's initializer: the calling process's ``environment``, with one BLAS / OpenMP thread.

    A forked worker would otherwise keep its server's environment, from
    when that started; one BLAS thread for the libraries it loads from now on.
    """
    if environment is not None:
        os.environ.clear()
        os.environ.update(environment)
    for name in BLAS_THREAD_VARIABLES:
        os.environ[name] = "1"


@contextlib.contextmanager
def _environment(**values: str) -> Iterator[None]:
    """While the block runs, the environment has ``values`` (processes started from here inherit them)."""
    saved = {name: os.environ.get(name) for name in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _one_blas_thread():
    """While the block runs, processes started from here inherit one BLAS thread (this process keeps its own)."""
    return _environment(**{name: "1" for name in BLAS_THREAD_VARIABLES})


class Executor:
    """Runs ``fn(job)`` for every job, in this process, on a process pool or on a Dask cluster.

    Parameters
    ----------
    workers : int
        Worker processes; 1 runs the jobs in this process (unless a
        ``scheduler`` is given).
    scheduler : str, optional
        Dask scheduler address, or ``"local"`` for a ``LocalCluster`` of
        ``workers`` processes with one thread each.
    retries : int
        Times a job whose worker process died is run again.

    Examples
    --------
    >>> Executor(workers=2).map(abs, [-1, 2, -3])  # doctest: +SKIP
    [1, 2, 3]
    """

    def __init__(self, workers: int = 1, scheduler: str | None = None, *, retries: int = RETRIES):
        if int(workers) < 1:
            raise ConfigError(f"--workers: expected a number of worker processes >= 1, found {workers!r}")
        if scheduler is not None and not str(scheduler).strip():
            raise ConfigError("--scheduler: expected a Dask scheduler address (tcp://host:8786) or 'local', found ''")
        self.workers = int(workers)
        self.scheduler = scheduler
        self.retries = int(retries)
        if scheduler is not None:
            _dask()  # asked for and not installed: say so before any job runs

    @classmethod
    def from_options(cls, config: ExecutorConfig | None = None, *, workers: int | None = None,
                     scheduler: str | None = None) -> "Executor":
        """The config's ``executor`` section with the command line's ``--workers`` / ``--scheduler`` over it."""
        config = config or ExecutorConfig()
        return cls(workers=workers if workers is not None else config.workers,
                   scheduler=scheduler if scheduler is not None else config.scheduler)

    @property
    def kind(self) -> str:
        """``serial``, ``processes`` or ``dask``."""
        if self.scheduler is not None:
            return "dask"
        return "serial" if self.workers == 1 else "processes"

    def describe(self) -> str:
        """Where the jobs run, for logs and reports: ``in this process``, ``on 2 worker processes``..."""
        if self.kind == "dask":
            return (f"on a Dask LocalCluster of {self.workers} workers" if self.scheduler == "local"
                    else f"on the Dask scheduler at {self.scheduler}")
        return "in this process" if self.kind == "serial" else f"on {self.workers} worker processes"

    def map(self, fn: Callable[[Any], Any], jobs: Sequence[Any]) -> list:
        """``[fn(job) for job in jobs]``, computed by the backend; results in the order of ``jobs``.

        ``fn`` must be a module-level function and every job picklable
        (for the process pool and Dask).
        """
        jobs = list(jobs)
        if not jobs:
            return []
        if self.kind == "serial":
            return [fn(job) for job in jobs]
        if self.kind == "processes":
            return _pool_map(fn, jobs, self.workers, self.retries)
        return _dask_map(fn, jobs, self.scheduler, self.workers, self.retries)


def _pool_map(fn, jobs: list, workers: int, retries: int) -> list:
    """The process-pool backend: a fresh pool for each round, the jobs a dead worker lost in the next round."""
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    results: list = [None] * len(jobs)
    pending = list(range(len(jobs)))
    context = worker_context()
    for attempt in range(retries + 1):
        lost: list[int] = []
        with _one_blas_thread(), ProcessPoolExecutor(
            max_workers=min(workers, len(pending)), mp_context=context, initializer=_init_worker,
            initargs=(dict(os.environ),),
        ) as pool:
            futures = [(i, pool.submit(fn, jobs[i])) for i in pending]
            try:
                for i, future in futures:
                    try:
                        results[i] = future.result()
                    except BrokenProcessPool:  # the worker died: this job (or one beside it) is run again
                        lost.append(i)
            except BaseException:  # a job's error, Ctrl-C, SIGTERM: drop the other jobs, do not wait for them
                _stop(pool)
                raise
        if not lost:
            return results
        pending = lost
    raise WorkerLost(
        f"executor: the worker process running job(s) {', '.join(str(i) for i in pending)} died "
        f"{retries + 1} times (killed, or out of memory?)"
    )


def _stop(pool) -> None:
    """Cancel a pool's queued jobs and end the worker processes it started (running jobs are dropped)."""
    pool.shutdown(wait=False, cancel_futures=True)
    for process in list((getattr(pool, "_processes", None) or {}).values()):  # the pool keeps no public handle
        if process.is_alive():
            process.terminate()


def _dask():
    """``distributed`` (Client, LocalCluster), or the one-line error saying how to install it."""
    try:
        import distributed
    except ImportError:
        raise ConfigError(
            f"executor.scheduler: a Dask scheduler was asked for but dask.distributed is not installed ({DASK_HINT})"
        ) from None
    return distributed


def _dask_map(fn, jobs: list, scheduler: str, workers: int, retries: int) -> list:
    """The Dask backend: one task per job, gathered in the order of the jobs.

    The scheduler runs a task again on another worker when its worker dies
    (``distributed.scheduler.allowed-failures``); ``retries`` is set to the
    same :data:`RETRIES` through that setting.
    """
    distributed = _dask()
    import dask

    with contextlib.ExitStack() as stack:
        stack.enter_context(dask.config.set({"distributed.scheduler.allowed-failures": retries}))
        if scheduler == "local":
            cluster = stack.enter_context(distributed.LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
            ))
            client = stack.enter_context(distributed.Client(cluster))
        else:
            try:
                client = stack.enter_context(distributed.Client(scheduler, timeout="30s"))
            except (OSError, TimeoutError) as exc:
                raise ConfigError(f"--scheduler: no Dask scheduler answers at {scheduler!r}: {exc}") from None
        futures = client.map(fn, jobs, pure=False)
        try:
            return client.gather(futures)
        except distributed.KilledWorker as exc:
            raise WorkerLost(f"executor: the Dask workers running a job died {retries + 1} times: {exc}") from None
