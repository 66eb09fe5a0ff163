#!/usr/bin/env python3
"""MJX on the CPU against the C MuJoCo limit of this machine (benchmark 2).

The same worlds (``models/ers7_obstacles.xml`` by default, as ``bench_rollout.py``),
the same populations (16, 64, 128) and control ticks (50) as ``bench_rollout.py``'s
defaults, in one run so that machine load hits all of them alike:

* C limit: ``mujoco.rollout.Rollout(nthread=all cores).rollout`` stepping P worlds for
  ticks x substeps steps in one call, open loop (the set points the closed-loop C
  backend produced, replayed); also ``mujoco.batch.Batch.rollout`` (nothing recorded);
* MJX on CPU: ``neuroevo.simulation.rollout.make_rollout`` (the rollout ``bench_rollout.py``
  times), network in the loop;
* the C MuJoCo backend (``neuroevo.simulation.backends.cmujoco``, network in the loop).

This is a thin wrapper of ``bench_backends.bench_one`` (which does all the measuring:
the C cases interleaved best-of-``--reps``, MJX best-of-``--reps`` in a fresh worker
process right before them; and checks that the replays end in the closed-loop worlds'
final state); it adds the headline ratios MJX-CPU / C limit and the C backend's
loop breakdown, and writes ``benchmarks/results/cpu_limit[_smoke].json``
(``common.save``: ``BENCH_OUT`` honoured), load average included.

    python benchmarks/bench_cpu_limit.py            # P 16 64 128, 50 ticks, obstacles
    python benchmarks/bench_cpu_limit.py --smoke    # CI: < 1 minute

Known problem (jax/jaxlib 0.10.2, this 2-core CPU): the MJX rollout at P = 128 (50 ticks,
obstacle scene) hangs for good in its first execution (compile finishes; every thread
then waits; also in a fresh process with nothing but the MJX rollout, and also with
``XLA_FLAGS=--xla_cpu_multi_thread_eigen=false``). P = 16 and 64 run.
"""
from __future__ import annotations

import argparse
import inspect
import os
import time

import bench_backends
from common import add_model_flags, add_name_flag, save, table


def summarize(r: dict) -> dict:
    """One table row from a ``bench_backends.bench_one`` result."""
    rt, run = r["rates"], r["run_s"]
    bd = r["cmujoco_breakdown_s"]
    physics_per_tick = r["physics_only_per_tick_s"]["batch_step_per_tick"]
    return dict(
        pop=r["population"], ticks=r["ticks"], substeps=r["substeps"],
        physics_steps=r["physics_steps"],
        c_limit_steps_per_s=rt["bare_rollout"]["physics_steps_per_s"],
        c_batch_steps_per_s=rt["bare_batch"]["physics_steps_per_s"],
        c_backend_steps_per_s=rt["cmujoco"]["physics_steps_per_s"],
        mjx_cpu_steps_per_s=rt["mjx"]["physics_steps_per_s"],
        mjx_compile_s=r["compile_or_first_call_s"]["mjx"] - run["mjx"],
        mjx_robot_s_per_s=rt["mjx"]["robot_seconds_per_s"],
        c_limit_robot_s_per_s=rt["bare_rollout"]["robot_seconds_per_s"],
        mjx_over_c_limit=run["bare_rollout"] / run["mjx"],
        mjx_over_c_batch=run["bare_batch"] / run["mjx"],
        c_backend_over_c_limit=r["ratios"]["cmujoco_over_bare_rollout"],
        c_backend_over_mjx=r["ratios"]["cmujoco_over_mjx"],
        c_backend_jax_tick_over_c_limit=r["ratios"]["cmujoco_jax_tick_over_bare_rollout"],
        # the C backend's own clock: reset, tick loop (network + physics + observation),
        # eq. 2; the loop minus the physics-only per-tick time is the Python/network cost
        c_backend_reset_s=bd["reset_s"], c_backend_loop_s=bd["loop_s"],
        c_backend_fitness_s=bd["fitness_s"], c_physics_only_per_tick_s=physics_per_tick,
        c_backend_loop_minus_physics_s=bd["loop_s"] - physics_per_tick,
        mjx_vs_c_max_abs_fitness_diff=r.get("mjx_vs_c_max_abs_fitness_diff"),
        replay_max_abs_qpos_diff=max(r["same_worlds_max_abs_qpos_diff"].values()),
    )


def build_parser() -> argparse.ArgumentParser:
    """The command line of this benchmark (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pops", type=int, nargs="+", default=[16, 64, 128],
                    help="population sizes P (default: %(default)s)")
    ap.add_argument("--ticks", type=int, default=50,
                    help="control ticks (8 ms) per rollout (default: %(default)s)")
    add_model_flags(ap)
    ap.add_argument("--reps", type=int, default=3,
                    help="timed runs per backend, the best kept (default: %(default)s)")
    ap.add_argument("--nthread", type=int, default=None,
                    help="C MuJoCo threads (default: all CPUs)")
    ap.add_argument("--smoke", action="store_true",
                    help="P = 4, 10 ticks, 1 rep: < 1 minute (default: off)")
    add_name_flag(ap, tail=" (default: cpu_limit, with --smoke cpu_limit_smoke)")
    return ap


def main(argv=None):
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.smoke:
        args.pops, args.ticks, args.reps = [4], 10, 1

    from neuroevo.simulation import rollout
    from neuroevo.simulation.envs import ers7

    nthread = args.nthread or os.cpu_count() or 1
    env = ers7.ERS7Env(scene=args.scene, init_noise=0.02)
    load0 = os.getloadavg()
    t_start = time.perf_counter()
    raw, rows = [], []
    for p in args.pops:
        genomes, layout = bench_backends.population(p, args.max_hidden)
        spec = rollout.make_spec(layout, ers7.default_io())
        extra = {k: v for k, v in (("scene", args.scene), ("max_hidden", args.max_hidden))
                 if k in inspect.signature(bench_backends.bench_one).parameters}
        r = bench_backends.bench_one(env, spec, genomes, p, args.ticks, args.reps, nthread,
                                     do_mjx=True, **extra)
        if "mjx" not in r["run_s"]:
            raise SystemExit(f"P={p}: {r.get('mjx_error', 'no MJX result')}")
        raw.append(r)
        rows.append(summarize(r))
        print(f"P={p}: MJX-CPU / C limit {rows[-1]['mjx_over_c_limit']:.3f} "
              f"({time.perf_counter() - t_start:.0f} s, load {os.getloadavg()[0]:.2f})",
              flush=True)
    load1 = os.getloadavg()
    device = {"kind": "cpu", "cpu": bench_backends.cpu_name(), "cores": os.cpu_count(),
              "nthread": nthread, "date": time.strftime("%Y-%m-%d %H:%M:%S")}
    cols = ["pop", "physics_steps", "c_limit_steps_per_s", "c_batch_steps_per_s",
            "c_backend_steps_per_s", "mjx_cpu_steps_per_s", "mjx_compile_s",
            "mjx_over_c_limit", "c_backend_over_c_limit", "c_backend_over_mjx"]
    print(f"\nMJX-on-CPU vs C MuJoCo limit -- {device['cpu']}, {device['cores']} cores, "
          f"nthread {nthread}; {args.scene}, {args.ticks} ticks x {env.substeps} substeps, "
          f"best of {args.reps}; load avg {load0[0]:.2f} -> {load1[0]:.2f}")
    print(table(rows, cols))
    name = args.name or "cpu_limit" + ("_smoke" if args.smoke else "")
    path = save(name, {"benchmark": "bench_cpu_limit", "device": device,
                       "versions": bench_backends.versions(), "args": vars(args),
                       "substeps": env.substeps, "timestep_s": float(env.mj_model.opt.timestep),
                       "load_average_before_after": [list(load0), list(load1)],
                       "wall_s": time.perf_counter() - t_start, "rows": rows,
                       "bench_backends_results": raw})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
