#!/usr/bin/env python3
"""Which team objective over the K randomised starts evolves gaits that work everywhere?

Every variant is the cpu preset's evolution (domain randomisation and delays on, as the
main job; no tuning stage) with one ``objective`` setting, at the same seeds and the same
number of generations, so the variants differ only in how ``generation.team_fitness``
forms a team's fitness from its starts (selection, the candidate and its confirmation on
fresh randomised starts alike). Each run's kept best (``best.json``) is then scored by the
project's robustness report (``neuroevo.analysis.robustness``: nominal, every single
change and delay, the minimum over random models; ``--trials`` trials a row): its worst
row, the smallest share of its nominal speed kept, its nominal speed.

Each run has its own process pinned to ``--cores`` CPU cores (C MuJoCo threads = that
count), so on a 16-core machine 8 runs go at once, each on what a 2-core laptop has.
Printed and saved as ``benchmarks/results/<name>.json``.

    python benchmarks/bench_objectives.py --generations 120 --seeds 0 1
    python benchmarks/bench_objectives.py --main-job --variants mean mean-std1 quantile25 nominal --seeds 0 1
    python benchmarks/bench_objectives.py --smoke        # the code path only
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import add_name_flag, device_info, run_pinned, save, table  # noqa: E402

#: the objectives compared (RunConfig overrides)
VARIANTS: dict[str, dict] = {
    "mean": dict(objective="mean"),
    "mean-std1": dict(objective="mean-std", objective_k=1.0),
    "quantile25": dict(objective="quantile", objective_q=0.25),
    # mean-std1 with the ranges widening from the nominal robot over the first 70
    # generations (half of the cpu preset's 140)
    "widen70": dict(objective="mean-std", objective_k=1.0, dr_widen_generations=70),
    # mean-std1 with a new best confirmed on 8 fresh starts instead of 4
    "confirm8": dict(objective="mean-std", objective_k=1.0, confirm_starts=8),
    # mean-std1 over 4 starts a team instead of 2 (twice the evaluations a generation)
    "starts4": dict(objective="mean-std", objective_k=1.0, starts=4),
}
#: today's nominal run (``--nominal``), the reference the robust runs are compared with
REFERENCE = {"nominal": "NOMINAL"}


def _overrides(name):
    from neuroevo.run import config
    return dict(config.NOMINAL) if name in REFERENCE else dict(VARIANTS[name])


def _main_job(name, seed, runs_dir):
    """The whole main job (``experiments/aibo_walk.py`` with the variant's flags: evolution,
    tuning, both robustness reports), resumed from its checkpoints if a run folder holds
    them; scored from its summary and robustness.json."""
    from neuroevo.run import config
    from neuroevo.run import report
    overrides = _overrides(name)
    run_dir = Path(runs_dir) / f"{name}_s{seed}"
    cfg = config.from_preset("cpu", run_dir=str(run_dir), seed=seed, progress=False,
                             backend="cmujoco", **overrides)
    resume = (run_dir / "checkpoints").is_dir() and any((run_dir / "checkpoints").iterdir())
    t0 = time.perf_counter()
    summary = report.main_job(cfg, resume=resume, log=lambda *a: None)
    wall = time.perf_counter() - t0
    rob = json.loads((run_dir / "robustness.json").read_text())
    out = {"variant": name, "seed": seed, "overrides": overrides, "resumed": resume,
           "wall_s": round(wall, 1), "command": config.run_command(cfg),
           "generations": summary.get("generations_run")}
    for who, res in rob.items():
        sm = res["summary"]
        out |= {f"{who}_nominal_cm_s": res["nominal"]["mean_speed_all_cm_s"],
                f"{who}_worst_cm_s": sm["worst_speed_cm_s"], f"{who}_worst_row": sm["worst_row"],
                f"{who}_min_kept": sm["min_kept"], f"{who}_all_ok": sm["all_ok"],
                f"{who}_random_min_cm_s": res["random_summary"]["min_speed_cm_s"]}
    return out


def _one(args):
    name, overrides, seed, generations, trials, n_random, runs_dir, smoke = args
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    if overrides is None:
        return _main_job(name, seed, runs_dir)
    from neuroevo import analysis
    from neuroevo.run import config
    from neuroevo.run import engine

    base = dict(run_dir=str(Path(runs_dir) / f"{name}_s{seed}"), seed=seed, progress=False,
                backend="cmujoco", tune_iterations=0, generations=generations,
                checkpoint_every=1_000_000)
    if smoke:
        base |= dict(episode_s=1.0, slots=6, mean_size=3.0, initial_size=3)
    cfg = config.from_preset("cpu", **{**base, **overrides})
    t0 = time.perf_counter()
    summary = engine.run(cfg, log=lambda *a: None)
    t_evo = time.perf_counter() - t0
    best = Path(cfg.run_dir) / "best.json"
    rob = analysis.robustness(best, trials=trials, n_random=n_random, seed=seed, freqs=[],
                              log=None,
                              protocol=dict(timeout_s=4.0) if smoke else None)
    sm = rob["summary"]
    return {"variant": name, "seed": seed, "overrides": overrides,
            "generations": summary.get("generations_run"), "evolution_s": round(t_evo, 1),
            "kept_best_confirmed": summary.get("best_fitness"),
            "kept_best_generation": summary.get("best_generation"),
            "nominal_cm_s": rob["nominal"]["mean_speed_all_cm_s"],
            "worst_cm_s": sm["worst_speed_cm_s"], "worst_row": sm["worst_row"],
            "min_kept": sm["min_kept"], "min_kept_row": sm["min_kept_row"],
            "random_min_cm_s": rob["random_summary"]["min_speed_cm_s"],
            "random_mean_cm_s": rob["random_summary"]["mean_speed_cm_s"],
            "falls": sm["falls"], "rows": [
                {"name": r["name"], "speed": r["mean_speed_all_cm_s"], "falls": r["falls"]}
                for r in [rob["nominal"]] + rob["grid"]]}


def _aggregate(out):
    """Per variant: the mean over seeds of nominal, worst row, share kept, random min."""
    rows = []
    for v in dict.fromkeys(r["variant"] for r in out):
        rs = [r for r in out if r["variant"] == v]
        mean = lambda k: sum(r[k] for r in rs) / len(rs)  # noqa: E731
        rows.append({"variant": v, "seeds": len(rs), "nominal_cm_s": mean("nominal_cm_s"),
                     "worst_cm_s": mean("worst_cm_s"), "min_kept": mean("min_kept"),
                     "random_min_cm_s": mean("random_min_cm_s"),
                     "random_mean_cm_s": mean("random_mean_cm_s")})
    return rows


def build_parser() -> argparse.ArgumentParser:
    """The command line of this benchmark (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", nargs="*", default=list(VARIANTS),
                    choices=list(VARIANTS) + list(REFERENCE),
                    help="team objectives compared (mean, mean - 1 std, 25 %% quantile "
                         "over the starts; widen70: mean - 1 std with the ranges widening "
                         "over the first 70 generations); nominal: the main job's --nominal (nominal "
                         "robot, no delays, the plain mean) (default: %(default)s)")
    ap.add_argument("--main-job", action="store_true",
                    help="run each variant's whole main job (the cpu preset's generations, "
                         "tuning, both robustness reports; resumed where a run folder has "
                         "checkpoints) instead of evolution for --generations (default: off)")
    ap.add_argument("--seeds", nargs="*", type=int, default=[0],
                    help="run seeds; every variant runs at each (default: %(default)s)")
    ap.add_argument("--generations", type=int, default=200,
                    help="generations of every run, the same budget for all "
                         "(default: %(default)s)")
    ap.add_argument("--trials", type=int, default=10,
                    help="speed-protocol trials a row of the robustness report "
                         "(default: %(default)s)")
    ap.add_argument("--random", type=int, default=8,
                    help="random models of the robustness report (default: %(default)s)")
    ap.add_argument("--cores", type=int, default=2,
                    help="CPU cores per run (default: %(default)s)")
    ap.add_argument("--runs-dir", default="runs/bench_objectives",
                    help="folder of the runs' folders, NAME_sSEED each "
                         "(default: %(default)s)")
    add_name_flag(ap, "bench_objectives",
                  tail="; _smoke appended with --smoke (default: %(default)s)")
    ap.add_argument("--smoke", action="store_true",
                    help="tiny populations, 2 generations, 1 trial, short timeouts "
                         "(default: off)")
    return ap


def main(argv=None):
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.smoke:
        args.generations, args.trials, args.random = 2, 1, 1
    jobs = [(v, None if args.main_job else _overrides(v), s, args.generations, args.trials,
             args.random, args.runs_dir, args.smoke) for s in args.seeds for v in args.variants]
    t0 = time.perf_counter()
    out = run_pinned(_one, jobs, args.cores)
    if args.main_job:
        cols = ["variant", "seed", "wall_s", "evolved_nominal_cm_s", "evolved_worst_cm_s",
                "evolved_min_kept", "final_nominal_cm_s", "final_worst_cm_s", "final_worst_row",
                "final_all_ok"]
        agg = []
    else:
        cols = ["variant", "seed", "generations", "evolution_s", "nominal_cm_s", "worst_cm_s",
                "worst_row", "min_kept", "random_min_cm_s", "falls"]
        agg = _aggregate(out)
    print(table(out, cols))
    if agg:
        print(table(agg, list(agg[0])))
    payload = {"device": device_info(), "args": vars(args), "results": out, "mean": agg,
               "wall_s": round(time.perf_counter() - t0, 1),
               "command": "python benchmarks/bench_objectives.py " + " ".join(sys.argv[1:])}
    print("saved", save(args.name + ("_smoke" if args.smoke else ""), payload))
    return out


if __name__ == "__main__":
    main()
