"""The speed measure of every study: :func:`speed_summary`, the project's speed protocol
(:func:`neuroevo.simulation.evaluate.speed_protocol`: C MuJoCo, flat scene, flying start of 3 s,
time for one metre, ``trials`` runs with U(-0.05, 0.05) rad joint noise) without the
per-trial detail, and :func:`_pct` (the relative change of a speed)."""
from __future__ import annotations

import time

import numpy as np

from neuroevo.simulation import evaluate


def speed_summary(ctrl, trials: int = 10, seed: int = 0, **protocol) -> dict:
    """:func:`evaluate.speed_protocol` without the per-trial detail (JSON-ready).

    Keys: mean / std / top / mean_all speed (cm/s), speeds, n_success, n_trials, falls,
    timeouts, lateral_drift_cm_per_m, lateral_signed_cm_per_m (mean signed lateral
    deviation at 1 m, left positive), wall_s.
    """
    t0 = time.perf_counter()
    r = evaluate.speed_protocol(ctrl, trials=trials, seed=seed, **protocol)
    lat = [t["lateral_cm"] for t in r["trials"] if t["success"]]
    dist = r["protocol"]["distance_m"]
    s = {k: r[k] for k in ("mean_speed_cm_s", "std_speed_cm_s", "top_speed_cm_s",
                           "mean_speed_all_cm_s", "speeds", "n_success", "n_trials", "falls",
                           "timeouts", "lateral_drift_cm_per_m")}
    s["lateral_signed_cm_per_m"] = float(np.mean(lat)) / dist if lat else None
    s["wall_s"] = time.perf_counter() - t0
    return s


def _pct(new: float, ref: float):
    return None if not ref else 100.0 * (new / ref - 1.0)

