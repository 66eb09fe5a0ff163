"""Where an MJX rollout's time goes, jax and Warp physics side by side in one process.

At one batch, episode and physics step (default: the gpu preset's), for each physics:

  rollout           bench_rollout's rollout: network in the loop, eq. 2, poses, validity
                    (an invalid world keeps its integration state and sensors)
  rollout-hold-all  the same, an invalid world keeping every field of its physics state
                    (a select over the whole mjx.Data each tick)
  rollout-unroll    the rollout with the other choice of unrolling a tick's substeps
                    than the env's default (Warp's are unrolled, jax's run as a loop)
  rollout-ticks4    the rollout with its loop over the ticks unrolled 4 times (one loop
                    condition, read by the host, every 4 ticks)
  rollout-staged    Warp on a GPU only: the rollout with Warp's CUDA graphs captured on staging
                    buffers, the copies inside the graph (GraphMode.WARP_STAGED; the
                    default, GraphMode.WARP, keeps a graph per set of buffer addresses)
  rollout-staged-ex Warp on a GPU only: the same with the copies outside the graph
                    (GraphMode.WARP_STAGED_EX)
  rollout-maxmatch64 Warp only: the rollout with contact sensors matching up to 64
                    contacts (mujoco_warp's default; the project's Warp model: a world's
                    contacts, ``buffer_sizes``)
  rollout-sorted    the rollout with the contact sensors' matches sorted by distance
                    (``reduce="mindist"``; the model's sensors count matches unsorted, the
                    same "found" value)
  rollout-sap       Warp only: the rollout with the sweep-and-prune broad phase (tile
                    sort; the default checks all pairs, NXN)
  step              lax.scan of env.step (substeps, Warp's overflow check, validity and
                    the hold) with a sine set point, no network
  substeps          lax.scan of the physics substeps alone, same set points

Robot-s/s per row, Warp over jax per row, saved to benchmarks/results/<name>.json (or
$BENCH_OUT). The differences between rows are the costs of the parts a row adds.

    python benchmarks/warp_overhead.py --physics jax,warp        # on a GPU
    python benchmarks/warp_overhead.py --pops 8 --ticks 10       # CPU: seconds
"""
from __future__ import annotations

import argparse

from common import (add_gpu_batch_flags, add_name_flag, coevo_state, device_info, save,
                    sorted_contact_sensors, static_rows, table, timed)

MODES = ("rollout", "rollout-hold-all", "rollout-unroll", "rollout-ticks4",
         "rollout-staged", "rollout-staged-ex", "rollout-maxmatch64", "rollout-sap",
         "rollout-sorted", "step", "substeps")

#: rows that change one of Warp's options: mode -> (option, value(env))
OPTION_MODES = {"rollout-maxmatch64": ("contact_sensor_maxmatch", lambda env: 64),
                "rollout-sap": ("broadphase", lambda env: _broadphase("SAP_TILE"))}


def _broadphase(name):
    from mujoco.mjx.third_party.mujoco_warp._src import types as wtypes

    return int(getattr(wtypes.BroadphaseType, name))


def sorted_sensor_model(env):
    """The env's physics model with its contact sensors' matches sorted by distance
    (:func:`common.sorted_contact_sensors`), put on the device as the env puts its own."""
    from mujoco import mjx

    from neuroevo.core import physics

    m = sorted_contact_sensors(env.mj_model)
    if env.physics == "warp":
        return physics.put_model_warp(m, contacts_per_world=env.contacts_per_world)
    return mjx.put_model(m)


def with_warp_option(mx, name, value):
    """The Warp ``mjx.Model`` ``mx`` with its option ``name`` (``mx.opt._impl``) = ``value``."""
    return mx.replace(opt=mx.opt.replace(_impl=mx.opt._impl.replace(**{name: value})))

#: rows that set Warp's graph capture mode (mujoco.mjx.warp.types.GraphMode member)
GRAPH_MODES = {"rollout-staged": "WARP_STAGED", "rollout-staged-ex": "WARP_STAGED_EX"}


def with_graph_mode(mx, name):
    """The Warp ``mjx.Model`` ``mx`` with the graph capture mode ``name``."""
    from mujoco.mjx.warp import types as warp_types

    mode = getattr(warp_types.GraphMode, name)
    return mx.replace(opt=mx.opt.replace(_impl=mx.opt._impl.replace(graph_mode=mode)))


def hold_all(valid, new, old, also=()):
    """Every field of ``old`` where a world is invalid (Warp: ``Data.where``, which leaves
    the batch-shared buffers alone)."""
    import jax
    import jax.numpy as jnp

    from mujoco import mjx

    if new.impl == mjx.Impl.WARP:
        return old.where(valid, new)
    return jax.tree_util.tree_map(lambda a, b: jnp.where(valid, a, b), new, old)


def build_parser() -> argparse.ArgumentParser:
    """The command line of this benchmark (module docstring)."""
    from neuroevo.run import config

    gpu = config.from_preset("gpu")
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_gpu_batch_flags(ap)
    ap.add_argument("--ticks", type=int, default=gpu.n_ticks,
                    help="control ticks (default: the gpu preset's, %(default)s)")
    ap.add_argument("--physics", default="jax,warp",
                    help="comma-separated: jax, warp (default: %(default)s)")
    ap.add_argument("--modes", default=",".join(MODES),
                    help=f"comma-separated rows of {', '.join(MODES)} (default: all)")
    ap.add_argument("--repeats", type=int, default=2,
                    help="timed calls per row, the best kept (default: %(default)s)")
    add_name_flag(ap, default="warp_overhead")
    return ap


def main(argv=None):
    from neuroevo.run import config

    gpu = config.from_preset("gpu")
    ap = build_parser()
    args = ap.parse_args(argv)
    pops = args.pops or static_rows(gpu)
    modes = [m for m in args.modes.split(",") if m]
    bad = [m for m in modes if m not in MODES]
    if bad:
        ap.error(f"--modes {bad}: allowed {MODES}")

    import jax
    import jax.numpy as jnp

    from neuroevo.core import physics
    from neuroevo.simulation import modules, rollout
    from neuroevo.simulation.envs import ers7

    layout = modules.RobotLayout(modules.LegLayout(max_hidden=gpu.max_hidden))
    spec = rollout.make_spec(layout, ers7.default_io())
    info = device_info()
    rows, plain = [], {}
    for impl in [physics.resolve(x) for x in args.physics.split(",") if x]:
        env = ers7.ERS7Env(init_noise=0.02, timestep=args.timestep, physics=impl)
        physics.announce(impl)
        batch = _batch(pops, gpu.max_hidden)
        unroll = env.unroll
        model = env.mjx_model
        for mode in modes:
            if mode in GRAPH_MODES and (impl != "warp" or jax.devices()[0].platform != "gpu"):
                continue       # Warp's graph capture: CUDA only
            if mode in OPTION_MODES and impl != "warp":
                continue
            env.mjx_model = model
            if mode in GRAPH_MODES:
                env.mjx_model = with_graph_mode(model, GRAPH_MODES[mode])
            if mode in OPTION_MODES:
                name, value = OPTION_MODES[mode]
                env.mjx_model = with_warp_option(model, name, value(env))
            if mode == "rollout-sorted":
                env.mjx_model = sorted_sensor_model(env)
            env.unroll = (1 if unroll is True else True) if mode == "rollout-unroll" else unroll
            env.tick_unroll = 4 if mode == "rollout-ticks4" else 1
            saved = ers7.hold_last_finite      # the hold the env's step traces with
            if mode == "rollout-hold-all":
                ers7.hold_last_finite = hold_all
            try:
                fn, fn_args = _program(mode, env, spec, batch, pops, args.ticks, jax, jnp,
                                       ers7, rollout)
                compile_s, run_s, out = timed(fn, *fn_args, repeats=args.repeats)
            finally:
                ers7.hold_last_finite = saved
            x = jax.tree_util.tree_leaves(out)[0]
            if mode == "rollout":
                plain[impl] = x
            same = (mode.startswith("rollout") and mode != "rollout" and impl in plain
                    and x.shape == plain[impl].shape)
            robot_s = pops * args.ticks / ers7.CONTROL_HZ
            rows.append(dict(physics=impl, mode=mode, unroll=str(env.unroll),
                             tick_unroll=env.tick_unroll, pop=pops,
                             ticks=args.ticks, timestep=args.timestep, compile_s=compile_s - run_s,
                             run_s=run_s, robot_s_per_s=robot_s / run_s,
                             finite=bool(jnp.all(jnp.isfinite(x))),
                             max_abs_diff_vs_rollout=(float(jnp.max(jnp.abs(x - plain[impl])))
                                                      if same else None)))
            print(table([rows[-1]], list(rows[-1])), flush=True)
    ratios = []
    for mode in modes:
        by = {r["physics"]: r for r in rows if r["mode"] == mode}
        if mode in OPTION_MODES:    # Warp-only rows: against jax's plain rollout
            by.update({r["physics"]: r for r in rows
                       if r["mode"] == "rollout" and r["physics"] == "jax"})
        if "jax" in by and "warp" in by:
            ratios.append(dict(mode=mode, jax=by["jax"]["robot_s_per_s"],
                               warp=by["warp"]["robot_s_per_s"],
                               warp_over_jax=by["warp"]["robot_s_per_s"]
                               / by["jax"]["robot_s_per_s"]))
    print(table(rows, list(rows[0])))
    if ratios:
        print("\nwarp / jax robot-s/s (same process, same card):")
        print(table(ratios, list(ratios[0])))
    path = save(args.name, dict(device=info, rows=rows, ratios=ratios))
    print(f"wrote {path}")


def _batch(pops, max_hidden):
    """One generation's assembled robots (index pairing of fresh populations)."""
    import jax

    from neuroevo.evolution import coevolution

    state, _, _ = coevo_state(pops, max_hidden)
    pr = coevolution.pairing(jax.random.PRNGKey(1), state, "index")
    return jax.jit(coevolution.assemble_batch)(state, pr)


def _program(mode, env, spec, batch, pops, ticks, jax, jnp, ers7, rollout):
    """(jitted function, its arguments) of one row."""
    key = jax.random.PRNGKey(1)
    if mode.startswith("rollout"):
        fn = rollout.make_rollout(env, spec, ticks)
        return (lambda b, k: fn(b, k, jnp.float32(0.5)).fitness), (batch, key)
    envb = env.for_batch(pops) if hasattr(env, "for_batch") else env
    home = jnp.asarray(envb.home_ctrl, jnp.float32)
    phase = jnp.linspace(0.0, 2 * jnp.pi, pops, dtype=jnp.float32)

    def setpoint(t, ph):
        return (home + 0.4 * jnp.sin(2 * jnp.pi * 2.2 * t / ers7.CONTROL_HZ + ph
                                     + jnp.arange(12))).astype(jnp.float32)

    def one(k, ph):
        s = envb.reset(k)
        if mode == "step":
            def body(s, t):
                return envb.step(s, setpoint(t, ph)), None
            s, _ = jax.lax.scan(body, s, jnp.arange(ticks))
            return s.data.qpos[0]

        def body(d, t):
            d, _ = envb._substeps(envb.mjx_model, d.replace(ctrl=setpoint(t, ph)))
            return d, None
        d, _ = jax.lax.scan(body, s.data, jnp.arange(ticks))
        return d.qpos[0]

    keys = jax.random.split(key, pops)
    return jax.jit(jax.vmap(one)), (keys, phase)


if __name__ == "__main__":
    main()
