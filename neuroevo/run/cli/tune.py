"""Tune a controller's CPG frequency, posture and amplitudes by machine (OpenAI-ES + Adam),
the step the paper did by hand (section 3).

    neuroevo-tune runs/aibo_walk/best.json --out tuned.json
    neuroevo-tune ctrl.json --out OUT.json --tune-iterations 150 --tune-pop 32 --seed 0

Writes OUT.json (neuroevo-controller/1), OUT.cpp (C++ port, with the runtime header
neuroevo_controller.h beside it), OUT.history.json (per
iteration scores, final parameters, config, speed protocol before / after) and
OUT.history.png. The speed protocol (neuroevo.simulation.evaluate.speed_protocol, 10 trials) is
measured before and after and printed. Population rollouts: neuroevo.simulation.backends
(--backend auto: MJX on an accelerator, C MuJoCo on a CPU).

Domain randomisation: --dr draws every episode's robot from
neuroevo.simulation.randomization.DEFAULT_RANGES (--dr-range NAME=LO,HI changes or adds a range,
--dr-off NAME drops one; --dr-nominal makes the first robot the nominal one); use
--episodes N to average over N robots per iteration
(common random numbers: the same N robots for every candidate of an iteration). With
--dr the plausible single changes (neuroevo.analysis.PLAUSIBLE) are measured after
tuning (speed protocol, --trials trials each) and written to the history.

A follow-ball controller (with the tropism inputs) is tuned on its task instead: the
task's fitness, the mean over --episodes ball draws of --tune-episode-s s, on the nominal
robot, its tropism weights added to the groups; its follow-ball protocol (5 starts a
bearing) is measured before and after and written to the history, for example
    neuroevo-tune experiments/results/ers7_ball.json --out ball_tuned.json \\
        --tune-episode-s 8 --episodes 6 --noise 0.02
"""
import argparse
import json
import sys
import time
from pathlib import Path

from neuroevo.analysis import tune
from neuroevo.analysis.config import TuningSection
from neuroevo.core.cpp import save_cpp
from neuroevo.core.export import ControllerFormatError, load_controller, save_controller
from neuroevo.core.files import atomic_write_text, repo_relative
from neuroevo.run.cli import add_number_flags, command_line, controller_parser
from neuroevo.run.config import BACKENDS
from neuroevo.simulation.evaluate import format_speed_table


def build_parser():
    p = controller_parser(__doc__, "neuroevo-controller/1 JSON to tune")
    p.add_argument("--out", type=Path, default=None,
                   help="tuned controller JSON; beside it OUT.cpp, OUT.history.json and "
                        "OUT.history.png (default: NAME.tuned.json in the current "
                        "directory, NAME the controller's)")
    _add_es_flags(p)
    _add_objective_flags(p)
    _add_protocol_and_dr_flags(p)
    p.add_argument("--nthread", type=int, default=None,
                   help="C MuJoCo threads (default: the backend's; results do not depend on it)")
    p.add_argument("--quiet", action="store_true", help="no per-iteration lines")
    return p


def _add_es_flags(p):
    """The ES flags: iterations, samples, noise, learning rate and episode length (the run
    config's ``tune_*`` names and defaults, the old names as hidden aliases), the two
    schedules and the seed."""
    d = TuningSection    # the defaults and flag names: the run config's tune_* fields
    hidden = argparse.SUPPRESS

    def tuned(flag, old, **kw):   # the main job's flag name, the old one as a hidden alias
        p.add_argument(flag, **kw)
        p.add_argument(old, dest=kw.get("dest", flag[2:].replace("-", "_")), type=kw["type"],
                       default=hidden, help=hidden)
    tuned("--tune-iterations", "--iterations", type=int, default=d.tune_iterations,
          help="ES iterations (default %(default)s)")
    tuned("--tune-pop", "--pop", type=int, default=d.tune_pop,
          help="ES samples per iteration, an even number (default %(default)s)")
    tuned("--tune-sigma", "--sigma", type=float, default=d.tune_sigma,
          help="ES noise, normalised parameter units (default %(default)s)")
    tuned("--tune-lr", "--lr", type=float, default=d.tune_lr,
          help="Adam learning rate (default %(default)s)")
    tuned("--tune-episode-s", "--episode", type=float, default=d.tune_episode_s,
          help="episode length, simulated s (default %(default)s)")
    p.add_argument("--lr-final", type=float, default=0.02,
                   help="cosine-decay the learning rate to this value (default %(default)s)")
    p.add_argument("--sigma-final", type=float, default=None,
                   help="decay sigma geometrically to this value (default: constant sigma)")
    p.add_argument("--seed", type=int, default=0, help="seed of the ES (default 0)")


def _add_objective_flags(p):
    """The objective's flags (backend, run-up, episodes, drift, noise) and the parameter
    space's (groups, scales, tie), weight decay and which centre is the result."""
    p.add_argument("--backend", default="auto", choices=BACKENDS,
                   help="population rollouts: auto = MJX on an accelerator, C MuJoCo on a "
                        "CPU (default auto)")
    p.add_argument("--physics", default="auto", choices=("auto", "jax", "warp"),
                   help="MJX physics: jax, warp (MuJoCo Warp) or auto (warp on a GPU "
                        "with warp-lang, else jax); MJX backend only")
    add_number_flags(p, [
        ("--runup", float, 1.5, "flying-start run-up of the objective, s"),
        ("--episodes", int, 1, "episodes per candidate per iteration"),
        ("--score-k", float, 0.0, "a candidate's score: the mean over its episodes less this "
         "times their standard deviation (0: the mean)"),
        ("--drift-weight", float, 0.5, "penalty per cm/s of sideways speed"),
        ("--validate-robots", int, 16, "with --select validated: the fixed robots the "
         "centres are scored on (the nominal one, then random ones), by the mean of their "
         "worst quarter"),
        ("--validate-every", int, 10, "with --select validated: score the centre every "
         "this many iterations (and the first and final ones)"),
        ("--noise", float, 0.05, "reset joint noise U(-noise, noise), rad")])
    p.add_argument("--groups", nargs="+", default=list(tune.DEFAULT_GROUPS),
                   choices=tune.GROUPS, help="parameter groups (default: %(default)s)")
    p.add_argument("--scale", action="append", default=[], metavar="GROUP=VALUE",
                   help="override a group's scale (repeatable; default: "
                        "neuroevo.analysis.tune.DEFAULT_SCALES)")
    p.add_argument("--tie", default="pairs", choices=("none", "pairs"),
                   help="share parameters between left and right legs (default pairs)")
    p.add_argument("--weight-decay", type=float, default=0.0,
                   help="Adam weight decay of theta (default 0)")
    p.add_argument("--select", default="final", choices=("final", "best", "validated"),
                   help="result: the final ES centre, the best centre seen, or the centre "
                        "best on fixed validation robots (default final)")


def _add_protocol_and_dr_flags(p):
    """The speed protocol's trials and the domain randomisation flags."""
    p.add_argument("--trials", type=int, default=10,
                   help="speed-protocol trials before and after (default 10)")
    p.add_argument("--dr", action="store_true",
                   help="domain randomisation with randomization.DEFAULT_RANGES (default "
                        "off)")
    p.add_argument("--dr-range", action="append", default=[], metavar="NAME=LO,HI",
                   help="set one randomisation range (repeatable; implies --dr)")
    p.add_argument("--dr-off", action="append", default=[], metavar="NAME",
                   help="do not randomise NAME (repeatable; default: none)")
    p.add_argument("--dr-nominal", action="store_true",
                   help="with --dr: the first of the --episodes robots is the nominal one "
                        "(default off)")


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    argv_used = list(argv if argv is not None else sys.argv[1:])
    if args.out is None:
        args.out = Path(f"{args.controller.stem}.tuned.json")
    scales = _scales(args.scale)
    if scales is None:
        return 2
    try:
        ranges = dr_ranges(args)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from neuroevo.analysis import speed_summary
    try:
        ctrl = load_controller(args.controller)
    except (ControllerFormatError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from neuroevo.simulation import ball
    if ball.is_ball_controller(ctrl):
        return _tune_ball(args, ctrl, scales, ranges, argv_used)
    t0 = time.perf_counter()
    before = speed_summary(ctrl, args.trials, 0)
    print(f"before: {before['mean_speed_cm_s']:.2f} cm/s (top {before['top_speed_cm_s']:.2f}"
          f", {before['n_success']}/{args.trials} ok, falls {before['falls']}, drift "
          f"{before['lateral_drift_cm_per_m']} cm/m)", flush=True)
    tuned, hist = tune.tune(ctrl, **_tune_args(args, scales), runup_s=args.runup,
                            drift_weight=args.drift_weight, randomization=ranges,
                            dr_nominal=args.dr_nominal, score_k=args.score_k,
                            validate_robots=args.validate_robots,
                            validate_every=args.validate_every)
    from neuroevo.simulation.evaluate import speed_protocol
    after_full = speed_protocol(tuned, trials=args.trials, seed=0)
    print(format_speed_table(after_full))
    after = speed_summary(tuned, args.trials, 0)
    command = command_line("tune", argv_used)
    tuned["metadata"]["tuned"]["command"] = command
    tuned["metadata"]["tuned"]["speed_before_cm_s"] = before["mean_speed_cm_s"]
    tuned["metadata"]["tuned"]["speed_after_cm_s"] = after["mean_speed_cm_s"]
    out = args.out
    save_controller(tuned, out)
    save_cpp(out, out.with_suffix(".cpp"))
    hist.update({"command": command, "speed_before": before, "speed_after": after,
                 "source": repo_relative(args.controller)})
    if ranges is not None:
        _plausible(tuned, hist, args.trials, out)
    hpath = _write_history(hist, out, t0)
    _print_result(before, after, hist, args.trials)
    print(f"wrote {out}, {out.with_suffix('.cpp')}, {hpath}")
    return 0


def _tune_args(args, scales) -> dict:
    """The keyword arguments of :func:`tune.tune` that the flags give."""
    return dict(iterations=args.tune_iterations, pop_size=args.tune_pop,
                sigma=args.tune_sigma, lr=args.tune_lr, seed=args.seed, backend=args.backend,
                episode_s=args.tune_episode_s, groups=args.groups, scales=scales,
                tie=args.tie, init_noise=args.noise, episodes=args.episodes,
                weight_decay=args.weight_decay, select=args.select, lr_final=args.lr_final,
                sigma_final=args.sigma_final, verbose=not args.quiet, nthread=args.nthread,
                physics=args.physics)


#: The figures of the follow-ball protocol that the tuning of a ball controller reports.
BALL_FIGURES = ("share_reached", "min_share_reached", "straight_speed_cm_s",
                "min_turn_radius_m", "moving_mean_distance_m", "falls")


def _tune_ball(args, ctrl, scales, ranges, argv_used) -> int:
    """:func:`main` for a follow-ball controller: tuned on its task (nominal robot; the
    settings it refuses, :func:`tune.tune`'s ValueError, end it before any simulation),
    then the follow-ball protocol (its own 5 starts a bearing) of the controller before and
    after instead of the speed protocol; no plausible changes."""
    from neuroevo.analysis.ball_protocol import ball_protocol
    t0 = time.perf_counter()
    try:
        tuned, hist = tune.tune(ctrl, **_tune_args(args, scales), randomization=ranges,
                                dr_nominal=args.dr_nominal, score_k=args.score_k)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    def figures(c):
        res = ball_protocol(c)
        return {k: res[k] for k in BALL_FIGURES}
    before, after = figures(ctrl), figures(tuned)
    command = command_line("tune", argv_used)
    tuned["metadata"]["tuned"].update(command=command, protocol_before=before,
                                      protocol_after=after)
    save_controller(tuned, args.out)
    save_cpp(args.out, args.out.with_suffix(".cpp"))
    hist.update({"command": command, "protocol_before": before, "protocol_after": after,
                 "source": repo_relative(args.controller)})
    hpath = _write_history(hist, args.out, t0)
    print(f"before: {before}\nafter: {after}\ntuning {hist['wall_s']:.0f} s; wrote "
          f"{args.out}, {args.out.with_suffix('.cpp')}, {hpath}")
    return 0


def _write_history(hist, out, t0) -> Path:
    """Record the total wall time since ``t0`` in ``hist`` and write it beside ``out``:
    OUT.history.json and its figure OUT.history.png. Returns the JSON's path."""
    hist["total_wall_s"] = time.perf_counter() - t0
    hpath = out.with_suffix(".history.json")
    atomic_write_text(hpath, json.dumps(hist, indent=1) + "\n")
    plot_history(hist, out.with_suffix(".history.png"))
    return hpath


def _scales(flags):
    """The ``--scale GROUP=VALUE`` flags as ``{group: scale}``, or None after printing the
    error of a malformed one."""
    scales = {}
    for s in flags:
        g, _, v = s.partition("=")
        if g not in tune.GROUPS or not v:
            print(f"error: --scale {s!r}: expected GROUP=VALUE with GROUP in {tune.GROUPS}",
                  file=sys.stderr)
            return None
        scales[g] = float(v)
    return scales


def _plausible(tuned, hist, trials, out):
    """Measure the tuned controller under the plausible single model changes (speed
    protocol, ``trials`` each), print them, record them in ``hist`` and the controller's
    metadata and write the controller (JSON and C++) again."""
    from neuroevo import analysis
    grid = [v for v in analysis.robustness_grid() if v["plausible"]]
    rob = analysis.robustness(tuned, trials=trials, n_random=0, grid=grid,
                              freq_random=0, freqs=[], log=None)
    hist["plausible"] = {"rows": [{k: r[k] for k in ("name", "mean_speed_all_cm_s",
                                                      "n_success", "falls")}
                                  for r in rob["grid"]], **rob["plausible"]}
    tuned["metadata"]["tuned"]["plausible_min_speed_cm_s"] = \
        rob["plausible"]["min_speed_cm_s"]
    for r in hist["plausible"]["rows"]:
        print(f"  {r['name']:24s} {r['mean_speed_all_cm_s']:6.2f} cm/s, falls "
              f"{r['falls']}")
    save_controller(tuned, out)
    save_cpp(out, out.with_suffix(".cpp"))


def _print_result(before, after, hist, trials):
    """The summary line: speed protocol before and after, CPG frequency, tuning time."""
    print(f"speed protocol: before {before['mean_speed_cm_s']:.2f} cm/s -> after "
          f"{after['mean_speed_cm_s']:.2f} cm/s (top {after['top_speed_cm_s']:.2f}), "
          f"falls {after['falls']}/{trials}, drift {after['lateral_drift_cm_per_m']} "
          f"cm/m; CPG {hist['freq_hz_before']} -> {hist['freq_hz_after']} Hz; tuning "
          f"{hist['wall_s']:.0f} s")


def dr_ranges(args):
    """The randomisation ranges of the flags (dict for tune.tune) or None."""
    if not (args.dr or args.dr_range):
        return None
    from neuroevo.simulation import randomization
    r = dict(randomization.DEFAULT_RANGES)
    for s in args.dr_range:
        name, _, v = s.partition("=")
        lo, _, hi = v.partition(",")
        if name not in randomization.Ranges._fields or not hi:
            raise ValueError(f"--dr-range {s!r}: expected NAME=LO,HI with NAME in "
                             f"{randomization.Ranges._fields}")
        r[name] = (float(lo), float(hi))
    for name in args.dr_off:
        r.pop(name, None)
    randomization.as_arrays(randomization.Ranges(**r))   # validate
    return r


def plot_history(hist, path, title=None):
    """The tuning history figure (:func:`neuroevo.analysis.plots.tuning_history`)."""
    from neuroevo.analysis import plots

    return plots.tuning_history(hist, path, title)


if __name__ == "__main__":
    sys.exit(main())
