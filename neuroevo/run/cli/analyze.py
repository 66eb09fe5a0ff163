"""The paper's analysis (section 3) of a controller: speed, duty factor, output and input
lesions, CPG frequency and posture sweeps, heading drift, figures.

    neuroevo-analyze runs/aibo_walk/best.json --out analysis_best
    neuroevo-analyze ctrl.json --out DIR --trials 10 --sweep-trials 10

    neuroevo-analyze ctrl.json --robustness            # robustness report

Writes DIR/analysis.json and DIR/*.png (gait.png, frequency.png, posture.png,
connectors.png, rf_m1_s1.png). Every speed is the speed protocol
(neuroevo.simulation.evaluate.speed_protocol, C MuJoCo, flat scene). Default budget: ~300 protocol
trials, a few minutes on 2 CPU cores for a walking controller.

--robustness: instead, the robustness report (neuroevo.analysis.robustness): speed under
single-parameter model changes and latency, on random models of the domain-randomisation
distribution, and speed / stride vs CPG frequency on the nominal and random models;
prints a table, writes DIR/NAME.json and DIR/NAME.png (DIR default ./robustness, NAME
the controller's file name).

In a checkout, ``python experiments/analyze.py`` is the same command.
"""
import json
import sys
import time
from pathlib import Path

from neuroevo import analysis
from neuroevo.core.export import ControllerFormatError
from neuroevo.core.files import atomic_write_text, repo_relative
from neuroevo.run.cli import add_number_flags, command_line, controller_parser

SECTIONS = ("duty_factor", "lesions", "inputs", "frequency", "posture", "heading", "signals")


def build_parser():
    p = controller_parser(__doc__, "neuroevo-controller/1 JSON")
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (default: analysis_NAME, with --robustness "
                        "robustness, in the current directory; NAME the controller's)")
    add_number_flags(p, [
        ("--trials", int, 10, "speed-protocol trials for the baseline and lesions"),
        ("--sweep-trials", int, 10, "trials per frequency point"),
        ("--posture-trials", int, 5, "trials per posture point")])
    p.add_argument("--freqs", type=float, nargs="+", default=None,
                   help="CPG frequencies, Hz (default 1.4 1.6 ... 2.6)")
    p.add_argument("--posture-deltas", type=float, nargs="+",
                   default=[-0.2, -0.1, 0.0, 0.1, 0.2],
                   help="output bias shifts of the posture sweep (default: %(default)s)")
    p.add_argument("--lesions", nargs="+", default=list(analysis.DEFAULT_LESIONS),
                   metavar="GROUP", help="output groups to lesion, of "
                   f"{', '.join(sorted(analysis.OUTPUT_GROUPS))} or output names "
                   "(default: %(default)s)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the speed protocol's joint noise (default 0)")
    p.add_argument("--timeout", type=float, default=None,
                   help="speed-protocol timeout per trial, s (default 20)")
    p.add_argument("--skip", nargs="+", default=[], choices=SECTIONS,
                   help="sections to leave out (default: none)")
    g = p.add_argument_group("robustness report")
    g.add_argument("--robustness", action="store_true",
                   help="run the robustness report instead of the analysis")
    add_number_flags(g, [
        ("--robustness-trials", int, 10, "speed-protocol trials per model change / random model"),
        ("--random-models", int, 8, "random models of the randomisation distribution"),
        ("--freq-trials", int, 4, "trials per frequency point, nominal model"),
        ("--freq-random", int, 4, "random models per frequency point, 1 trial each")])
    g.add_argument("--only", nargs="+", default=None, metavar="NAME",
                   help="only these single changes (names as printed; default: all)")
    g.add_argument("--name", default=None,
                   help="output file name, no suffix (default: the controller's)")
    return p


def robustness_main(args, argv) -> int:
    """The robustness report of ``args.controller``: a table, NAME.json and NAME.png."""
    out_dir = args.out or Path("robustness")
    name = args.name or args.controller.stem
    protocol = {} if args.timeout is None else {"timeout_s": args.timeout}
    t0 = time.perf_counter()
    try:
        grid = analysis.robustness_grid()
        if args.only:
            grid = [v for v in grid if v["name"] in args.only]
        with _labelled(args):
            res = analysis.robustness(args.controller, trials=args.robustness_trials,
                                      n_random=args.random_models, seed=args.seed, grid=grid,
                                      freqs=args.freqs, freq_trials=args.freq_trials,
                                      freq_random=args.freq_random, protocol=protocol,
                                      plot_path=out_dir / f"{name}.png")
    except (ControllerFormatError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    res["command"] = command_line("analyze", argv)
    res["device"] = tune_device()
    print(analysis.format_robustness(res))
    out = out_dir / f"{name}.json"
    atomic_write_text(out, json.dumps(res, indent=1) + "\n")
    print(f"wrote {out}, {res.get('plot')} ({time.perf_counter() - t0:.0f} s)")
    return 0


def _labelled(args):
    """Every figure names the controller and the seed it shows."""
    from neuroevo.analysis import plots

    return plots.labelled(f"controller {repo_relative(args.controller)}, seed {args.seed}")


def tune_device() -> str:
    import os
    import platform
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{cpu} x{os.cpu_count()}"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    if args.robustness:
        return robustness_main(args, argv)
    if args.out is None:
        args.out = Path(f"analysis_{args.controller.stem}")
    protocol = {} if args.timeout is None else {"timeout_s": args.timeout}
    t0 = time.perf_counter()
    try:
        with _labelled(args):
            res = analysis.analyze(args.controller, args.out, trials=args.trials,
                                   sweep_trials=args.sweep_trials,
                                   posture_trials=args.posture_trials, seed=args.seed,
                                   freqs=args.freqs, posture_deltas=args.posture_deltas,
                                   lesions=args.lesions, skip=args.skip, protocol=protocol)
    except (ControllerFormatError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    res["command"] = command_line("analyze", argv)
    out = args.out / "analysis.json"
    atomic_write_text(out, json.dumps(res, indent=1) + "\n")
    print(f"wrote {out} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
