"""GPU batch fill: the share of a generation's rollout rows that are live teams.

The MJX generation program has a static shape: every island simulates 3 x slots team
rows x K starts whether the slots are alive or not. How many are alive is a property of
ENS3's population dynamics, not of the physics backend, so it is measured here on the C
backend (which skips dead rows) with 0.2-s episodes, for the ``gpu`` preset and the
sizings given with ``--variant NAME=islands,slots,mean_size``:

    python benchmarks/bench_fill.py --generations 10
    python benchmarks/bench_fill.py --variant old=16,170,56 --variant new=24,112,56

Prints and saves ``benchmarks/results/bench_fill.json``: per generation the live rows,
the static rows and their ratio, and the mean population sizes per island.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile

from common import device_info, save, table


def fill(overrides: dict, generations: int) -> dict:
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    from neuroevo import config, engine

    with tempfile.TemporaryDirectory() as d:
        cfg = config.from_preset("gpu", run_dir=d, backend="cmujoco", episode_s=0.2,
                                 progress=False, generations=generations, **overrides)
        exp = engine.Experiment(cfg)
        state = exp.initial_state()
        # every island's team rows x K starts, plus the confirmation's Kc rows (live
        # rows count both)
        static = cfg.islands * 3 * cfg.slots * cfg.starts + cfg.confirm_starts
        rows = []
        for g in range(generations):
            state, m = exp.generation(state, g)
            rows.append({"generation": g, "live_rows": m["rollout_rows"],
                         "static_rows": static,
                         "live_share": m["rollout_rows"] / static,
                         **{f"{p}_size_per_island": m[f"{p}_size"] / cfg.islands
                            for p in ("fore", "hind", "coord")}})
    return {"islands": cfg.islands, "slots": cfg.slots, "mean_size": cfg.mean_size,
            "rows": rows}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--generations", type=int, default=10)
    ap.add_argument("--variant", action="append", default=[],
                    help="NAME=islands,slots,mean_size (default: the gpu preset and 16,170,56)")
    args = ap.parse_args(argv)
    variants = {"gpu preset": {}}
    for v in args.variant or ["16x170=16,170,56"]:
        name, vals = v.split("=")
        i, s, n = vals.split(",")
        variants[name] = dict(islands=int(i), slots=int(s), mean_size=float(n),
                              initial_size=int(float(n)))
    out = {name: fill(ov, args.generations) for name, ov in variants.items()}
    for name, r in out.items():
        print(f"{name}: {r['islands']} islands x {r['slots']} slots, mean size {r['mean_size']}")
        print(table(r["rows"], ["generation", "live_rows", "static_rows", "live_share",
                                "fore_size_per_island", "hind_size_per_island",
                                "coord_size_per_island"]))
    print("saved", save("bench_fill", {"device": device_info(), "args": vars(args),
                                       "results": out,
                                       "command": " ".join(["python benchmarks/bench_fill.py", *sys.argv[1:]])}))


if __name__ == "__main__":
    main()
