"""Pieces of consecutive Jacobian chunks per thread (:mod:`pendid.identify.pieces`): the split and its run.

Pure Python stand-ins for the chunk functions (a chunk adds its index to the
state): no CasADi, a few milliseconds.  That the split leaves a fit unchanged
to the last bit is ``tests/identify/test_threads.py``'s.
"""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from pendid.identify.pieces import ChunkCosts, differentiate_pieces, plan_pieces


def test_two_threads_split_a_run_where_the_rollout_and_the_first_piece_finish_together():
    """10 chunks of one segment, a rollout chunk a quarter of a Jacobian chunk: 6 on the calling thread (6 chunk
    times) against the pool thread's rollout over those 6 and its 4 chunks (1.5 + 4 = 5.5); 5 and 5 would take
    1.25 + 5 = 6.25.  Chaining a chunk a tenth of a Jacobian chunk (on the calling thread, every chunk): 5 and 5
    (5 + 1 = 6, 1.25 + 5 + 0.1 = 6.35) against 6 and 4 (6 + 1 = 7).  With every start known there is no
    rollout: halves."""
    one_segment = [True] + [False] * 9
    assert plan_pieces(one_segment, 2, 0.25) == [0, 6]
    assert plan_pieces(one_segment, 2, 0.25, 0.1) == [0, 5]
    assert plan_pieces(one_segment, 1, 0.25) == [0]
    assert plan_pieces([True] * 10, 2, 0.25) == [0, 5]
    # three 1-chunk-long pieces on three threads (0.5 chunk times of rollout in all): each thread one
    assert plan_pieces([True, False, False], 3, 0.25) == [0, 1, 2]
    # a second segment starting at chunk 3 needs no rollout to start a piece there
    assert plan_pieces([True, False, False, True, False, False], 2, 0.25) == [0, 3]
    assert plan_pieces([True], 4, 0.25) == [0]


@pytest.mark.parametrize("agents", [2, 3, 4])
def test_pieces_are_increasing_and_never_empty(agents):
    for n in range(1, 25):
        for known in ([True] + [False] * (n - 1), [c % 4 == 0 for c in range(n)], [True] * n):
            plan = plan_pieces(known, agents, 0.27, 0.05)
            assert plan[0] == 0 and len(plan) <= agents
            assert all(b > a for a, b in zip(plan, plan[1:])) and plan[-1] < n


def _chunks(n: int, first: set[int]):
    """Chunk ``c`` maps state ``x`` to ``x + c + 1``; the chunks in ``first`` start segments from 100 c."""
    starts = [100.0 * c if c in first else None for c in range(n)]
    seen: dict[int, tuple[float, str]] = {}
    rolled: list[int] = []
    lock = threading.Lock()

    def jacobian(c, x):
        with lock:
            seen[c] = (x, threading.current_thread().name)
        return (x + c + 1, c)

    def rollout(c, x):
        rolled.append(c)
        return x + c + 1

    expected, x = [], None
    for c in range(n):
        x = starts[c] if starts[c] is not None else x
        expected.append(x)
        x = x + c + 1
    return starts, jacobian, rollout, seen, rolled, expected


def test_every_chunk_starts_from_its_state_and_the_results_come_in_order():
    starts, jacobian, rollout, seen, rolled, expected = _chunks(12, {0, 7})
    got: list[int] = []
    with ThreadPoolExecutor(2) as pool:
        differentiate_pieces(starts, [0, 3, 9], jacobian, rollout, lambda res: got.append(res[1]), pool)
    assert got == list(range(12))
    assert [seen[c][0] for c in range(12)] == expected
    # the pool threads rolled out to chunk 3 (0, 1, 2) and from the segment start at 7 to chunk 9 (7, 8)
    assert sorted(rolled) == [0, 1, 2, 7, 8]
    main = threading.current_thread().name
    assert {seen[c][1] for c in range(3)} == {main}
    assert len({seen[c][1] for c in range(3, 9)}) == len({seen[c][1] for c in range(9, 12)}) == 1
    assert main not in {seen[c][1] for c in range(3, 12)}


def test_a_later_piece_rolls_out_from_the_start_the_piece_before_it_found():
    """Three pieces in one segment: the second pool thread's rollout starts where the first one's ended."""
    starts, jacobian, rollout, seen, rolled, expected = _chunks(9, {0})
    with ThreadPoolExecutor(2) as pool:
        differentiate_pieces(starts, [0, 3, 6], jacobian, rollout, lambda res: None, pool)
    assert [seen[c][0] for c in range(9)] == expected
    assert sorted(rolled) == [0, 1, 2, 3, 4, 5]


def test_a_failing_chunk_is_raised_after_the_pool_threads_are_done():
    """The calling thread's chunk 2 fails while the pool thread is still on its piece (slowed down): the error
    comes out once that piece is finished, so that no thread reads the problem's data after the call."""
    starts, jacobian, rollout, _, _, _ = _chunks(8, {0})
    finished = []

    def failing(c, x):
        if c == 2:
            raise RuntimeError("rootfinder failed")
        if c >= 4:
            time.sleep(0.02)
        out = jacobian(c, x)
        finished.append(c)
        return out

    with ThreadPoolExecutor(2) as pool, pytest.raises(RuntimeError, match="rootfinder"):
        differentiate_pieces(starts, [0, 4], failing, rollout, lambda res: None, pool)
    assert set(finished) == {0, 1, 4, 5, 6, 7}


def test_a_failing_pool_piece_fails_the_pieces_waiting_for_its_start():
    starts, jacobian, _, _, _, _ = _chunks(9, {0})

    def rollout(c, x):
        if c == 1:
            raise RuntimeError("rootfinder failed")
        return x + c + 1

    with ThreadPoolExecutor(2) as pool, pytest.raises(RuntimeError, match="rootfinder"):
        differentiate_pieces(starts, [0, 3, 6], jacobian, rollout, lambda res: None, pool)


def test_chunk_costs_keep_a_running_mean():
    costs = ChunkCosts()
    assert costs.ratio("residual") == 0.25  # before any measurement
    for s in (2.0, 4.0):
        costs.add("jacobian", s)
    costs.add("residual", 0.75)
    assert costs.seconds["jacobian"] == 3.0 and costs.ratio("residual") == 0.25
