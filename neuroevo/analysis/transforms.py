"""Controller transforms of the analysis: new ``neuroevo-controller/1`` dicts (validated,
the change recorded under ``metadata.analysis``) that never modify their input, and the
names they take.

* :func:`resolve_outputs` -- output names / actuator names / :data:`OUTPUT_GROUPS`.
* :func:`with_lesion` -- outputs held at their resting set point.
* :func:`input_neurons`, :func:`with_input_lesion` -- sensors cut off.
* :func:`cpg_ring`, :func:`with_cpg_frequency` -- the CPG ring rebuilt at a frequency.
* :func:`with_posture` -- output biases shifted.

No simulation here (numpy only, and :mod:`neuroevo.analysis.tune` for the ring).
"""
from __future__ import annotations

import re
from typing import Mapping

from neuroevo.core import cpg, export
from neuroevo.core.files import jsonable
from neuroevo.simulation.envs import ers7

LEGS = ers7.LEGS
FORE, HIND = ("LF", "RF"), ("LH", "RH")

#: Output groups by leg kind and joint (M1 fore/aft = J1, M2 sideways = J2, M3 knee = J3).
OUTPUT_GROUPS = {f"{kind}_M{k}": tuple(f"{leg}_M{k}" for leg in legs)
                 for kind, legs in (("fore", FORE), ("hind", HIND)) for k in (1, 2, 3)}
OUTPUT_GROUPS.update({f"all_M{k}": tuple(f"{leg}_M{k}" for leg in LEGS) for k in (1, 2, 3)})

#: Lesion sets of :func:`lesion_study` (the paper's experiment first).
DEFAULT_LESIONS = ("hind_M2", "fore_M2", "all_M2", "fore_M1", "hind_M1", "fore_M3",
                   "hind_M3")


def _raw(ctrl) -> dict:
    return export.to_dict(export.as_controller(ctrl))


def _finish(d: dict, note: Mapping) -> dict:
    """Validate, and record what was done in the metadata (``analysis`` list)."""
    meta = dict(d.get("metadata", {}))
    meta["analysis"] = list(meta.get("analysis", [])) + [dict(note)]
    d["metadata"] = jsonable(meta)
    export.controller_from_dict(d, source="analysis")
    return d


def _neuron_ids(d: dict) -> dict:
    return {n["name"]: n["id"] for n in d["neurons"]}


def resolve_outputs(ctrl, outputs) -> list[str]:
    """Output neuron names for names / actuator names / group names.

    Accepts neuron names (``"LH_M2"``), actuator names (``"LH_j2"``), groups of
    :data:`OUTPUT_GROUPS` (``"hind_M2"``; ``"hind_J2"`` is the same) or a single string.
    """
    d = export.to_dict(export.as_controller(ctrl))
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


# --------------------------------------------------------------------------------------
# Output lesions
# --------------------------------------------------------------------------------------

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


# --------------------------------------------------------------------------------------
# Input lesions
# --------------------------------------------------------------------------------------

def input_neurons(ctrl) -> dict:
    """{sensor name: (neuron id, neuron name, [target names])} for every listed input."""
    d = export.to_dict(export.as_controller(ctrl))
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
    # neuron id by input neuron name and by sensor name (a sensor name wins)
    by_name = {**{v[1]: v[0] for v in info.values()}, **{k: v[0] for k, v in info.items()}}
    for s in sensors:
        if s not in by_name:
            raise ValueError(f"unknown sensor / input neuron {s!r}")
    ids = {by_name[s] for s in sensors}
    d["synapses"] = [s for s in d["synapses"] if s["from"] not in ids]
    return _finish(d, {"op": "input_lesion", "sensors": list(sensors)})


# --------------------------------------------------------------------------------------
# CPG frequency
# --------------------------------------------------------------------------------------

def cpg_ring(ctrl):
    """(neuron ids of CPG5..CPG8, alpha, phi, freq_hz) of a controller's ring, or None."""
    from neuroevo.analysis import tune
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
    alpha = min(float(a_own if alpha is None else alpha), cpg.ALPHA_MAX)  # ALPHA_MAX > 1
    W = cpg.ring_weights(float(freq_hz), d["update_hz"], alpha)
    ring_ids = {int(v) for v in idx}
    syn = [s for s in d["synapses"] if not (s["from"] in ring_ids and s["to"] in ring_ids)]
    syn += [{"from": int(frm), "to": int(to), "weight": float(W[i, j])}
            for i, to in enumerate(idx) for j, frm in enumerate(idx)]
    syn.sort(key=lambda s: (s["to"], s["from"]))
    d["synapses"] = syn
    return _finish(d, {"op": "cpg_frequency", "freq_hz": float(freq_hz), "alpha": alpha,
                       "freq_hz_before": f_old})


# --------------------------------------------------------------------------------------
# Posture
# --------------------------------------------------------------------------------------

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

