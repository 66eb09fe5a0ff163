#!/usr/bin/env python3
"""MJX rollout throughput of the ERS-7 with the assembled network in the loop.

Benchmark 1 (CPU) and 4 (GPU, through the device tool) of the benchmarks issue:
physics steps/s, control ticks/s and simulated robot-seconds per wall-clock second
against population size; compile and run time separately; peak device memory; and the
time of one generation's network-free evolution work (pairing + assembly + ENS3
selection and variation) as a share of the generation.

    python benchmarks/bench_rollout.py                    # CPU, small populations
    python benchmarks/bench_rollout.py --pops 1024 4096 16384 32768 --ticks 250   # GPU
    python benchmarks/bench_rollout.py --smoke            # CI: seconds

``--randomization none obstacle dr`` measures the same rollout side by side without
randomisation (``none``, the default), with the obstacle heights drawn per robot as the
cpu and gpu presets evolve (``obstacle``: ``RunConfig(obstacle_height_min=0)``) and with
the domain randomisation of ``--dr`` on top (``dr``: ``RunConfig(dr=True,
obstacle_height_min=0)``, the config's default ranges): each drawn robot has its own
model fields, which is what the randomisation costs the device.

``--physics jax,warp`` (or ``--physics jax warp``) runs the same rollouts with MJX's JAX
physics and with MuJoCo Warp side by side in one process and prints / saves the ratio of
their robot-s/s (``ratios``: warp / jax per timestep, population and randomisation mode).
Default ``auto``: warp on a GPU with warp-lang installed, else jax.
"""
from __future__ import annotations

import argparse

from common import (add_model_flags, add_name_flag, coevo_state, device_info,
                    peak_memory_bytes, save, table, timed)


#: --randomization modes: the RunConfig fields whose randomization.from_config draws them
RANDOMIZATION = {"none": None, "obstacle": dict(obstacle_height_min=0.0, dr=False),
                 "dr": dict(obstacle_height_min=0.0, dr=True)}


class _Physics(tuple):
    """The --physics choices; a value may name several, comma separated (jax,warp)."""

    def __contains__(self, value):
        parts = [x for x in str(value).split(",") if x]
        return bool(parts) and all(tuple.__contains__(self, x) for x in parts)


def build_parser() -> argparse.ArgumentParser:
    """The command line of this benchmark (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pops", type=int, nargs="+", default=[16, 64, 128],
                    help="population sizes (default: %(default)s)")
    ap.add_argument("--ticks", type=int, default=50,
                    help="control ticks (8 ms) per rollout (default: %(default)s)")
    ap.add_argument("--timestep", type=float, nargs="+", default=[0.002],
                    help="physics timestep(s) in s; 0.004 = 2 substeps per tick "
                         "(default: %(default)s)")
    add_model_flags(ap)
    ap.add_argument("--repeats", type=int, default=2,
                    help="timed calls per measurement, the best kept (default: %(default)s)")
    ap.add_argument("--randomization", nargs="+", default=["none"],
                    choices=list(RANDOMIZATION),
                    help="none | obstacle (heights drawn per robot) | dr (and --dr); "
                         "several side by side (default: %(default)s)")
    ap.add_argument("--physics", nargs="+", default=["auto"],
                    choices=_Physics(("auto", "jax", "warp")),
                    help="MJX physics, several (or comma-separated) side by side, e.g. "
                         "jax,warp; auto: warp on a GPU with warp-lang, else jax "
                         "(default: %(default)s)")
    ap.add_argument("--smoke", action="store_true",
                    help="tiny run for CI: P 4, 10 ticks, 1 repeat (default: off)")
    add_name_flag(ap, tail=" (default: rollout_<platform>, _smoke appended with --smoke)")
    return ap


def main(argv=None):
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.smoke:
        args.pops, args.ticks, args.repeats = [4], 10, 1
    args.physics = [x for v in args.physics for x in v.split(",") if x]
    bad = [x for x in args.physics if x not in ("auto", "jax", "warp")]
    if bad:
        ap.error(f"--physics {bad}: allowed auto, jax, warp")

    import jax
    import jax.numpy as jnp
    import numpy as np

    from neuroevo.core import controller, network, physics
    from neuroevo.evolution import coevolution
    from neuroevo.run import config
    from neuroevo.simulation import modules, randomization, rollout
    from neuroevo.simulation.envs import ers7

    info = device_info()
    layout = modules.RobotLayout(modules.LegLayout(max_hidden=args.max_hidden))
    spec = rollout.make_spec(layout, ers7.default_io())
    rows = []
    impls = list(dict.fromkeys(physics.resolve(x) for x in args.physics))
    for dt, impl in [(dt, impl) for dt in args.timestep for impl in impls]:
        env = ers7.ERS7Env(scene=args.scene, init_noise=0.02, timestep=dt, physics=impl)
        physics.announce(impl)
        substeps = env.substeps
        for p in args.pops:
            # a real, varied population: co-evolution state of p slots, "index" pairing
            state, _, params = coevo_state(p, args.max_hidden)
            pair = jax.jit(lambda k, s: coevolution.pairing(k, s, "index"))
            assemble = jax.jit(coevolution.assemble_batch)
            tell = jax.jit(coevolution.tell)
            fn = rollout.make_rollout(env, spec, args.ticks)
            key = jax.random.PRNGKey(1)

            def generation_overhead(state, key):
                pr = pair(key, state)
                batch = assemble(state, pr)
                return pr, batch

            c0, t_pair, (pr, batch) = timed(generation_overhead, state, key, repeats=args.repeats)
            net_fn = jax.jit(lambda g, a, q: controller.tick(network.to_controller(g, spec), a, q, xp=jnp))
            a0 = jnp.broadcast_to(spec.initial_activation, (p, layout.capacity))
            q0 = jnp.zeros((p, 12))

            def net_only(g, a, q):
                def body(a, _):
                    a, u = net_fn(g, a, q)
                    return a, None
                return jax.lax.scan(body, a, None, length=args.ticks)[0]

            c3, t_net, _ = timed(jax.jit(net_only), batch, a0, q0, repeats=args.repeats)
            t_tell = None
            ticks = p * args.ticks
            for mode in args.randomization:
                ranges = None if RANDOMIZATION[mode] is None else \
                    randomization.from_config(config.RunConfig(**RANDOMIZATION[mode]))
                c1, t_roll, res = timed(fn, batch, key, jnp.float32(0.5), ranges,
                                        repeats=args.repeats)
                if t_tell is None:
                    t_tell = timed(tell, key, state, res.fitness, pr, params,
                                   repeats=args.repeats)[1]
                overhead = t_pair + t_tell
                row = dict(timestep=dt, substeps=substeps, pop=p, ticks=args.ticks,
                           randomization=mode, physics=impl,
                           compile_rollout_s=c1 - t_roll, run_rollout_s=t_roll,
                           physics_steps_per_s=ticks * substeps / t_roll,
                           ticks_per_s=ticks / t_roll, robot_s_per_s=ticks * env.dt / t_roll,
                           net_updates_per_s=ticks / t_net, net_share_of_rollout=t_net / t_roll,
                           evo_overhead_s=overhead,
                           evo_share_of_generation=overhead / (overhead + t_roll),
                           diverged=int((~np.asarray(res.valid)).sum()),
                           falls=int(np.asarray(res.fallen).sum()),
                           peak_memory_bytes=peak_memory_bytes())
                rows.append(row)
                print(table([row], list(row)), flush=True)
    cols = ["physics", "timestep", "pop", "ticks", "randomization", "compile_rollout_s", "run_rollout_s", "physics_steps_per_s",
            "ticks_per_s", "robot_s_per_s", "net_share_of_rollout", "evo_share_of_generation",
            "diverged", "peak_memory_bytes"]
    print(f"\n{info['device_kind']} ({info['platform']}), jax {info['jax']}, mujoco {info['mujoco']}")
    print(table(rows, cols))
    ratios = physics_ratios(rows)
    if ratios:
        print("\nwarp / jax robot-s/s (same process, same card):")
        print(table(ratios, list(ratios[0])))
    name = args.name or f"rollout_{info['platform']}" + ("_smoke" if args.smoke else "")
    path = save(name, {"device": info, "args": vars(args), "rows": rows, "ratios": ratios})
    print(f"wrote {path}")


def physics_ratios(rows):
    """warp / jax robot-s/s of the rows measured with both physics (same timestep,
    population, ticks and randomisation mode)."""
    by = {}
    for row in rows:
        k = (row["timestep"], row["pop"], row["ticks"], row["randomization"])
        by.setdefault(k, {})[row["physics"]] = row["robot_s_per_s"]
    return [dict(timestep=k[0], pop=k[1], ticks=k[2], randomization=k[3],
                 jax_robot_s_per_s=v["jax"], warp_robot_s_per_s=v["warp"],
                 warp_over_jax=v["warp"] / v["jax"])
            for k, v in by.items() if "jax" in v and "warp" in v]


if __name__ == "__main__":
    main()
