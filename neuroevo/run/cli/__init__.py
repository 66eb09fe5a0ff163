"""The command lines, one module per command; each is a console command of the installed
package and a script of the checkout (``experiments/*.py`` call the same ``main``):

* :mod:`~neuroevo.run.cli.walk` -- ``neuroevo-walk`` / ``experiments/aibo_walk.py``: the main
  job (evolution, tuning, speed protocol, report).
* :mod:`~neuroevo.run.cli.replay` -- ``neuroevo-replay`` / ``experiments/replay.py``: the viewer
  or an MP4 of a controller.
* :mod:`~neuroevo.run.cli.analyze` -- ``neuroevo-analyze`` / ``experiments/analyze.py``: the
  paper's analysis or the robustness report of a controller.
* :mod:`~neuroevo.run.cli.tune` -- ``neuroevo-tune`` / ``experiments/tune.py``: tune a
  controller's continuous parameters.
* :mod:`~neuroevo.run.cli.speed` -- ``neuroevo-speed`` / ``experiments/measure_speed.py``: the
  speed protocol of a controller.
* :mod:`~neuroevo.run.cli.ball_protocol` -- ``neuroevo-ball-protocol`` /
  ``experiments/ball_protocol.py``: the follow-ball protocol of a controller.

This is the top layer: it imports the others, nothing imports it.
"""
import argparse
import os
import sys
from pathlib import Path

from neuroevo.core.files import repo_relative


def command_line(script: str, argv) -> str:
    """The command line to record in a result: ``python experiments/<script>.py ARGS`` when
    run as the checkout's script, else ``<console command> ARGS``; paths inside the
    repository are written relative to it, others by their file name (no machine paths)."""
    prog = Path(sys.argv[0]).name if sys.argv and sys.argv[0] else ""
    head = (["python", f"experiments/{script}.py"] if prog.endswith(".py") or not prog
            or prog in ("-c", "pytest", "__main__.py") else [prog])
    args = [repo_relative(a) if os.path.isabs(a) else a for a in map(str, argv)]
    return " ".join(head + args)


def add_number_flags(parser, rows) -> None:
    """One flag per row ``(flag, type, default, help)`` of ``parser`` (or an argument
    group), its help ending with ``(default <default>)``."""
    for flag, kind, default, text in rows:
        parser.add_argument(flag, type=kind, default=default, help=f"{text} (default {default})")


def controller_parser(doc: str, controller_help: str):
    """The parser of a command on one controller file: ``doc`` as its description (kept
    as written), the positional ``controller`` path."""
    p = argparse.ArgumentParser(description=doc,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("controller", type=Path, help=controller_help)
    return p
