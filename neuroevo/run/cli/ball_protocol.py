"""The follow-ball protocol of a controller with tropism inputs (C MuJoCo): balls at
1.5 m at 9 bearings -90 .. 90 deg x 5 perturbed starts (share reached within 10 s, time
to reach, path ratio), the smallest turning radius, the speed toward a ball straight
ahead, a moving ball (15 cm/s on a 1 m circle for 30 s: mean distance); the figures
against the targets, as JSON, and a top view of the trajectories
(neuroevo.analysis.ball_protocol).

    neuroevo-ball-protocol experiments/results/ers7_ball.json \\
        --out experiments/results/ers7_ball.protocol.json --plot experiments/results/ers7_ball_top.png

In a checkout, ``python experiments/ball_protocol.py`` is the same command.
"""
import argparse
import json
import sys
from pathlib import Path

from neuroevo.core.files import atomic_write_text, jsonable, repo_relative
from neuroevo.run.cli import controller_parser


def build_parser() -> argparse.ArgumentParser:
    p = controller_parser(__doc__, "neuroevo-controller/1 JSON file with the tropism inputs")
    p.add_argument("--trials", type=int, default=5, help="starts per bearing (default: 5)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the starts' joint noise (default: 0)")
    p.add_argument("--scene", default="ers7_ball.xml",
                   help="MJCF ball scene: a path or a name in models/ (default: ers7_ball.xml)")
    p.add_argument("--noise", type=float, default=0.02,
                   help="initial joint-angle perturbation U(-noise, noise), rad (default: 0.02)")
    p.add_argument("--dr", action="store_true",
                   help="every trial on its own randomised robot: the default run's domain "
                        "randomisation and delays (the robustness section's ranges, no "
                        "obstacles), drawn from the trial's key (default: off, the "
                        "nominal robot)")
    p.add_argument("--out", type=Path, default=None,
                   help="write the figures as JSON here (default: unset, not written)")
    p.add_argument("--plot", type=Path, default=None,
                   help="write the top view (PNG) here (default: unset, not drawn)")
    return p


def main(argv=None) -> int:
    from neuroevo.analysis import ball_protocol
    from neuroevo.core.export import ControllerFormatError
    from neuroevo.run.cli import command_line

    ap = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = ap.parse_args(argv)
    if args.trials < 1:
        ap.error(f"--trials {args.trials}: allowed >= 1")
    if not 0 <= args.noise <= 0.5:
        ap.error(f"--noise {args.noise}: allowed 0 .. 0.5 rad")
    ranges = None
    if args.dr:
        from neuroevo.run import config
        from neuroevo.simulation import randomization
        ranges = randomization.from_config(config.RunConfig(obstacle_height_min=1.0))
    try:
        res = ball_protocol.ball_protocol(args.controller, trials=args.trials, seed=args.seed,
                                          scene=args.scene, init_noise=args.noise,
                                          keep_traces=args.plot is not None,
                                          randomization=ranges)
    except (ControllerFormatError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.plot is not None:
        res["plot"] = repo_relative(ball_protocol.top_view(res, args.plot))
    res.pop("traces", None)
    res["controller"] = repo_relative(res["controller"])
    res["command"] = command_line("ball_protocol", [
        repo_relative(a) if Path(a).exists() else a for a in argv])
    if args.out is not None:
        atomic_write_text(args.out, json.dumps(jsonable(res), indent=2))
    for t in res["targets"].values():
        print(f"{t['target']:<50} {t['value']!s:>24}  {'met' if t['met'] else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
