#!/usr/bin/env python3
"""Per-generation rollout time with latency / domain randomisation on vs off.

One population rollout per "generation" (a varied population: the seed robot network
with ENS3 weight / bias mutations), timed side by side in ONE run, the variants
interleaved (off, latency, dr, off, latency, dr, ...) so that load from other
processes hits them alike:

* ``off``: ``fn(genomes, key, alpha)`` (today's rollout);
* ``latency``: the OPEN-R delays only (command 4, sensor 1 ticks: ring buffers);
* ``dr``: the default ranges of ``neuroevo.simulation.randomization`` (every physical parameter
  and both delays drawn per row; ``common_random_numbers=False`` so every world differs).

The C backend steps every world for the whole episode here (``mask_done=False``, as
MJX does), since randomised robots fall more often and masking would make them look
cheaper; ``--mask-done`` times the default behaviour.

    python benchmarks/bench_randomization.py                   # C MuJoCo, CPU
    python benchmarks/bench_randomization.py --backend mjx --pops 1024 4096   # GPU
    python benchmarks/bench_randomization.py --smoke

Target: dr <= 10 % more time than off. Besides wall-clock times (median and
best of ``--repeats``) the process CPU time (all threads) is recorded: on a CPU shared
with other processes it is the steadier measure of the work. Prints a table and writes
``benchmarks/results/randomization_<backend>_<platform>.json``.
"""
from __future__ import annotations

import argparse
import statistics
import time

from common import add_model_flags, add_name_flag, device_info, save, table


def build_parser() -> argparse.ArgumentParser:
    """The command line of this benchmark (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--backend", choices=("cmujoco", "mjx"), default="cmujoco",
                    help="population-rollout backend: C MuJoCo or MJX "
                         "(default: %(default)s)")
    ap.add_argument("--pops", type=int, nargs="+", default=[24],
                    help="population sizes (default: %(default)s)")
    ap.add_argument("--ticks", type=int, default=750,
                    help="control ticks per rollout, 8 ms each (default: %(default)s = 6 s)")
    add_model_flags(ap)
    ap.add_argument("--repeats", type=int, default=5,
                    help="timed generations per variant (default: %(default)s)")
    ap.add_argument("--nthread", type=int, default=None,
                    help="C backend threads (default: the backend's, all CPUs)")
    ap.add_argument("--mask-done", action="store_true",
                    help="C backend: stop stepping fallen worlds (default: step all, so "
                         "that variants with more falls do not look faster)")
    ap.add_argument("--smoke", action="store_true",
                    help="tiny run for CI: P 4, 20 ticks, 1 repeat (default: off)")
    add_name_flag(ap, tail=" (default: randomization_<backend>_<platform>, _smoke "
                           "appended with --smoke)")
    return ap


def main(argv=None):
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.smoke:
        args.pops, args.ticks, args.repeats = [4], 20, 1

    import jax
    import numpy as np

    from neuroevo.core import network
    from neuroevo.evolution import variation
    from neuroevo.simulation import backends, modules, randomization, rollout
    from neuroevo.simulation.envs import ers7

    info = device_info()
    layout = modules.RobotLayout(modules.LegLayout(max_hidden=args.max_hidden))
    spec = rollout.make_spec(layout, ers7.default_io())
    seeds = modules.seed_genomes(layout.leg)
    base = network.as_jax(modules.assemble(*(network.as_jax(seeds[n])
                                             for n in ("fore", "hind", "coord"))))
    env = ers7.ERS7Env(scene=args.scene, init_noise=0.02)
    variants = {
        "off": None,
        "latency": randomization.fixed(latency_cmd=randomization.LATENCY_PRESETS["openr"][0],
                                       latency_sensor=randomization.LATENCY_PRESETS["openr"][1]),
        "dr": randomization.as_arrays(randomization.Ranges(**randomization.DEFAULT_RANGES)),
    }
    kw = {}
    if args.backend == "cmujoco":
        kw["mask_done"] = bool(args.mask_done)
        if args.nthread:
            kw["nthread"] = args.nthread
    rows = []
    for p in args.pops:
        vp = variation.gentle_variation_params(max_hidden=args.max_hidden)
        keys = jax.random.split(jax.random.PRNGKey(0), p)
        genomes = jax.vmap(lambda k: variation.mutate(k, base, vp))(keys)
        fn = backends.make_population_rollout(args.backend, env, spec, args.ticks,
                                              common_random_numbers=False, **kw)
        times = {v: [] for v in variants}
        cpu = {v: [] for v in variants}
        falls = {v: [] for v in variants}
        first = {}
        for v, rg in variants.items():          # warm-up: compile / thread pools
            t0 = time.perf_counter()
            jax.block_until_ready(fn(genomes, jax.random.PRNGKey(99), 0.5, rg))
            first[v] = time.perf_counter() - t0
        for r in range(args.repeats):
            for v, rg in variants.items():
                key = jax.random.PRNGKey(r)
                t0, c0 = time.perf_counter(), time.process_time()
                res = jax.block_until_ready(fn(genomes, key, 0.5, rg))
                times[v].append(time.perf_counter() - t0)
                cpu[v].append(time.process_time() - c0)
                falls[v].append(int(np.asarray(res.fallen).sum()))
        row = {"pop": p, "ticks": args.ticks}
        for v in variants:
            row[f"{v}_median_s"] = statistics.median(times[v])
            row[f"{v}_best_s"] = min(times[v])
            row[f"{v}_first_s"] = first[v]
            row[f"{v}_cpu_median_s"] = statistics.median(cpu[v])
        for v in ("latency", "dr"):
            row[f"{v}_overhead_median"] = row[f"{v}_median_s"] / row["off_median_s"] - 1.0
            row[f"{v}_overhead_best"] = row[f"{v}_best_s"] / row["off_best_s"] - 1.0
            row[f"{v}_overhead_cpu"] = row[f"{v}_cpu_median_s"] / row["off_cpu_median_s"] - 1.0
        for v in variants:
            row[f"{v}_falls_mean"] = float(np.mean(falls[v]))
        row["times"] = times
        row["cpu_times"] = cpu
        rows.append(row)
    cols = ["pop", "ticks", "off_median_s", "latency_median_s", "dr_median_s", "off_best_s",
            "dr_best_s", "latency_overhead_median", "dr_overhead_median", "dr_overhead_best",
            "latency_overhead_cpu", "dr_overhead_cpu", "off_first_s", "dr_first_s",
            "off_falls_mean", "dr_falls_mean"]
    print(f"\n{args.backend} on {info['device_kind']} ({info['platform']}, "
          f"{info['cpu_count']} CPUs), jax {info['jax']}, mujoco {info['mujoco']}")
    print(table(rows, cols))
    name = args.name or (f"randomization_{args.backend}_{info['platform']}"
                         + ("_smoke" if args.smoke else ""))
    path = save(name, {"device": info, "args": vars(args), "rows": rows})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
