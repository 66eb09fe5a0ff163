"""Do the committed results still walk as their files say? Reruns the speed protocol of
every result controller of experiments/results/ (the README table's rows) on this
checkout's code, with the trials and seed of its committed speed file, and prints, per
file, the committed and the new mean speed and whether the ten trials are identical bit
for bit. Exits 1 if a mean differs by more than 1e-6 cm/s (files made with another MuJoCo
version may differ in the last digits of a trial).

Usage: ``python benchmarks/recheck_speeds.py``  (about 15 s on 2 cores)
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from neuroevo.run import report  # noqa: E402
from neuroevo.simulation import evaluate  # noqa: E402


def main() -> int:
    bad = 0
    for p in report._result_files(ROOT):
        name = p.relative_to(ROOT).as_posix()
        got = report._speed_of(p, ROOT)
        if got is None:
            print(f"{name}: no speed file")
            continue
        d, src = got
        pr = d.get("protocol", {})
        if pr.get("command_delay_ticks") or pr.get("sensor_delay_ticks"):
            print(f"{name}: measured with delays, not rechecked")
            continue
        r = evaluate.speed_protocol(str(p), trials=pr.get("trials", d.get("n_trials", 10)),
                                    seed=pr.get("seed", 0))
        same = "speeds" in d and r["speeds"] == d["speeds"]
        ok = abs(r["mean_speed_cm_s"] - d["mean_speed_cm_s"]) <= 1e-6
        bad += not ok
        print(f"{name} ({src}): committed {d['mean_speed_cm_s']:.6f}, now "
              f"{r['mean_speed_cm_s']:.6f} cm/s; trials bit-identical: {same}"
              f"{'' if ok else '  DIFFERS'}", flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
