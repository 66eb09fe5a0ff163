#!/usr/bin/env python3
"""Which evolution settings climb? Run named variants of the main job side by side.

Every variant is ``report.main_job`` of the CPU preset with a few fields changed,
evolution only (no tuning stage), a fixed wall-clock budget, then the C MuJoCo speed
protocol of its evolved controller, on the flat scene and on the obstacle scene. Each
variant runs in its own process pinned to its own ``--cores`` CPU cores (C MuJoCo
threads = that count), so on a 16-core machine 7 variants run at once, each on what a
2-core laptop has. Printed and saved (``benchmarks/results/<name>.json``): per variant
the generations run, the population mean of eq. 2 over the first and the last tenth of
the run, the kept (confirmed) best, the protocol speed, and the successful trials /
speed of the same protocol on the obstacle scene (``obstacle_success``,
``obstacle_speed_cm_s``).

    python benchmarks/sweep_evolution.py --budget-min 6 --name sweep_cpu
    python benchmarks/sweep_evolution.py --variants base k2m4 --budget-min 1 --smoke

The variants are defined in VARIANTS below (each a dict of RunConfig overrides), so the
settings behind every row of benchmarks/RESULTS.md are in this file.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import add_name_flag, device_info, save, table  # noqa: E402

GENTLE_SMALL = dict(leg_sigma_w=0.2, leg_p_w=0.3, leg_sigma_b=0.1)

GENTLE_TINY = dict(leg_sigma_w=0.1, leg_p_w=0.2, leg_sigma_b=0.05)

#: the cpu preset ("k2m4g2s_f3" at the 200 generations the main job ran before the robust
#: defaults), which the seed studies below vary one size or rate of
PRESET = dict(starts=2, memory=4.0, gamma=2.0, cpg_freq_hz=3.0, generations=200,
              **GENTLE_SMALL)

#: populations x 1.4 (slots, N-bar and initial size)
N32 = dict(slots=32, mean_size=11.0, initial_size=11)

_VARIANTS: dict[str, dict] = {
    # the algorithm as on main before this change: one start, last draw decides
    "base": dict(starts=1, memory=1.0),
    # noise-robust evaluation alone
    "k2m4": dict(starts=2, memory=4.0),
    # + stronger selection
    "k2m4g2": dict(starts=2, memory=4.0, gamma=2.0),
    # + smaller variation steps of the leg modules
    "k2m4g2s": dict(starts=2, memory=4.0, gamma=2.0, **GENTLE_SMALL),
    # + smaller still
    "k2m4g2t": dict(starts=2, memory=4.0, gamma=2.0, **GENTLE_TINY),
    # stronger selection and longer memory
    "k2m8g3s": dict(starts=2, memory=8.0, gamma=3.0, **GENTLE_SMALL),
    # three starts, shorter episodes (same cost per generation as k2 at 6 s)
    "k3e4": dict(starts=3, memory=4.0, gamma=2.0, episode_s=4.0, **GENTLE_SMALL),
    # two islands of the same total size, ring migration every 10 generations
    "isl2": dict(starts=2, memory=4.0, gamma=2.0, islands=2, slots=16, mean_size=6.0,
                 initial_size=6, migrate_every=10, **GENTLE_SMALL),
    # a faster CPG at the start (the paper: 2.2 Hz; in this model speed rises with it)
    "k2m4g2s_f3": dict(starts=2, memory=4.0, gamma=2.0, cpg_freq_hz=3.0, **GENTLE_SMALL),
    # around the 3 Hz variant (the cpu preset)
    "f3_dr": dict(starts=2, memory=4.0, gamma=2.0, cpg_freq_hz=3.0, dr=True, **GENTLE_SMALL),
    "f3_k3e4": dict(starts=3, memory=4.0, gamma=2.0, cpg_freq_hz=3.0, episode_s=4.0,
                    **GENTLE_SMALL),
    "f3_isl2": dict(starts=2, memory=4.0, gamma=2.0, cpg_freq_hz=3.0, islands=2, slots=16,
                    mean_size=6.0, initial_size=6, migrate_every=10, **GENTLE_SMALL),
    "f3_m8g3": dict(starts=2, memory=8.0, gamma=3.0, cpg_freq_hz=3.0, **GENTLE_SMALL),
    # the CPG at the tuned gaits' frequency; twice the populations (200 generations each)
    "f34": {**PRESET, "cpg_freq_hz": 3.4},
    "f3_p48": {**PRESET, "slots": 48, "mean_size": 16.0, "initial_size": 16},
    # around the cpu preset (200 generations each, as the main job): the CPG frequency
    # (the 3 Hz controller's own sweep peaks at 2.6 Hz), longer episodes, stronger
    # selection, three starts, and a second seed of the preset and of 2.6 Hz
    "p200": PRESET,
    "p200_s1": {**PRESET, "seed": 1},
    "f26": {**PRESET, "cpg_freq_hz": 2.6},
    "f26_s1": {**PRESET, "cpg_freq_hz": 2.6, "seed": 1},
    "f28": {**PRESET, "cpg_freq_hz": 2.8},
    "f26_e8": {**PRESET, "cpg_freq_hz": 2.6, "episode_s": 8.0},
    "f26_m8g3": {**PRESET, "cpg_freq_hz": 2.6, "memory": 8.0, "gamma": 3.0},
    # the preset with more of the 15-minute budget spent on evolution (x1.4 each)
    "p280": {**PRESET, "generations": 280},
    "p200_n32": {**PRESET, **N32},
    "p200_k3": {**PRESET, "starts": 3},
    "p200_e8": {**PRESET, "episode_s": 8.0},
    "f32": {**PRESET, "cpg_freq_hz": 3.2},
    "p200_m8g3": {**PRESET, "memory": 8.0, "gamma": 3.0},
    # room above the hidden-neuron cap (every leg module sits at 3 from generation ~40)
    "p200_h5": {**PRESET, "max_hidden": 5},
    # seed spread (2026-12-15, third session): the preset and the two closest candidates
    # (populations x 1.4, K = 3) over further seeds
    **{f"p200_s{s}": {**PRESET, "seed": s} for s in range(2, 9)},
    **{f"n32_s{s}": {**PRESET, **N32, "seed": s} for s in range(1, 8)},
    **{f"k3_s{s}": {**PRESET, "starts": 3, "seed": s} for s in range(1, 8)},
    # the preset with 300 generations (~3 min more of the 15-minute budget; 2026-12-17):
    # the first 200 are the preset's, bit for bit, so this shows what the last 100 add
    **{f"p300_s{s}": {**PRESET, "generations": 300, "seed": s} for s in range(0, 8)},
    # the preset with 8-s episodes (2026-12-18): more of each evaluation is steady walking
    # rather than the start from a standstill, closer to what the speed protocol measures;
    # 200 generations cost ~1.33x the preset's evolution time (still inside 15 minutes)
    **{f"e8_s{s}": {**PRESET, "episode_s": 8.0, "seed": s} for s in range(0, 8)},
    # the preset with ISEE's "index" pairing (one team per slot index: a third of the
    # evaluations per generation) and three times the generations (2026-12-18)
    **{f"idx600_s{s}": {**PRESET, "generations": 600, "pairing": "index", "seed": s}
       for s in range(0, 8)},
    # three islands with "index" pairing (2026-12-18): about the preset's evaluations per
    # generation (three islands x a third of the rows), ring migration every 10; the kept
    # best is the best confirmed team of all three
    **{f"isl3idx_s{s}": {**PRESET, "islands": 3, "pairing": "index", "migrate_every": 10,
                          "seed": s} for s in range(0, 8)},
    # the preset at 3.2 Hz initial CPG frequency, seeds 1-7 (seed 0 is "f32"; 2026-12-18):
    # the CPG's weights are fixed during evolution (the paper), so its frequency is the
    # preset's, and the tuning stage moves the evolved gait to 3.2-3.4 Hz
    **{f"f32_s{s}": {**PRESET, "cpg_freq_hz": 3.2, "seed": s} for s in range(1, 8)},
    # the preset evolved on the flat scene, seeds 0-7 (2026-12-18, fourth session): the
    # speed protocol measures on the flat scene while the preset evolves on the paper's
    # low obstacles; this asks how much of the gap between the two is the scene
    **{f"flat_s{s}": {**PRESET, "scene": "ers7_scene.xml", "seed": s} for s in range(0, 8)},
    # the preset with the obstacles' height drawn per evaluation (2026-12-18, sixth session):
    # x U(0.25, 1) or x U(0.5, 1) of the paper's 16 mm, common to a generation's rows, so
    # that a fast low stride scores on low obstacles while clearance still pays on high
    # ones (the flat-scene study: flat gaits are fast and fail on 16 mm)
    **{f"obs25_s{s}": {**PRESET, "obstacle_height_min": 0.25, "seed": s} for s in range(0, 8)},
    **{f"obs50_s{s}": {**PRESET, "obstacle_height_min": 0.5, "seed": s} for s in range(0, 8)},
    # from 0 (the flat floor) to 16 mm (2026-12-18, seventh session): the cpu preset since
    **{f"obs0_s{s}": {**PRESET, "obstacle_height_min": 0.0, "seed": s} for s in range(0, 8)},
    # with domain randomisation (servo, ground, payload, latency; default ranges)
    "k2m4g2s_dr": dict(starts=2, memory=4.0, gamma=2.0, dr=True, **GENTLE_SMALL),
    "isl2_dr": dict(starts=2, memory=4.0, gamma=2.0, islands=2, slots=16, mean_size=6.0,
                    initial_size=6, migrate_every=10, dr=True, **GENTLE_SMALL),
}


#: What every variant changes is relative to the main job as it was before the noise-robust
#: evaluation (one start, last draw, ISEE gamma, the gentle widths, the paper's 2.2 Hz);
#: the cpu preset is now "k2m4g2s_f3" with obstacle heights x U(0, 1) ("obs0_s0"; x U(0.25,
#: 1), "obs25_s0", before), so OLD pins the obstacles at 16 mm for the variants from before
#: that.
#: The robustness settings every variant ran with (the nominal robot unless a variant sets
#: dr; --dr's draws as they were then), pinned since the presets randomise by default.
PRE_ROBUST = dict(dr=False, objective="mean", dr_latency_sensor_max=2, dr_com_mm=0.0, dr_sensor_noise_deg=0.0)
OLD = dict(starts=1, memory=1.0, gamma=0.55, cpg_freq_hz=2.2, leg_p_w=None,
           leg_sigma_w=None, leg_sigma_b=None, obstacle_height_min=1.0, **PRE_ROBUST)
VARIANTS = {name: {**OLD, **v} for name, v in _VARIANTS.items()}

#: The gpu preset forecast on C MuJoCo (2026-12-18, eighth session): a variant with
#: ``"preset": "gpu"`` starts from that preset, not from the cpu preset and OLD. Two of its
#: 24 islands (the same island size, episode, starts, variation, migration) for 30
#: generations, about what one H100 runs in the issue's 10 minutes (14 s a generation by the
#: 2026-12-15 bench, plus compilation); obstacle heights x U(0, 1) as the device session runs
#: it (benchmarks/gpu_session.sh), with its domain randomisation on and off. ``dr`` is
#: pinned: the gpu preset had it on when these ran, and has it off since (their result);
#: so are the 112 slots of its islands (the preset's; "gpu2s96" tries 96) and the model's
#: 2 ms physics step (the preset's 4 ms since "gpu2dt4", below)
GPU_FORECAST = dict(preset="gpu", islands=2, generations=30, obstacle_height_min=0.0,
                    **{**PRE_ROBUST, "dr": True}, slots=112, timestep=None)
VARIANTS |= {
    **{f"gpu2_dr_s{s}": {**GPU_FORECAST, "seed": s} for s in range(0, 8)},
    **{f"gpu2_nodr_s{s}": {**GPU_FORECAST, "dr": False, "seed": s} for s in range(0, 8)},
    # the same rows in twice the islands of half the size (4 x 56 slots, N-bar 28): a gpu
    # preset of 48 x 56 would give the same batch
    **{f"gpu4s56_nodr_s{s}": {**GPU_FORECAST, "dr": False, "islands": 4, "slots": 56,
                              "mean_size": 28.0, "initial_size": 28, "seed": s}
       for s in range(0, 8)},
    # the same rows in half the islands of twice the size (1 x 224 slots, N-bar 112; 2026-12-20,
    # eleventh session): a gpu preset of 12 x 224 would give the same batch
    **{f"gpu1s224_nodr_s{s}": {**GPU_FORECAST, "dr": False, "islands": 1, "slots": 224,
                               "mean_size": 112.0, "initial_size": 112, "seed": s}
       for s in range(0, 8)},
    # 3-s episodes (2026-12-20, eleventh session): the same rows simulate 3/4 of the
    # robot-seconds, so the same device minutes run 4/3 of the generations (40 for 30)
    **{f"gpu2e3_nodr_s{s}": {**GPU_FORECAST, "dr": False, "episode_s": 3.0,
                             "generations": 40, "seed": s} for s in range(0, 8)},
    # 96 slots for the same N-bar 56 (2026-12-20, eleventh session): ENS3 holds ~81 members
    # a population, 0.72 of 112 slots; 28 x 96 islands give the same 16,136 rows, fuller
    **{f"gpu2s96_nodr_s{s}": {**GPU_FORECAST, "dr": False, "slots": 96, "seed": s}
       for s in range(0, 8)},
    # evolution at a 4 ms physics step (2 substeps a tick; 2026-12-20, twelfth session): the
    # bench's 9,375 robot-s/s against 4,721 at 2 ms, so the same device minutes run twice the
    # generations (60 for 30); the speed protocol still measures at the model's 2 ms
    **{f"gpu2dt4_nodr_s{s}": {**GPU_FORECAST, "dr": False, "timestep": 0.004,
                              "generations": 60, "seed": s} for s in range(0, 8)},
}


def _pin(core_sets):
    """Pool initializer: each worker process takes one core set for all its variants (a
    variant's cores then never overlap those of the variant running beside it)."""
    cores = core_sets.get()
    try:
        os.sched_setaffinity(0, cores)
    except (AttributeError, OSError):
        pass
    n = len(cores)
    os.cpu_count = lambda: n          # the C backend's thread count follows the pinning


def _one(args):
    name, overrides, budget_min, out_dir, seed, smoke = args
    overrides = dict(overrides)
    preset = overrides.pop("preset", "cpu")
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    from neuroevo.run import config
    from neuroevo.run import report
    from neuroevo.simulation import evaluate
    from neuroevo.simulation.envs import ers7

    base = dict(run_dir=str(Path(out_dir) / name), seed=seed, progress=False,
                backend="cmujoco", tune_iterations=0, time_budget_min=budget_min,
                generations=100_000, checkpoint_every=1_000_000)
    if smoke:
        base |= dict(episode_s=1.0, speed_trials=2, slots=6, mean_size=3.0, initial_size=3)
    cfg = config.from_preset(preset, **{**base, **overrides})
    t0 = time.perf_counter()
    summary = report.main_job(cfg, log=lambda *a: None)
    wall = time.perf_counter() - t0
    rows = [json.loads(x) for x in (Path(cfg.run_dir) / "log.jsonl").read_text().splitlines()]
    means = [r["mean_fitness"] for r in rows if r.get("mean_fitness") is not None]
    # the evolved controller on the paper's obstacle scene, by the same speed protocol: a
    # gait that is fast on the flat floor but cannot step over 16 mm fails here
    obst = evaluate.speed_protocol(Path(cfg.run_dir) / "best.json", trials=cfg.speed_trials,
                                   model_path=ers7.MODELS_DIR / "ers7_obstacles.xml",
                                   workers=os.cpu_count() or 1)
    k = max(1, len(means) // 10)
    first = sum(means[:k]) / k if means else None
    last = sum(means[-k:]) / k if means else None
    return {"variant": name, "preset": preset, "overrides": overrides, "generations": len(rows),
            "wall_s": round(wall, 1),
            "gen_per_min": round(60 * len(rows) / max(rows[-1]["wall_seconds"], 1e-9), 2),
            "mean_first_tenth": first, "mean_last_tenth": last,
            "kept_best_confirmed": summary["best_fitness"],
            "kept_best_spread": summary.get("best_fitness_spread"),
            "kept_best_generation": summary["best_generation"],
            "evolved_speed_cm_s": summary.get("evolved_speed_mean_cm_s"),
            "evolved_falls": summary.get("evolved_speed_falls"),
            "obstacle_success": obst["n_success"], "obstacle_falls": obst["falls"],
            "obstacle_speed_cm_s": obst["mean_speed_cm_s"],
            "log": [{k2: r.get(k2) for k2 in ("generation", "mean_fitness", "best_fitness",
                                               "best_so_far", "wall_seconds")} for r in rows]}


def build_parser() -> argparse.ArgumentParser:
    """The command line of this sweep (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", nargs="*", default=list(VARIANTS), choices=list(VARIANTS),
                    help="variants to run, the names of VARIANTS in this file (default: all "
                         f"{len(VARIANTS)})")
    ap.add_argument("--budget-min", type=float, default=6.0,
                    help="evolution wall-clock budget per variant, minutes "
                         "(default: %(default)s)")
    ap.add_argument("--cores", type=int, default=2,
                    help="CPU cores per variant, taken in order from the cores this process "
                         "may use: a second sweep started beside a running one shares its "
                         "cores unless started under taskset -c (e.g. taskset -c 1) "
                         "(default: %(default)s)")
    ap.add_argument("--seed", type=int, default=0,
                    help="run seed of variants that set none (default: %(default)s)")
    ap.add_argument("--runs-dir", default="runs/sweep",
                    help="folder of the variants' run folders (default: %(default)s)")
    add_name_flag(ap, "sweep_cpu",
                  tail="; _smoke appended with --smoke (default: %(default)s)")
    ap.add_argument("--smoke", action="store_true",
                    help="tiny populations and episodes (default: off)")
    return ap


def main(argv=None):
    ap = build_parser()
    args = ap.parse_args(argv)
    avail = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") \
        else list(range(os.cpu_count() or 1))
    n_par = max(1, min(len(args.variants), len(avail) // args.cores))
    jobs = [(v, VARIANTS[v], args.budget_min, args.runs_dir, args.seed, args.smoke)
            for v in args.variants]
    ctx = mp.get_context("spawn")
    core_sets = ctx.Queue()
    for slot in range(n_par):
        core_sets.put(set(avail[slot * args.cores:(slot + 1) * args.cores]))
    with ctx.Pool(n_par, initializer=_pin, initargs=(core_sets,)) as pool:
        out = pool.map(_one, jobs, chunksize=1)
    cols = ["variant", "generations", "gen_per_min", "mean_first_tenth", "mean_last_tenth",
            "kept_best_confirmed", "kept_best_spread", "kept_best_generation",
            "evolved_speed_cm_s", "evolved_falls", "obstacle_success", "obstacle_speed_cm_s"]
    print(table(out, cols))
    payload = {"device": device_info(), "args": vars(args), "results": out,
               "command": "python benchmarks/sweep_evolution.py " + " ".join(sys.argv[1:])}
    print("saved", save(args.name + ("_smoke" if args.smoke else ""), payload))
    return out


if __name__ == "__main__":
    main()
