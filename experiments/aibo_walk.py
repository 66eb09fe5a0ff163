#!/usr/bin/env python3
"""The main job (``neuroevo.run.cli.walk``; installed: ``neuroevo-walk``). See --help.

    python experiments/aibo_walk.py                      # 2-core CPU default (< 15 min)
    python experiments/aibo_walk.py --preset gpu         # one GPU, big populations
    python experiments/aibo_walk.py --run-dir runs/a --resume   # continue a killed run
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from neuroevo.run.cli.walk import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(prog="aibo_walk.py"))
