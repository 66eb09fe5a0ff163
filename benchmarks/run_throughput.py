#!/usr/bin/env python3
"""An evolution run's simulated robot-seconds per second against bench_rollout.py.

The throughput target of the evolution issue: during the gpu preset's run (compilation
excluded), the live teams' robot-seconds per second are >= 70 % of ``bench_rollout.py``
at the same batch, scene and timestep, measured in the same device session::

    python benchmarks/run_throughput.py RUN_DIR BENCH_JSON [BENCH_JSON ...]
    # e.g. runs/gpu_session/gpu_run benchmarks/results/rollout_gpu_evo_batch.json

From the run's ``log.jsonl``: per generation ``rollout_rows`` (live rows: teams of live
slots x K starts, plus the confirmation rows) x ``episode_s`` over ``sim_seconds`` (the
generation's device program: pairing, assembly, rollout, selection). A generation that
compiled (the first of each process: a resumed run compiles again) is recognised by its
time, over ``COMPILE_FACTOR`` x the median, and left out, as is any generation slowed as
much by something else (another job on the machine); the ones left out are printed
("compiled").
Also the static rows' throughput (every row the program simulates, live or not) and the
live share. Each bench file's row at ``pop`` = the run's static rows is the reference.
"""
from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

from common import static_rows   # also puts the repository on sys.path

COMPILE_FACTOR = 3.0


def run_throughput(rows: list[dict], episode_s: float, static: int) -> dict:
    """Throughput of the generations that did not compile (see the module doc)."""
    if not rows:
        raise ValueError("the run's log.jsonl has no generations")
    med = statistics.median(r["sim_seconds"] for r in rows)
    kept = [r for r in rows if r["sim_seconds"] <= COMPILE_FACTOR * med]
    t = sum(r["sim_seconds"] for r in kept)
    live = sum(r["rollout_rows"] for r in kept)
    return {"generations": len(rows), "counted": len(kept),
            "compile_generations": [r["generation"] for r in rows if r not in kept],
            "counted_sim_seconds": t, "static_rows": static,
            "live_robot_s_per_s": live * episode_s / t,
            "static_robot_s_per_s": len(kept) * static * episode_s / t,
            "live_share": live / (len(kept) * static)}


def model_timestep(scene) -> float:
    """The physics step of a scene's model file (what a run without ``timestep`` steps)."""
    import mujoco

    from neuroevo.simulation.envs import ers7
    return float(mujoco.MjModel.from_xml_path(str(ers7.resolve_model_path(scene))).opt.timestep)


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir", type=Path,
                    help="run folder with config.yaml and log.jsonl (read only)")
    ap.add_argument("bench", type=Path, nargs="*", help="bench_rollout.py result JSON")
    return ap


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    from neuroevo.run import config

    cfg = config.load_config(args.run_dir / "config.yaml")
    dt = cfg.timestep or model_timestep(cfg.scene)
    rows = [json.loads(x) for x in (args.run_dir / "log.jsonl").read_text().splitlines()]
    r = run_throughput(rows, cfg.episode_s, static_rows(cfg))
    print(f"{args.run_dir}: {r['counted']} of {r['generations']} generations counted "
          f"(compiled: {r['compile_generations']}), {r['counted_sim_seconds']:.1f} s; "
          f"live {r['live_robot_s_per_s']:.0f} robot-s/s, static "
          f"{r['static_robot_s_per_s']:.0f}, live share {r['live_share']:.3f}")
    for path in args.bench:
        d = json.loads(path.read_text())
        for b in d["rows"]:
            if b["pop"] != r["static_rows"]:
                continue
            if abs(b["timestep"] - dt) > 1e-12:   # not the run's physics step
                print(f"  {path.name}: row at timestep {b['timestep']} s left out "
                      f"(the run's: {dt} s)")
                continue
            print(f"  vs {path.name} ({d['device'].get('device_kind')}, physics "
                  f"{b.get('physics', 'jax')}, randomization "
                  f"{b.get('randomization', 'none')}, {b['robot_s_per_s']:.0f} robot-s/s): "
                  f"live {r['live_robot_s_per_s'] / b['robot_s_per_s']:.3f}, static "
                  f"{r['static_robot_s_per_s'] / b['robot_s_per_s']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
