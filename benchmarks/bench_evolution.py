#!/usr/bin/env python3
"""Network and evolution costs alone, without physics (benchmark 3 of the benchmarks issue).

For each population size P (slots of each of the three co-evolved populations, all
alive) and leg-module capacity Nl = 7 + max_hidden (robot network capacity 4 Nl + 4):

* network: ``controller.tick`` of P assembled robot networks, ``lax.scan``-ned
  over ``--ticks`` control ticks with the set points fed back as the next joint angles
  (no physics): network updates/s = P * ticks / run time;
* evolution: one generation's non-physics work with the engine's own jitted functions
  (``engine.py``): ``coevolution.pairing`` (``--scheme``, default the engine's "best":
  E = 3 P evaluations), ``coevolution.assemble_batch`` (the E robot networks) and
  ``coevolution.tell`` (fitness assignment, ENS3 selection and variation of the three
  populations) on random finite fitness values.

Compile time (``jit(...).lower(...).compile()``) and run time (best of ``--repeats``
calls of the compiled function) are reported separately.

    python benchmarks/bench_evolution.py                       # CPU: P 64 256 1024
    python benchmarks/bench_evolution.py --pops 1024 4096 16384 --name evolution_gpu  # GPU
    python benchmarks/bench_evolution.py --smoke               # CI: seconds

Writes ``benchmarks/results/evolution_<platform>[_smoke].json`` (``BENCH_OUT`` honoured).
"""
from __future__ import annotations

import argparse
import os
import time

from common import (add_name_flag, coevo_state, device_info, peak_memory_bytes, save, table,
                    timed)
from neuroevo.evolution.config import PAIRINGS  # common puts the repository on sys.path


def compiled(fn, *args):
    """(compiled fn, compile seconds) of ``jax.jit(fn)`` for these arguments."""
    import jax

    t0 = time.perf_counter()
    c = jax.jit(fn).lower(*args).compile()
    return c, time.perf_counter() - t0


def bench_one(p, max_hidden, ticks, scheme, repeats):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from neuroevo.core import controller, network
    from neuroevo.evolution import coevolution
    from neuroevo.simulation import rollout
    from neuroevo.simulation.envs import ers7

    state, layout, params = coevo_state(p, max_hidden)
    spec = rollout.make_spec(layout, ers7.default_io())
    key = jax.random.PRNGKey(1)

    # ---- network alone: P robot networks ("index" pairing: one team per slot)
    nets = coevolution.assemble_batch(state, coevolution.pairing(key, state, "index"))
    a0 = jnp.broadcast_to(spec.initial_activation, (p, layout.capacity))
    q0 = jnp.broadcast_to(spec.output_offset, (p, 12))

    def net_scan(g, a, q):
        def body(carry, _):
            a, q = carry
            a, u = controller.tick(network.to_controller(g, spec), a, q, xp=jnp)
            return (a, u), None        # set points fed back as the next joint angles
        return jax.lax.scan(body, (a, q), None, length=ticks)[0]

    net_c, net_compile = compiled(net_scan, nets, a0, q0)
    _, t_net, (a_end, _) = timed(net_c, nets, a0, q0, repeats=repeats)

    # ---- evolution alone: pairing + assembly + tell (the engine's three jitted calls)
    pair_c, c_pair = compiled(lambda k, s: coevolution.pairing(k, s, scheme), key, state)
    _, t_pair, pr = timed(pair_c, key, state, repeats=repeats)
    asm_c, c_asm = compiled(coevolution.assemble_batch, state, pr)
    _, t_asm, batch = timed(asm_c, state, pr, repeats=repeats)
    E = int(batch.bias.shape[0])
    fit = jax.random.normal(jax.random.PRNGKey(2), (E,), jnp.float32) * 50.0 + 100.0
    tell_c, c_tell = compiled(coevolution.tell, key, state, fit, pr, params)
    _, t_tell, new_state = timed(tell_c, key, state, fit, pr, params, repeats=repeats)
    alive = [int(np.asarray(new_state.populations[n].alive).sum())
             for n in coevolution.POPULATIONS]
    t_evo = t_pair + t_asm + t_tell
    n = layout.capacity
    return dict(
        pop=p, max_hidden=max_hidden, leg_capacity=layout.leg.capacity, capacity=n,
        scheme=scheme, evaluations=E, ticks=ticks,
        net_compile_s=net_compile, net_run_s=t_net,
        net_updates_per_s=p * ticks / t_net,
        net_macs_per_s=p * ticks * n * n / t_net,
        net_finite=bool(np.isfinite(np.asarray(a_end)).all()),
        pair_compile_s=c_pair, assemble_compile_s=c_asm, tell_compile_s=c_tell,
        evo_compile_s=c_pair + c_asm + c_tell,
        pair_run_s=t_pair, assemble_run_s=t_asm, tell_run_s=t_tell,
        evo_run_s=t_evo, evo_generations_per_s=1.0 / t_evo,
        evo_us_per_evaluation=1e6 * t_evo / E,
        alive_after_tell=alive,
        peak_memory_bytes=peak_memory_bytes(),
    )


def build_parser() -> argparse.ArgumentParser:
    """The command line of this benchmark (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pops", type=int, nargs="+", default=[64, 256, 1024],
                    help="slots of each population, all alive (default: %(default)s)")
    ap.add_argument("--max-hidden", type=int, nargs="+", default=[3, 8, 20],
                    help="hidden neurons per leg module: leg capacity 7 + max_hidden "
                         "(default: %(default)s)")
    ap.add_argument("--ticks", type=int, default=125,
                    help="network ticks per scan, 8 ms each (default: %(default)s = 1 s)")
    ap.add_argument("--scheme", default="best", choices=PAIRINGS,
                    help="pairing scheme, as the main job's pairing field (default: "
                         "%(default)s, the engine's)")
    ap.add_argument("--repeats", type=int, default=3,
                    help="timed calls of each compiled function, the best kept "
                         "(default: %(default)s)")
    ap.add_argument("--smoke", action="store_true",
                    help="tiny run for CI, seconds: P 8, max_hidden 3, 10 ticks, 1 repeat "
                         "(default: off)")
    add_name_flag(ap, tail=" (default: evolution_<platform>, _smoke appended with --smoke)")
    return ap


def main(argv=None):
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.smoke:
        args.pops, args.max_hidden, args.ticks, args.repeats = [8], [3], 10, 1

    from bench_backends import cpu_name

    info = device_info()
    info["cpu_model"] = cpu_name()
    name = args.name or f"evolution_{info['platform']}" + ("_smoke" if args.smoke else "")
    load0 = os.getloadavg()
    rows = []

    def write(complete):
        return save(name, {"benchmark": "bench_evolution", "device": info, "args": vars(args),
                           "load_average_before_after": [list(load0), list(os.getloadavg())],
                           "complete": complete, "rows": rows})

    for mh in args.max_hidden:
        for p in args.pops:
            row = bench_one(p, mh, args.ticks, args.scheme, args.repeats)
            rows.append(row)
            write(False)        # partial results survive an interrupted run
            print(f"P={p} max_hidden={mh}: net {row['net_updates_per_s']:.3g} updates/s, "
                  f"evo {row['evo_run_s'] * 1e3:.2f} ms, load {os.getloadavg()[0]:.2f}",
                  flush=True)
    load1 = os.getloadavg()
    cols = ["pop", "leg_capacity", "capacity", "evaluations", "net_compile_s", "net_run_s",
            "net_updates_per_s", "evo_compile_s", "pair_run_s", "assemble_run_s",
            "tell_run_s", "evo_run_s", "evo_us_per_evaluation", "peak_memory_bytes"]
    print(f"\n{info['device_kind']} ({info['platform']}, {info['cpu_model']}, "
          f"{info['cpu_count']} cores), jax {info['jax']}; ticks {args.ticks}, scheme "
          f"{args.scheme}, best of {args.repeats}; load avg {load0[0]:.2f} -> {load1[0]:.2f}")
    print(table(rows, cols))
    print(f"wrote {write(True)}")


if __name__ == "__main__":
    main()
