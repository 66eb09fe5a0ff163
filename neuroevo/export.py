"""Controller export: the ``neuroevo-controller/1`` JSON format, its validating loader,
the :class:`Controller` it gives and the numpy reference tick.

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
(hidden) its connector, ``CPG5``..``CPG8`` the CPG ring. One control tick (reference:
:func:`controller_tick`, C++: :func:`neuroevo.cpp.controller_to_cpp`):

1. each listed input neuron's activation is set to ``scale * sensor + offset``;
2. every neuron's output is ``o_j = a_j`` for inputs and ``tanh(a_j)`` otherwise;
3. every non-input neuron updates synchronously, ``a_i <- bias_i + sum_j w_ij o_j``
   (input neurons keep their value; the bias of an input neuron is ignored);
4. each listed actuator's ``ctrl = offset + scale * tanh(a_i)`` of its (updated) neuron;

then the physics runs ``1 / update_hz`` seconds. This is eq. 1 of
``neuroevo/network.py`` with the sensor/servo mapping of ``docs/ARCHITECTURE.md``.

Public API
----------
* :func:`genome_to_controller` (one assembled network -> dict), :func:`save_controller`
* :func:`load_controller` (file -> :class:`Controller`), :func:`controller_from_dict`,
  :func:`as_controller`
* :func:`controller_tick` (numpy reference)

The C++ of a controller (a class + the C ABI ``neuroevo_reset`` / ``neuroevo_step``) is
:func:`neuroevo.cpp.save_cpp`; the seed network as a controller dict is
:func:`neuroevo.modules.seed_controller`; paths and atomic writes are
:mod:`neuroevo.files`.

Errors in a controller file raise :class:`ControllerFormatError` (a ``ValueError``)
whose message names the file, the field and the allowed values. Imports numpy only.
"""
from __future__ import annotations

import functools
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from neuroevo import controller   # the one tick of every backend (imports numpy only)
from neuroevo.files import atomic_write_text
from neuroevo.files import jsonable as _jsonable

FORMAT = "neuroevo-controller/1"
KINDS = ("input", "output", "hidden")
DEFAULT_MODEL = "models/ers7_scene.xml"
DEFAULT_UPDATE_HZ = 125

_TOP_KEYS_REQUIRED = ("format", "model", "update_hz", "neurons", "synapses", "inputs",
                      "outputs", "initial_activation")
_TOP_KEYS_OPTIONAL = ("metadata",)
_NEURON_KEYS = ("id", "kind", "bias", "name")
_SYNAPSE_KEYS = ("from", "to", "weight")

# Roles of neuroevo.network (kept literal so this module does not need jax).
_ROLE_INPUT, _ROLE_OUTPUT, _ROLE_HIDDEN = 0, 1, 2
_ROLE_KIND = {_ROLE_INPUT: "input", _ROLE_OUTPUT: "output", _ROLE_HIDDEN: "hidden"}




class ControllerFormatError(ValueError):
    """A controller dict / file violates the ``neuroevo-controller/1`` format."""


# --------------------------------------------------------------------------------------
# The loaded controller
# --------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Controller:
    """A validated controller with dense numpy arrays (float64).

    ``n`` neurons, ``n_in`` listed inputs, ``n_out`` listed outputs.
    """

    W: np.ndarray                 # (n, n) float64, W[to, from]
    bias: np.ndarray              # (n,) float64 (ignored for inputs)
    is_input: np.ndarray          # (n,) bool
    kinds: tuple                  # (n,) str, "input" | "output" | "hidden"
    names: tuple                  # (n,) str, neuron names
    input_neuron: np.ndarray      # (n_in,) int64, neuron id of each input
    input_sensor: tuple           # (n_in,) str, MJCF sensor names
    input_scale: np.ndarray       # (n_in,) float64
    input_offset: np.ndarray      # (n_in,) float64
    output_neuron: np.ndarray     # (n_out,) int64, neuron id of each output
    output_actuator: tuple        # (n_out,) str, MJCF actuator names
    output_scale: np.ndarray      # (n_out,) float64, rad (for position servos)
    output_offset: np.ndarray     # (n_out,) float64, rad
    a0: np.ndarray                # (n,) float64, initial activation
    model: str                    # repo-relative MJCF path of the flat scene
    update_hz: float              # control rate, Hz
    raw: dict = field(repr=False)  # the validated source dict
    source: str = "<dict>"        # file path (for messages)

    @property
    def n(self) -> int:
        return int(self.bias.shape[0])

    @property
    def n_synapses(self) -> int:
        return len(self.raw["synapses"])

    @property
    def metadata(self) -> dict:
        return dict(self.raw.get("metadata", {}))

    @property
    def roles(self) -> controller.Roles:
        """Legs, connectors and CPG ring of the neurons (``controller.roles_from_names``)."""
        return controller.roles_from_names(self.names, self.kinds)


# --------------------------------------------------------------------------------------
# Genome -> dict
# --------------------------------------------------------------------------------------

def _finite_float(x, what: str) -> float:
    v = float(x)
    if not math.isfinite(v):
        raise ValueError(f"genome_to_controller: {what} is not finite ({v!r})")
    return v



def genome_to_controller(genome, names: Sequence[str], input_index, output_index, io,
                         initial_activation, model: str = DEFAULT_MODEL,
                         update_hz: float = DEFAULT_UPDATE_HZ,
                         sensor_names: Sequence[str] | None = None,
                         actuator_names: Sequence[str] | None = None,
                         metadata: Mapping | None = None) -> dict:
    """Flatten ONE assembled network into a ``neuroevo-controller/1`` dict.

    genome: a ``neuroevo.network.Genome`` of capacity ``N`` (numpy or jax, no batch axis).
    names: (N,) neuron names (``RobotLayout.names``).
    input_index: (k_in,) flat slot of the input neuron fed by each sensor.
    output_index: (k_out,) flat slot of the output neuron driving each actuator.
    io: an ``IOMap`` (attributes ``input_scale``, ``input_offset`` of shape (k_in,) and
        ``output_scale``, ``output_offset`` of shape (k_out,)); ``None``: ERS-7 defaults.
    initial_activation: (N,) activation at reset (``modules.initial_activation``).
    model: repo-relative MJCF path of the flat scene; update_hz: control rate in Hz.
    sensor_names / actuator_names: MJCF names per input / output (default: the ERS-7
        ``{leg}_j{k}_pos`` / ``{leg}_j{k}``, ``neuroevo.envs.ers7.JOINT_NAMES``).
    metadata: optional free dict stored under ``"metadata"`` (must be JSON-serialisable).

    Only alive neurons and present synapses between alive neurons are written; alive
    neurons are renumbered ``0..n-1`` in slot order. Synapses ending on input neurons
    have no effect in eq. 1 and are dropped.
    """
    w, syn, bias, alive, role, names, a_init = _genome_arrays(genome, names,
                                                              initial_activation)
    cap = bias.shape[0]
    in_idx = np.asarray(input_index, np.int64).reshape(-1)
    out_idx = np.asarray(output_index, np.int64).reshape(-1)
    sensor_names, actuator_names, (in_scale, in_off, out_scale, out_off) = _io_maps(
        io, sensor_names, actuator_names, in_idx, out_idx)
    _check_io_slots(in_idx, out_idx, alive, role, names, cap)

    slots = np.flatnonzero(alive)
    new_id = -np.ones(cap, np.int64)
    new_id[slots] = np.arange(len(slots))
    neurons = []
    for s in slots:
        kind = _ROLE_KIND.get(int(role[s]))
        if kind is None:
            raise ValueError(f"genome_to_controller: slot {s} has unknown role "
                             f"{int(role[s])} (allowed 0=input, 1=output, 2=hidden)")
        neurons.append({"id": int(new_id[s]), "kind": kind,
                        "bias": _finite_float(bias[s], f"bias of slot {s}"),
                        "name": names[s]})
    live = syn & alive[:, None] & alive[None, :] & (role != _ROLE_INPUT)[:, None]
    synapses = [{"from": int(new_id[frm]), "to": int(new_id[to]),
                 "weight": _finite_float(w[to, frm], f"weight[{to}, {frm}]")}
                for to, frm in zip(*np.nonzero(live))]  # row-major: sorted by (to, from)
    inputs = [{"neuron": int(new_id[s]), "sensor": sensor_names[k],
               "scale": _finite_float(in_scale[k], f"io.input_scale[{k}]"),
               "offset": _finite_float(in_off[k], f"io.input_offset[{k}]")}
              for k, s in enumerate(in_idx)]
    outputs = [{"neuron": int(new_id[s]), "actuator": actuator_names[k],
                "scale": _finite_float(out_scale[k], f"io.output_scale[{k}]"),
                "offset": _finite_float(out_off[k], f"io.output_offset[{k}]")}
               for k, s in enumerate(out_idx)]
    d = {"format": FORMAT, "model": str(model), "update_hz": update_hz,
         "neurons": neurons, "synapses": synapses, "inputs": inputs, "outputs": outputs,
         "initial_activation": [_finite_float(a_init[s], f"initial_activation[{s}]")
                                for s in slots]}
    if metadata is not None:
        d["metadata"] = _jsonable(dict(metadata))
    controller_from_dict(d, source="genome_to_controller")  # validate what we produce
    return d


def _genome_arrays(genome, names, initial_activation):
    """The genome's arrays as numpy (one network, shapes checked), names as str and the
    initial activation."""
    w = np.asarray(genome.weights, np.float64)
    syn = np.asarray(genome.syn_mask, bool)
    bias = np.asarray(genome.bias, np.float64)
    alive = np.asarray(genome.alive, bool)
    role = np.asarray(genome.role)
    if bias.ndim != 1:
        raise ValueError(f"genome_to_controller: expected ONE network (bias of shape (N,)),"
                         f" got bias of shape {bias.shape}; index the population first")
    cap = bias.shape[0]
    if w.shape != (cap, cap) or syn.shape != (cap, cap):
        raise ValueError(f"genome_to_controller: weights/syn_mask must be ({cap}, {cap}),"
                         f" got {w.shape} / {syn.shape}")
    names = [str(s) for s in names]
    if len(names) != cap:
        raise ValueError(f"genome_to_controller: {len(names)} names for capacity {cap}")
    a_init = np.asarray(initial_activation, np.float64).reshape(-1)
    if a_init.shape != (cap,):
        raise ValueError(f"genome_to_controller: initial_activation must have shape "
                         f"({cap},), got {a_init.shape}")
    return w, syn, bias, alive, role, names, a_init


def _io_maps(io, sensor_names, actuator_names, in_idx, out_idx):
    """Sensor / actuator names (ERS-7 defaults where None) and the I/O scales and
    offsets (``io``; None: ERS-7 defaults), one per input / output index."""
    if sensor_names is None or actuator_names is None:
        from neuroevo.envs import ers7  # lazy: only needed for the defaults
        sensor_names = ers7.SENSOR_NAMES if sensor_names is None else sensor_names
        actuator_names = ers7.JOINT_NAMES if actuator_names is None else actuator_names
    sensor_names = [str(s) for s in sensor_names]
    actuator_names = [str(s) for s in actuator_names]
    if io is None:
        from neuroevo.envs.ers7 import default_io
        io = default_io()
    in_scale, in_off, out_scale, out_off = (np.asarray(getattr(io, a), np.float64).reshape(-1)
                                            for a in ("input_scale", "input_offset",
                                                      "output_scale", "output_offset"))
    for what, arr, ref in (("sensor_names", sensor_names, in_idx),
                           ("io.input_scale", in_scale, in_idx),
                           ("io.input_offset", in_off, in_idx),
                           ("actuator_names", actuator_names, out_idx),
                           ("io.output_scale", out_scale, out_idx),
                           ("io.output_offset", out_off, out_idx)):
        if len(arr) != len(ref):
            raise ValueError(f"genome_to_controller: {what} has {len(arr)} entries, "
                             f"expected {len(ref)} (one per "
                             f"{'input' if ref is in_idx else 'output'}_index entry)")
    return sensor_names, actuator_names, (in_scale, in_off, out_scale, out_off)


def _check_io_slots(in_idx, out_idx, alive, role, names, cap):
    """Every input / output index is an alive slot of the right role."""
    for what, idx, want in (("input_index", in_idx, _ROLE_INPUT),
                            ("output_index", out_idx, _ROLE_OUTPUT)):
        for k, s in enumerate(idx):
            if not 0 <= s < cap:
                raise ValueError(f"genome_to_controller: {what}[{k}] = {s} out of range "
                                 f"0..{cap - 1}")
            if not alive[s]:
                raise ValueError(f"genome_to_controller: {what}[{k}] = slot {s} "
                                 f"({names[s]}) is not alive")
            if int(role[s]) != want:
                raise ValueError(f"genome_to_controller: {what}[{k}] = slot {s} "
                                 f"({names[s]}) has role {_ROLE_KIND.get(int(role[s]))!r},"
                                 f" expected {_ROLE_KIND[want]!r}")


# --------------------------------------------------------------------------------------
# Save / load / validate
# --------------------------------------------------------------------------------------

def save_controller(d: Mapping | Controller, path) -> Path:
    """Validate and write a controller dict (or a :class:`Controller`) as JSON.

    Atomic: written to a temporary file in the target directory, then ``os.replace``.
    Returns the path.
    """
    path = Path(path)
    if isinstance(d, Controller):
        d = d.raw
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
    W = _parse_synapses(d, source, is_input, names)
    in_neuron, in_sensor, in_scale, in_off = _parse_io(d, source, kinds, names, "inputs",
                                                       "sensor")
    out_neuron, out_act, out_scale, out_off = _parse_io(d, source, kinds, names, "outputs",
                                                        "actuator")

    a0_list = _list(d["initial_activation"], source, "initial_activation")
    if len(a0_list) != n:
        raise _err(source, "initial_activation", f"must have one value per neuron "
                                                 f"({n}), got {len(a0_list)}")
    a0 = np.array([_num(x, source, f"initial_activation[{i}]")
                   for i, x in enumerate(a0_list)])

    return Controller(
        W=W, bias=bias, is_input=is_input, kinds=tuple(kinds), names=tuple(names),
        input_neuron=np.array(in_neuron, np.int64), input_sensor=tuple(in_sensor),
        input_scale=np.array(in_scale), input_offset=np.array(in_off),
        output_neuron=np.array(out_neuron, np.int64), output_actuator=tuple(out_act),
        output_scale=np.array(out_scale), output_offset=np.array(out_off),
        a0=a0, model=model, update_hz=update_hz, raw=dict(d), source=source)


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


def _parse_synapses(d, source, is_input, names) -> np.ndarray:
    """The dense (n, n) weight matrix ``W[to, from]`` of ``d["synapses"]`` (no synapse
    onto an input, no duplicates)."""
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
    return W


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


# --------------------------------------------------------------------------------------
# Reference tick
# --------------------------------------------------------------------------------------

def controller_tick(ctrl: Controller, a, sensor_values):
    """One control tick (steps 1-4 of the module doc), numpy float64.

    a: (n,) activation before the tick (start with ``ctrl.a0``).
    sensor_values: (n_in,) raw sensor readings in ``ctrl.input_sensor`` order (rad).
    Returns ``(a_new (n,), ctrl_values (n_out,))``, the latter in ``ctrl.output_actuator``
    order. Does not modify ``a``. This is :func:`neuroevo.controller.tick` in float64.
    """
    a = np.asarray(a, np.float64)
    s = np.asarray(sensor_values, np.float64).reshape(-1)
    if a.shape != (ctrl.n,):
        raise ValueError(f"controller_tick: activation must have shape ({ctrl.n},), "
                         f"got {a.shape}")
    if s.shape != ctrl.input_neuron.shape:
        raise ValueError(f"controller_tick: expected {len(ctrl.input_neuron)} sensor "
                         f"values, got {s.shape[0]}")
    return controller.tick(_policy(ctrl), a, s, xp=np)


#: The tick arrays of a Controller (the same arrays, frozen), built once per controller.
_policy = functools.lru_cache(maxsize=64)(controller.from_export)
