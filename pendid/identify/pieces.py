"""A linearisation's Jacobian chunks on several threads: pieces of consecutive chunks, started by rollouts.

Every Jacobian chunk is differentiated from its own start state
(:meth:`~pendid.identify.evaluation.ChunkChain._chunk_jacobian`), so any
thread can take any chunk whose start state is known, and the sensitivities
are chained after, in order.  A segment's first chunk starts from the
segment's state; a later chunk from the end state of the chunk before it,
which the thread that differentiated that chunk has, or which a *rollout*
(the cheaper residual chunks, about a quarter of a Jacobian chunk) finds
ahead of time.  The end state of a Jacobian chunk and of a residual chunk are
the same expression, so the same bits.

:func:`plan_pieces` splits the chunks into one piece of consecutive chunks
per thread.  A piece is differentiated in order by one thread, each chunk
from the end of the one before, so it needs one start state.  The calling
thread takes the first piece, whose start is known, and chains every chunk
in order (its own as it goes, the others' as they come); each pool thread
rolls out from the start of the piece before its own (or from a later known
start) to the start of its own, hands that start on to the next pool thread,
and differentiates its piece.  The split balances the threads' finishing
times: on two threads and a 10-chunk run, 5 chunks (and the chaining) on the
calling thread against the rollout over those 5 and the other 5 on the pool
thread: 10 Jacobian and 5 residual chunks of work, against 10 and 9 when one
thread rolls out to every chunk and two pool threads share them (three
threads on two cores).  On one thread it is the one piece: every chunk in
order, no rollout.

:func:`differentiate_pieces` runs a plan and hands the results to the
caller in order.  Which thread differentiates a chunk, and whether its start
state came from a rollout or a Jacobian chunk, changes nothing in the result.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import Future, wait
from typing import Callable, Sequence

__all__ = ["plan_pieces", "differentiate_pieces", "ChunkCosts", "timed"]


class ChunkCosts:
    """CPU seconds per Jacobian chunk, residual chunk and chaining step, as measured (running means).

    The split of :func:`plan_pieces` follows their ratios; the results do not
    depend on it (nor on a measurement lost when two threads add at once: no
    lock).  Before any measurement: a residual chunk a quarter of a Jacobian
    chunk, chaining a twentieth.
    """

    def __init__(self) -> None:
        self.seconds = {"jacobian": 4.0, "residual": 1.0, "chain": 0.2}
        self.counts = {"jacobian": 0, "residual": 0, "chain": 0}

    def add(self, which: str, seconds: float) -> None:
        """One more measurement: the mean of the last (about) 50."""
        n = min(self.counts[which], 49)
        self.seconds[which] = seconds if n == 0 else (self.seconds[which] * n + seconds) / (n + 1)
        self.counts[which] += 1

    def ratio(self, which: str) -> float:
        """``which``'s cost in Jacobian chunks."""
        jac = self.seconds["jacobian"]
        return self.seconds[which] / jac if jac > 0 else 0.0


def _pieces_within(T: float, last_known: Sequence[int], agents: int, roll: float, chain: float) -> list[int] | None:
    """Starts of pieces that all finish by ``T`` (in Jacobian chunks of time), or None.

    The first piece is the calling thread's: its chunks, and the chaining of
    every chunk (``chain`` each), by ``T``.  Each later piece is a pool
    thread's: it starts once the rollouts reach it (the pool threads roll out
    piece after piece) and takes the chunks that fit before ``T``, less the
    chaining of its last chunk and of every later one (which waits for it).
    """
    n = len(last_known)
    take = min(n, math.floor(T - chain * n + 1e-9))
    if take < 1:
        return None
    starts, t, cursor, g = [0], 0.0, 0, take
    for _ in range(1, agents):
        if g >= n:
            return starts
        t += roll * (g - max(last_known[g], cursor))  # from the last start state known to this pool thread
        cursor = g
        # t + take + chain (n - (g + take) + 1) <= T
        take = math.floor((T - t - chain * (n - g + 1)) / (1.0 - chain) + 1e-9) if chain < 1 else 0
        if take < 1:
            return None
        starts.append(g)
        g += take
    return starts if g >= n else None


def plan_pieces(known: Sequence[bool], agents: int, roll: float, chain: float = 0.0) -> list[int]:
    """First chunk of each piece, in order (the first 0), for ``agents`` threads; the first piece is the caller's.

    Parameters
    ----------
    known : sequence of bool
        Per chunk (in order): whether its start state is known without a
        rollout (a segment's first chunk, or start states from an earlier
        residual evaluation at the same point).  The first must be True.
    agents : int
        Threads, the calling one included.
    roll : float
        Cost of a residual chunk in Jacobian chunks (:meth:`ChunkCosts.ratio`).
    chain : float
        Cost of chaining one chunk (on the calling thread) in Jacobian chunks.

    Returns
    -------
    list of int
        The smallest finishing time's split, by bisection on it; at most
        ``agents`` pieces, none empty.  One piece: ``[0]``.
    """
    n = len(known)
    if n == 0 or agents <= 1:
        return [0]
    last_known, k = [], 0
    for c, kn in enumerate(known):
        k = c if kn else k
        last_known.append(k)
    lo, hi = n / agents, float(n) * (1.0 + chain) + 1.0
    best = _pieces_within(hi, last_known, agents, roll, chain) or [0]
    for _ in range(24):  # to about 1e-6 of the run's chunks
        mid = 0.5 * (lo + hi)
        got = _pieces_within(mid, last_known, agents, roll, chain)
        if got is None:
            lo = mid
        else:
            hi, best = mid, got
    return best


def _differentiate_chunks(
    a: int,
    b: int,
    xl,
    starts: Sequence,
    jacobian: Callable[[int, object], tuple],
    done: list[Future],
    after: Callable[[], None] | None = None,
) -> None:
    """Differentiate chunks ``a .. b-1`` in order, each from the end state of the one before, into ``done``.

    Parameters
    ----------
    a, b : int
        First chunk and one past the last.
    xl : object
        Start state of chunk ``a`` (replaced by ``starts[c]`` wherever that is known).
    starts, jacobian
        As in :func:`differentiate_pieces`.
    done : list of Future
        Per chunk: its result, set here as each chunk is done.
    after : callable, optional
        Called after each chunk's result is set (the calling thread: consume what is ready).
    """
    for c in range(a, b):
        if starts[c] is not None:
            xl = starts[c]
        res = jacobian(c, xl)
        done[c].set_result(res)
        xl = res[0]
        if after is not None:
            after()


def _pool_piece(
    p: int,
    bounds: Sequence[int],
    starts: Sequence,
    jacobian: Callable[[int, object], tuple],
    rollout: Callable[[int, object], object],
    done: list[Future],
    handed: list[Future],
) -> None:
    """A pool thread's piece ``p``: roll out to its start, hand that start on, differentiate its chunks.

    The rollout starts from the last start state known in the piece before
    (up to this piece's first chunk), else from the start handed on by the
    piece before.  An exception fails this piece's remaining chunks and the
    start it hands on (so the pieces waiting for it fail with it); it is
    not raised here.

    Parameters
    ----------
    p : int
        The piece (>= 1; piece 0 is the calling thread's).
    bounds : sequence of int
        First chunk of each piece, then the number of chunks.
    starts, jacobian, rollout
        As in :func:`differentiate_pieces`.
    done : list of Future
        Per chunk: its result.
    handed : list of Future
        Per piece: its start state, for the next piece's rollout.
    """
    a, b = bounds[p], bounds[p + 1]
    try:
        k = max(c for c in range(bounds[p - 1], a + 1) if c == bounds[p - 1] or starts[c] is not None)
        xl = starts[k] if starts[k] is not None else handed[p - 1].result()
        for c in range(k, a):
            xl = rollout(c, xl)
        handed[p].set_result(xl)
        _differentiate_chunks(a, b, xl, starts, jacobian, done)
    except BaseException as exc:  # the rest of the piece, and the pieces waiting for its start, fail with it
        if not handed[p].done():
            handed[p].set_exception(exc)
        for f in done[a:b]:
            if not f.done():
                f.set_exception(exc)


def differentiate_pieces(
    starts: Sequence,
    plan: Sequence[int],
    jacobian: Callable[[int, object], tuple],
    rollout: Callable[[int, object], object],
    consume: Callable[[tuple], None],
    pool=None,
    started: Callable[[], None] | None = None,
) -> None:
    """Differentiate every chunk along ``plan`` (:func:`plan_pieces`) and ``consume`` the results in order.

    Parameters
    ----------
    starts : sequence
        Per chunk: its start state when known up front (a segment's first
        chunk, or from an earlier rollout), else None (then it follows the
        chunk before it).
    plan : sequence of int
        First chunk of each piece; the first piece is the calling thread's,
        the others go to ``pool``.
    jacobian : callable
        ``jacobian(c, xl) -> result``, ``result[0]`` the end state; thread-safe.
    rollout : callable
        ``rollout(c, xl) -> end state`` (the residual chunk), on the pool threads; thread-safe.
    consume : callable
        Called on the calling thread with each result, in chunk order (its
        own chunks as they are done, then the others' as they come).
    pool : concurrent.futures.Executor, optional
        Needed when the plan has more than one piece.
    started : callable, optional
        Called once the pool threads have their pieces, before the calling
        thread's first chunk: the caller's own preparations, while they work.

    An exception in any chunk is raised here, after every pool thread of
    this call has finished (none still reads the caller's data).
    """
    n = len(starts)
    if n == 0:
        return
    bounds = list(plan) + [n]
    done: list[Future] = [Future() for _ in range(n)]
    handed: list[Future] = [Future() for _ in plan]  # the start state of each piece, for the next one's rollout
    consumed = 0

    def drain(block: bool) -> None:
        nonlocal consumed
        while consumed < n and (block or done[consumed].done()):
            consume(done[consumed].result())
            consumed += 1

    handed[0].set_result(starts[0])
    tasks = [pool.submit(_pool_piece, p, bounds, starts, jacobian, rollout, done, handed) for p in range(1, len(plan))]
    try:
        if started is not None:
            started()
        _differentiate_chunks(bounds[0], bounds[1], starts[0], starts, jacobian, done, after=lambda: drain(False))
        drain(True)
    finally:
        wait(tasks)  # a piece catches its exceptions: they reach the caller through ``done``


def timed(costs: ChunkCosts, which: str, fn: Callable) -> Callable:
    """``fn`` with its thread CPU time added to ``costs`` under ``which``."""

    def call(*args):
        t0 = time.thread_time()
        out = fn(*args)
        costs.add(which, time.thread_time() - t0)
        return out

    return call
