#!/usr/bin/env python3
"""Which tuning-stage settings give a final controller that works everywhere?

Every variant is the main job's tuning stage (``report.tune_best`` with the cpu preset's
config and the variant's overrides: domain randomisation and delays on, C MuJoCo) from
the same evolved controller (default: ``experiments/results/ers7_cpu.json``, the main
job's own), so the variants differ only in their tuning settings. Each tuned controller
is scored by the project's robustness report (the main job's: nominal, every single
change and delay, the minimum over random models; ``robustness_trials`` trials a row):
its nominal speed, its worst row, the smallest share of the nominal speed it keeps.

Each variant has its own process pinned to ``--cores`` CPU cores (C MuJoCo threads = that
count), so on a 16-core machine 8 go at once, each on what a 2-core laptop has. A line is
printed as each variant finishes; all are saved as ``benchmarks/results/<name>.json``.

    python benchmarks/bench_tuning.py --variants main-job episodes4 k1
    python benchmarks/bench_tuning.py --smoke        # the code path only
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import add_name_flag, device_info, run_pinned, save, table  # noqa: E402

#: the tuning settings compared (RunConfig overrides of the cpu preset)
VARIANTS: dict[str, dict] = {
    "main-job": dict(),
    "episodes4": dict(tune_episodes=4),
    "k1": dict(tune_score_k=1.0),
    "episodes4-k1": dict(tune_episodes=4, tune_score_k=1.0),
    "episodes4-iterations200": dict(tune_episodes=4, tune_iterations=200),
    "iterations200": dict(tune_iterations=200),
    "iterations240": dict(tune_iterations=240),
    "pop64": dict(tune_pop=64),
    "random-only": dict(tune_dr_nominal=False),
    "validated": dict(tune_select="validated"),
    "validated-v32e5": dict(tune_select="validated", tune_validate_robots=32,
                            tune_validate_every=5),
    "validated-iterations200": dict(tune_select="validated", tune_iterations=200),
    "validated-episodes4": dict(tune_select="validated", tune_episodes=4),
}


def _one(args):
    name, controller, runs_dir, smoke = args
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    from neuroevo.run import config
    from neuroevo.run import report

    run_dir = Path(runs_dir) / name
    run_dir.mkdir(parents=True, exist_ok=True)
    over = dict(VARIANTS[name])
    if smoke:
        over |= dict(tune_iterations=1, tune_pop=4, tune_episode_s=2.5, robustness_trials=1,
                     robustness_random=1)
    cfg = config.from_preset("cpu", run_dir=str(run_dir), progress=False, **over)
    shutil.copy(controller, run_dir / "best.json")
    t0 = time.perf_counter()
    tuned = report.tune_best(cfg, run_dir / "best.json", run_dir, log=lambda *a: None)
    t_tune = time.perf_counter() - t0
    report.robustness_reports(cfg, {"final": tuned}, run_dir, log=None)
    rob = json.loads((run_dir / "robustness.json").read_text())["final"]
    sm = rob["summary"]
    return {"variant": name, "overrides": VARIANTS[name], "tune_s": round(t_tune, 1),
            "nominal_cm_s": rob["nominal"]["mean_speed_all_cm_s"],
            "worst_cm_s": sm["worst_speed_cm_s"], "worst_row": sm["worst_row"],
            "min_kept": sm["min_kept"], "random_min_cm_s": rob["random_summary"]["min_speed_cm_s"],
            "rows_below_40": sum(r["mean_speed_all_cm_s"] < sm["row_floor_cm_s"]
                                 for r in [rob["nominal"]] + rob["grid"]),
            "falls": sm["falls"], "all_ok": sm["all_ok"]}


COLS = ["variant", "tune_s", "nominal_cm_s", "worst_cm_s", "worst_row", "min_kept",
        "random_min_cm_s", "rows_below_40", "falls"]


def build_parser() -> argparse.ArgumentParser:
    """The command line of this benchmark (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", nargs="*", default=list(VARIANTS), choices=list(VARIANTS),
                    help="tuning settings compared: main-job (the cpu preset's), episodes4 "
                         "(4 robots a candidate), k1 (mean - 1 std over them), episodes4-k1, "
                         "episodes4-iterations200, "
                         "iterations200, iterations240, pop64 (64 samples an iteration), random-only (no "
                         "nominal robot among them) (default: all)")
    ap.add_argument("--controller", default="experiments/results/ers7_cpu.json",
                    help="the evolved controller every variant tunes "
                         "(default: experiments/results/ers7_cpu.json)")
    ap.add_argument("--cores", type=int, default=2,
                    help="CPU cores per variant (default: %(default)s)")
    ap.add_argument("--runs-dir", default="runs/bench_tuning",
                    help="folder of the variants' run folders (default: %(default)s)")
    add_name_flag(ap, "bench_tuning", tail="; _smoke appended with --smoke (default: %(default)s)")
    ap.add_argument("--smoke", action="store_true",
                    help="1 iteration of 4 samples, 1 trial a row, 1 random model (default: off)")
    return ap


def main(argv=None):
    args = build_parser().parse_args(argv)
    t0 = time.perf_counter()
    jobs = [(v, args.controller, args.runs_dir, args.smoke) for v in args.variants]
    out = run_pinned(_one, jobs, args.cores, on_result=lambda r: print(
        table([r], COLS), flush=True))
    print(table(out, COLS))
    payload = {"device": device_info(), "args": vars(args), "results": out,
               "wall_s": round(time.perf_counter() - t0, 1),
               "command": "python benchmarks/bench_tuning.py " + " ".join(sys.argv[1:])}
    print("saved", save(args.name + ("_smoke" if args.smoke else ""), payload))
    return out


if __name__ == "__main__":
    main()
