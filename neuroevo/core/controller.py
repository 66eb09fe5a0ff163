"""The controller record and its tick, written once for every backend.

:class:`Controller` is the one record of a controller: its tick arrays (effective
weights, biases, the sensor / servo maps, initial activation), its synapse mask, its
neurons' :class:`Roles` and :class:`Info` (names, kinds, sensor and actuator names,
model, control rate, metadata). Evolution's genomes become one (with a leading (P,) for
a population) through ``network.to_controller``; a ``neuroevo-controller/1`` file is one
(:mod:`neuroevo.core.export` reads and writes it); the rollouts, the C backend, the speed
protocol, tuning and the C++ generator all take it.

:func:`tick`: inputs, eq. 1 of ``network.py``, set points, over an array namespace
``xp`` (``jax.numpy`` or ``numpy``), for one network (N,) or a batch (P, N): the MJX
rollout (jax float32), the C backend (numpy float32 or jitted jax) and the reference run
of a file (numpy float64, what the generated C++ is tested against). Imports numpy only,
and nothing of neuroevo.

:class:`Roles`: what each neuron is in the robot network (its leg, connector, CPG ring),
the structure the tuning stage works on. An assembled network's roles come from its
layout (``modules.RobotLayout.roles``); a file serialises them as its neuron names
(:func:`roles_from_names`): leg neurons ``{leg}_{slot}`` (``LF_M1``, ``RH_H7``; leg in
:data:`LEGS`), a leg's connector ``{leg}_C`` (hidden), the CPG ring ``CPG5``..``CPG8``.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, NamedTuple

import numpy as np

#: Robot leg order (``Roles.leg`` indexes it; ``modules.LEGS``).
LEGS = ("LF", "RF", "LH", "RH")


@dataclass(frozen=True, eq=False)
class Info:
    """The static part of a :class:`Controller`: per neuron slot its name and kind
    ("input" / "output" / "hidden"), per input its sensor, per output its actuator
    (MJCF names), the repo-relative MJCF model, the control rate as written in a file
    (``update_hz``), free-form ``metadata`` (None: none) and ``source`` (a file path,
    for messages). Not a pytree leaf (``network`` registers it as static)."""

    names: tuple
    kinds: tuple
    sensors: tuple
    actuators: tuple
    model: str = "models/ers7_scene.xml"
    update_hz: Any = 125
    metadata: Any = None
    source: str = "<dict>"

    def replace(self, **kw) -> "Info":
        return replace(self, **kw)


class Controller(NamedTuple):
    """A controller; a population adds ``(P,)`` in front of the network fields (weights
    .. alive, syn_mask); the maps, roles and info stay unbatched. The tick reads the
    fields from ``weights`` to ``output_offset``; a wiring (the maps shared by a
    population, ``rollout.make_spec``) has the network fields None."""

    weights: Any             # (..., N, N) effective weights [to, from], masks applied
    bias: Any                # (..., N)
    is_input: Any            # (..., N) bool
    alive: Any               # (..., N) bool
    input_index: Any         # (k_in,) int, neuron fed by each sensor
    input_scale: Any         # (k_in,)  a_in = input_scale * q + input_offset
    input_offset: Any        # (k_in,)
    output_index: Any        # (k_out,) int, neuron driving each actuator
    output_scale: Any        # (k_out,) u = output_offset + output_scale * tanh(a_out)
    output_offset: Any       # (k_out,)
    initial_activation: Any  # (N,) activation at reset
    roles: Any = None        # Roles (leg, connector, CPG per neuron), or None if unknown
    syn_mask: Any = None     # (..., N, N) bool, synapses a file lists (none onto inputs)
    info: Info | None = None

    @property
    def n(self) -> int:
        """Neuron slots N."""
        return int(np.shape(self.initial_activation)[-1])

    # the static Info's fields, read through the record
    names = property(lambda self: self.info.names, doc="Neuron names.")
    kinds = property(lambda self: self.info.kinds, doc="Neuron kinds.")
    sensors = property(lambda self: self.info.sensors, doc="Sensor names, in tick order.")
    actuators = property(lambda self: self.info.actuators, doc="Actuator names, in tick order.")
    model = property(lambda self: self.info.model, doc="The MJCF model file.")

    @property
    def update_hz(self) -> float:
        return float(self.info.update_hz)

    @property
    def metadata(self) -> dict:
        return dict(self.info.metadata or {})

    @property
    def source(self) -> str:
        return self.info.source

    @property
    def n_synapses(self) -> int:
        return int(np.count_nonzero(self.syn_mask))


class Roles(NamedTuple):
    """Per-neuron roles of a robot network, (N,) numpy arrays (a pytree)."""

    leg: Any        # int, leg of a leg-module neuron (0..3, LEGS order), -1 for none
    connector: Any  # bool, a leg's connector neuron
    cpg: Any        # bool, a neuron of the CPG ring (in ring order)


def roles_from_names(names, kinds) -> Roles:
    """The :class:`Roles` a controller file's neuron ``names`` and ``kinds`` ("input" /
    "output" / "hidden") serialise (module docstring)."""
    leg = np.array([LEGS.index(n[:2]) if n[:2] in LEGS and n[2:3] == "_" else -1
                    for n in names], np.int64)
    conn = [g >= 0 and n[3:] == "C" and k == "hidden" for n, k, g in zip(names, kinds, leg)]
    cpg = [n[:3] == "CPG" and n[3:].isdigit() for n in names]
    return Roles(leg, np.array(conn, bool), np.array(cpg, bool))


def cast(c: Controller, dtype=np.float32) -> Controller:
    """``c`` in numpy: floats as ``dtype``, flags bool, indices ``np.intp``."""
    def one(name, x):
        if name == "info" or x is None:
            return x
        if name == "roles":
            return Roles(*(np.asarray(r) for r in x))
        x = np.asarray(x)
        return x.astype(np.intp if name.endswith("_index") else
                        bool if x.dtype == bool else dtype)

    return Controller(*(one(k, v) for k, v in zip(Controller._fields, c)))


def pad(c: Controller, capacity: int) -> Controller:
    """ONE controller padded to ``capacity`` neuron slots (dead, hidden, unnamed, no
    synapses, no roles); the tick of the padded controller is the same."""
    n, cap = c.n, int(capacity)
    if cap < n:
        raise ValueError(f"capacity {cap} is smaller than the controller's {n} neurons")
    p1, p2 = (0, cap - n), ((0, cap - n), (0, cap - n))
    roles = None if c.roles is None else Roles(np.pad(c.roles.leg, p1, constant_values=-1),
                                               np.pad(c.roles.connector, p1),
                                               np.pad(c.roles.cpg, p1))
    info = c.info.replace(names=tuple(c.info.names) + ("",) * (cap - n),
                          kinds=tuple(c.info.kinds) + ("hidden",) * (cap - n))
    return c._replace(weights=np.pad(c.weights, p2), bias=np.pad(c.bias, p1),
                      is_input=np.pad(c.is_input, p1), alive=np.pad(c.alive, p1),
                      initial_activation=np.pad(c.initial_activation, p1), roles=roles,
                      syn_mask=np.pad(c.syn_mask, p2), info=info)


def reorder(c: Controller, sensors, actuators) -> Controller:
    """``c`` with its inputs in the order of the sensor names ``sensors`` and its outputs
    in that of the actuator names ``actuators`` (what a rollout feeds and drives).
    Raises ValueError naming ``c.info.source`` unless ``c`` has exactly these."""
    have_s, have_a = list(c.info.sensors), list(c.info.actuators)
    if sorted(have_s) != sorted(sensors) or sorted(have_a) != sorted(actuators):
        want = list(sensors) + list(actuators)
        missing = [x for x in want if x not in have_s + have_a]
        extra = [x for x in have_s + have_a if x not in want]
        raise ValueError(f"{c.info.source}: needs exactly the sensors {list(sensors)} and "
                         f"actuators {list(actuators)} as inputs / outputs; missing: "
                         f"{missing}, extra: {extra}")
    ik = np.array([have_s.index(s) for s in sensors], np.int64)
    ok = np.array([have_a.index(a) for a in actuators], np.int64)
    return c._replace(
        input_index=np.asarray(c.input_index)[ik], input_scale=np.asarray(c.input_scale)[ik],
        input_offset=np.asarray(c.input_offset)[ik],
        output_index=np.asarray(c.output_index)[ok],
        output_scale=np.asarray(c.output_scale)[ok],
        output_offset=np.asarray(c.output_offset)[ok],
        info=c.info.replace(sensors=tuple(sensors), actuators=tuple(actuators)))


def synapses(c: Controller) -> list:
    """``(from, to, weight)`` of the synapses of one controller, sorted by (to, from)."""
    mask = np.asarray(c.syn_mask, bool)
    w = np.asarray(c.weights, np.float64)
    return [(int(f), int(t), float(w[t, f])) for t, f in zip(*np.nonzero(mask))]


def update(w, bias, is_input, alive, a, xp=np):
    """Eq. 1 on ``a`` (..., N), input buffers set: ``o = a`` (inputs) or ``tanh(a)``, 0 if
    dead; ``a' = bias + W o``, inputs keep ``a``, dead neurons 0."""
    zero = xp.zeros((), a.dtype)
    o = xp.where(alive, xp.where(is_input, a, xp.tanh(a)), zero)
    new = bias + (w @ o if o.ndim == 1 else xp.matmul(w, o[..., None])[..., 0])
    return xp.where(alive, xp.where(is_input, a, new), zero)


def tick(c: Controller, a, q, xp=np):
    """One control tick in namespace ``xp``; a (N,) or (P, N) activations, q (k_in,) or
    (P, k_in) sensor readings (rad, in ``input_index`` order) -> ``(a_new, u)``, u the
    set points (rad, ``output_index`` order). In order:
    (1) ``a[input_index] = input_scale * q + input_offset``; (2)-(3) :func:`update`;
    (4) ``u = output_offset + output_scale * tanh(a_new[output_index])``. ``a`` is kept."""
    if xp is not np:
        a = a.at[..., c.input_index].set(c.input_scale * q + c.input_offset)
        new = update(c.weights, c.bias, c.is_input, c.alive, a, xp)
        return new, c.output_offset + c.output_scale * xp.tanh(new[..., c.output_index])
    with np.errstate(over="ignore", invalid="ignore"):   # overflow -> NaN -> invalid
        a = a.copy()
        a[..., c.input_index] = c.input_scale * q + c.input_offset
        new = update(c.weights, c.bias, c.is_input, c.alive, a, xp)
        return new, c.output_offset + c.output_scale * np.tanh(new[..., c.output_index])
