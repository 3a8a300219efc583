"""``identify.threads``: runs and Jacobian chunks evaluated in parallel, the result unchanged to the last bit.

Each chunk is differentiated from its own start state (the sensitivity
seeded at every loop state and parameter) and the chunks are chained after,
in order (:meth:`pendid.identify.evaluation.ChunkChain._join_chunks`): on one
thread the chunks run one after the other, on several in parallel from the
start states of a residual pass, and each sees the same inputs.  The fits run
in CasADi's virtual machine (``jit=False``) on short simulated Furuta runs
with 256-sample chunks: nothing to compile, a few CPU seconds.
"""

from __future__ import annotations

import math
import threading
from pathlib import Path

import numpy as np
import pytest

import pendid
from pendid.config import IdentifyConfig, ParameterConfig
from pendid.data import Run
from pendid.identify import Identifier, Problem
from pendid.identify.linearization import Evaluation
from pendid.identify.chunks import ChunkFunctions
from pendid.identify.evaluation import resolve_threads
from pendid.simulate import simulate

DT = 0.002  # s
FREE = ("Rm", "Jp", "Bp")
_BUILD = Problem.build.__func__


def _run(model, p, n: int, seed: int, name: str) -> Run:
    """Voltage pulses from hanging at rest, 4096-count encoders (the bench's run, shorter)."""
    rng = np.random.default_rng(seed)
    u = np.zeros(n)
    for k, start in enumerate(range(50, n, 300)):
        u[start : start + 50] = (-1) ** k * rng.uniform(2.0, 3.0)
    x0 = np.array([0.0, math.pi, 0.0, 0.0])
    y = simulate(model, p, x0, u[:, None], DT, method="rk4", substeps=4).y
    enc = 2 * math.pi / 4096
    y = np.round(y / enc) * enc + 0.3 * enc * rng.standard_normal(y.shape)
    return Run(name=name, role="train", file=Path(f"{name}.csv"), sha256="-", dt=DT, t=np.arange(n) * DT,
               u=u[:, None], y=y, measured=("theta", "alpha"), x0=x0)


@pytest.fixture(scope="module")
def furuta_runs():
    model = pendid.get_model("furuta")
    p = model.parameter_vector("srv02_seed003")
    return model, [_run(model, p, 600, 1, "a"), _run(model, p, 450, 2, "b")]


@pytest.fixture
def chunk_threads(monkeypatch):
    """Names of the threads the Jacobian chunks ran on."""
    names: set[str] = set()
    call = ChunkFunctions.call_jacobian

    def spy(self, *args):
        names.add(threading.current_thread().name)
        return call(self, *args)

    monkeypatch.setattr(ChunkFunctions, "call_jacobian", spy)
    return names


def _fit(model, runs, threads: int, monkeypatch, **options):
    monkeypatch.setattr(Problem, "build", classmethod(lambda cls, *a, **k: _BUILD(cls, *a, **{**k, "chunk_samples": 256})))
    p = model.parameter_vector("srv02_seed003")
    params = {n: ParameterConfig(value=float(p[model.parameter_index(n)]) * f, free=True)
              for n, f in zip(FREE, (1.2, 1.25, 0.7))}
    opts = IdentifyConfig(threads=threads, tolerance=1e-10, **options)
    return Identifier(model, parameters=params, preset="srv02_seed003", options=opts, jit=False).fit(runs)


def _same(a, b) -> None:
    ra, rb = a.result_, b.result_
    assert ra.iterations == rb.iterations and ra.status == rb.status == "converged"
    assert ra.cost == rb.cost  # bit for bit
    assert np.array_equal(ra.values, rb.values)
    assert np.array_equal(ra.covariance, rb.covariance)
    for fa, fb in zip(ra.runs, rb.runs):
        assert np.array_equal(fa.y_sim, fb.y_sim)


def test_one_run_in_parallel_chunks_gives_the_same_fit_to_the_last_bit(furuta_runs, chunk_threads, monkeypatch):
    """One run of 600 samples (3 chunks of 256), 3 parameters and 2 estimated initial states: 1, 2 and 3 threads."""
    model, runs = furuta_runs
    one = _fit(model, runs[:1], 1, monkeypatch, estimate_initial_state=["theta_dot", "alpha_dot"])
    assert one.problem_.threads == 1 and len(chunk_threads) == 1
    for threads in (2, 3):
        chunk_threads.clear()
        par = _fit(model, runs[:1], threads, monkeypatch, estimate_initial_state=["theta_dot", "alpha_dot"])
        assert len(chunk_threads) == threads  # the chunks of the one run ran side by side
        _same(one, par)
    # a Jacobian after a residual evaluation at the same point starts its chunks from that one's states
    z = 0.5 * (one.problem_.initial_z() + one.outcome_.z)
    par.problem_.evaluate(z)
    assert np.array_equal(par.problem_._chunk_starts[0], z)
    J1 = one.problem_.dense_jacobian(one.problem_.evaluate(z, jacobian=True))
    rollouts = []
    call = ChunkFunctions.call_residual
    monkeypatch.setattr(ChunkFunctions, "call_residual", lambda self, *a: rollouts.append(1) or call(self, *a))
    J3 = par.problem_.dense_jacobian(par.problem_.evaluate(z, jacobian=True))
    assert not rollouts and np.array_equal(J1, J3)


def test_the_dense_jacobian_and_its_first_qr_level_built_chunk_by_chunk_are_the_ones_built_after(
        furuta_runs, monkeypatch):
    """Two runs (2 100 residual rows: a first TSQR level of 5 blocks), Bp per run, both initial velocities
    estimated: what :class:`~pendid.identify.evaluation.DenseRows` fills as the chunks come on 1 and 2 threads is
    bit for bit the same, and ``dense_jacobian`` and ``_tall_qr_r([J r])`` of the whole evaluation (built after)."""
    from pendid.identify.steps import _tall_qr_r

    model, runs = furuta_runs
    monkeypatch.setattr(Problem, "build", classmethod(lambda cls, *a, **k: _BUILD(cls, *a, **{**k, "chunk_samples": 256})))
    p = model.parameter_vector("srv02_seed003")
    params = {n: ParameterConfig(value=float(p[model.parameter_index(n)]) * f, free=True, per_run=n == "Bp")
              for n, f in zip(FREE, (1.2, 1.25, 0.7))}
    for threads in (1, 2):
        opts = IdentifyConfig(threads=threads, max_iterations=1, estimate_initial_state=["theta_dot", "alpha_dot"])
        problem = Identifier(model, parameters=params, preset="srv02_seed003", options=opts, jit=False).fit(runs).problem_
        ev = problem.evaluate(problem.initial_z(), jacobian=True)
        J, first = ev.dense
        if threads == 1:
            J1, first1 = J, first
            continue
        assert np.array_equal(J, J1) and all(map(np.array_equal, first, first1))  # and the same as one thread's
        assert problem.n_residuals == 2100 and len(first) == 5
        assert not np.array_equal(problem.q_columns[0], problem.q_columns[1])  # Bp: a column per run
        # the chained rows of every segment, scaled and placed after (Problem._linearization, dense_jacobian)
        z = problem.initial_z()
        q, _, seg_states = problem.unpack(z)
        segments, _, _ = problem._linearised_segments(z, [problem.run_q(q, r) for r in range(2)], seg_states,
                                                   problem.params.p_fixed)
        dirs = problem._directions()
        after = Evaluation(r=ev.r, defects=ev.defects, lin=[
            [problem._linearization(dirs, segments[r][0][3], None, lin.rows)] for r, (lin,) in enumerate(ev.lin)])
        assert np.array_equal(J, problem.dense_jacobian(after))
        assert np.array_equal(_tall_qr_r(np.empty((0, J.shape[1] + 1)), first=first),
                              _tall_qr_r(np.column_stack([J, ev.r])))


def test_runs_and_segments_in_parallel_give_the_same_multiple_shooting_fit(furuta_runs, chunk_threads, monkeypatch):
    """Two runs in 0.4 s segments (multiple shooting, one chunk each): 1 and 2 threads.  The segment outputs a
    Jacobian evaluation keeps (those of the result) are bit for bit those of a residual evaluation."""
    model, runs = furuta_runs
    one = _fit(model, runs, 1, monkeypatch, shooting="multiple", segment_length=0.4)
    chunk_threads.clear()
    par = _fit(model, runs, 2, monkeypatch, shooting="multiple", segment_length=0.4)
    assert len(chunk_threads) == 2
    _same(one, par)
    for fa, fb in zip(one.result_.runs, par.result_.runs):
        assert np.array_equal(fa.y_segments, fb.y_segments)
    z = par.outcome_.z
    with_jacobian = par.problem_.evaluate(z, jacobian=True)
    residuals_only = par.problem_.evaluate(z, keep_outputs=True)
    for a, b in zip(with_jacobian.simulated, residuals_only.simulated):
        assert np.isfinite(a).all() and np.array_equal(a, b)


def test_default_threads_follow_the_environment(monkeypatch):
    """``threads`` unset: ``$PENDID_THREADS`` (a process pool's workers get 1), else the idle cores."""
    monkeypatch.setenv("PENDID_THREADS", "1")
    assert resolve_threads(None) == 1
    monkeypatch.delenv("PENDID_THREADS")
    monkeypatch.setattr("os.sched_getaffinity", lambda pid: {0, 1, 2, 3})
    for load, expected in ((0.2, 4), (1.4, 3), (2.6, 1), (9.0, 1)):
        monkeypatch.setattr("os.getloadavg", lambda load=load: (load, 0.0, 0.0))
        assert resolve_threads(None) == expected
    assert resolve_threads(3) == 3
    with pytest.raises(Exception, match="threads"):
        IdentifyConfig(threads=0)
