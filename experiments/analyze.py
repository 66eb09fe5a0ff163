#!/usr/bin/env python3
"""The paper's analysis or the robustness report of a controller (``neuroevo.run.cli.analyze``;
installed: ``neuroevo-analyze``). See --help.

    python experiments/analyze.py runs/aibo_walk/best.json --out analysis_best
    python experiments/analyze.py ctrl.json --robustness
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from neuroevo.run.cli.analyze import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
