"""Measure a controller's walking speed with the project's speed protocol (C MuJoCo).

    neuroevo-speed runs/a/best.json
    neuroevo-speed ctrl.json --trials 10 --seed 0 --json out.json

Protocol (neuroevo.simulation.evaluate.speed_protocol): 10 trials from the ``home`` keyframe with
U(-0.05, 0.05) rad joint perturbations, 3 s run-up (flying start), then the time to
cover 1 m along the heading at the end of the run-up; falls and 20 s timeouts fail.
Prints a table and writes the full result as JSON (default: ``<name>.speed.json`` in the
current directory; ``--no-json`` to skip). In a checkout, ``python
experiments/measure_speed.py`` is the same command.
"""
import argparse
import json
import sys
from pathlib import Path

from neuroevo.core.export import ControllerFormatError
from neuroevo.core.files import atomic_write_text, model_file
from neuroevo.run.cli import controller_parser
from neuroevo.simulation.evaluate import format_speed_table, speed_protocol


def build_parser() -> argparse.ArgumentParser:
    p = controller_parser(__doc__, "neuroevo-controller/1 JSON file")
    p.add_argument("--trials", type=int, default=10, help="trials (default 10)")
    p.add_argument("--seed", type=int, default=0, help="seed of the joint noise (default 0)")
    p.add_argument("--runup", type=float, default=3.0, help="run-up, s (default 3)")
    p.add_argument("--distance", type=float, default=1.0,
                   help="measured distance, m (default 1)")
    p.add_argument("--noise", type=float, default=0.05,
                   help="initial joint-angle perturbation U(-noise, noise), rad (default "
                        "0.05)")
    p.add_argument("--timeout", type=float, default=20.0,
                   help="time allowed for the distance after the run-up, s (default 20)")
    p.add_argument("--scene", default=None,
                   help="MJCF scene: a path or a name in models/ (default: the "
                        "controller's model, the flat scene)")
    p.add_argument("--model", dest="scene", help=argparse.SUPPRESS)   # the old name
    p.add_argument("--workers", type=int, default=2,
                   help="C threads stepping the trials, one world each (results identical; "
                        "default 2)")
    p.add_argument("--json", type=Path, default=None,
                   help="output JSON (default: NAME.speed.json in the current directory, "
                        "NAME the controller's)")
    p.add_argument("--no-json", action="store_true", help="do not write JSON")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    try:
        res = speed_protocol(args.controller, trials=args.trials, seed=args.seed,
                             runup_s=args.runup, distance_m=args.distance,
                             noise_rad=args.noise, timeout_s=args.timeout,
                             model_path=None if args.scene is None
                             else model_file(args.scene), workers=args.workers)
    except (ControllerFormatError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{args.controller}: speed protocol on {res['protocol']['model']}")
    print(format_speed_table(res))
    if not args.no_json:
        out = args.json or Path(f"{args.controller.stem}.speed.json")
        atomic_write_text(out, json.dumps(res, indent=1) + "\n")
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
