#!/usr/bin/env python3
"""Tune a controller's CPG frequency, posture and amplitudes by machine (``neuroevo.run.cli.tune``; installed: ``neuroevo-tune``). See --help."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from neuroevo.run.cli.tune import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
