"""The JIT cache folder's files: where libraries go, the rent paid towards them, aliases, compile claims.

:mod:`pendid.compile` keeps its compiled libraries in one folder
(:func:`cache_dir`) shared by every process on the machine.  Beside a
library's name, a ``.rent`` file counts the samples processes evaluated in
the VM towards its compile (:class:`pendid.compile.OnDemand`), an ``.alias``
file names the library of the function's better form, and a ``.claim`` file
is locked (``flock``) by the one process compiling it (:func:`compile_claim`).
:func:`prune` keeps the folder under :data:`CACHE_MAX_BYTES` and deletes rent
and claims nobody has touched for :data:`RENT_MAX_AGE`.
"""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path
from typing import Iterator

__all__ = ["CACHE_MAX_BYTES", "RENT_MAX_AGE", "ALIAS_SUFFIX", "RENT_SUFFIX", "CLAIM_SUFFIX", "CLAIM_WAIT", "cache_dir",
           "prune", "rent_paid", "pay_rent", "compile_claim"]

#: the cache keeps at most this many bytes of libraries (the least recently used go first)
CACHE_MAX_BYTES = 1 << 30
#: a rent or claim file (:data:`RENT_SUFFIX`, :data:`CLAIM_SUFFIX`) no process has written to for this long (s)
#: is deleted by the pruning
RENT_MAX_AGE = 30 * 24 * 3600.0
#: an alias file beside a library: ``<plain name>-<plain key>.alias`` holds the file name of the library of its
#: better form (:class:`pendid.compile.OnDemand`'s ``better``), which gives the same outputs bit for bit
ALIAS_SUFFIX = ".alias"
#: a rent file beside a library's name: one line per VM call of the function, the samples it evaluated
#: (:class:`pendid.compile.OnDemand` compiles once their sum over every process reaches its price)
RENT_SUFFIX = ".rent"
#: a claim file beside a library's name: locked by the process compiling it, so that no other compiles it too
CLAIM_SUFFIX = ".claim"


def cache_dir() -> Path | None:
    """Folder of compiled libraries: ``$PENDID_JIT_CACHE`` (``off``: none), else ``~/.cache/pendid/jit``."""
    env = os.environ.get("PENDID_JIT_CACHE")
    if env is not None and env.strip().lower() in ("", "0", "off", "no", "false"):
        return None
    base = Path(env) if env else Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "pendid" / "jit"
    try:
        base.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return base if os.access(base, os.W_OK) else None


def prune(folder: Path) -> None:
    """Delete the least recently used libraries while the folder holds more than :data:`CACHE_MAX_BYTES`."""
    try:
        files = sorted(folder.glob("*.so"), key=lambda f: f.stat().st_mtime)
        total = sum(f.stat().st_size for f in files)
        while files and total > CACHE_MAX_BYTES:
            f = files.pop(0)
            total -= f.stat().st_size
            f.unlink(missing_ok=True)
        stale = time.time() - RENT_MAX_AGE
        for suffix in (RENT_SUFFIX, CLAIM_SUFFIX):  # rent and claims of functions no process has run for a month
            for f in folder.glob(f"*{suffix}"):
                if f.stat().st_mtime < stale:
                    f.unlink(missing_ok=True)
    except OSError:  # another process pruned at the same time
        pass


def rent_paid(target: Path) -> int:
    """Samples that processes have evaluated in the VM for the library at ``target`` (its ``.rent`` file); 0 if none."""
    try:
        return sum(int(line) for line in target.with_suffix(RENT_SUFFIX).read_text().split())
    except (OSError, ValueError):  # none yet, or a line being written: count what can be read
        return 0


def pay_rent(target: Path, samples: int) -> None:
    """Record ``samples`` evaluated in the VM for ``target``'s function: one line appended (atomic for a short
    write in append mode, so concurrent processes do not mix their lines)."""
    try:
        with open(target.with_suffix(RENT_SUFFIX), "a") as f:
            f.write(f"{int(samples)}\n")
    except OSError:  # a read-only or vanished cache: this process counts on alone
        pass


#: longest wait (s) for another process's compile of the same library; then this process compiles it too
CLAIM_WAIT = 600.0


@contextlib.contextmanager
def compile_claim(target: Path | None, wait: float = CLAIM_WAIT) -> Iterator[None]:
    """Hold the machine's one claim to compile the library ``target`` while the block runs.

    A process that finds another compiling the same library waits for it
    (an exclusive ``flock`` on ``target``'s ``.claim`` file, polled) and
    then, the library being there, loads it instead of compiling it again:
    two test workers or two ``--workers`` processes that reach a function's
    price together compiled it twice before.  The lock is the kernel's, so
    a process that dies (killed mid-compile) releases it; one that holds it
    longer than ``wait`` s (a hung compiler, a stopped process) is not
    waited for further.  None (no cache folder), a folder whose claim file
    cannot be opened, or a system without ``flock``: no claim.
    """
    fd = _claim(target, wait) if target is not None else None
    try:
        yield
    finally:
        if fd is not None:
            os.close(fd)  # releases the lock


def _claim(target: Path, wait: float) -> int | None:
    """The locked claim file's descriptor, or None (no ``flock``, no file, or ``wait`` s passed)."""
    try:
        import fcntl
    except ImportError:  # not POSIX: each process compiles on its own
        return None
    try:
        fd = os.open(target.with_suffix(CLAIM_SUFFIX), os.O_CREAT | os.O_RDWR, 0o666)
    except OSError:
        return None
    deadline = time.monotonic() + wait
    try:
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:  # another process compiles it
                if time.monotonic() > deadline:
                    os.close(fd)
                    return None
                time.sleep(0.05)
        with contextlib.suppress(OSError):
            os.utime(fd)  # in use: kept by the pruning
    except BaseException:  # an error, or Ctrl-C while waiting: the descriptor is not kept
        os.close(fd)
        raise
    return fd
