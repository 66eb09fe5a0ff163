#!/usr/bin/env python3
"""See a controller walk: the interactive MuJoCo viewer, or an MP4 video
(``neuroevo.run.cli.replay``, ``neuroevo.analysis.render``; installed: ``neuroevo-replay``). See --help.

    python experiments/replay.py experiments/results/ers7_tuned.json              # viewer
    python experiments/replay.py experiments/results/ers7_tuned.json --video walk.mp4
    python experiments/replay.py runs/aibo_walk/best.json --video best.mp4 --seconds 6 \\
        --scene ers7_obstacles.xml

On a machine without a display the OpenGL backend is chosen automatically (EGL, else
OSMesa; ``MUJOCO_GL`` overrides); if none works the error says what to install. A
follow-ball controller (tropism inputs, ``--task follow-ball``) follows random balls (a
new one when reached) in its ball scene, the ball shown.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from neuroevo.run.cli import replay  # noqa: E402  (imports no mujoco: the GL backend comes first)

if __name__ == "__main__":
    sys.exit(replay.main())
