"""pendid.executor: the jobs' results in job order on every backend, lost workers retried once.

The job functions live at module level so pool workers (and Dask
workers) import them by name.  No test here measures time.
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import pytest

from pendid.errors import ConfigError
from pendid.executor import BLAS_THREAD_VARIABLES, Executor, ExecutorConfig, WorkerLost


def square(job: int) -> int:
    return job * job


def worker_facts(job: int) -> tuple[int, int, dict]:
    """The job, the worker's process id and its BLAS thread variables."""
    return job, os.getpid(), {name: os.environ.get(name) for name in BLAS_THREAD_VARIABLES}


def worker_start(name: str) -> tuple[str | None, int]:
    """The variable ``name`` in the worker's environment, and the worker's parent process."""
    return os.environ.get(name), os.getppid()


def die_once(job: dict) -> int:
    """Kill this process the first time (no marker file yet), then answer: a worker lost mid-job."""
    marker = Path(job["marker"])
    if job["die"] and not marker.exists():
        marker.write_text("died once")
        os.kill(os.getpid(), signal.SIGKILL)
    return job["value"]


def die_always(job: int) -> int:
    os.kill(os.getpid(), signal.SIGKILL)
    return job


def refuse(job: int) -> int:
    if job == 2:
        raise ValueError(f"job {job} refuses")
    return job


@pytest.mark.parametrize("workers", [1, 2])
def test_results_come_back_in_job_order(workers):
    assert Executor(workers=workers).map(square, range(7)) == [k * k for k in range(7)]


def test_pool_workers_are_other_processes_with_one_blas_thread():
    facts = Executor(workers=2).map(worker_facts, [0, 1, 2])
    assert [f[0] for f in facts] == [0, 1, 2]
    assert all(pid != os.getpid() for _, pid, _ in facts)
    assert all(env == {name: "1" for name in BLAS_THREAD_VARIABLES} for _, _, env in facts)


def test_the_parent_keeps_its_own_blas_setting(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "7")
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    Executor(workers=2).map(square, [1, 2])
    assert os.environ["OMP_NUM_THREADS"] == "7" and "MKL_NUM_THREADS" not in os.environ


def test_workers_are_forked_from_one_server_with_the_environment_of_their_start(monkeypatch):
    """Where the platform has a forkserver, workers are its forks (their parent is the server, not this
    process); each takes the calling process's environment as it is when the pool starts, not the server's."""
    import multiprocessing

    Executor(workers=2).map(square, [1, 2])  # the server is running from here on
    monkeypatch.setenv("PENDID_EXECUTOR_MARK", "after the server started")
    facts = Executor(workers=2).map(worker_start, ["PENDID_EXECUTOR_MARK"] * 2)
    assert [f[0] for f in facts] == ["after the server started"] * 2
    forked = "forkserver" in multiprocessing.get_all_start_methods()
    assert all((parent != os.getpid()) == forked for _, parent in facts)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="pendid forks its workers on Linux only")
def test_a_forkserver_started_by_someone_else_is_not_used():
    """Its BLAS threads are unknown (numpy may have been loaded without the one-thread setting): spawn instead."""
    import subprocess

    code = ("import multiprocessing as mp, multiprocessing.forkserver as fs\n"
            "mp.set_forkserver_preload(['numpy']); fs.ensure_running()\n"
            "from pendid.executor import worker_context\n"
            "print(worker_context().get_start_method())\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.split() == ["spawn"], done.stderr


def test_a_worker_that_dies_is_retried_and_the_job_completes(tmp_path):
    jobs = [{"marker": str(tmp_path / f"died{k}"), "die": k == 1, "value": 10 + k} for k in range(4)]
    assert Executor(workers=2).map(die_once, jobs) == [10, 11, 12, 13]
    assert (tmp_path / "died1").exists()  # the job did kill its worker once


def test_a_worker_that_dies_twice_is_one_error():
    with pytest.raises(WorkerLost, match="job\\(s\\) 0 died 2 times"):
        Executor(workers=2).map(die_always, [0])


def test_a_job_that_raises_is_not_retried_its_error_is_raised():
    with pytest.raises(ValueError, match="job 2 refuses"):
        Executor(workers=2).map(refuse, [0, 1, 2, 3])


def test_options_and_their_errors():
    assert Executor.from_options(ExecutorConfig(workers=3)).kind == "processes"
    assert Executor.from_options(ExecutorConfig(workers=3), workers=1).kind == "serial"
    with pytest.raises(ConfigError, match="--workers: expected a number of worker processes >= 1, found 0"):
        Executor(workers=0)
    with pytest.raises(ValueError):
        ExecutorConfig(workers=2, hosts=3)  # unknown key


def test_dask_asked_for_and_not_installed_is_one_config_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(ConfigError, match=r'dask.distributed is not installed \(pip install "pendid\[dask\]"\)'):
        Executor(scheduler="tcp://127.0.0.1:8786")


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_results_and_retries_a_dead_worker(tmp_path):
    pytest.importorskip("distributed")
    ex = Executor(workers=2, scheduler="local")
    assert ex.kind == "dask"
    jobs = [{"marker": str(tmp_path / f"died{k}"), "die": k == 2, "value": 10 + k} for k in range(4)]
    assert ex.map(die_once, jobs) == [10, 11, 12, 13]
    assert (tmp_path / "died2").exists()


@pytest.mark.parametrize("flags, message", [
    (["--workers", "0"], "--workers: expected a number of worker processes >= 1, found 0"),
    (["--scheduler", "tcp://127.0.0.1:1"], 'dask.distributed is not installed (pip install "pendid[dask]")'),
])
def test_identify_refuses_bad_executor_flags_in_one_line_before_any_output(tmp_path, capsys, monkeypatch, flags,
                                                                            message):
    from pendid.cli import main
    from tests.paths import CONFIGS

    monkeypatch.setitem(sys.modules, "distributed", None)
    out = tmp_path / "out"
    code = main(["identify", str(CONFIGS / "identify_furuta_srv02.yaml"), "--out", str(out), *flags])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and message in err[0]
    assert not out.exists()
