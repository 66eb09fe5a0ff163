"""neuroevo: massively parallel ENS3 evolution of modular recurrent neurocontrollers
for legged robots, simulated in MuJoCo MJX (and C MuJoCo on CPUs).

See README.md and docs/guide.md for the user guide and docs/ARCHITECTURE.md for the module contract.
"""
import importlib.abc
import re
import sys

__version__ = "0.1.0"

# --------------------------------------------------------------------------------------
# Quiet start-up. ``mujoco.mjx`` imports its optional Warp backend (``mujoco.mjx.warp``)
# and, when the ``warp`` package is not installed, ``print``s "Failed to import warp: No
# module named 'warp'" and "Failed to import mujoco_warp: No module named 'warp'" to
# stdout on every start. We do not use that backend, so exactly those two lines are
# dropped: a meta-path hook wraps the execution of ``mujoco.mjx.warp`` (and only it) in a
# stdout filter that swallows lines matching ``_WARP_NOISE`` and passes everything else
# through. Any other message (e.g. warp installed but failing to load) still shows.
# Nothing is imported eagerly.
# --------------------------------------------------------------------------------------

_WARP_MODULE = "mujoco.mjx.warp"
_WARP_NOISE = re.compile(r"^Failed to import (warp|mujoco_warp): "
                         r"No module named '(warp|mujoco_warp)(\.[\w.]+)?'\s*$")


class _LineFilter:
    """A text stream proxy that drops whole lines matching ``pattern``."""

    def __init__(self, stream, pattern):
        self._stream, self._pattern, self._buf = stream, pattern, ""

    def write(self, s):
        self._buf += s
        while "\n" in self._buf:
            line, self._buf = self._buf.split("\n", 1)
            if not self._pattern.match(line):
                self._stream.write(line + "\n")
        return len(s)

    def close_filter(self):
        if self._buf and not self._pattern.match(self._buf):
            self._stream.write(self._buf)
        self._buf = ""

    def __getattr__(self, name):  # flush, isatty, encoding, fileno, ...
        return getattr(self._stream, name)


class _QuietLoader(importlib.abc.Loader):
    def __init__(self, loader):
        self._loader = loader

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module):
        real = sys.stdout
        filt = _LineFilter(real, _WARP_NOISE)
        sys.stdout = filt
        try:
            self._loader.exec_module(module)
        finally:
            if sys.stdout is filt:
                sys.stdout = real
            filt.close_filter()

    def __getattr__(self, name):
        return getattr(self._loader, name)


class _QuietWarpFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name != _WARP_MODULE:
            return None
        for finder in sys.meta_path:
            if finder is self or not hasattr(finder, "find_spec"):
                continue
            spec = finder.find_spec(name, path, target)
            if spec is not None:
                if spec.loader is not None and hasattr(spec.loader, "exec_module"):
                    spec.loader = _QuietLoader(spec.loader)
                return spec
        return None


if _WARP_MODULE not in sys.modules and not any(
        isinstance(f, _QuietWarpFinder) for f in sys.meta_path):
    sys.meta_path.insert(0, _QuietWarpFinder())
