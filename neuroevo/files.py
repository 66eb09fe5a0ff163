"""Generic file helpers of the results: atomic writes, repository-relative paths and
JSON-ready values (numpy and jax scalars / arrays -> plain Python).

Every module that writes a result file (controllers, C++, logs, reports, analyses) uses
:func:`atomic_write_text`, names files by :func:`repo_relative` and makes its dicts
JSON-ready with :func:`jsonable`. Imports nothing of ``neuroevo`` (numpy only).
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Mapping

import numpy as np

#: The repository root (the folder holding ``neuroevo/``); :func:`repo_relative` is relative to it.
REPO_ROOT = Path(__file__).resolve().parent.parent


def repo_relative(path) -> str:
    """``path`` as written into committed files (metadata, C++ headers, logs): a POSIX path
    relative to the repository root when it lies inside the repository (relative paths
    are taken from the current directory), else just its file name, so that no machine's
    absolute paths end up in results. Non-path labels such as ``"<dict>"`` are returned
    unchanged."""
    s = os.fspath(path)
    if not s or s.startswith("<"):
        return s
    p = Path(s).expanduser()
    try:
        return p.resolve().relative_to(REPO_ROOT).as_posix()
    except (ValueError, OSError, RuntimeError):
        return p.name if (p.is_absolute() or s.startswith("~") or ".." in p.parts) \
            else p.as_posix()


def atomic_write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temp file in the same directory, fsync,
    ``os.replace``); creates the parent directory."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def jsonable(x):
    """Convert numpy scalars/arrays (and jax arrays) inside dicts / lists to plain Python."""
    if isinstance(x, Mapping):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if hasattr(x, "__array__") and hasattr(x, "shape"):  # jax arrays
        return jsonable(np.asarray(x))
    return x
