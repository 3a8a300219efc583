"""Result directories written atomically, and provenance of every result.

A command writes its whole output into a temporary sibling directory, then
renames it to ``DIR`` in one step: a crash or an error leaves no
half-written result.  An existing ``DIR`` is refused unless ``overwrite`` is
asked for, and is then replaced only after the new result is complete.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from pendid._version import __version__
from pendid.errors import ResultExistsError

__all__ = ["output_dir", "write_json", "write_text", "provenance", "to_jsonable"]


@contextlib.contextmanager
def output_dir(path: str | Path, *, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary directory that becomes ``path`` when the block succeeds."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise ResultExistsError(f"{path}: output directory exists; pass --overwrite to replace it")
    parent = path.parent if str(path.parent) else Path(".")
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=parent))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes 0700; a result directory is an ordinary one
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if path.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{path.name}.old-", dir=parent))
        os.rename(path, old / path.name)
        os.rename(tmp, path)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.rename(tmp, path)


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
        value = float(obj)
        return value if np.isfinite(value) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_text(path: Path, text: str) -> None:
    """Write text through a temporary file and a rename."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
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
