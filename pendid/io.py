"""Result directories (claimed, written atomically, marked), safe file names, provenance.

Every command writes its output through :func:`output_dir`:

- the output path ``DIR`` is claimed first by an exclusive lock on a file
  beside it (``.DIR.lock``): a second run into the same ``--out`` is refused
  while the first runs, and refused because ``DIR`` exists once it is done;
- the result is written into a temporary sibling ``.DIR.tmp-*`` and renamed
  to ``DIR`` in one step: a crash or an error leaves no half-written result;
- every result directory holds a marker file ``.pendid-result`` (one line
  naming the pendid version, the same for every run, so a result is
  reproduced byte for byte); ``overwrite`` replaces only an empty directory
  or one holding the marker, never a file, a link, or a directory that holds
  an input of the run;
- while a run writes, the marker of its temporary directory names the
  process and host; temporary directories of killed runs (a process no
  longer alive on this host) are removed the next time ``DIR`` is claimed,
  and a replacement cut short between its two renames is rolled back.

Every file name a command takes from a config (a run's name, a recorded
file's name) goes through :func:`safe_file_name`, so nothing a config says
makes a file land outside the result directory.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import shutil
import signal
import socket
import stat
import tempfile
import time
from pathlib import Path
from typing import Any, Iterable, Iterator

import numpy as np

from pendid._version import __version__
from pendid.errors import ConfigError, OutputError, PendidError, ResultExistsError

log = logging.getLogger(__name__)  # phases for `pendid -v`

try:  # POSIX: a lock the kernel releases when its process dies
    import fcntl
except ImportError:  # pragma: no cover - Windows: an exclusive lock file with the owner's pid
    fcntl = None

__all__ = [
    "MARKER", "output_dir", "safe_file_name", "file_stems", "run_file_stems", "config_inputs",
    "write_json", "write_text", "write_bytes", "provenance", "to_jsonable", "json_number",
]

#: file in every result directory; ``--overwrite`` replaces only directories holding it
MARKER = ".pendid-result"
_OWNER = ".pendid-owner"
#: longest name (bytes) taken from a config; prefixes and suffixes stay under the 255-byte limit
MAX_NAME_BYTES = 100
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]")


# ------------------------------------------------------------------ file names
def safe_file_name(name: str, where: str, *, clean: bool = True, reserved: Iterable[str] = ()) -> str:
    """A config's name as a plain file name inside the result directory, or a one-line ConfigError.

    Refused: an empty name, a name with ``/`` or ``\\``, one starting with ``.``
    (also ``.`` and ``..``, and pendid's own hidden files), control characters,
    more than ``MAX_NAME_BYTES`` bytes, and any of ``reserved`` (files the
    command writes itself).  With ``clean`` every character other than ASCII
    letters, digits, ``.``, ``_`` and ``-`` becomes ``_``.

    Parameters
    ----------
    name : str
        The name from the config.
    where : str
        ``file: key`` the error names.
    clean : bool
        Replace unusual characters (``False``: return ``name`` as it is once accepted).
    reserved : iterable of str
        File names the name must not take (compared ignoring case).
    """
    text = str(name)
    shown = text if len(text) <= 60 else text[:57] + "..."

    def refuse(why: str) -> None:
        raise ConfigError(f"{where}: expected a plain file name ({why}), found {shown!r}")

    if not text.strip():
        refuse("not empty")
    if "/" in text or "\\" in text or (os.altsep and os.altsep in text):
        refuse("no '/' or '\\'")
    if text.startswith("."):
        refuse("not starting with '.'")
    if any(ord(c) < 32 or ord(c) == 127 for c in text):
        refuse("no control characters")
    if len(text.encode("utf-8", "surrogatepass")) > MAX_NAME_BYTES:
        refuse(f"at most {MAX_NAME_BYTES} bytes")
    out = _UNSAFE.sub("_", text) if clean else text
    taken = {r.casefold(): r for r in reserved}
    if out.casefold() in taken:
        refuse(f"not {taken[out.casefold()]!r}, a file this command writes")
    return out


def file_stems(names: Iterable[tuple[str, str]], **kwargs) -> dict[str, str]:
    """``name -> safe_file_name(name)`` for ``(name, where)`` pairs; two names giving one file are refused.

    Names are compared ignoring case (a case-insensitive file system would
    make them one file).  ``kwargs`` go to :func:`safe_file_name`.
    """
    stems: dict[str, str] = {}
    seen: dict[str, str] = {}
    for name, where in names:
        if name in stems:
            continue
        stem = safe_file_name(name, where, **kwargs)
        if stem.casefold() in seen:
            raise ConfigError(f"{where}: name {name!r} gives the file name {stem!r}, as {seen[stem.casefold()]!r} "
                              "does; rename one of them")
        seen[stem.casefold()] = name
        stems[name] = stem
    return stems


def run_file_stems(cfg, runs, *, series: bool = False, reserved: Iterable[str] = ()) -> dict[str, str]:
    """File stem of each run's name (``series``: of each recorded run a split run's pieces come from)."""
    index = {rc.display_name: i for i, rc in enumerate(cfg.runs)}
    items = []
    for r in runs:
        origin = getattr(r, "series", None) or r.name
        items.append((origin if series else r.name, f"{cfg.path}: runs[{index.get(origin, '?')}].name"))
    return file_stems(items, reserved=tuple(reserved))


def config_inputs(cfg, runs=(), *, run_files: bool = True) -> list[Path]:
    """Files a command reads: the config, each run's data file, every config string naming a file beside it.

    ``run_files=False``: the ``runs[*].file`` of the config name files the
    command writes (``record``, ``swingup``), not inputs.
    """
    paths: list[Path] = [Path(r.file) for r in runs]
    base = Path.cwd()
    if getattr(cfg, "path", None) is not None:
        paths.append(Path(cfg.path))
        base = Path(cfg.path).parent

    def walk(value: Any) -> None:
        if isinstance(value, dict):
            for v in value.values():
                walk(v)
        elif isinstance(value, (list, tuple)):
            for v in value:
                walk(v)
        elif isinstance(value, str) and 0 < len(value) < 4096:
            with contextlib.suppress(OSError, ValueError):
                if (base / value).exists():
                    paths.append(base / value)

    with contextlib.suppress(Exception):
        dump = cfg.model_dump()
        if not run_files:
            dump["runs"] = [{k: v for k, v in rc.items() if k != "file"} for rc in dump.get("runs", [])]
        walk(dump)
    return paths


# ----------------------------------------------------------- result directory
def _why(exc: OSError) -> str:
    if isinstance(exc, (NotADirectoryError, FileExistsError)) and exc.filename:
        return f"{exc.filename} is not a directory"
    if exc.strerror:
        return f"{exc.strerror}: {exc.filename}" if exc.filename else exc.strerror
    return str(exc)


def _marker_text() -> str:
    return f"pendid result directory (pendid {__version__}); pendid --overwrite may replace it\n"


def _owner_record() -> str:
    return json.dumps({"pendid_version": __version__, "pid": os.getpid(), "host": socket.gethostname(),
                       "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}) + "\n"


def _owner_alive(path: Path) -> bool:
    """Whether the process an owner record names may still run (unknown, another host: yes)."""
    try:
        info = json.loads(path.read_text())
        pid, host = int(info["pid"]), str(info["host"])
    except (OSError, ValueError, KeyError, TypeError):
        return True
    if host != socket.gethostname() or pid <= 0 or pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


def _clean_stale(target: Path) -> None:
    """Remove ``.NAME.tmp-*`` of dead runs; roll back a replacement a dead run left half-done."""
    name = target.name
    with contextlib.suppress(OSError):
        entries = list(os.scandir(target.parent))
        for entry in entries:
            if not entry.is_dir(follow_symlinks=False):
                continue
            path = Path(entry.path)
            if entry.name.startswith(f".{name}.tmp-") and not _owner_alive(path / MARKER):
                shutil.rmtree(path, ignore_errors=True)
            elif entry.name.startswith(f".{name}.old-") and not _owner_alive(path / _OWNER):
                earlier = path / name
                if earlier.is_dir() and not os.path.lexists(target):
                    os.rename(earlier, target)  # the earlier result, moved aside by a run killed mid-swap
                shutil.rmtree(path, ignore_errors=True)


def _check_target(target: Path, shown: str, overwrite: bool, inputs: Iterable) -> None:
    """Refuse what must not be replaced; return when ``target`` is absent or may be replaced."""
    if not os.path.lexists(target):
        return
    if target.is_symlink() or not target.is_dir():
        kind = "a link" if target.is_symlink() else "a file"
        raise ResultExistsError(f"{shown}: exists and is {kind}, not a result directory; pendid never replaces it")
    if not overwrite:
        raise ResultExistsError(f"{shown}: output directory exists; pass --overwrite to replace it")
    marker = target / MARKER
    entries = os.listdir(target)
    if entries and not (marker.is_file() and not marker.is_symlink()):
        raise OutputError(f"{shown}: not a pendid result directory (no {MARKER} in it, {len(entries)} other "
                          "entries); --overwrite replaces only a result pendid wrote, or an empty directory")
    real = target.resolve()
    for p in inputs:
        try:
            rp = Path(p).resolve()
        except (OSError, RuntimeError):  # a loop of links: compare the path as written
            rp = Path(os.path.abspath(p))
        if rp == real or real in rp.parents:
            raise OutputError(f"{shown}: holds {p}, an input of this run; --overwrite never replaces a "
                              "directory holding the run's inputs")
    cwd = Path.cwd().resolve()
    if cwd == real or real in cwd.parents:
        raise OutputError(f"{shown}: holds the current directory; --overwrite never replaces it")


@contextlib.contextmanager
def _claim(target: Path, shown: str) -> Iterator[None]:
    """Hold the exclusive lock ``.NAME.lock`` beside ``target`` for the block."""
    lock = target.parent / f".{target.name}.lock"
    busy = (f"{shown}: another pendid run is writing this output directory (it holds {lock.name}); "
            "wait for it or choose another --out")
    flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    for _ in range(5):
        try:
            fd = os.open(lock, flags | (os.O_EXCL if fcntl is None else 0), 0o644)
        except FileExistsError:  # pragma: no cover - Windows
            if _owner_alive(lock):
                raise ResultExistsError(busy) from None
            with contextlib.suppress(OSError):
                os.unlink(lock)
            continue
        except OSError as exc:
            raise OutputError(f"{shown}: cannot create the output directory ({_why(exc)})") from None
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                raise ResultExistsError(busy) from None
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(lock, follow_symlinks=False))
            except OSError:
                same = False
            if not same:  # the run before us removed the file while we opened it: take the new one
                os.close(fd)
                continue
        break
    else:
        raise OutputError(f"{shown}: could not claim the output directory ({lock.name} kept changing)")
    try:
        st = os.fstat(fd)
        if stat.S_ISREG(st.st_mode) and st.st_nlink == 1:
            os.ftruncate(fd, 0)
            os.write(fd, _owner_record().encode())
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock)
        os.close(fd)


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM wait until the block is done (a replacement is never left half-done)."""
    held = {signal.SIGINT, signal.SIGTERM}
    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - Windows
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextlib.contextmanager
def output_dir(path: str | Path, *, overwrite: bool = False, inputs: Iterable = ()) -> Iterator[Path]:
    """Claim ``path``, yield a temporary directory, and make it ``path`` when the block succeeds.

    Parameters
    ----------
    path : str or Path
        The result directory (``--out``).
    overwrite : bool
        Replace an existing result directory (one holding ``MARKER``, or an empty one).
    inputs : iterable of path
        Files the command reads (:func:`config_inputs`); a directory holding one is never replaced.

    Raises
    ------
    ResultExistsError
        ``path`` exists (and ``overwrite`` is not given, or it is not a
        directory), or another run holds the claim on it.
    OutputError
        ``path`` cannot be created or written, or ``overwrite`` would replace
        something that is not a pendid result.
    """
    shown = str(path)
    target = Path(os.path.abspath(path))
    inputs = list(inputs)
    if not target.name:
        raise OutputError(f"{shown}: not a directory pendid can write a result into")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{shown}: cannot create the output directory ({_why(exc)})") from None
    with _claim(target, shown):
        _clean_stale(target)
        _check_target(target, shown, overwrite, inputs)
        try:
            tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes 0700; a result directory is an ordinary one
            (tmp / MARKER).write_text(_owner_record())
        except OSError as exc:
            raise OutputError(f"{shown}: cannot create the output directory ({_why(exc)})") from None
        try:
            yield tmp
            with _signals_held():
                _check_target(target, shown, overwrite, inputs)
                (tmp / MARKER).write_text(_marker_text())
                _install(tmp, target)
            log.info("result complete in %s", shown)
        except BaseException as exc:
            shutil.rmtree(tmp, ignore_errors=True)
            if isinstance(exc, OSError) and not isinstance(exc, PendidError):
                raise OutputError(f"{shown}: writing the result failed ({_why(exc)}); nothing written") from None
            raise


def _install(tmp: Path, target: Path) -> None:
    if not os.path.lexists(target):
        os.rename(tmp, target)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
    (old / _OWNER).write_text(_owner_record())
    os.rename(target, old / target.name)
    os.rename(tmp, target)
    shutil.rmtree(old, ignore_errors=True)


# ------------------------------------------------------------------ contents
def json_number(value: Any) -> float | None:
    """A number for a JSON file: ``float(value)``, or None for None, NaN and inf (JSON has no NaN)."""
    if value is None:
        return None
    value = float(value)
    return value if np.isfinite(value) else None


def to_jsonable(obj: Any) -> Any:
    """numpy scalars and arrays, paths and tuples to plain JSON types (NaN -> None)."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return json_number(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_text(path: Path, text: str) -> None:
    """Write text through a temporary file and a rename."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_bytes(path: Path, data: bytes) -> None:
    """Write bytes through a temporary file and a rename (a copy byte for byte)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def write_json(path: Path, data: Any) -> None:
    """Write JSON (sorted keys, indented) atomically."""
    write_text(path, json.dumps(to_jsonable(data), indent=2, sort_keys=False) + "\n")


def provenance(cfg=None, runs=None) -> dict:
    """pendid version, config path and hash, where the model came from, and the hash of every data file used.

    ``model_source`` holds the config's ``model:`` text, its kind (built-in,
    file, module, entry point), what it resolved to, and the path and SHA-256
    of the Python file holding the model.
    """
    out: dict[str, Any] = {"pendid_version": __version__}
    if cfg is not None:
        from pendid.config import config_model_source

        out["config"] = str(cfg.path) if cfg.path is not None else None
        out["config_sha256"] = cfg.sha256
        out["model_source"] = config_model_source(cfg)
    if runs is not None:
        out["data"] = {run.name: {"file": str(run.file), "sha256": run.sha256} for run in runs}
    return out
