"""``neuroevo-replay`` / ``experiments/replay.py``: see a controller walk, in the viewer or
as an MP4 (the parser and ``main`` are :mod:`neuroevo.render`'s, which chooses the GL
backend before mujoco is imported)."""
import sys

from neuroevo.render import build_parser, main

__all__ = ["build_parser", "main"]

if __name__ == "__main__":
    sys.exit(main())
