"""pendid.plotting.pool: figures drawn by worker processes are the files, in the order, drawn here."""

from __future__ import annotations

import numpy as np

from pendid import progress
from pendid.plotting import jobs
from pendid.plotting.pool import FigurePool, run_jobs


def _jobs(folder):
    corr = np.array([[1.0, -0.7, 0.1], [-0.7, 1.0, 0.3], [0.1, 0.3, 1.0]])
    return [(jobs.correlation_matrix_figure, (corr[:k, :k], ["a", "b", "c"][:k], [False] * k, [""] * k,
                                              folder / f"m{k}.png")) for k in (3, 2)]


def test_two_workers_write_the_same_png_bytes_in_the_same_order_as_the_calling_process(tmp_path):
    (tmp_path / "here").mkdir(), (tmp_path / "pool").mkdir()
    here = run_jobs(_jobs(tmp_path / "here"))
    events = progress.Collect()
    with progress.reporting(events), progress.phase("figures", unit="figures"), FigurePool(workers=2) as pool:
        assert pool.workers == 2
        drawn = pool.draw(_jobs(tmp_path / "pool"))
    assert here == drawn == ["m3.png", "m2.png"]
    for name in here:
        assert (tmp_path / "here" / name).read_bytes() == (tmp_path / "pool" / name).read_bytes()
    assert sorted(e.info for e in events if e.kind == "update") == ["m2.png", "m3.png"]  # counted here, once each


def test_no_pool_for_one_worker_and_on_request_by_the_environment(monkeypatch):
    import pendid.plotting.pool as pool

    assert FigurePool(workers=1).workers == 0
    monkeypatch.delenv("PENDID_FIGURE_WORKERS", raising=False)
    for free, workers in ((0.0, 0), (0.45, 0), (0.5, 2), (0.9, 2), (1.6, 2)):  # half a core free is enough
        monkeypatch.setattr(pool, "free_cores", lambda free=free: free)
        assert pool.default_workers() == workers
    monkeypatch.setenv("PENDID_FIGURE_WORKERS", "3")
    assert pool.default_workers() == 3
    monkeypatch.setenv("PENDID_FIGURE_WORKERS", "0")
    with FigurePool() as pool:
        assert pool.workers == 0 and pool._executor is None


def _dies_in_a_worker(path):
    """A figure job whose worker process dies (as if killed); drawn normally in the calling process."""
    import multiprocessing
    import os

    if multiprocessing.parent_process() is not None:
        os._exit(1)
    corr = np.eye(2)
    return jobs.correlation_matrix_figure(corr, ["a", "b"], [False, False], ["", ""], path)


def test_a_worker_that_dies_leaves_its_figures_to_the_calling_process(tmp_path):
    with FigurePool(workers=2) as pool:
        drawn = pool.draw([(_dies_in_a_worker, (tmp_path / "d.png",))] + _jobs(tmp_path))
    assert drawn == ["d.png", "m3.png", "m2.png"]
    assert all((tmp_path / name).is_file() for name in drawn)


def test_the_pool_and_the_identify_command_import_no_matplotlib_in_the_calling_process():
    """The workers draw; the process that runs the fit must not pay for matplotlib (0.4 s) as well."""
    import subprocess
    import sys

    code = ("import sys, pendid.commands.identify, pendid.plotting.pool, pendid.plotting as p; "
            "print('matplotlib' in sys.modules, p.save.__module__, 'matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "pendid.plotting.base", "True"]  # imported on first use of a figure name
