"""The physics step's sim-to-sim gap: the speed protocol of controllers at several steps.

A controller evolved at one physics step (``--timestep``, e.g. the 4 ms of two substeps a
tick) is measured by the speed protocol at the model's 2 ms. This runs the protocol of
each given controller at every step of ``--timesteps`` (the flat scene with only
``opt.timestep`` changed, so 8, 4 or 2 substeps a tick), same trials and seed (by
default the controller's run seed, as the main job's protocol takes it, so that the 2-ms
row is the committed ``speed.json``):

    python benchmarks/bench_timestep.py benchmarks/results/gpu_forecast/gpu2dt4_nodr_s0.json
    python benchmarks/bench_timestep.py CONTROLLER... --timesteps 0.001 0.002 0.004

Prints and saves ``benchmarks/results/timestep_transfer.json`` (``--name``): per
controller and step the mean speed, trials that reached the metre, falls.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from common import add_name_flag, device_info, save, table


def build_parser() -> argparse.ArgumentParser:
    """The command line of this benchmark (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("controllers", type=Path, nargs="+", help="neuroevo-controller/1 JSON")
    ap.add_argument("--timesteps", type=float, nargs="+", default=[0.001, 0.002, 0.004],
                    help="physics steps to measure at, s (default: %(default)s)")
    ap.add_argument("--trials", type=int, default=10,
                    help="speed-protocol trials per controller and step "
                         "(default: %(default)s)")
    ap.add_argument("--seed", type=int, default=None,
                    help="protocol seed (default: the controller's metadata seed, else 0)")
    ap.add_argument("--workers", type=int, default=2,
                    help="speed-protocol threads, results identical (default: %(default)s)")
    add_name_flag(ap, "timestep_transfer")
    return ap


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    from neuroevo.core import export, files
    from neuroevo.simulation import evaluate
    from neuroevo.simulation.envs import ers7

    envs = {dt: ers7.ERS7Env(scene="ers7_scene.xml", timestep=dt) for dt in args.timesteps}
    rows = []
    for path in args.controllers:
        ctrl = export.load_controller(path)
        seed = int(ctrl.metadata.get("seed", 0)) if args.seed is None else args.seed
        name = files.repo_relative(path)
        for dt, env in envs.items():
            r = evaluate.speed_protocol(ctrl, trials=args.trials, seed=seed,
                                        workers=args.workers, mj_model=env.mj_model)
            rows.append(dict(controller=name, timestep=dt,
                             substeps=env.substeps, seed=seed,
                             speed_cm_s=round(r["mean_speed_cm_s"], 2),
                             success=r["n_success"], trials=r["n_trials"], falls=r["falls"]))
            print(table([rows[-1]], list(rows[-1])).splitlines()[-1], flush=True)
    print(table(rows, list(rows[0])))
    save(args.name, {"device": device_info(), "args": {**vars(args), "controllers": [
        r["controller"] for r in rows[::len(envs)]]}, "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
