"""Named phases of long work, and whoever listens to them.

Library code says what it is doing and stays silent unless someone listens::

    from pendid import progress

    with progress.phase("fitting", unit="it") as ph:
        for k in ...:
            ph.update(info=f"cost {cost:.4g}, step {step:.2g}")   # one more iteration done
        ph.summary = f"{k} iterations, cost {cost:.6g}"
    progress.update(unit="figures")   # the innermost open phase if it counts figures (code without the handle)

A listener is any callable taking an :class:`Event`; :func:`reporting`
installs one for a block (per thread / task: a :mod:`contextvars` variable).
The command line installs a :class:`Terminal` on standard error (silent with
``-q``): on a terminal one bar per phase (tqdm: the phase's name, k of n,
elapsed time and its latest detail), elsewhere (CI logs, pipes) plain lines
without carriage returns: one line when a phase ends, with its summary and
seconds, and at most one line every ``interval`` seconds while a long phase
goes on.  With ``verbose`` a plain line also opens each phase and every
update and note is a line of its own.

A phase opened inside another (the fits of a diagnosis step) is shown as the
detail of the outer one, not as a bar or a line of its own (``verbose``: as
lines of its own).
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import sys
import threading
import time
from dataclasses import dataclass
from typing import IO, Callable, Iterator

__all__ = ["Event", "Listener", "Phase", "phase", "update", "note", "reporting", "active", "Terminal", "Collect"]


@dataclass(frozen=True)
class Event:
    """One thing a phase did.

    Attributes
    ----------
    kind : str
        ``start``, ``update`` (``done`` moved on, ``info`` is the latest
        detail), ``note`` (a detail line, ``info``) or ``end`` (``info`` is
        the summary; ``ok`` False when the phase ended by an exception).
    phase : str
        The phase's name, e.g. ``fitting``.
    depth : int
        0 for a phase opened outside any other, 1 inside one, ...
    done, total : int, int or None
        Units done, and expected (None: unknown).
    unit : str
        What ``done`` counts (``it``, ``candidate``, ``step``, ``figure``).
    info : str
    seconds : float
        Since the phase started, s.
    ok : bool
    """

    kind: str
    phase: str
    depth: int = 0
    done: int = 0
    total: int | None = None
    unit: str = ""
    info: str = ""
    seconds: float = 0.0
    ok: bool = True


Listener = Callable[[Event], None]

_listener: contextvars.ContextVar[Listener | None] = contextvars.ContextVar("pendid_progress", default=None)
_open: contextvars.ContextVar[tuple["Phase", ...]] = contextvars.ContextVar("pendid_phases", default=())


class Phase:
    """An open phase: :meth:`update` after each unit of work, :attr:`summary` for its last line."""

    __slots__ = ("name", "total", "unit", "depth", "done", "info", "summary", "start", "_listener")

    def __init__(self, name: str, total: int | None, unit: str, depth: int, listener: Listener | None):
        self.name, self.total, self.unit, self.depth = name, total, unit, depth
        self.done, self.info, self.summary = 0, "", ""
        self.start = time.monotonic()
        self._listener = listener

    def _event(self, kind: str, info: str, ok: bool = True) -> None:
        if self._listener is not None:
            self._listener(Event(kind, self.name, self.depth, self.done, self.total, self.unit, info,
                                 time.monotonic() - self.start, ok))

    def update(self, n: int = 1, info: str | None = None) -> None:
        """``n`` more units done; ``info``: the latest detail (e.g. ``cost 1.2e+08, step 3e-4``)."""
        self.done += n
        if info is not None:
            self.info = info
        if self._listener is not None:
            self._event("update", self.info)

    def note(self, text: str) -> None:
        """A detail line (shown by a verbose listener)."""
        self._event("note", text)


@contextlib.contextmanager
def phase(name: str, *, total: int | None = None, unit: str = "") -> Iterator[Phase]:
    """Open the phase ``name`` for the block; its end (and whether it failed) is reported when the block ends."""
    stack = _open.get()
    ph = Phase(name, total, unit, len(stack), _listener.get())
    token = _open.set(stack + (ph,))
    ph._event("start", "")
    ok = False
    try:
        yield ph
        ok = True
    finally:
        _open.reset(token)
        ph._event("end", ph.summary or _counted(ph), ok)


def _counted(ph: Phase) -> str:
    if ph.total is not None:
        return f"{ph.done}/{ph.total} {ph.unit}".rstrip()
    return f"{ph.done} {ph.unit}".rstrip() if ph.done else "done"


def update(n: int = 1, info: str | None = None, *, unit: str | None = None) -> None:
    """:meth:`Phase.update` of the innermost open phase (nothing when none is open).

    ``unit``: only a phase counting that unit moves (a figure saved inside a
    phase that counts runs does not count as a run).
    """
    stack = _open.get()
    if stack and (unit is None or stack[-1].unit == unit):
        stack[-1].update(n, info)


def note(text: str) -> None:
    """:meth:`Phase.note` of the innermost open phase (nothing when none is open)."""
    stack = _open.get()
    if stack:
        stack[-1].note(text)


def active() -> bool:
    """Whether a listener is installed (e.g. to skip formatting a detail nobody reads)."""
    return _listener.get() is not None


@contextlib.contextmanager
def reporting(listener: Listener | None) -> Iterator[Listener | None]:
    """Send the phases of the block to ``listener`` (None: to nobody)."""
    token = _listener.set(listener)
    try:
        yield listener
    finally:
        _listener.reset(token)
        close = getattr(listener, "close", None)
        if close is not None:
            close()


class Collect(list):
    """A listener that keeps every :class:`Event` (for tests and for programs that report on their own)."""

    def __call__(self, event: Event) -> None:
        self.append(event)


def _isatty(stream: IO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class Terminal:
    """The command line's listener: bars on a terminal, plain lines elsewhere (module docstring).

    Parameters
    ----------
    command : str
        Prefix of the plain lines (``pendid identify: fitting: ...``).
    verbose : bool
        Plain lines for every start, update and note too.
    stream : file, optional
        Default: standard error at the time of the call.
    interval : float
        s between two plain lines of one running phase.
    bars : bool, optional
        Default: whether ``stream`` is a terminal.
    """

    def __init__(self, command: str, *, verbose: bool = False, stream: IO | None = None, interval: float = 10.0,
                 bars: bool | None = None):
        self.prefix = f"pendid {command}: " if command else ""
        self.verbose = verbose
        self.stream = stream if stream is not None else sys.stderr
        self.interval = interval
        self.bars = _isatty(self.stream) if bars is None else bars
        self._names: list[str] = []  # the open phases, outermost first
        self._last_line = time.monotonic()
        self._bar = None  # tqdm of the outermost phase (bars only)
        self._lock = threading.Lock()
        self._ticker: threading.Thread | None = None

    def __call__(self, ev: Event) -> None:
        with self._lock:
            if ev.kind == "start":
                self._names.append(ev.phase)
            elif ev.kind == "end" and self._names:
                self._names.pop()
            (self._show_bar if self.bars else self._show_line)(ev)

    # ------------------------------------------------------------ plain lines
    def _line(self, text: str) -> None:
        self.stream.write(self.prefix + text + "\n")
        self.stream.flush()
        self._last_line = time.monotonic()

    def _show_line(self, ev: Event) -> None:
        name = ": ".join(self._names + ([ev.phase] if ev.kind == "end" else []))
        if ev.kind == "start":
            if self.verbose:
                self._line(f"{name} ...")
        elif ev.kind == "end":
            if ev.ok and (ev.depth == 0 or self.verbose):
                self._line(f"{name}: {ev.info} ({ev.seconds:.1f} s)")
        elif ev.kind == "note":
            if self.verbose:
                self._line(f"{name}: {ev.info}")
        elif self.verbose or time.monotonic() - self._last_line >= self.interval:
            self._line(f"{name}: {_position(ev)}{', ' + ev.info if ev.info else ''}")

    # ------------------------------------------------------------------ bars
    def _show_bar(self, ev: Event) -> None:
        if ev.depth > 0:  # an inner phase: the outer bar's detail
            if self._bar is not None:
                if ev.kind == "note" and self.verbose:
                    self._bar.write(f"{self.prefix}{': '.join(self._names)}: {ev.info}", file=self.stream)
                elif ev.kind in ("start", "update"):
                    self._bar.set_postfix_str(f"{ev.phase} {_position(ev)}{', ' + ev.info if ev.info else ''}")
            return
        if ev.kind == "start":
            self._open_bar(ev)
        elif ev.kind == "update" and self._bar is not None:
            self._bar.update(ev.done - self._bar.n)
            self._bar.set_postfix_str(ev.info, refresh=False)
        elif ev.kind == "note" and self._bar is not None and self.verbose:
            self._bar.write(f"{self.prefix}{ev.phase}: {ev.info}", file=self.stream)
        elif ev.kind == "end" and self._bar is not None:
            bar, self._bar = self._bar, None
            if ev.total is not None:
                bar.total = ev.total  # the phase may end before its first estimate of the work
            bar.update(ev.done - bar.n)
            plain = ev.info in ("done", _position(ev))  # the bar shows that already
            bar.set_postfix_str("failed" if not ev.ok else "" if plain else ev.info, refresh=False)
            bar.close()

    def _open_bar(self, ev: Event) -> None:
        from tqdm import tqdm  # only on a terminal: a command in CI never imports it

        counted = ("{percentage:3.0f}%|{bar:16}| {n_fmt}/{total_fmt} " if ev.total else
                   "{n_fmt} " + ev.unit + " " if ev.unit else "")
        width = _columns(self.stream)  # a terminal of unknown size (0 columns) gets 100
        self._bar = tqdm(total=ev.total, desc=self.prefix + ev.phase, unit=ev.unit or "it", file=self.stream,
                         leave=True, dynamic_ncols=width > 0, ncols=None if width > 0 else 100, mininterval=0.2,
                         bar_format="{desc}: " + counted + "[{elapsed}{postfix}]")
        if self._ticker is None:  # the elapsed time moves on while a step (a compilation) takes long
            self._ticker = threading.Thread(target=self._tick, name="pendid-progress", daemon=True)
            self._ticker.start()

    def _tick(self) -> None:
        while self._ticker is not None:
            time.sleep(0.5)
            with self._lock:
                if self._bar is not None:
                    self._bar.refresh()

    def close(self) -> None:
        """End the bar of a phase left open and the thread that refreshes it."""
        with self._lock:
            self._ticker = None
            if self._bar is not None:
                self._bar.close()
                self._bar = None


def _columns(stream: IO) -> int:
    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, ValueError, OSError):
        return 0


def _position(ev: Event) -> str:
    if ev.total is not None:
        return f"{ev.done}/{ev.total} {ev.unit}".rstrip()
    return f"{ev.done} {ev.unit}".rstrip()
