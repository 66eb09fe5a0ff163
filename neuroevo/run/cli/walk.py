"""The paper's experiment: co-evolve fore- and hind-leg modules with a fixed SO(2) CPG
for the Sony Aibo ERS-7 in the low-obstacle scene; then tune the best controller's
continuous parameters by machine (OpenAI-ES + optax.adam, ``--tune-iterations``, 0 to
skip; the paper tuned by hand); measure both by the C MuJoCo speed protocol.

    neuroevo-walk                                # 2-core CPU default (< 15 min)
    neuroevo-walk --preset gpu                   # one GPU, big populations
    neuroevo-walk --preset gpu --help            # the flags with the gpu preset's defaults
    neuroevo-walk --run-dir runs/a --resume      # continue a killed run

(in a checkout, ``python experiments/aibo_walk.py`` is the same command). Every field of
neuroevo.run.config.RunConfig is a flag (``--episode-s 8``, ``--alpha 1``); edit
``<run-dir>/settings.yaml`` while it runs to change alpha, costs or mutation rates.
"""
import argparse
import sys

from neuroevo.run import config_flags


def build_parser(preset: str = "cpu", prog: str | None = None) -> argparse.ArgumentParser:
    """The main job's parser, its ``--help`` showing the defaults of ``preset``."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    config_flags.add_arguments(parser, preset=preset)
    parser.add_argument("--resume", action="store_true",
                        help="continue from the latest good checkpoint in --run-dir")
    return parser


def main(argv=None, prog: str | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(config_flags.preset_of(argv), prog)
    args = parser.parse_args(argv)
    try:
        cfg = config_flags.from_args(args)
    except ValueError as e:
        parser.error(str(e))
    from neuroevo.run import report  # jax and the engine: not needed for --help

    summary = report.main_job(cfg, resume=args.resume)
    width = max(len(k) for k in summary)
    for k, v in summary.items():
        print(f"{k:<{width}}  {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
