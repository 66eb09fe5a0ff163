"""Studies of the analysis: the speed protocol (:func:`speed_summary`) of a controller and
of transformed copies of it (:mod:`neuroevo.analysis.transforms`).

* :func:`lesion_study` -- output lesions (paper: the hind legs' sideways M2 movement
  adds 11.8 % speed).
* :func:`input_lesions` -- which sensors the controller uses (paper: only one sensor
  input mattered).
* :func:`frequency_sweep` -- speed against the CPG frequency (paper: 1.8 Hz beat the
  initial 2.2 Hz).
* :func:`posture_sweep` -- speed against output bias shifts (leg posture).
"""
from __future__ import annotations

from typing import Iterable, Mapping, Sequence

import numpy as np

from neuroevo.analysis.speed import _pct, speed_summary
from neuroevo.analysis.transforms import (DEFAULT_LESIONS, cpg_ring, input_neurons,
                                          resolve_outputs, with_cpg_frequency,
                                          with_input_lesion, with_lesion, with_posture)


def lesion_study(ctrl, lesions: Sequence = DEFAULT_LESIONS, trials: int = 10,
                 seed: int = 0, mode: str = "neuron", baseline: dict | None = None,
                 protocol: Mapping | None = None) -> dict:
    """Speed protocol of the intact controller and of each lesion.

    lesions: output groups / names (each entry one lesion; a list entry lesions several).
    For each: the summary, ``change_pct = 100 (v_lesion / v_intact - 1)`` and
    ``gain_pct = 100 (v_intact / v_lesion - 1)`` -- the speed the lesioned part adds,
    the paper's sense ("the sideways movement [of the hind legs] resulted in a gain of
    speed of 11.8 %"). Speeds are ``mean_speed_cm_s`` (mean over successful trials;
    falls and timeouts are listed). ``protocol``: extra speed-protocol keywords (all
    study functions take it, e.g. ``{"timeout_s": 5}``).
    """
    protocol = dict(protocol or {})
    base = baseline or speed_summary(ctrl, trials, seed, **protocol)
    v0 = base["mean_speed_cm_s"]
    out = {"baseline": base, "mode": mode, "lesions": {}}
    for les in lesions:
        key = les if isinstance(les, str) else "+".join(les)
        names = resolve_outputs(ctrl, les)
        s = speed_summary(with_lesion(ctrl, names, mode), trials, seed, **protocol)
        v = s["mean_speed_cm_s"]
        out["lesions"][key] = {"outputs": names, **s, "change_pct": _pct(v, v0),
                               "gain_pct": _pct(v0, v) if v > 0 else None}
    if "hind_M2" in out["lesions"]:
        out["hind_M2_gain_pct"] = out["lesions"]["hind_M2"]["gain_pct"]
    return out


def input_lesions(ctrl, trials: int = 10, seed: int = 0, threshold_pct: float = 5.0,
                  baseline: dict | None = None, include_all: bool = True,
                  protocol: Mapping | None = None) -> dict:
    """Which sensors the controller uses: one lesion per input (:func:`with_input_lesion`).

    Inputs without outgoing synapses are "unconnected" (change 0, not simulated). A
    sensor *matters* when its lesion changes the mean speed by at least
    ``threshold_pct`` % or adds falls / failed trials. ``include_all`` also lesions all
    inputs at once (the open-loop controller). The paper: only one sensor (hind legs)
    was used.
    """
    protocol = dict(protocol or {})
    base = baseline or speed_summary(ctrl, trials, seed, **protocol)
    v0 = base["mean_speed_cm_s"]
    info = input_neurons(ctrl)
    per = {}
    for sensor, (nid, name, targets) in info.items():
        if not targets:
            per[sensor] = {"neuron": name, "targets": [], "connected": False,
                           "change_pct": 0.0, "matters": False}
            continue
        s = speed_summary(with_input_lesion(ctrl, [sensor]), trials, seed, **protocol)
        ch = _pct(s["mean_speed_cm_s"], v0)
        matters = bool((ch is not None and abs(ch) >= threshold_pct)
                       or s["falls"] > base["falls"] or s["n_success"] < base["n_success"])
        per[sensor] = {"neuron": name, "targets": targets, "connected": True, **s,
                       "change_pct": ch, "matters": matters}
    out = {"baseline": base, "per_sensor": per, "threshold_pct": threshold_pct,
           "connected": [k for k, v in per.items() if v["connected"]],
           "matters": [k for k, v in per.items() if v["matters"]]}
    out["n_matter"] = len(out["matters"])
    if include_all and out["connected"]:
        s = speed_summary(with_input_lesion(ctrl, out["connected"]), trials, seed,
                          **protocol)
        out["all_inputs_lesioned"] = {**s, "change_pct": _pct(s["mean_speed_cm_s"], v0)}
    return out


def frequency_sweep(ctrl, freqs: Iterable[float] | None = None, trials: int = 10,
                    seed: int = 0, alpha: float | None = None, plot_path=None,
                    protocol: Mapping | None = None) -> dict:
    """Speed (speed protocol) against CPG frequency.

    freqs: Hz, default 1.4, 1.6, ..., 2.6 (contains the paper's 1.8 and 2.2 Hz), extended
    in 0.2 Hz steps to 0.2 Hz above the controller's own frequency, plus that frequency.
    The controller's own frequency is marked in the plot. Returns the grid, the summaries,
    ``stride_cm`` (mean speed / CPG frequency: body travel per cycle, cm),
    ``best_freq_hz`` and ``speed_1.8_cm_s`` / ``speed_2.2_cm_s`` where on the grid.
    """
    from neuroevo.analysis import plots

    ring = cpg_ring(ctrl)
    if freqs is None:
        own = None if ring is None or ring[3] is None else float(ring[3])
        top = max(2.6, (own or 0.0) + 0.2)
        freqs = np.round(np.arange(1.4, top + 1e-6, 0.2), 3)
        if own is not None and not np.isclose(freqs, own, atol=0.02).any():
            freqs = np.sort(np.r_[freqs, round(own, 2)])
    freqs = np.asarray(list(freqs), np.float64)
    protocol = dict(protocol or {})
    rows = []
    for f in freqs:
        s = speed_summary(with_cpg_frequency(ctrl, float(f), alpha), trials, seed,
                          **protocol)
        # stride: body travel per CPG cycle (paper Fig. 3: longer steps at low f)
        rows.append({"freq_hz": float(f), **s, "stride_cm": s["mean_speed_cm_s"] / float(f)})
    v = np.array([r["mean_speed_cm_s"] for r in rows])
    out = {"freq_hz": [float(f) for f in freqs], "mean_speed_cm_s": v.tolist(),
           "stride_cm": [r["stride_cm"] for r in rows],
           "top_speed_cm_s": [r["top_speed_cm_s"] for r in rows], "points": rows,
           "best_freq_hz": float(freqs[int(np.argmax(v))]),
           "best_speed_cm_s": float(v.max()),
           "controller_freq_hz": None if ring is None else ring[3], "trials": trials}
    for f in (1.8, 2.2):
        k = np.flatnonzero(np.isclose(freqs, f))
        if len(k):
            out[f"speed_{f}_cm_s"] = float(v[k[0]])
    if plot_path is not None:
        plots.sweep(freqs, v, plot_path, "CPG frequency (Hz)",
                    title="speed vs CPG frequency (speed protocol)",
                    mark=out["controller_freq_hz"])
        out["plot"] = str(plot_path)
    return out


def posture_sweep(ctrl, groups: Sequence[str] = ("fore_J1", "fore_J3", "hind_J1",
                                                 "hind_J3"),
                  deltas: Iterable[float] = (-0.2, -0.1, 0.0, 0.1, 0.2),
                  trials: int = 5, seed: int = 0, plot_path=None,
                  protocol: Mapping | None = None) -> dict:
    """Speed against a bias shift of each output group (one group at a time; the
    unshifted point is simulated once and shared)."""
    deltas = [float(x) for x in deltas]
    protocol = dict(protocol or {})
    out = {"groups": list(groups), "deltas": deltas, "trials": trials, "sweeps": {}}
    zero = None
    for g in groups:
        rows = []
        for dl in deltas:
            if dl == 0.0:
                s = zero = zero or speed_summary(ctrl, trials, seed, **protocol)
            else:
                s = speed_summary(with_posture(ctrl, {g: dl}), trials, seed, **protocol)
            rows.append({"delta": dl, **s})
        v = [r["mean_speed_cm_s"] for r in rows]
        out["sweeps"][g] = {"mean_speed_cm_s": v, "points": rows,
                            "best_delta": deltas[int(np.argmax(v))],
                            "best_speed_cm_s": float(max(v))}
    if plot_path is not None:
        from neuroevo.analysis import plots
        plots.speed_curves(deltas, {g: out["sweeps"][g]["mean_speed_cm_s"] for g in groups},
                    plot_path, "output bias shift (activation units)",
                    "speed vs posture (speed protocol)")
        out["plot"] = str(plot_path)
    return out

