#!/usr/bin/env python3
"""The paper's experiment: co-evolve fore- and hind-leg modules with a fixed SO(2) CPG
for the Sony Aibo ERS-7 in the low-obstacle scene; then tune the best controller's
continuous parameters by machine (OpenAI-ES + optax.adam, ``--tune-iterations``, 0 to
skip; the paper tuned by hand); measure both by the C MuJoCo speed protocol.

    python experiments/aibo_walk.py                      # 2-core CPU default (< 15 min)
    python experiments/aibo_walk.py --preset gpu         # one GPU, big populations
    python experiments/aibo_walk.py --run-dir runs/a --resume   # continue a killed run

Every field of neuroevo.config.RunConfig is a flag (``--episode-s 8``, ``--alpha 1``).
Edit ``<run-dir>/settings.yaml`` while it runs to change alpha, costs or mutation rates.
"""
import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from neuroevo import config, report  # noqa: E402


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    config.add_arguments(parser)
    parser.add_argument("--resume", action="store_true",
                        help="continue from the latest good checkpoint in --run-dir")
    args = parser.parse_args(argv)
    try:
        cfg = config.from_args(args)
    except ValueError as e:
        parser.error(str(e))
    summary = report.main_job(cfg, resume=args.resume)
    width = max(len(k) for k in summary)
    for k, v in summary.items():
        print(f"{k:<{width}}  {v}")


if __name__ == "__main__":
    main()
