"""Controller export: a :class:`neuroevo.core.controller.Controller` <-> the
``neuroevo-controller/1`` JSON format, with its validation.

File format (``FORMAT = "neuroevo-controller/1"``)
-------------------------------------------------
::

    {"format": "neuroevo-controller/1",
     "model": "models/ers7_scene.xml",   # repo-relative MJCF of the flat scene
     "update_hz": 125,
     "neurons":  [{"id": 0, "kind": "input"|"output"|"hidden", "bias": 0.0, "name": "LF_S1"}, ...],
     "synapses": [{"from": 3, "to": 7, "weight": 0.12}, ...],
     "inputs":   [{"neuron": 0, "sensor": "LF_j1_pos", "scale": 1.0, "offset": 0.0}, ...],
     "outputs":  [{"neuron": 5, "actuator": "LF_j1", "scale": 1.0, "offset": 0.0}, ...],
     "initial_activation": [0.0, ...],   # one per neuron
     "metadata": {...}}                  # optional, free-form (generation, fitness, seed)

Neuron ids are ``0..n-1`` in array order. The names serialise the neurons' roles
(``controller.Roles``, read by ``controller.roles_from_names``): ``{leg}_{slot}`` for a
leg module's neurons (leg LF, RF, LH, RH; ``LF_S1``, ``LF_M1``, ``LF_H7``), ``{leg}_C``
(hidden) its connector, ``CPG5``..``CPG8`` the CPG ring. One control tick
(:func:`neuroevo.core.controller.tick`, C++: :func:`neuroevo.core.cpp.controller_to_cpp`):

1. each listed input neuron's activation is set to ``scale * sensor + offset``;
2. every neuron's output is ``o_j = a_j`` for inputs and ``tanh(a_j)`` otherwise;
3. every non-input neuron updates synchronously, ``a_i <- bias_i + sum_j w_ij o_j``
   (input neurons keep their value; the bias of an input neuron is ignored);
4. each listed actuator's ``ctrl = offset + scale * tanh(a_i)`` of its (updated) neuron;

then the physics runs ``1 / update_hz`` seconds. This is eq. 1 of
``neuroevo/core/network.py`` with the sensor/servo mapping of ``docs/ARCHITECTURE.md``.

Public API
----------
* :func:`to_dict` (one Controller -> dict; a genome's Controller is
  ``network.to_controller(genome, wiring)``), :func:`save_controller`
* :func:`load_controller` (file -> Controller, float64 arrays, the file's input and
  output order), :func:`controller_from_dict`, :func:`as_controller`

The C++ of a controller (a class + the C ABI ``neuroevo_reset`` / ``neuroevo_step``) is
:func:`neuroevo.core.cpp.save_cpp`; the seed network as a controller dict is
:func:`neuroevo.simulation.modules.seed_controller`; paths and atomic writes are
:mod:`neuroevo.core.files`.

Errors in a controller file raise :class:`ControllerFormatError` (a ``ValueError``)
whose message names the file, the field and the allowed values. Imports numpy only.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Mapping

import numpy as np

from neuroevo.core import controller  # the record and its tick (imports numpy only)
from neuroevo.core.controller import Controller
from neuroevo.core.files import atomic_write_text
from neuroevo.core.files import jsonable as _jsonable

FORMAT = "neuroevo-controller/1"
KINDS = ("input", "output", "hidden")
DEFAULT_MODEL = "models/ers7_scene.xml"
DEFAULT_UPDATE_HZ = 125

_TOP_KEYS_REQUIRED = ("format", "model", "update_hz", "neurons", "synapses", "inputs",
                      "outputs", "initial_activation")
_TOP_KEYS_OPTIONAL = ("metadata",)
_NEURON_KEYS = ("id", "kind", "bias", "name")
_SYNAPSE_KEYS = ("from", "to", "weight")



class ControllerFormatError(ValueError):
    """A controller dict / file violates the ``neuroevo-controller/1`` format."""


_KEEP = object()


def _finite_float(x, what: str) -> float:
    v = float(x)
    if not math.isfinite(v):
        raise ValueError(f"to_dict: {what} is not finite ({v!r})")
    return v


def to_dict(c: Controller, metadata=_KEEP) -> dict:
    """ONE controller (no population axis) as a validated ``neuroevo-controller/1`` dict.

    Only alive neurons and the synapses of ``syn_mask`` between alive neurons, not onto
    inputs, are written, in (to, from) order; alive neurons are renumbered ``0..n-1`` in
    slot order; names, kinds, sensors, actuators, model and update rate from
    ``c.info``. metadata: replaces ``c.info.metadata`` (None: no metadata)."""
    w, syn, bias, alive, a0 = _arrays(c)
    names, kinds = [str(x) for x in c.info.names], list(c.info.kinds)
    in_idx = np.asarray(c.input_index, np.int64).reshape(-1)
    out_idx = np.asarray(c.output_index, np.int64).reshape(-1)
    io = [np.asarray(x, np.float64).reshape(-1) for x in
          (c.input_scale, c.input_offset, c.output_scale, c.output_offset)]
    _check_io(c, in_idx, out_idx, io, alive, kinds, names)
    slots = np.flatnonzero(alive)
    new_id = -np.ones(len(alive), np.int64)
    new_id[slots] = np.arange(len(slots))
    neurons = [{"id": int(new_id[s]), "kind": kinds[s],
                "bias": _finite_float(bias[s], f"bias of slot {s}"), "name": names[s]}
               for s in slots]
    is_in = np.array([k == "input" for k in kinds])
    live = syn & alive[:, None] & alive[None, :] & ~is_in[:, None]
    synapses = [{"from": int(new_id[frm]), "to": int(new_id[to]),
                 "weight": _finite_float(w[to, frm], f"weight[{to}, {frm}]")}
                for to, frm in zip(*np.nonzero(live))]  # row-major: sorted by (to, from)
    ports = [[{"neuron": int(new_id[s]), label: str(lab[k]),
               "scale": _finite_float(sc[k], f"{what}_scale[{k}]"),
               "offset": _finite_float(off[k], f"{what}_offset[{k}]")}
              for k, s in enumerate(idx)]
             for what, label, lab, idx, sc, off in (
                 ("input", "sensor", c.info.sensors, in_idx, io[0], io[1]),
                 ("output", "actuator", c.info.actuators, out_idx, io[2], io[3]))]
    d = {"format": FORMAT, "model": str(c.info.model), "update_hz": c.info.update_hz,
         "neurons": neurons, "synapses": synapses, "inputs": ports[0], "outputs": ports[1],
         "initial_activation": [_finite_float(a0[s], f"initial_activation[{s}]")
                                for s in slots]}
    meta = c.info.metadata if metadata is _KEEP else metadata
    if meta is not None:
        d["metadata"] = _jsonable(dict(meta))
    controller_from_dict(d, source="to_dict")  # validate what we produce
    return d


def _arrays(c: Controller):
    """One network's weights, synapse mask, biases, alive flags and initial activation
    as numpy, shapes checked."""
    w, syn = np.asarray(c.weights, np.float64), np.asarray(c.syn_mask, bool)
    bias, alive = np.asarray(c.bias, np.float64), np.asarray(c.alive, bool)
    if bias.ndim != 1:
        raise ValueError(f"to_dict: expected ONE network (bias of shape (N,)), got bias "
                         f"of shape {bias.shape}; index the population first")
    cap = bias.shape[0]
    if w.shape != (cap, cap) or syn.shape != (cap, cap):
        raise ValueError(f"to_dict: weights/syn_mask must be ({cap}, {cap}), got "
                         f"{w.shape} / {syn.shape}")
    if len(c.info.names) != cap or len(c.info.kinds) != cap:
        raise ValueError(f"to_dict: {len(c.info.names)} names / {len(c.info.kinds)} "
                         f"kinds for {cap} neurons")
    a0 = np.asarray(c.initial_activation, np.float64).reshape(-1)
    if a0.shape != (cap,):
        raise ValueError(f"to_dict: initial_activation must have shape ({cap},), got "
                         f"{a0.shape}")
    return w, syn, bias, alive, a0


def _check_io(c, in_idx, out_idx, io, alive, kinds, names):
    """One sensor / actuator name, scale and offset per input / output index, and every
    index an alive slot of the right kind."""
    for what, arr, ref in (("info.sensors", c.info.sensors, in_idx),
                           ("input_scale", io[0], in_idx), ("input_offset", io[1], in_idx),
                           ("info.actuators", c.info.actuators, out_idx),
                           ("output_scale", io[2], out_idx),
                           ("output_offset", io[3], out_idx)):
        if len(arr) != len(ref):
            raise ValueError(f"to_dict: {what} has {len(arr)} entries, expected "
                             f"{len(ref)} (one per {'input' if ref is in_idx else 'output'}"
                             f"_index entry)")
    for what, idx, want in (("input_index", in_idx, "input"),
                            ("output_index", out_idx, "output")):
        for k, s in enumerate(idx):
            if not 0 <= s < len(alive):
                raise ValueError(f"to_dict: {what}[{k}] = {s} out of range "
                                 f"0..{len(alive) - 1}")
            if not alive[s]:
                raise ValueError(f"to_dict: {what}[{k}] = slot {s} ({names[s]}) is not "
                                 f"alive")
            if kinds[s] != want:
                raise ValueError(f"to_dict: {what}[{k}] = slot {s} ({names[s]}) has kind "
                                 f"{kinds[s]!r}, expected {want!r}")


# --------------------------------------------------------------------------------------
# Save / load / validate
# --------------------------------------------------------------------------------------

def save_controller(d: Mapping | Controller, path) -> Path:
    """Validate and write a controller dict (or a Controller, :func:`to_dict`) as JSON.

    Atomic: written to a temporary file in the target directory, then ``os.replace``.
    Returns the path.
    """
    path = Path(path)
    if isinstance(d, Controller):
        d = to_dict(d)
    controller_from_dict(d, source=str(path))
    try:
        text = json.dumps(d, indent=1, allow_nan=False) + "\n"
    except (TypeError, ValueError) as e:  # only "metadata" is not checked field by field
        raise ControllerFormatError(f"{path}: metadata: not JSON-serialisable with finite "
                                    f"numbers only: {e}") from None
    atomic_write_text(path, text)
    return path


def load_controller(path) -> Controller:
    """Read and strictly validate a ``neuroevo-controller/1`` JSON file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ControllerFormatError(f"{path}: cannot read controller file: {e}") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise ControllerFormatError(f"{path}: not valid JSON: {e}") from None
    return controller_from_dict(d, source=str(path))


def _err(source, where, msg):
    return ControllerFormatError(f"{source}: {where}: {msg}")


def _is_int(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


def _num(x, source, where) -> float:
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, float, np.integer,
                                                             np.floating)):
        raise _err(source, where, f"expected a number, got {type(x).__name__} {x!r}")
    v = float(x)
    if not math.isfinite(v):
        raise _err(source, where, f"must be finite, got {v!r}")
    return v


def _keys(obj, required, optional, source, where):
    if not isinstance(obj, Mapping):
        raise _err(source, where, f"expected an object, got {type(obj).__name__}")
    missing = [k for k in required if k not in obj]
    if missing:
        raise _err(source, where, f"missing key(s) {missing} (required: {list(required)})")
    extra = [k for k in obj if k not in required and k not in optional]
    if extra:
        raise _err(source, where, f"unknown key(s) {extra} "
                                  f"(allowed: {list(required) + list(optional)})")


def _list(obj, source, where):
    if not isinstance(obj, list):
        raise _err(source, where, f"expected a list, got {type(obj).__name__}")
    return obj


def _str(x, source, where):
    if not isinstance(x, str) or not x:
        raise _err(source, where, f"expected a non-empty string, got {x!r}")
    return x



def _neuron_ref(x, n, source, where) -> int:
    if not _is_int(x) or not 0 <= int(x) < n:
        raise _err(source, where, f"must be an existing neuron id 0..{n - 1}, "
                                  f"got {x!r}")
    return int(x)


def controller_from_dict(d: Mapping, source: str = "<dict>") -> Controller:
    """Validate a controller dict and build the :class:`Controller` (see module doc).

    Raises :class:`ControllerFormatError` naming ``source``, the field and the problem.
    """
    _keys(d, _TOP_KEYS_REQUIRED, _TOP_KEYS_OPTIONAL, source, "top level")
    if d["format"] != FORMAT:
        raise _err(source, "format", f"expected {FORMAT!r}, got {d['format']!r}")
    model = _str(d["model"], source, "model")
    update_hz = _num(d["update_hz"], source, "update_hz")
    if update_hz <= 0:
        raise _err(source, "update_hz", f"must be > 0 (Hz), got {update_hz!r}")
    if "metadata" in d and not isinstance(d["metadata"], Mapping):
        raise _err(source, "metadata", f"expected an object, got "
                                       f"{type(d['metadata']).__name__}")

    kinds, names, bias = _parse_neurons(d, source)
    n = len(kinds)
    is_input = np.array([k == "input" for k in kinds], bool)
    W, mask = _parse_synapses(d, source, is_input, names)
    ins = _parse_io(d, source, kinds, names, "inputs", "sensor")
    outs = _parse_io(d, source, kinds, names, "outputs", "actuator")
    a0_list = _list(d["initial_activation"], source, "initial_activation")
    if len(a0_list) != n:
        raise _err(source, "initial_activation", f"must have one value per neuron "
                                                 f"({n}), got {len(a0_list)}")
    a0 = np.array([_num(x, source, f"initial_activation[{i}]")
                   for i, x in enumerate(a0_list)])
    meta = d.get("metadata")
    info = controller.Info(names=tuple(names), kinds=tuple(kinds), sensors=tuple(ins[1]),
                           actuators=tuple(outs[1]), model=model, update_hz=d["update_hz"],
                           metadata=None if meta is None else dict(meta), source=source)
    return Controller(
        weights=W, bias=bias, is_input=is_input, alive=np.ones(n, bool),
        input_index=np.array(ins[0], np.int64), input_scale=np.array(ins[2]),
        input_offset=np.array(ins[3]), output_index=np.array(outs[0], np.int64),
        output_scale=np.array(outs[2]), output_offset=np.array(outs[3]),
        initial_activation=a0, roles=controller.roles_from_names(names, kinds),
        syn_mask=mask, info=info)


def _parse_neurons(d, source):
    """(kinds, names, bias (n,)) of ``d["neurons"]`` (ids 0..n-1 in order, n >= 1)."""
    neurons = _list(d["neurons"], source, "neurons")
    n = len(neurons)
    if n == 0:
        raise _err(source, "neurons", "must contain at least one neuron")
    kinds, names, bias = [], [], np.zeros(n)
    for i, nd in enumerate(neurons):
        where = f"neurons[{i}]"
        _keys(nd, _NEURON_KEYS, (), source, where)
        if not _is_int(nd["id"]) or int(nd["id"]) != i:
            raise _err(source, f"{where}.id", f"ids must be 0..{n - 1} in array order; "
                                              f"expected {i}, got {nd['id']!r}")
        if nd["kind"] not in KINDS:
            raise _err(source, f"{where}.kind", f"unknown kind {nd['kind']!r} "
                                                f"(allowed: {', '.join(map(repr, KINDS))})")
        kinds.append(nd["kind"])
        bias[i] = _num(nd["bias"], source, f"{where}.bias")
        names.append(_str(nd["name"], source, f"{where}.name"))
    return kinds, names, bias


def _parse_synapses(d, source, is_input, names):
    """The dense (n, n) weight matrix ``W[to, from]`` and synapse mask of
    ``d["synapses"]`` (no synapse onto an input, no duplicates)."""
    n = len(names)
    W = np.zeros((n, n))
    seen = set()
    for k, sd in enumerate(_list(d["synapses"], source, "synapses")):
        where = f"synapses[{k}]"
        _keys(sd, _SYNAPSE_KEYS, (), source, where)
        frm = _neuron_ref(sd["from"], n, source, f"{where}.from")
        to = _neuron_ref(sd["to"], n, source, f"{where}.to")
        if is_input[to]:
            raise _err(source, f"{where}.to", f"neuron {to} ({names[to]}) is an input "
                                              f"neuron; synapses may not end on inputs")
        if (frm, to) in seen:
            raise _err(source, where, f"duplicate synapse {frm} -> {to}")
        seen.add((frm, to))
        W[to, frm] = _num(sd["weight"], source, f"{where}.weight")
    mask = np.zeros((n, n), bool)
    if seen:
        frm, to = np.array(sorted(seen)).T
        mask[to, frm] = True
    return W, mask


def _parse_io(d, source, kinds, names, key, label_key):
    """(neuron ids, sensor / actuator names, scales, offsets) of ``d["inputs"]`` (input
    neurons, each fed once) or ``d["outputs"]`` (output neurons, each actuator driven
    once)."""
    n, want = len(names), key[:-1]
    nids, labels, scales, offsets = [], [], [], []
    for k, sd in enumerate(_list(d[key], source, key)):
        where = f"{key}[{k}]"
        _keys(sd, ("neuron", label_key, "scale", "offset"), (), source, where)
        nid = _neuron_ref(sd["neuron"], n, source, f"{where}.neuron")
        if kinds[nid] != want:
            raise _err(source, f"{where}.neuron", f"neuron {nid} ({names[nid]}) has kind "
                                                  f"{kinds[nid]!r}, expected {want!r}")
        if want == "input" and nid in nids:
            raise _err(source, f"{where}.neuron", f"neuron {nid} ({names[nid]}) is fed "
                                                  f"by more than one sensor")
        label = _str(sd[label_key], source, f"{where}.{label_key}")
        if want == "output" and label in labels:
            raise _err(source, f"{where}.actuator", f"duplicated actuator {label!r} (each "
                                                    f"actuator may be driven only once)")
        nids.append(nid)
        labels.append(label)
        scales.append(_num(sd["scale"], source, f"{where}.scale"))
        offsets.append(_num(sd["offset"], source, f"{where}.offset"))
    return nids, labels, scales, offsets


def as_controller(c) -> Controller:
    """A :class:`Controller` from a Controller, a controller dict or a JSON path."""
    if isinstance(c, Controller):
        return c
    if isinstance(c, Mapping):
        return controller_from_dict(c)
    if isinstance(c, (str, os.PathLike)):
        return load_controller(c)
    raise TypeError(f"expected a Controller, a controller dict or a path, got "
                    f"{type(c).__name__}")
