"""The paper's analysis of the evolved controller (section 3), on exported controllers.

Every function takes a controller (:class:`neuroevo.export.Controller`, a controller
dict or a JSON path); every speed is the project's speed protocol
(:func:`neuroevo.evaluate.speed_protocol`: C MuJoCo, flat scene, flying start of 3 s,
time for one metre, ``trials`` runs with U(-0.05, 0.05) rad joint noise), summarised by
:func:`speed_summary`. Controller transforms return new controller dicts (valid
``neuroevo-controller/1``) and never modify their input.

* :func:`duty_factor` -- per-leg fraction of each stride with ground contact (paper:
  beta = 0.58 +- 0.2 for all legs) and a gait diagram.
* :func:`with_lesion`, :func:`lesion_study` -- outputs held at their resting set point
  (paper: the hind legs' sideways M2 movement adds 11.8 % speed).
* :func:`with_input_lesion`, :func:`input_lesions` -- which sensors the controller uses
  (paper: only one sensor input mattered).
* :func:`with_cpg_frequency`, :func:`frequency_sweep` -- the CPG ring rebuilt at other
  frequencies (paper: 1.8 Hz beat the initial 2.2 Hz).
* :func:`with_posture`, :func:`posture_sweep` -- output biases shifted (leg posture).
* :func:`heading_drift` -- how straight it walks (the paper equalised the legs' signals
  by hand).
* :func:`robustness` -- speed under single-parameter model changes, latency and random
  models of the domain-randomisation distribution; speed and stride vs CPG frequency on
  the nominal and the random models (issue 12, ``experiments/analyze.py --robustness``).
* :func:`analyze` -- all of the above, figures and a JSON-ready dict
  (``experiments/analyze.py``).

Neuron names follow ``modules.RobotLayout.names``: ``{leg}_S1..S3`` inputs,
``{leg}_M1..M3`` outputs, ``{leg}_C`` connectors, ``CPG5..CPG8`` the ring.
"""
from __future__ import annotations

import copy
import math
import re
import time
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from neuroevo import cpg, evaluate, export
from neuroevo.envs import ers7

__all__ = [
    "OUTPUT_GROUPS", "speed_summary", "resolve_outputs", "duty_factor", "with_lesion",
    "lesion_study", "with_input_lesion", "input_lesions", "with_cpg_frequency",
    "frequency_sweep", "with_posture", "posture_sweep", "heading_drift", "analyze",
    "PLAUSIBLE", "robustness_grid", "variant_model", "robustness", "format_robustness",
]

LEGS = ers7.LEGS
FORE, HIND = ("LF", "RF"), ("LH", "RH")

#: Output groups by leg kind and joint (M1 fore/aft = J1, M2 sideways = J2, M3 knee = J3).
OUTPUT_GROUPS = {f"{kind}_M{k}": tuple(f"{leg}_M{k}" for leg in legs)
                 for kind, legs in (("fore", FORE), ("hind", HIND)) for k in (1, 2, 3)}
OUTPUT_GROUPS.update({f"all_M{k}": tuple(f"{leg}_M{k}" for leg in LEGS) for k in (1, 2, 3)})

#: Lesion sets of :func:`lesion_study` (the paper's experiment first).
DEFAULT_LESIONS = ("hind_M2", "fore_M2", "all_M2", "fore_M1", "hind_M1", "fore_M3",
                   "hind_M3")

#: Paper section 3, the numbers reproduced (docs/reproduction.md).
PAPER = {"speed_after_evolution_cm_s": 39.56, "speed_after_tuning_cm_s": 45.95,
         "top_speed_after_tuning_cm_s": 47.34, "duty_factor": 0.58, "duty_factor_std": 0.2,
         "hind_M2_gain_pct": 11.8, "best_freq_hz": 1.8, "initial_freq_hz": 2.2,
         "sensors_used": 1, "feedback_weight_range": (-0.08, 0.08)}


# ======================================================================================
# Helpers
# ======================================================================================

def _raw(ctrl) -> dict:
    return copy.deepcopy(export.as_controller(ctrl).raw)


def _finish(d: dict, note: Mapping) -> dict:
    """Validate, and record what was done in the metadata (``analysis`` list)."""
    meta = dict(d.get("metadata", {}))
    meta["analysis"] = list(meta.get("analysis", [])) + [dict(note)]
    d["metadata"] = export._jsonable(meta)
    export.controller_from_dict(d, source="analysis")
    return d


def _neuron_ids(d: dict) -> dict:
    return {n["name"]: n["id"] for n in d["neurons"]}


def resolve_outputs(ctrl, outputs) -> list[str]:
    """Output neuron names for names / actuator names / group names.

    Accepts neuron names (``"LH_M2"``), actuator names (``"LH_j2"``), groups of
    :data:`OUTPUT_GROUPS` (``"hind_M2"``; ``"hind_J2"`` is the same) or a single string.
    """
    d = export.as_controller(ctrl).raw
    if isinstance(outputs, str):
        outputs = [outputs]
    by_act = {o["actuator"]: d["neurons"][o["neuron"]]["name"] for o in d["outputs"]}
    out_names = set(by_act.values())
    res = []
    for s in outputs:
        g = re.sub(r"_J(\d)$", r"_M\1", s)
        if g in OUTPUT_GROUPS:
            names = OUTPUT_GROUPS[g]
        elif s in by_act:
            names = (by_act[s],)
        elif s in out_names:
            names = (s,)
        else:
            raise ValueError(f"unknown output {s!r}: use an output neuron name "
                             f"({sorted(out_names)[:3]}...), an actuator name or a group "
                             f"{sorted(OUTPUT_GROUPS)}")
        for nm in names:
            if nm not in out_names:
                raise ValueError(f"group {s!r}: output neuron {nm!r} not in the controller")
            if nm not in res:
                res.append(nm)
    return res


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
    keys = ("mean_speed_cm_s", "std_speed_cm_s", "top_speed_cm_s", "mean_speed_all_cm_s",
            "speeds", "n_success", "n_trials", "falls", "timeouts",
            "lateral_drift_cm_per_m")
    s = {k: r[k] for k in keys}
    s["lateral_signed_cm_per_m"] = float(np.mean(lat)) / dist if lat else None
    s["wall_s"] = time.perf_counter() - t0
    return s


def _pct(new: float, ref: float):
    return None if not ref else 100.0 * (new / ref - 1.0)


# ======================================================================================
# Duty factor
# ======================================================================================

def _close_gaps(on: np.ndarray, max_gap: int) -> np.ndarray:
    """Fill runs of False no longer than ``max_gap`` between True runs (contact chatter)."""
    on = np.asarray(on, bool).copy()
    if max_gap <= 0:
        return on
    n = len(on)
    d = np.diff(np.r_[1, on.astype(np.int8), 1])
    starts, ends = np.flatnonzero(d == -1), np.flatnonzero(d == 1)
    for s, e in zip(starts, ends):
        if s > 0 and e < n and e - s <= max_gap:
            on[s:e] = True
    return on


def _stride_bounds(res, ctrl: export.Controller, contacts: np.ndarray, skip: int):
    """Stride boundaries (tick indices, after ``skip``): upward zero crossings of the
    first CPG neuron's activation; without a CPG the touchdowns of the first leg."""
    names = list(ctrl.names)
    if "CPG5" in names:
        a = res.activation[skip:, names.index("CPG5")]
        up = np.flatnonzero((a[:-1] < 0) & (a[1:] >= 0)) + 1
        if len(up) >= 3:
            return up, "CPG5 zero crossings"
    c = contacts[:, 0].astype(np.int8)
    td = np.flatnonzero(np.diff(c) > 0) + 1
    return td, "LF touchdowns"


def duty_factor(ctrl, seconds: float = 8.0, skip_s: float = 3.0, trials: int = 3,
                seed: int = 0, noise_rad: float = 0.05, max_gap_ticks: int = 2,
                plot_path=None, plot_window_s: float = 3.0) -> dict:
    """Duty factor beta per leg: fraction of each stride that the foot touches the ground.

    ``trials`` runs of ``seconds`` s (C MuJoCo, :func:`evaluate.run_controller` with
    ``record=True``, joint noise U(-noise_rad, noise_rad), trial i seeded with
    ``SeedSequence(seed).spawn(trials)[i]``); the first ``skip_s`` s are dropped. Foot
    contact = the foot geom touching the floor at the end of the tick; gaps of at most
    ``max_gap_ticks`` ticks inside a contact (chatter) are filled. Strides are the CPG
    periods (upward zero crossings of CPG5; without a CPG, the LF touchdowns); beta of a
    leg in a stride = contact ticks / stride ticks. The paper defines beta as the ratio
    of the ground-contact time to the stride time ("0.58 +- 0.2 for all legs"); ours is
    the same, mean +- std over all strides.

    Also: ``touchdown_phase`` per leg (circular mean stride phase of the start of the
    longest contact in each stride, relative to LF, in fractions of a stride), ``stride_s``. ``plot_path``: a gait diagram
    (:func:`plots.gait_diagram`) of the first trial's first ``plot_window_s`` s.
    Returns a JSON-ready dict.
    """
    from neuroevo import plots

    c = export.as_controller(ctrl)
    b = evaluate.bind_controller(c)
    seqs = np.random.SeedSequence(int(seed)).spawn(int(trials))
    per_leg = {leg: [] for leg in LEGS}
    phases = {leg: [] for leg in LEGS}
    strides = []
    method = None
    fell = 0
    first = None
    for i in range(int(trials)):
        res = evaluate.run_controller(c, seconds=seconds, init_qpos_noise=noise_rad,
                                      record=True, rng=np.random.default_rng(seqs[i]),
                                      binding=b)
        if res.fell:
            fell += 1
        T = res.contact.shape[0]
        skip = int(round(skip_s / res.control_dt))
        if skip >= T - 2:
            continue
        con = np.stack([_close_gaps(res.contact[skip:, k], max_gap_ticks)
                        for k in range(4)], 1)
        if first is None:
            first = (res, con, skip)
        bounds, method = _stride_bounds(res, c, con, skip)
        for s, e in zip(bounds[:-1], bounds[1:]):
            if e - s < 5:
                continue
            strides.append((e - s) * res.control_dt)
            for k, leg in enumerate(LEGS):
                per_leg[leg].append(float(con[s:e, k].mean()))
                # touchdown = start of the stride's longest contact (not a brief scuff)
                x = np.r_[0, con[s:e, k].astype(np.int8), 0]
                on, off = np.flatnonzero(np.diff(x) == 1), np.flatnonzero(np.diff(x) == -1)
                if len(on):
                    j = int(np.argmax(off - on))
                    phases[leg].append(2 * math.pi * on[j] / (e - s))
    allb = np.concatenate([np.asarray(v) for v in per_leg.values()]) if strides else \
        np.zeros(0)
    out = {
        "duty_factor": float(allb.mean()) if allb.size else None,
        "duty_factor_std": float(allb.std()) if allb.size else None,
        "per_leg": {leg: {"mean": float(np.mean(v)) if v else None,
                          "std": float(np.std(v)) if v else None, "n_strides": len(v)}
                    for leg, v in per_leg.items()},
        "stride_s": float(np.mean(strides)) if strides else None,
        "n_strides": len(strides), "stride_from": method, "trials": int(trials),
        "falls": fell, "seconds": seconds, "skip_s": skip_s, "noise_rad": noise_rad,
        "max_gap_ticks": max_gap_ticks,
        "definition": "contact ticks / stride ticks per leg and stride; mean +- std over "
                      "all strides of all legs",
    }
    if phases["LF"]:
        ref = np.angle(np.mean(np.exp(1j * np.asarray(phases["LF"]))))
        out["touchdown_phase"] = {
            leg: (float(((np.angle(np.mean(np.exp(1j * np.asarray(v)))) - ref)
                         / (2 * math.pi)) % 1.0) if v else None)
            for leg, v in phases.items()}
    if plot_path is not None and first is not None:
        res, con, skip = first
        n = min(len(con), int(round(plot_window_s / res.control_dt)))
        t = res.t[1 + skip:1 + skip + n]
        plots.gait_diagram(t, con[:n], LEGS, plot_path,
                           title=f"gait diagram, beta = {out['duty_factor']:.2f} +- "
                                 f"{out['duty_factor_std']:.2f} (bars: foot on the ground)"
                           if out["duty_factor"] is not None else "gait diagram")
        out["plot"] = str(plot_path)
    return out


# ======================================================================================
# Output lesions
# ======================================================================================

def with_lesion(ctrl, outputs, mode: str = "neuron") -> dict:
    """A controller whose chosen outputs are held at their resting set point.

    outputs: names accepted by :func:`resolve_outputs` (e.g. ``["LH_M2", "RH_M2"]`` or
    ``"hind_M2"``).

    ``mode="neuron"`` (default): the output neuron loses all incoming synapses, its bias
    and initial activation become 0, so ``a = 0`` and the set point is
    ``offset + scale * tanh(0) = offset`` = the home angle (docs/ARCHITECTURE.md) at
    every tick. The neuron's output ``tanh(0) = 0`` also reaches its targets, so a
    lesion silences the motor signal everywhere (e.g. the seed's M1 -> M3 reflex).
    ``mode="actuator"``: the network is untouched and only the actuator map's ``scale``
    becomes 0 -- the same set point, but the neuron keeps driving its targets.
    """
    if mode not in ("neuron", "actuator"):
        raise ValueError(f"mode must be 'neuron' or 'actuator', got {mode!r}")
    d = _raw(ctrl)
    names = resolve_outputs(d, outputs)
    ids = _neuron_ids(d)
    targets = {ids[n] for n in names}
    if mode == "neuron":
        d["synapses"] = [s for s in d["synapses"] if s["to"] not in targets]
        for i in targets:
            d["neurons"][i]["bias"] = 0.0
            d["initial_activation"][i] = 0.0
    else:
        for o in d["outputs"]:
            if o["neuron"] in targets:
                o["scale"] = 0.0
    return _finish(d, {"op": "lesion", "outputs": names, "mode": mode})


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


# ======================================================================================
# Input lesions
# ======================================================================================

def input_neurons(ctrl) -> dict:
    """{sensor name: (neuron id, neuron name, [target names])} for every listed input."""
    d = export.as_controller(ctrl).raw
    names = [n["name"] for n in d["neurons"]]
    out = {}
    for i in d["inputs"]:
        nid = i["neuron"]
        tg = [names[s["to"]] for s in d["synapses"] if s["from"] == nid and s["weight"] != 0]
        out[i["sensor"]] = (nid, names[nid], tg)
    return out


def with_input_lesion(ctrl, sensors) -> dict:
    """A controller where the given sensors' input neurons have no outgoing synapses
    (their contribution is zero; the same as holding the sensor at its home angle,
    input 0). sensors: sensor names (``"LH_j1_pos"``) or input neuron names (``"LH_S1"``)."""
    d = _raw(ctrl)
    if isinstance(sensors, str):
        sensors = [sensors]
    info = input_neurons(d)
    by_name = {v[1]: v[0] for v in info.values()}
    ids = set()
    for s in sensors:
        if s in info:
            ids.add(info[s][0])
        elif s in by_name:
            ids.add(by_name[s])
        else:
            raise ValueError(f"unknown sensor / input neuron {s!r}")
    d["synapses"] = [s for s in d["synapses"] if s["from"] not in ids]
    return _finish(d, {"op": "input_lesion", "sensors": list(sensors)})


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


# ======================================================================================
# CPG frequency
# ======================================================================================

def cpg_ring(ctrl):
    """(neuron ids of CPG5..CPG8, alpha, phi, freq_hz) of a controller's ring, or None."""
    from neuroevo import tune
    info = tune.ring_info(ctrl)
    if info is None:
        return None
    return info["index"], info["alpha"], info["phi"], info["freq_hz"]


def with_cpg_frequency(ctrl, freq_hz: float, alpha: float | None = None) -> dict:
    """A controller whose CPG ring (CPG5..CPG8) is rebuilt at ``freq_hz``.

    The 16 ring weights are replaced by :func:`cpg.ring_weights` ``(freq_hz, update_hz,
    alpha)``; alpha defaults to the ring's own gain (``2 |(W_00, W_01)|``, 1.05 for every
    ring :func:`modules.coordination_genome` builds by default). Biases, connector
    drive and feedback are kept, so the actual frequency differs slightly where the
    feedback or biases change the period (paper Fig. 2).
    """
    d = _raw(ctrl)
    ring = cpg_ring(d)
    if ring is None:
        raise ValueError("controller has no CPG ring (neurons CPG5..CPG8)")
    idx, a_own, _, f_old = ring
    alpha = float(a_own if alpha is None else alpha)
    alpha = min(alpha, cpg.ALPHA_MAX) if alpha > 1.0 else alpha
    W = cpg.ring_weights(float(freq_hz), d["update_hz"], alpha)
    pos = {int(v): k for k, v in enumerate(idx)}
    syn = [s for s in d["synapses"] if not (s["from"] in pos and s["to"] in pos)]
    for to in idx:
        for frm in idx:
            syn.append({"from": int(frm), "to": int(to),
                        "weight": float(W[pos[int(to)], pos[int(frm)]])})
    syn.sort(key=lambda s: (s["to"], s["from"]))
    d["synapses"] = syn
    return _finish(d, {"op": "cpg_frequency", "freq_hz": float(freq_hz), "alpha": alpha,
                       "freq_hz_before": f_old})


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
    from neuroevo import plots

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
        rows.append({"freq_hz": float(f), **s})
    v = np.array([r["mean_speed_cm_s"] for r in rows])
    for r in rows:  # body travel per CPG cycle (paper Fig. 3: longer steps at low f)
        r["stride_cm"] = r["mean_speed_cm_s"] / r["freq_hz"]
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


# ======================================================================================
# Posture
# ======================================================================================

def with_posture(ctrl, deltas: Mapping[str, float]) -> dict:
    """A controller with output biases shifted: ``bias += delta``.

    deltas: {output name / actuator / group (``"fore_J1"`` = ``"fore_M1"``): delta}.
    The bias is in activation units: near the home posture the set point moves by about
    ``scale * delta`` rad (0.8 rad per unit for J1 / J3, 0.4 for J2), less where tanh
    saturates. Paper: "leg posture was determined by the bias values of the according
    output neurons; changing these values enabled a straighter posture of the legs".
    """
    d = _raw(ctrl)
    ids = _neuron_ids(d)
    applied = {}
    for key, delta in deltas.items():
        for nm in resolve_outputs(d, key):
            d["neurons"][ids[nm]]["bias"] = float(d["neurons"][ids[nm]]["bias"]) + \
                float(delta)
            applied[nm] = applied.get(nm, 0.0) + float(delta)
    return _finish(d, {"op": "posture", "deltas": applied})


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
                zero = zero or speed_summary(ctrl, trials, seed, **protocol)
                s = zero
            else:
                s = speed_summary(with_posture(ctrl, {g: dl}), trials, seed, **protocol)
            rows.append({"delta": dl, **s})
        v = [r["mean_speed_cm_s"] for r in rows]
        out["sweeps"][g] = {"mean_speed_cm_s": v, "points": rows,
                            "best_delta": deltas[int(np.argmax(v))],
                            "best_speed_cm_s": float(max(v))}
    if plot_path is not None:
        _plot_multi(deltas, {g: out["sweeps"][g]["mean_speed_cm_s"] for g in groups},
                    plot_path, "output bias shift (activation units)",
                    "speed vs posture (speed protocol)")
        out["plot"] = str(plot_path)
    return out


def _plot_multi(x, series: Mapping[str, Sequence[float]], path, xlabel, title):
    from neuroevo import plots
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.8, 3.6))
    for name, y in series.items():
        ax.plot(x, y, "o-", label=name)
    ax.axvline(0.0, color="k", ls="--", lw=1)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("speed (cm/s)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return plots._save(fig, path)


# ======================================================================================
# Heading drift
# ======================================================================================

def heading_drift(ctrl, trials: int = 4, seed: int = 0, runup_s: float = 3.0,
                  walk_s: float = 6.0, noise_rad: float = 0.05,
                  heading_window_s: float = 1.0, protocol: dict | None = None,
                  protocol_trials: int = 10, protocol_kw: Mapping | None = None) -> dict:
    """How straight the controller walks.

    * ``heading_drift_deg_per_m``: trunk yaw change per metre walked after the run-up
      (least-squares slope of the unwrapped yaw against the path length; positive =
      turning left), mean over ``trials`` runs of ``runup_s + walk_s`` s
      (:func:`evaluate.run_controller`, joint noise as the speed protocol's).
    * ``lateral_cm_per_m_1m``: sideways deviation from the run-up heading line after
      the first metre (signed, left positive), mean over the same runs.
    * from the speed protocol (``protocol``: a :func:`speed_summary` result, else run
      with ``protocol_trials``): ``lateral_drift_cm_per_m`` (mean |deviation| per metre,
      the project's straightness number, target < 10) and its signed mean.
    """
    c = export.as_controller(ctrl)
    b = evaluate.bind_controller(c)
    seqs = np.random.SeedSequence(int(seed)).spawn(int(trials))
    slopes, lats, falls = [], [], 0
    for i in range(int(trials)):
        r = evaluate.run_controller(c, seconds=runup_s + walk_s, init_qpos_noise=noise_rad,
                                    rng=np.random.default_rng(seqs[i]), binding=b)
        if r.fell:
            falls += 1
            continue
        k0 = int(round(runup_s / r.control_dt))
        w = max(1, int(round(heading_window_s / r.control_dt)))
        yaw = np.unwrap(r.yaw)
        h = math.atan2(np.sin(r.yaw[k0 - w + 1:k0 + 1]).mean(),
                       np.cos(r.yaw[k0 - w + 1:k0 + 1]).mean())
        hv = np.array([math.cos(h), math.sin(h)])
        dp = r.xy[k0:] - r.xy[k0]
        prog = dp @ hv
        lat = hv[0] * dp[:, 1] - hv[1] * dp[:, 0]
        path = np.r_[0.0, np.cumsum(np.hypot(*np.diff(r.xy[k0:], axis=0).T))]
        if path[-1] > 0.1:
            A = np.c_[path, np.ones_like(path)]
            slopes.append(float(np.degrees(np.linalg.lstsq(A, yaw[k0:], rcond=None)[0][0])))
        if prog.max() >= 1.0:
            j = int(np.argmax(prog >= 1.0))
            lats.append(float(100.0 * lat[j]))
    prot = protocol or speed_summary(c, protocol_trials, seed, **dict(protocol_kw or {}))
    out = {
        "heading_drift_deg_per_m": float(np.mean(slopes)) if slopes else None,
        "heading_drift_std_deg_per_m": float(np.std(slopes)) if slopes else None,
        "lateral_cm_per_m_1m": float(np.mean(lats)) if lats else None,
        "lateral_drift_cm_per_m": prot["lateral_drift_cm_per_m"],
        "lateral_signed_cm_per_m": prot["lateral_signed_cm_per_m"],
        "trials": int(trials), "falls": falls, "walk_s": walk_s, "runup_s": runup_s,
    }
    hd = out["heading_drift_deg_per_m"]
    out["turns"] = None if hd is None else ("left" if hd > 0 else "right")
    return out


# ======================================================================================
# Robustness (issue 12: gaits that survive a real ERS-7)
# ======================================================================================

#: The plausible single changes a tuned gait must survive (>= 40 cm/s, no falls).
PLAUSIBLE = ("motor torque -20 %", "kp x0.5", "foot friction x0.5", "payload +10 %",
             "command latency 32 ms")


def _variant(name, params=None, command_delay_ticks=0, sensor_delay_ticks=0) -> dict:
    return {"name": name, "params": dict(params or {}),
            "command_delay_ticks": int(command_delay_ticks),
            "sensor_delay_ticks": int(sensor_delay_ticks), "plausible": name in PLAUSIBLE}


def robustness_grid() -> list[dict]:
    """The single-parameter changes of :func:`robustness`, each a dict: ``name``,
    ``params`` (:class:`neuroevo.randomization.Params` fields, for ``apply_mjmodel``),
    ``command_delay_ticks``, ``sensor_delay_ticks``, ``plausible``. Factors x nominal;
    "motor torque" scales the torque limit at the same no-load speed, "no-load speed"
    the speed at the same torque (both through the back-EMF damping d = TMAX / VMAX, so
    "no-load speed -20 %" is also "joint damping x1.25"); "battery sag" both."""
    from neuroevo import randomization as R
    cmd, sens = R.LATENCY_PRESETS["openr"]
    two = math.radians(2.0)
    g = [("motor torque -20 %", {"torque": 0.8}), ("motor torque -10 %", {"torque": 0.9}),
         ("motor torque +10 %", {"torque": 1.1}),
         ("no-load speed -20 % (damping x1.25)", {"speed": 0.8}),
         ("no-load speed +20 % (damping x0.83)", {"speed": 1.2}),
         ("battery sag -20 % (torque, speed)", {"torque": 0.8, "speed": 0.8}),
         ("kp x0.5", {"kp": 0.5}), ("kp x0.75", {"kp": 0.75}), ("kp x1.5", {"kp": 1.5}),
         ("armature x0.6", {"armature": 0.6}), ("armature x1.4", {"armature": 1.4}),
         ("foot friction x0.5", {"friction": 0.5}),
         ("foot friction x0.7", {"friction": 0.7}),
         ("foot friction x1.2", {"friction": 1.2}),
         ("foot friction x1.5", {"friction": 1.5}),
         ("payload +5 %", {"payload": 0.05}), ("payload +10 %", {"payload": 0.10}),
         ("floor slope +2 deg (uphill)", {"slope": [two, 0.0]}),
         ("floor slope -2 deg (downhill)", {"slope": [-two, 0.0]})]
    out = [_variant(n, p) for n, p in g]
    out.append(_variant("command latency 32 ms", None, 4, 0))
    out.append(_variant(f"OPEN-R latency (cmd {cmd}, sensor {sens} ticks)", None, cmd, sens))
    return out


def variant_model(params: Mapping, scene="ers7_scene.xml"):
    """A freshly compiled scene with ``params`` (:class:`randomization.Params` fields)
    applied by :func:`neuroevo.randomization.apply_mjmodel` (empty: the nominal model)."""
    import mujoco
    m = mujoco.MjModel.from_xml_path(str(ers7.resolve_model_path(scene)))
    phys = {k: v for k, v in dict(params or {}).items() if not k.startswith("latency")}
    if phys:
        from neuroevo import randomization as R
        m = R.apply_mjmodel(m, R.Params(**{k: np.asarray(v, np.float64)
                                           for k, v in phys.items()}))
    return m


def _variant_speed(c, v: Mapping, trials, seed, protocol, scene) -> dict:
    kw = dict(protocol)
    if v.get("params"):
        kw["mj_model"] = variant_model(v["params"], scene)
    s = speed_summary(c, trials, seed, command_delay_ticks=v.get("command_delay_ticks", 0),
                      sensor_delay_ticks=v.get("sensor_delay_ticks", 0), **kw)
    return {**{k: v[k] for k in v if k != "params"}, "params": export._jsonable(
        v.get("params", {})), **s}


def _random_variants(n, seed, ranges) -> list[dict]:
    """``n`` draws of the domain-randomisation distribution (``randomization.sample``,
    keys ``fold_in(PRNGKey(seed), i)``), as variants (latency included where drawn)."""
    import jax
    from neuroevo import randomization as R
    r = R.as_arrays(R.Ranges(**dict(R.DEFAULT_RANGES if ranges is None else ranges)))
    out = []
    for i in range(int(n)):
        p = R.sample(jax.random.fold_in(jax.random.PRNGKey(int(seed)), i), r)
        d = {k: np.asarray(x).tolist() for k, x in p._asdict().items() if x is not None}
        out.append(_variant(f"random {i}", d, d.pop("latency_cmd", 0),
                            d.pop("latency_sensor", 0)))
    return out


def _default_ranges():
    from neuroevo import randomization as R
    return R.DEFAULT_RANGES


def robustness(ctrl, trials: int = 4, n_random: int = 8, seed: int = 0, ranges=None,
               grid: Sequence[Mapping] | None = None, freqs: Iterable[float] | None = None,
               freq_trials: int = 4, freq_random: int = 4, scene="ers7_scene.xml",
               plot_path=None, protocol: Mapping | None = None, log=print) -> dict:
    """Speed-protocol speed of ``ctrl`` under single-parameter changes and random models.

    * ``grid``: the nominal model plus :func:`robustness_grid` (default), ``trials``
      speed-protocol trials each (seed ``seed``), on the model changed by
      :func:`variant_model` and with the variant's latency.
    * ``random``: ``n_random`` models drawn from the domain-randomisation distribution
      (``randomization.sample`` with ``ranges``, a dict like
      ``randomization.DEFAULT_RANGES``, the default), ``trials`` each.
    * ``frequency``: speed and stride (speed / CPG frequency, cm per cycle) against the CPG
      frequency (:func:`with_cpg_frequency`), on the nominal model (``freq_trials``
      trials per point) and on ``freq_random`` random models (one trial each per point;
      failed trials count as 0 in ``mean_speed_all_cm_s``).
    * ``plausible``: the :data:`PLAUSIBLE` changes, their worst speed and whether all
      reach 40 cm/s without falls; plot_path: a figure of all of it.
    Returns a JSON-ready dict; ``wall_s`` its cost.
    """
    t0 = time.perf_counter()
    c = export.as_controller(ctrl)
    protocol = dict(protocol or {})
    log = log or (lambda *a, **k: None)
    variants = [_variant("nominal")] + list(robustness_grid() if grid is None else grid)
    rows = []
    for v in variants:
        rows.append(_variant_speed(c, v, trials, seed, protocol, scene))
        r = rows[-1]
        log(f"  {r['name']:28s} {r['mean_speed_cm_s']:6.2f} cm/s  {r['n_success']}/"
            f"{trials} ok  falls {r['falls']}")
    rand = [_variant_speed(c, v, trials, seed, protocol, scene)
            for v in _random_variants(n_random, seed, ranges)] if n_random else []
    rv = np.array([r["mean_speed_all_cm_s"] for r in rand]) if rand else np.zeros(0)
    if rand:
        log(f"  {n_random} random models: mean {rv.mean():.2f}, min {rv.min():.2f} cm/s, "
            f"falls {sum(r['falls'] for r in rand)}")
    ring = cpg_ring(c)
    freq = None
    freqs = None if freqs is None else list(freqs)
    if ring is not None and freqs != []:       # freqs=[]: no frequency sweeps
        own = ring[3]
        if freqs is None:
            freqs = np.round(np.arange(1.4, max(3.4, (own or 0) + 0.2) + 1e-6, 0.4), 2)
        freqs = [float(f) for f in freqs]
        nom = frequency_sweep(c, freqs, freq_trials, seed, protocol=protocol)
        models = _random_variants(freq_random, seed + 1, ranges) if freq_random else []
        rnd = []
        for f in freqs:
            cf = export.as_controller(with_cpg_frequency(c, f))
            pts = [_variant_speed(cf, v, 1, seed + i, protocol, scene)
                   for i, v in enumerate(models)]
            vals = [p["mean_speed_all_cm_s"] for p in pts]
            rnd.append({"freq_hz": f, "mean_speed_all_cm_s": float(np.mean(vals)) if vals
                        else None, "falls": int(sum(p["falls"] for p in pts)),
                        "speeds": vals})
        freq = {"freq_hz": freqs, "controller_freq_hz": own,
                "nominal": {"mean_speed_cm_s": nom["mean_speed_cm_s"],
                            "stride_cm": nom["stride_cm"], "falls": [
                                p["falls"] for p in nom["points"]], "trials": freq_trials},
                "randomized": {"mean_speed_all_cm_s": [r["mean_speed_all_cm_s"] for r in rnd],
                               "stride_cm": [None if r["mean_speed_all_cm_s"] is None else
                                             r["mean_speed_all_cm_s"] / r["freq_hz"]
                                             for r in rnd],
                               "falls": [r["falls"] for r in rnd], "models": freq_random,
                               "points": rnd}}
        for key in ("nominal", "randomized"):
            sp = freq[key].get("mean_speed_cm_s") or freq[key]["mean_speed_all_cm_s"]
            if sp and sp[0] is not None:
                freq[key]["best_freq_hz"] = freqs[int(np.argmax(sp))]
        log(f"  frequency: best {freq['nominal'].get('best_freq_hz')} Hz nominal, "
            f"{freq['randomized'].get('best_freq_hz')} Hz randomised")
    pl = [r for r in rows if r["plausible"]]
    res = {"controller": {"source": export.repo_relative(c.source),
                          "cpg_freq_hz": None if ring is None else ring[3]},
           "nominal": rows[0], "grid": rows[1:], "random": rand,
           "random_summary": {"n": len(rand),
                              "mean_speed_cm_s": float(rv.mean()) if rand else None,
                              "min_speed_cm_s": float(rv.min()) if rand else None,
                              "falls": int(sum(r["falls"] for r in rand)),
                              "ranges": export._jsonable(dict(ranges or _default_ranges()))},
           "plausible": {"names": [r["name"] for r in pl],
                         "min_speed_cm_s": min((r["mean_speed_all_cm_s"] for r in pl),
                                               default=None),
                         "falls": int(sum(r["falls"] for r in pl)),
                         "all_ok": bool(pl) and all(r["falls"] == 0 and
                                                    r["mean_speed_all_cm_s"] >= 40.0
                                                    for r in pl)},
           "frequency": freq, "trials": int(trials), "seed": int(seed),
           "protocol": protocol}
    if plot_path is not None:
        res["plot"] = str(_plot_robustness(res, plot_path))
    res["wall_s"] = time.perf_counter() - t0
    return export._jsonable(res)


def format_robustness(res: Mapping) -> str:
    """A markdown table of a :func:`robustness` result."""
    L = ["| change | speed (cm/s) | ok | falls | vs nominal |", "|---|---|---|---|---|"]
    v0 = res["nominal"]["mean_speed_all_cm_s"]
    for r in [res["nominal"]] + list(res["grid"]):
        mark = " *" if r.get("plausible") else ""
        L.append(f"| {r['name']}{mark} | {r['mean_speed_all_cm_s']:.2f} | {r['n_success']}/"
                 f"{r['n_trials']} | {r['falls']} | "
                 f"{_pct(r['mean_speed_all_cm_s'], v0) or 0.0:+.1f} % |")
    rs = res["random_summary"]
    if rs["n"]:
        L.append(f"| {rs['n']} random models (mean / min) | {rs['mean_speed_cm_s']:.2f} / "
                 f"{rs['min_speed_cm_s']:.2f} | | {rs['falls']} | |")
    return "\n".join(L)


def _plot_robustness(res, path):
    from neuroevo import plots
    import matplotlib.pyplot as plt

    rows = [res["nominal"]] + list(res["grid"])
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.6),
                           gridspec_kw={"width_ratios": [1.5, 1, 1]})
    y = np.arange(len(rows))[::-1]
    v = [r["mean_speed_all_cm_s"] for r in rows]
    col = ["C3" if r["falls"] or (r.get("plausible") and r["mean_speed_all_cm_s"] < 40)
           else ("C1" if r.get("plausible") else "C0") for r in rows]
    ax[0].barh(y, v, color=col)
    zero = np.asarray(v) <= 0
    ax[0].scatter(np.full(int(zero.sum()), 0.6), y[zero], marker="x", color="C3")
    labels = [r["name"] + (" *" if r.get("plausible") else "") for r in rows]
    if res["random"]:
        rv = [r["mean_speed_all_cm_s"] for r in res["random"]]
        ax[0].scatter(rv, np.full(len(rv), -1.0), marker="|", s=150, color="k")
        ax[0].set_ylim(-1.8, len(rows) - 0.4)
        y, labels = np.r_[y, -1.0], labels + [f"{len(rv)} random models (ticks)"]
    ax[0].set_yticks(y, labels, fontsize=7)
    ax[0].axvline(40, color="k", ls=":", lw=1)
    ax[0].set_xlabel("speed protocol, cm/s (failed trials = 0)")
    ax[0].set_title("single changes (* plausible: >= 40, no falls)", fontsize=9)
    fr = res.get("frequency")
    if fr:
        f = fr["freq_hz"]
        for k, (key, lab) in enumerate((("nominal", "nominal model"),
                                        ("randomized", "random models"))):
            sp = fr[key].get("mean_speed_cm_s") or fr[key]["mean_speed_all_cm_s"]
            ax[1].plot(f, sp, "o-", label=lab)
            ax[2].plot(f, fr[key]["stride_cm"], "o-", label=lab)
        for a, lab in ((ax[1], "speed (cm/s)"), (ax[2], "stride = speed / f (cm/cycle)")):
            if fr.get("controller_freq_hz"):
                a.axvline(fr["controller_freq_hz"], color="k", ls="--", lw=1)
            a.axvline(1.8, color="C2", ls=":", lw=1)
            a.set_xlabel("CPG frequency (Hz)")
            a.set_ylabel(lab)
            a.legend(fontsize=8)
        ax[1].set_title("speed vs frequency (dotted: paper's 1.8 Hz)", fontsize=9)
        ax[2].set_title("stride per cycle vs frequency", fontsize=9)
    fig.suptitle(f"robustness: {res['controller']['source']}", fontsize=10)
    return plots._save(fig, path)


# ======================================================================================
# Everything
# ======================================================================================

def _fig_signals(c, out_dir: Path, seconds=6.0, seed=0):
    """Paper Fig. 2 bottom (connector outputs) and Fig. 3 (RF M1 set point vs S1)."""
    from neuroevo import plots

    r = evaluate.run_controller(c, seconds=seconds, record=True, seed=seed)
    names = list(c.names)
    figs = {}
    conn = [n for n in names if n.endswith("_C")]
    if conn and r.activation is not None and len(r.activation):
        k0 = int(round(3.0 / r.control_dt))
        k1 = k0 + int(round(1.5 / r.control_dt))
        sig = np.tanh(r.activation[k0:k1, [names.index(n) for n in conn]])
        figs["connectors"] = str(plots.connector_signals(
            r.t[1 + k0:1 + k0 + len(sig)], sig, conn, out_dir / "connectors.png",
            title="connector neuron outputs (paper Fig. 2, bottom)"))
        if "RF_j1" in c.output_actuator and "RF_j1_pos" in c.input_sensor:
            ko = c.output_actuator.index("RF_j1")
            ki = c.input_sensor.index("RF_j1_pos")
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
    res = {"controller": {"source": export.repo_relative(c.source), "n_neurons": c.n,
                          "n_synapses": c.n_synapses, "metadata": c.metadata}}
    ring = cpg_ring(c)
    res["controller"]["cpg_freq_hz"] = None if ring is None else ring[3]
    fb = {}
    for s in c.raw["synapses"]:
        fn, tn = c.names[s["from"]], c.names[s["to"]]
        if fn.endswith("_C") and tn.startswith("CPG"):
            fb[f"{fn}->{tn}"] = s["weight"]
    res["feedback_weights"] = fb
    log(f"[analyze] {c.source}: speed protocol ({trials} trials)")
    base = speed_summary(c, trials, seed, **protocol)
    res["speed"] = base
    log(f"  {base['mean_speed_cm_s']:.2f} cm/s (top {base['top_speed_cm_s']:.2f}), "
        f"{base['n_success']}/{trials} ok, drift {base['lateral_drift_cm_per_m']}")
    figs = {}
    if "duty_factor" not in skip:
        log("[analyze] duty factor")
        res["duty_factor"] = duty_factor(c, seed=seed, plot_path=out_dir / "gait.png")
        figs["gait"] = res["duty_factor"].get("plot")
        log(f"  beta = {res['duty_factor']['duty_factor']}")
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
    return export._jsonable(res)
