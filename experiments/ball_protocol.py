#!/usr/bin/env python3
"""The follow-ball protocol of a controller (``neuroevo.run.cli.ball_protocol``; installed:
``neuroevo-ball-protocol``). See --help."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from neuroevo.run.cli.ball_protocol import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
