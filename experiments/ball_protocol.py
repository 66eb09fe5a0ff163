#!/usr/bin/env python3
"""The follow-ball protocol of a controller with tropism inputs (C MuJoCo): balls at
1.5 m at 9 bearings -90 .. 90 deg x 5 perturbed starts (share reached within 10 s, time
to reach, path ratio), the smallest turning radius, the speed toward a ball straight
ahead, a moving ball (15 cm/s on a 1 m circle for 30 s: mean distance); the figures
against the targets, as JSON, and a top view of the trajectories (neuroevo/ball_protocol.py).

    python experiments/ball_protocol.py experiments/results/ers7_ball.json \\
        --out experiments/results/ers7_ball.protocol.json --plot experiments/results/ers7_ball_top.png
"""
import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from neuroevo import ball_protocol  # noqa: E402
from neuroevo.files import atomic_write_text, jsonable, repo_relative  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("controller", help="controller JSON with the tropism inputs")
    ap.add_argument("--trials", type=int, default=5, help="starts per bearing (default 5)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", help="write the figures as JSON here")
    ap.add_argument("--plot", help="write the top view (PNG) here")
    args = ap.parse_args(argv)
    if args.trials < 1:
        ap.error("--trials must be >= 1")
    res = ball_protocol.ball_protocol(args.controller, trials=args.trials, seed=args.seed,
                                      keep_traces=bool(args.plot))
    if args.plot:
        res["plot"] = repo_relative(ball_protocol.top_view(res, args.plot))
    res.pop("traces", None)
    res["controller"] = repo_relative(res["controller"])
    res["command"] = " ".join(["python", "experiments/ball_protocol.py"] + [
        repo_relative(a) if Path(a).exists() else a for a in (argv or sys.argv[1:])])
    text = json.dumps(jsonable(res), indent=2)
    if args.out:
        atomic_write_text(Path(args.out), text)
    for k, t in res["targets"].items():
        print(f"{t['target']:<50} {t['value']!s:>24}  {'met' if t['met'] else 'NOT met'}")


if __name__ == "__main__":
    main()
