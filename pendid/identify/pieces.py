"""A linearisation's Jacobian chunks on several threads: pieces of consecutive chunks, started by one rollout.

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
from the end of the one before, so it needs one start state: the first
piece's is known; the calling thread rolls out to the start of each later
piece in turn, hands it to a pool thread, and differentiates the last piece
itself.  The split balances the threads' finishing times: on two threads and
a 10-chunk run, 6 chunks on the pool thread against the rollout over those 6
and the other 4 on the calling thread: 10 Jacobian and 6 residual chunks of
work, against 10 and 9 when the calling thread rolls out to every chunk and
two pool threads share them (three threads on two cores).  On one thread it
is the one piece: every chunk in order, no rollout.

:func:`differentiate_pieces` runs a plan and hands the results to the
caller in order, chaining them while the other threads are still working.
Which thread differentiates a chunk, and whether its start state came from
a rollout or a Jacobian chunk, changes nothing in the result.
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
    depend on it.  Before any measurement: a residual chunk a quarter of a
    Jacobian chunk, chaining a twentieth.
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

    Pieces before the last are the pool threads': each starts when the
    calling thread's rollout reaches it and takes the chunks that fit before
    ``T``, less the chaining of its last chunk and of every later one (which
    waits for it).  The last is the calling thread's, after its rollout, with
    the chaining of every chunk (``chain`` each: the others' between its own
    chunks, its own after) on top.
    """
    n = len(last_known)
    starts, t, cursor, g = [], 0.0, 0, 0
    for p in range(agents):
        if p:  # roll out from the last start state known to the calling thread
            k = max(last_known[g], cursor)
            t += roll * (g - k)
            cursor = g
        starts.append(g)
        if p == agents - 1:
            return starts if t + (n - g) + chain * n <= T + 1e-9 else None
        # t + take + chain (n - (g + take) + 1) <= T
        take = math.floor((T - t - chain * (n - g + 1)) / (1.0 - chain) + 1e-9) if chain < 1 else 0
        if take < 1:
            return None
        g += take
        if g >= n:
            return starts
    return None  # pragma: no cover - the loop returns on its last piece


def plan_pieces(known: Sequence[bool], agents: int, roll: float, chain: float = 0.0) -> list[int]:
    """First chunk of each piece, in order (the first 0), for ``agents`` threads; the last piece is the caller's.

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


def differentiate_pieces(
    starts: Sequence,
    plan: Sequence[int],
    jacobian: Callable[[int, object], tuple],
    rollout: Callable[[int, object], object],
    consume: Callable[[tuple], None],
    pool=None,
    started: Callable[[], None] | None = None,
    finishing: Callable[[], None] | None = None,
) -> None:
    """Differentiate every chunk along ``plan`` (:func:`plan_pieces`) and ``consume`` the results in order.

    Parameters
    ----------
    starts : sequence
        Per chunk: its start state when known up front (a segment's first
        chunk, or from an earlier rollout), else None (then it follows the
        chunk before it).
    plan : sequence of int
        First chunk of each piece; all but the last go to ``pool``.
    jacobian : callable
        ``jacobian(c, xl) -> result``, ``result[0]`` the end state.
    rollout : callable
        ``rollout(c, xl) -> end state`` (the residual chunk), on the calling thread.
    consume : callable
        Called on the calling thread with each result, in chunk order
        (while the pool threads work: after each chunk of its own piece).
    pool : concurrent.futures.Executor, optional
        Needed when the plan has more than one piece.
    started : callable, optional
        Called once every piece that starts from a known state is with the
        pool (before ``consume`` is first): the caller's own preparations,
        while the pool threads already work.
    finishing : callable, optional
        Called when the calling thread has differentiated its own piece and
        only chains the rest (the pool threads finish theirs, then are idle).

    An exception in any chunk is raised here, after every pool thread of
    this call has finished (none still reads the caller's data).
    """
    n = len(starts)
    if n == 0:
        return
    bounds = list(plan) + [n]
    done: list[Future] = [Future() for _ in range(n)]

    def piece(a: int, b: int, xl) -> None:
        c = a
        try:
            for c in range(a, b):
                if starts[c] is not None:
                    xl = starts[c]
                res = jacobian(c, xl)
                done[c].set_result(res)
                xl = res[0]
        except BaseException as exc:  # the rest of the piece fails with it
            for f in done[c:b]:
                if not f.done():
                    f.set_exception(exc)

    consumed = 0

    def drain(block: bool) -> None:
        nonlocal consumed
        while consumed < n and (block or done[consumed].done()):
            consume(done[consumed].result())
            consumed += 1

    tasks = []
    try:
        cursor, xl = 0, starts[0]  # the calling thread's rollout: the start state of chunk ``cursor``
        for p, a in enumerate(plan):  # roll out to the start of each piece, from the last start state known
            if started is not None and (p == len(plan) - 1 or starts[a] is None):
                started()
                started = None
            k = max((c for c in range(cursor, a + 1) if starts[c] is not None), default=cursor)
            xl = starts[k] if starts[k] is not None else xl
            for c in range(k, a):
                xl = rollout(c, xl)
            cursor = a
            if p < len(plan) - 1:
                tasks.append(pool.submit(piece, a, bounds[p + 1], xl))
        a, b = plan[-1], n
        for c in range(a, b):
            if starts[c] is not None:
                xl = starts[c]
            res = jacobian(c, xl)
            done[c].set_result(res)
            xl = res[0]
            drain(False)
        if finishing is not None and tasks:
            finishing()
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
