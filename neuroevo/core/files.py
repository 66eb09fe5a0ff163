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
REPO_ROOT = Path(__file__).resolve().parents[2]

#: The robot models shipped with the package (``neuroevo/models/``: ers7.xml and scenes).
MODELS_DIR = Path(__file__).resolve().parents[1] / "models"


def model_file(ref, base=None) -> Path:
    """An MJCF reference -> the existing file it names, else FileNotFoundError listing the
    places tried.

    ``ref`` is a path (absolute, or relative to ``base``, default the current directory)
    or a name of the package's models: ``"ers7_scene.xml"`` or ``"models/ers7_scene.xml"``
    (the form written into controller files) both name ``MODELS_DIR / "ers7_scene.xml"``.
    A file at the given path wins over the package's model of the same name.
    """
    p = Path(os.fspath(ref)).expanduser()
    tried = [p] if p.is_absolute() else [Path(base) / p if base is not None else p]
    if not p.is_absolute():
        name = Path(*p.parts[1:]) if len(p.parts) > 1 and p.parts[0] == "models" else p
        tried.append(MODELS_DIR / name)
    for c in tried:
        if c.is_file():
            return c.resolve()
    raise FileNotFoundError(f"MJCF file {os.fspath(ref)!r} not found (tried "
                            f"{', '.join(str(c) for c in tried)}; the package's models: "
                            f"{', '.join(sorted(q.name for q in MODELS_DIR.glob('*.xml')))})")


def repo_relative(path) -> str:
    """``path`` as written into committed files (metadata, C++ headers, logs): a POSIX path
    relative to the repository root when it lies inside the repository (relative paths
    are taken from the current directory), else just its file name, so that no machine's
    absolute paths end up in results. A file of the package's models is written
    ``models/<name>`` (the name :func:`model_file` resolves, installed or not). Non-path
    labels such as ``"<dict>"`` are returned unchanged."""
    s = os.fspath(path)
    if not s or s.startswith("<"):
        return s
    p = Path(s).expanduser()
    with contextlib.suppress(ValueError, OSError, RuntimeError):   # the package's models
        return "models/" + p.resolve().relative_to(MODELS_DIR).as_posix()
    try:
        return p.resolve().relative_to(REPO_ROOT).as_posix()
    except (ValueError, OSError, RuntimeError):
        return p.name if (p.is_absolute() or s.startswith("~") or ".." in p.parts) \
            else p.as_posix()


def atomic_write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temp file in the same directory, fsync,
    ``os.replace``); creates the parent directory. The file gets the mode of a plain
    ``open(path, "w")`` (0666 less the umask, e.g. 0644)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())   # mkstemp makes 0600; a result file is 0644-like
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    """The process's umask (read by setting and restoring it: there is no getter)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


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
