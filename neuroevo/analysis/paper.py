"""The paper's analysis (section 3) in one call: :func:`analyze` runs every study of
:mod:`neuroevo.analysis` on a controller, draws the figures and returns a JSON-ready dict
(``experiments/analyze.py``); :data:`PAPER` the numbers it is compared with."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from neuroevo.analysis.gait import duty_factor, heading_drift
from neuroevo.analysis.speed import speed_summary
from neuroevo.analysis.sweeps import frequency_sweep, input_lesions, lesion_study, posture_sweep
from neuroevo.analysis.transforms import DEFAULT_LESIONS, cpg_ring
from neuroevo.core import controller, export
from neuroevo.core.files import jsonable, repo_relative
from neuroevo.simulation import evaluate


#: Paper section 3, the numbers reproduced (docs/reproduction.md).
PAPER = {"speed_after_evolution_cm_s": 39.56, "speed_after_tuning_cm_s": 45.95,
         "top_speed_after_tuning_cm_s": 47.34, "duty_factor": 0.58, "duty_factor_std": 0.2,
         "hind_M2_gain_pct": 11.8, "best_freq_hz": 1.8, "initial_freq_hz": 2.2,
         "sensors_used": 1, "feedback_weight_range": (-0.08, 0.08)}


def _fig_signals(c, out_dir: Path, seconds=6.0, seed=0):
    """Paper Fig. 2 bottom (connector outputs) and Fig. 3 (RF M1 set point vs S1)."""
    from neuroevo.analysis import plots

    r = evaluate.run_controller(c, seconds=seconds, record=True, seed=seed)
    names = list(c.names)
    figs = {}
    conn = [n for n, is_c in zip(names, c.roles.connector) if is_c]
    if conn and r.activation is not None and len(r.activation):
        k0 = int(round(3.0 / r.control_dt))
        k1 = k0 + int(round(1.5 / r.control_dt))
        sig = np.tanh(r.activation[k0:k1, [names.index(n) for n in conn]])
        figs["connectors"] = str(plots.connector_signals(
            r.t[1 + k0:1 + k0 + len(sig)], sig, conn, out_dir / "connectors.png",
            title="connector neuron outputs (paper Fig. 2, bottom)"))
        if "RF_j1" in c.actuators and "RF_j1_pos" in c.sensors:
            ko = c.actuators.index("RF_j1")
            ki = c.sensors.index("RF_j1_pos")
            n = min(len(sig), int(round(1.5 / r.control_dt)))
            figs["m1_vs_s1"] = str(plots.setpoint_vs_sensor(
                r.t[1 + k0:1 + k0 + n], r.ctrl[k0:k0 + n, ko], r.sensors[k0:k0 + n, ki],
                out_dir / "rf_m1_s1.png", title="right fore leg: M1 set point and S1 "
                                                 "(paper Fig. 3)"))
    return figs


def analyze(ctrl, out_dir, trials: int = 10, sweep_trials: int = 10,
            posture_trials: int = 5, seed: int = 0, freqs=None,
            posture_deltas: Iterable[float] = (-0.2, -0.1, 0.0, 0.1, 0.2),
            lesions: Sequence = DEFAULT_LESIONS, skip: Sequence[str] = (),
            protocol: Mapping | None = None, log=print) -> dict:
    """Run every analysis of this module on ``ctrl``; figures go to ``out_dir``.

    Returns a JSON-ready dict with keys ``speed``, ``duty_factor``, ``lesions``,
    ``inputs``, ``frequency``, ``posture``, ``heading``, ``figures``, ``feedback_weights``,
    ``controller``, ``wall_s``. ``skip``: names of sections to leave out (``duty_factor``,
    ``lesions``, ``inputs``, ``frequency``, ``posture``, ``heading``, ``signals``).
    ``protocol``: extra speed-protocol keywords for every speed measured.
    """
    protocol = dict(protocol or {})
    t0 = time.perf_counter()
    c = export.as_controller(ctrl)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    log = log or (lambda *a, **k: None)
    ring = cpg_ring(c)
    res = _controller_summary(c, ring)
    log(f"[analyze] {c.source}: speed protocol ({trials} trials)")
    res["speed"] = base = speed_summary(c, trials, seed, **protocol)
    log(f"  {base['mean_speed_cm_s']:.2f} cm/s (top {base['top_speed_cm_s']:.2f}), "
        f"{base['n_success']}/{trials} ok, drift {base['lateral_drift_cm_per_m']}")
    figs = {}
    if "duty_factor" not in skip:
        log("[analyze] duty factor")
        res["duty_factor"] = duty_factor(c, seed=seed, plot_path=out_dir / "gait.png")
        figs["gait"] = res["duty_factor"].get("plot")
        log(f"  beta = {res['duty_factor']['duty_factor']}")
    res.update(_lesion_studies(c, lesions, trials, seed, base, protocol, skip, log))
    if "frequency" not in skip and ring is not None:
        log("[analyze] frequency sweep")
        res["frequency"] = frequency_sweep(c, freqs, sweep_trials, seed,
                                           plot_path=out_dir / "frequency.png",
                                           protocol=protocol)
        figs["frequency"] = res["frequency"].get("plot")
        log(f"  best {res['frequency']['best_freq_hz']} Hz")
    if "posture" not in skip:
        log("[analyze] posture sweep")
        res["posture"] = posture_sweep(c, deltas=posture_deltas, trials=posture_trials,
                                       seed=seed, plot_path=out_dir / "posture.png",
                                       protocol=protocol)
        figs["posture"] = res["posture"].get("plot")
    if "heading" not in skip:
        log("[analyze] heading drift")
        res["heading"] = heading_drift(c, seed=seed, protocol=base,
                                       trials=min(4, max(1, trials)))
        log(f"  {res['heading']['heading_drift_deg_per_m']} deg/m")
    if "signals" not in skip:
        figs.update(_fig_signals(c, out_dir, seed=seed))
    res["figures"] = {k: v for k, v in figs.items() if v}
    res["wall_s"] = time.perf_counter() - t0
    return jsonable(res)


def _lesion_studies(c, lesions, trials, seed, base, protocol, skip, log) -> dict:
    """The ``lesions`` (outputs) and ``inputs`` (sensors) parts of :func:`analyze`, those
    not in ``skip``; ``base``: the intact controller's speed summary."""
    res = {}
    if "lesions" not in skip:
        log("[analyze] output lesions")
        res["lesions"] = lesion_study(c, lesions, trials=trials, seed=seed, baseline=base,
                                      protocol=protocol)
        log(f"  hind M2 gain {res['lesions'].get('hind_M2_gain_pct')}")
    if "inputs" not in skip:
        log("[analyze] input lesions")
        res["inputs"] = input_lesions(c, trials=trials, seed=seed, baseline=base,
                                      protocol=protocol)
        log(f"  sensors that matter: {res['inputs']['matters']}")
    return res


def _controller_summary(c, ring) -> dict:
    """The ``controller`` part of :func:`analyze` (source, sizes, metadata, CPG frequency)
    and the connector -> CPG ``feedback_weights``."""
    ends = [(c.names[f], c.names[t], w) for f, t, w in controller.synapses(c)]
    return {"controller": {"source": repo_relative(c.source), "n_neurons": c.n,
                           "n_synapses": c.n_synapses, "metadata": c.metadata,
                           "cpg_freq_hz": None if ring is None else ring[3]},
            "feedback_weights": {f"{fn}->{tn}": w for fn, tn, w in ends
                                 if fn.endswith("_C") and tn.startswith("CPG")}}
