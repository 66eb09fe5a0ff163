"""Where MuJoCo Warp's physics step spends its time, and what its options cost.

MuJoCo Warp (``mujoco_warp``, the engine behind ``impl='warp'``) stepped directly, with no
JAX and no network: the ERS-7 scene at one batch and physics step (default: the gpu
preset's), every world at the ``home`` keyframe with the home set points (four feet on
the floor). Each variant is a CUDA graph of one ``step``, launched ``--steps`` times:

  default           the buffers and options the project's Warp path uses
                    (:func:`neuroevo.core.physics.put_model_warp`, ``buffer_sizes``:
                    contact sensors match at most a world's contacts)
  maxmatch64        contact sensors matching up to 64 contacts (mujoco_warp's default)
  sorted            the contact sensors' matches sorted by distance (``reduce="mindist"``;
                    the model counts them unsorted, the same "found" value)
  sap-tile          sweep-and-prune broad phase, tile sort (default: all pairs, NXN)
  sap-segmented     sweep-and-prune broad phase, segmented sort
  njmax-half        half the constraint rows per world

With ``--trace`` the default variant's step is also timed stage by stage (mujoco_warp's
``EventTracer``: CUDA events around its ``event_scope`` functions), ms per step.

Per variant: ms per step, physics steps/s and robot-s/s (steps/s x timestep), and the
mean trunk height after the steps (the variants simulate the same robots). Saved to
benchmarks/results/<name>.json (or $BENCH_OUT).

    python benchmarks/warp_profile.py --trace                 # on a GPU
    python benchmarks/warp_profile.py --pops 4 --steps 5      # CPU: seconds
"""
from __future__ import annotations

import argparse
import time

from common import (add_gpu_batch_flags, add_name_flag, device_info, save,
                    sorted_contact_sensors, static_rows, table)

VARIANTS = ("default", "maxmatch64", "sorted", "sap-tile", "sap-segmented", "njmax-half")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_gpu_batch_flags(ap)
    ap.add_argument("--steps", type=int, default=500, help="timed steps (default: %(default)s)")
    ap.add_argument("--scene", default="ers7_obstacles.xml",
                    help="scene in models/ or a path (default: %(default)s)")
    ap.add_argument("--variants", default=",".join(VARIANTS),
                    help=f"comma-separated of {', '.join(VARIANTS)} (default: all)")
    ap.add_argument("--trace", action="store_true",
                    help="time the default step stage by stage (CUDA only)")
    add_name_flag(ap, default="warp_profile")
    return ap


def _flat_trace(trace, prefix="", out=None):
    """{'a/b/c': ms per call (mean)} of an EventTracer trace."""
    out = {} if out is None else out
    for name, (events, sub) in trace.items():
        key = f"{prefix}{name}"
        out[key] = out.get(key, 0.0) + sum(events) / max(1, len(events))
        _flat_trace(sub, key + "/", out)
    return out


def run_variant(variant, mj_model, nworld, steps, trace, wp, mjw, warp_util, np):
    """One variant's row (and its stage trace, ms per step, when ``trace``)."""
    from mujoco.mjx.third_party.mujoco_warp._src import types as wtypes

    from neuroevo.core import physics

    nc, nj = physics.buffer_sizes(mj_model)
    if variant == "sorted":
        mj_model = sorted_contact_sensors(mj_model)
    m = mjw.put_model(mj_model)
    m.opt.warn_overflow = int(m.opt.warn_overflow) & ~physics.iteration_overflow_bits()
    m.opt.contact_sensor_maxmatch = 64 if variant == "maxmatch64" else nc
    if variant == "sap-tile":
        m.opt.broadphase = wtypes.BroadphaseType.SAP_TILE
    if variant == "sap-segmented":
        m.opt.broadphase = wtypes.BroadphaseType.SAP_SEGMENTED
    if variant == "njmax-half":
        nj = nj // 2
    d = mjw.make_data(mj_model, nworld=nworld, naconmax=nworld * nc, njmax=nj)
    key = mj_model.key("home")
    wp.copy(d.qpos, wp.array(np.tile(key.qpos, (nworld, 1)).astype(np.float32)))
    wp.copy(d.ctrl, wp.array(np.tile(key.ctrl, (nworld, 1)).astype(np.float32)))
    mjw.forward(m, d)
    cuda = wp.get_device().is_cuda
    stages = {}
    with warp_util.EventTracer(enabled=trace and cuda) as tracer:
        graph = None
        if cuda:
            with wp.ScopedCapture() as cap:
                mjw.step(m, d)
            graph = cap.graph
        launch = (lambda: wp.capture_launch(graph)) if graph else (lambda: mjw.step(m, d))
        for _ in range(10):
            launch()
        wp.synchronize()
        t0 = time.perf_counter()
        for _ in range(steps):
            launch()
            if trace and cuda:
                wp.synchronize()
                for k, v in _flat_trace(tracer.trace()).items():
                    stages[k] = stages.get(k, 0.0) + v / steps
        wp.synchronize()
        wall = time.perf_counter() - t0
    z = d.qpos.numpy()[:, 2]
    over = int(np.bitwise_or.reduce(d.overflow.numpy().ravel())) if hasattr(d, "overflow") else 0
    row = dict(variant=variant, nworld=nworld, steps=steps, timestep=mj_model.opt.timestep,
               naconmax=nworld * nc, njmax=nj, maxmatch=int(m.opt.contact_sensor_maxmatch),
               broadphase=int(m.opt.broadphase), ms_per_step=1e3 * wall / steps,
               physics_steps_per_s=nworld * steps / wall,
               robot_s_per_s=nworld * steps * mj_model.opt.timestep / wall,
               traced=bool(trace and cuda), mean_trunk_z=float(np.mean(z)),
               finite=bool(np.all(np.isfinite(z))), overflow_bits=over)
    return row, stages


def main(argv=None):
    from neuroevo.run import config

    ap = build_parser()
    args = ap.parse_args(argv)
    variants = [v for v in args.variants.split(",") if v]
    bad = [v for v in variants if v not in VARIANTS]
    if bad:
        ap.error(f"--variants {bad}: allowed {VARIANTS}")
    nworld = args.pops or static_rows(config.from_preset("gpu"))

    import numpy as np
    import warp as wp

    import mujoco.mjx.third_party.mujoco_warp as mjw
    from mujoco.mjx.third_party.mujoco_warp._src import warp_util
    from neuroevo.simulation.envs import ers7

    env = ers7.ERS7Env(scene=args.scene, init_noise=0.0, timestep=args.timestep, physics="jax")
    mj_model = env.mj_model
    info = device_info()
    info["warp_device"] = str(wp.get_device())
    rows, stages = [], {}
    for v in variants:
        row, st = run_variant(v, mj_model, nworld, args.steps, False, wp, mjw, warp_util, np)
        rows.append(row)
        print(table([row], list(row)), flush=True)
    if args.trace and "default" in variants:
        row, stages = run_variant("default", mj_model, nworld, args.steps, True, wp, mjw,
                                  warp_util, np)
        rows.append(row)
        print(table([row], list(row)), flush=True)
        print("\nms per step, stage by stage (nested stages after their parent):")
        for k, v in stages.items():
            print(f"  {v:8.4f}  {k}")
    print(table(rows, list(rows[0])))
    path = save(args.name, dict(device=info, args=vars(args), rows=rows, stages_ms=stages))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
