#!/usr/bin/env python3
"""The paper's analysis (section 3) of a controller: speed, duty factor, output and input
lesions, CPG frequency and posture sweeps, heading drift, figures.

    python experiments/analyze.py runs/aibo_walk/best.json --out experiments/results/analysis_evolved
    python experiments/analyze.py ctrl.json --out DIR --trials 10 --sweep-trials 10

Writes DIR/analysis.json and DIR/*.png (gait.png, frequency.png, posture.png,
connectors.png, rf_m1_s1.png). Every speed is the speed protocol
(neuroevo.evaluate.speed_protocol, C MuJoCo, flat scene). Default budget: ~300 protocol
trials, a few minutes on 2 CPU cores for a walking controller.
"""
import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from neuroevo import analysis  # noqa: E402
from neuroevo.export import ControllerFormatError, atomic_write_text  # noqa: E402

SECTIONS = ("duty_factor", "lesions", "inputs", "frequency", "posture", "heading", "signals")


def build_parser():
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("controller", type=Path, help="neuroevo-controller/1 JSON")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--trials", type=int, default=10,
                   help="speed-protocol trials for the baseline and lesions (default 10)")
    p.add_argument("--sweep-trials", type=int, default=10,
                   help="trials per frequency point (default 10)")
    p.add_argument("--posture-trials", type=int, default=5,
                   help="trials per posture point (default 5)")
    p.add_argument("--freqs", type=float, nargs="+", default=None,
                   help="CPG frequencies, Hz (default 1.4 1.6 ... 2.6)")
    p.add_argument("--posture-deltas", type=float, nargs="+",
                   default=[-0.2, -0.1, 0.0, 0.1, 0.2],
                   help="output bias shifts of the posture sweep")
    p.add_argument("--lesions", nargs="+", default=list(analysis.DEFAULT_LESIONS),
                   help="output groups to lesion (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--timeout", type=float, default=None,
                   help="speed-protocol timeout per trial, s (default 20)")
    p.add_argument("--skip", nargs="+", default=[], choices=SECTIONS,
                   help="sections to leave out")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    protocol = {} if args.timeout is None else {"timeout_s": args.timeout}
    t0 = time.perf_counter()
    try:
        res = analysis.analyze(args.controller, args.out, trials=args.trials,
                               sweep_trials=args.sweep_trials,
                               posture_trials=args.posture_trials, seed=args.seed,
                               freqs=args.freqs, posture_deltas=args.posture_deltas,
                               lesions=args.lesions, skip=args.skip, protocol=protocol)
    except (ControllerFormatError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    res["command"] = " ".join(["python", "experiments/analyze.py"] +
                              [str(a) for a in (argv if argv is not None else sys.argv[1:])])
    out = args.out / "analysis.json"
    atomic_write_text(out, json.dumps(res, indent=1) + "\n")
    print(f"wrote {out} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
