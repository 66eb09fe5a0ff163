"""GPU batch fill: the share of a generation's rollout rows that are live teams.

The MJX generation program has a static shape: every island simulates 3 x slots team
rows x K starts whether the slots are alive or not. How many are alive is a property of
ENS3's population dynamics, not of the physics backend, so it is measured here on the C
backend (which skips dead rows), for the ``gpu`` preset and the sizings given with
``--variant NAME=islands,slots,mean_size``:

    python benchmarks/bench_fill.py --generations 10
    python benchmarks/bench_fill.py --variant old=16,170,56 --variant new=24,112,56
    python benchmarks/bench_fill.py --episode-s 4 --variant 2x96=2,96,56

The population sizes follow the fitness values, so the episode matters: the default
0.2-s episodes (seconds a generation) overestimate the preset's 4-s runs (24 x 112:
0.81-0.85 live here, 0.66-0.76 in the 4-s run of benchmarks/RESULTS.md, "All 24 islands
of the gpu preset on C MuJoCo"); ``--episode-s 4`` measures what the preset runs, at
minutes a generation for its 24 islands on 2 cores.

Prints and saves ``benchmarks/results/bench_fill.json``: per generation the live rows,
the static rows and their ratio, and the mean population sizes per island.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile

from common import device_info, save, static_rows, table


def fill(overrides: dict, generations: int, episode_s: float = 0.2) -> dict:
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    from neuroevo.run import config
    from neuroevo.run import engine

    with tempfile.TemporaryDirectory() as d:
        cfg = config.from_preset("gpu", run_dir=d, backend="cmujoco", episode_s=episode_s,
                                 progress=False, generations=generations, **overrides)
        exp = engine.Experiment(cfg)
        state = exp.initial_state()
        static = static_rows(cfg)   # live rows count the confirmation's rows too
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


def build_parser() -> argparse.ArgumentParser:
    """The command line of this benchmark (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--generations", type=int, default=10,
                    help="generations of every sizing (default: %(default)s)")
    ap.add_argument("--episode-s", type=float, default=0.2,
                    help="episode, s (0.2: fast, overestimates the fill; the preset's: 4) "
                         "(default: %(default)s)")
    ap.add_argument("--variant", action="append", default=[], metavar="NAME=I,S,N",
                    help="a sizing besides the gpu preset: NAME=islands,slots,mean_size, "
                         "repeatable (default: 16x170=16,170,56)")
    return ap


def main(argv=None):
    ap = build_parser()
    args = ap.parse_args(argv)
    variants = {"gpu preset": {}}
    for v in args.variant or ["16x170=16,170,56"]:
        name, vals = v.split("=")
        i, s, n = vals.split(",")
        variants[name] = dict(islands=int(i), slots=int(s), mean_size=float(n),
                              initial_size=int(float(n)))
    out = {name: fill(ov, args.generations, args.episode_s) for name, ov in variants.items()}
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
