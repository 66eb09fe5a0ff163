#!/usr/bin/env python3
"""The speed protocol of a controller (``neuroevo.run.cli.speed``; installed: ``neuroevo-speed``). See --help."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from neuroevo.run.cli.speed import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
