"""The tuning stage's parameter space: which continuous parameters of a robot network
the ES changes (named groups, :data:`GROUPS`) and how a batch of normalised theta
vectors becomes a batch of genomes (:class:`ParamSpace`): ``value = base + scale[group]
* theta``, theta = 0 is the original network. The space works on the network's pytree
(``Genome``, its wiring ``controller.Controller`` and :class:`neuroevo.core.controller.Roles`);
a controller file is converted once (:class:`ParamSpace`), an assembled network is used
directly (:meth:`ParamSpace.from_genome`).
"""
from __future__ import annotations

import dataclasses
from typing import Mapping, Sequence

import numpy as np

from neuroevo.analysis.tuning.ring import _ring_batch, ring_of
from neuroevo.core import controller as _ctl
from neuroevo.core import cpg, export, network
from neuroevo.core.controller import LEGS
from neuroevo.core.network import INPUT, OUTPUT, Genome

__all__ = ["GROUPS", "DEFAULT_GROUPS", "DEFAULT_SCALES", "FREQ_BOUNDS", "ParamSpace"]

#: Parameter groups (see :class:`ParamSpace`).
GROUPS = ("freq", "posture", "drive", "sensor", "conn_bias", "feedback", "cpg_bias",
          "coupling", "hidden", "tropism")
#: Groups tuned by default: frequency, posture, amplitudes, sensor links, connector
#: biases, connector -> CPG feedback.
DEFAULT_GROUPS = ("freq", "posture", "drive", "sensor", "conn_bias", "feedback")
#: Raw change per unit of theta, per group (Hz for "freq", weight / bias units else).
DEFAULT_SCALES = {"freq": 0.2, "posture": 0.15, "drive": 0.25, "sensor": 0.25,
                  "conn_bias": 0.05, "feedback": 0.02, "cpg_bias": 0.002,
                  "coupling": 0.1, "hidden": 0.1, "tropism": 0.02}
#: Frequency range (Hz) a tuned CPG may take.
FREQ_BOUNDS = (1.0, 3.5)


@dataclasses.dataclass(frozen=True)
class _Entry:
    group: str
    kind: str            # "bias" | "weight" | "freq"
    index: tuple         # (i,) or (to, from) or ()
    base: float
    name: str            # display name (the first entry of a tie key names its component)
    tie: object          # entries with the same tie key share one theta component


def _neurons(roles, alive, names, tie: str):
    """Per neuron: its tie key and display name. ``tie="pairs"``: a leg neuron's key is
    (LF/RF = 0 or LH/RH = 1, its position among its leg's alive neurons), shown as
    ``F_`` / ``H_`` + its name without the leg prefix."""
    keys, labels = list(range(len(alive))), list(names)
    for leg in range(4) if tie == "pairs" else ():
        for pos, i in enumerate(np.flatnonzero((roles.leg == leg) & alive)):
            keys[i] = (leg // 2, pos)
            labels[i] = "FH"[leg // 2] + "_" + names[i].removeprefix(LEGS[leg] + "_")
    return keys, labels


def _bias_group(i: int, role, roles) -> str:
    """The group of neuron ``i``'s bias (inputs have none: their bias is unused)."""
    if role[i] == OUTPUT:
        return "posture"
    if roles.connector[i]:
        return "conn_bias"
    if roles.cpg[i]:
        return "cpg_bias"
    return "hidden"


def _weight_group(frm: int, to: int, role, roles) -> str:
    """The group of synapse ``frm -> to`` (not called for the ring's own synapses)."""
    if role[to] == OUTPUT and role[frm] != INPUT:
        return "drive"
    if role[frm] == INPUT and roles.leg[frm] < 0:
        return "tropism"
    if role[frm] == INPUT:
        return "sensor"
    if roles.connector[frm] and roles.cpg[to]:
        return "feedback"
    if roles.cpg[frm] and roles.connector[to]:
        return "coupling"
    return "hidden"


def _entries(g: Genome, roles, names, groups, tie: str, ring) -> list[_Entry]:
    """The tuned parameters of network ``g`` in ``groups``: the frequency first, then the
    biases of alive non-input neurons in neuron order, then the weights of the synapses
    the exporter writes (between alive neurons, not onto inputs) in (to, from) order."""
    role, alive = np.asarray(g.role), np.asarray(g.alive, bool)
    keys, labels = _neurons(roles, alive, names, tie)
    entries: list[_Entry] = []
    if "freq" in groups:
        if ring is None or ring["freq_hz"] is None:
            raise ValueError("no oscillating CPG ring (4 neurons roles.cpg, CPG5..CPG8 in "
                             "a file) found; drop 'freq' from the groups")
        entries.append(_Entry("freq", "freq", (), float(ring["freq_hz"]), "freq_hz",
                              "freq_hz"))
    for i in np.flatnonzero(alive & (role != INPUT)):
        grp = _bias_group(i, role, roles)
        if grp in groups:
            entries.append(_Entry(grp, "bias", (i,), float(g.bias[i]), f"bias:{labels[i]}",
                                  ("bias", keys[i])))
    live = np.asarray(g.syn_mask, bool) & alive[:, None] & alive[None, :]
    for to, frm in zip(*np.nonzero(live & (role != INPUT)[:, None])):
        if roles.cpg[frm] and roles.cpg[to]:
            continue  # the ring: only via freq
        grp = _weight_group(frm, to, role, roles)
        if grp in groups:
            own = grp == "tropism"   # per leg, named by the leg's own neuron
            entries.append(_Entry(grp, "weight", (to, frm), float(g.weights[to, frm]),
                                  f"w:{labels[frm]}->{names[to] if own else labels[to]}",
                                  (frm, to) if own else (keys[frm], keys[to])))
    return entries


class ParamSpace:
    """Continuous parameters theta of a robot network, in normalised units.

    Groups (a parameter belongs to the first group that matches; roles from
    :class:`neuroevo.core.controller.Roles`):

    ======== ===========================================================================
    freq     CPG frequency (Hz): the ring (``roles.cpg``) is rebuilt,
             :func:`cpg.ring_weights` at the ring's own alpha (1 value)
    posture  biases of the output neurons M1-M3 (set point offsets), one per output
    drive    weights of synapses into output neurons from non-input neurons (amplitude:
             connector -> M, M1 -> M3, ...)
    sensor   weights of synapses from the joint-angle inputs (sensor feedback)
    conn_bias biases of the connector neurons (``roles.connector``)
    feedback weights connector -> CPG
    cpg_bias biases of CPG neurons (small: biases ~0.01 can stop the ring)
    coupling weights CPG -> connector
    hidden   all other synapses between non-ring neurons and other hidden biases
    tropism  weights of synapses from the follow-ball task's tropism inputs
             (:mod:`neuroevo.simulation.ball`), never tied: they steer left and right
    ======== ===========================================================================

    ``value = base + scales[group] * theta``; ``tie="pairs"`` shares one theta component
    between the left and right leg of a pair (``roles.leg`` LF with RF, LH with RH, the
    same position in the leg module), ``tie="none"`` (default) gives every leg its own.
    Synapses among the CPG ring are never tuned directly (only through ``freq``).

    ``ParamSpace(ctrl, ...)``: a controller (Controller / dict / path) of the ERS-7's 12
    joint sensors and actuators, converted once: its wiring ``spec`` is the controller
    in joint order (``controller.reorder``) in float32, its genome
    ``network.from_controller`` of that (roles from the neuron names); :meth:`controller`
    writes its inputs and outputs in joint order and its numbers as float32.
    :meth:`from_genome`: a network given as its pytree. Parameter names use the neuron
    names (``bias:LF_M1``, ``w:LF_C->LF_M1``; tied: ``bias:F_M1``).
    """

    def __init__(self, ctrl, groups: Sequence[str] = DEFAULT_GROUPS,
                 scales: Mapping[str, float] | None = None, tie: str = "none",
                 freq_bounds=FREQ_BOUNDS):
        from neuroevo.simulation import ball
        from neuroevo.simulation.envs.ers7 import JOINT_NAMES, SENSOR_NAMES

        c = export.as_controller(ctrl)
        sensors = ball.SENSOR_NAMES if ball.is_ball_controller(c) else SENSOR_NAMES
        spec = _ctl.cast(_ctl.reorder(c, sensors, JOINT_NAMES), np.float32)
        genome = network.from_controller(spec)
        try:
            self._build(genome, spec, spec.roles, c.update_hz,
                        groups, scales, tie, freq_bounds, c.names)
        except ValueError as e:          # bad input: the error names the file
            raise ValueError(f"{c.source}: {e}") from None
        self.ctrl = c

    @classmethod
    def from_genome(cls, genome: Genome, spec, roles, update_hz: float,
                    groups: Sequence[str] = DEFAULT_GROUPS,
                    scales: Mapping[str, float] | None = None, tie: str = "none",
                    freq_bounds=FREQ_BOUNDS, names: Sequence[str] | None = None):
        """The space of one network ``genome`` (numpy or jax) with its ``spec``
        (the wiring, ``rollout.make_spec``), ``roles`` (``RobotLayout.roles()``; None: the
        spec's, which ``rollout.make_spec`` takes from the layout) and control rate;
        ``names``: neuron names for the parameter names (default ``n0``, ``n1``, ...).
        Such a space has no controller file (:meth:`controller` needs ``ParamSpace(ctrl)``).
        """
        self = cls.__new__(cls)
        roles = spec.roles if roles is None else roles
        if roles is None:
            raise ValueError("ParamSpace.from_genome needs the neurons' roles: pass roles= "
                             "or a spec from rollout.make_spec")
        g = Genome(*(np.asarray(x) for x in genome))
        names = [f"n{i}" for i in range(g.bias.shape[0])] if names is None else names
        self._build(g, spec, roles, update_hz, groups, scales, tie, freq_bounds, names)
        self.ctrl = None
        return self

    def _build(self, genome, spec, roles, update_hz, groups, scales, tie, freq_bounds,
               names):
        bad = [g for g in groups if g not in GROUPS]
        if bad:
            raise ValueError(f"unknown parameter group(s) {bad} (allowed: {GROUPS})")
        if tie not in ("none", "pairs"):
            raise ValueError(f"tie must be 'none' or 'pairs', got {tie!r}")
        self.groups, self.tie, self.update_hz = tuple(groups), tie, float(update_hz)
        self.scales = dict(DEFAULT_SCALES, **(scales or {}))
        self.freq_bounds = tuple(float(x) for x in freq_bounds)
        self.genome, self.spec, self.roles = genome, spec, roles
        self.ring = ring_of(np.where(genome.syn_mask, genome.weights, 0), roles.cpg,
                            self.update_hz)
        entries = _entries(genome, roles, names, self.groups, tie, self.ring)
        self.entries = tuple(entries)
        col = {}   # theta component of each tie key, in order of first appearance
        self._col = np.array([col.setdefault(e.tie, len(col)) for e in entries], np.int64)
        self._first = np.unique(self._col, return_index=True)[1]   # first entry of each
        self.names = tuple(entries[n].name for n in self._first)
        self.group_of = tuple(entries[n].group for n in self._first)
        self.dim = len(col)
        self._scale = np.array([self.scales[e.group] for e in entries], np.float64)
        self._base = np.array([e.base for e in entries], np.float64)
        at = {k: [n for n, e in enumerate(entries) if e.kind == k]
              for k in ("bias", "weight", "freq")}
        self._kb, self._kw = (np.array(at[k], np.int64) for k in ("bias", "weight"))
        self._bias_idx = np.array([entries[n].index[0] for n in at["bias"]], np.int64)
        self._w_to, self._w_from = np.array([entries[n].index for n in at["weight"]],
                                            np.int64).reshape(-1, 2).T
        self._kf = at["freq"]

    # ---------------------------------------------------------------- theta -> values
    def values(self, thetas) -> np.ndarray:
        """(P, D) or (D,) theta -> (P, n_entries) raw values (frequency clipped)."""
        th = np.atleast_2d(np.asarray(thetas, np.float64))
        if th.shape[-1] != self.dim:
            raise ValueError(f"theta must have {self.dim} components, got {th.shape[-1]}")
        v = self._base + self._scale * th[:, self._col]
        for n in self._kf:
            v[:, n] = np.clip(v[:, n], *self.freq_bounds)
        return v

    def frequency(self, theta) -> float | None:
        """CPG frequency (Hz) at ``theta`` (None if 'freq' is not tuned)."""
        if not self._kf:
            return None if self.ring is None else self.ring["freq_hz"]
        return float(self.values(theta)[0, self._kf[0]])

    def genomes(self, thetas) -> Genome:
        """A batch of genomes (numpy, leading axis P) for a (P, D) batch of theta."""
        v = self.values(thetas)
        g = Genome(*(np.broadcast_to(x, (v.shape[0],) + x.shape) for x in self.genome))
        w, b = g.weights.copy(), g.bias.copy()
        b[:, self._bias_idx] = v[:, self._kb]
        w[:, self._w_to, self._w_from] = v[:, self._kw]
        if self._kf:
            ring = _ring_batch(v[:, self._kf[0]], self.update_hz, self.ring["alpha"],
                               self.freq_bounds,
                               anchor=(self.ring["freq_hz"], self.ring["phi"]))
            ri = self.ring["index"]
            w[:, ri[:, None], ri[None, :]] = ring
        return g._replace(weights=w, bias=b)

    def controller(self, theta, metadata: Mapping | None = None) -> dict:
        """The controller dict at ``theta`` (exact :func:`cpg.ring_weights` ring; the
        names, I/O maps, model and, with ``metadata`` None, the metadata of the space's
        controller file)."""
        if self.ctrl is None:
            raise ValueError("a ParamSpace.from_genome has no controller file; build it "
                             "with ParamSpace(ctrl) to write controllers")
        g1 = self.genomes(np.asarray(theta)[None])
        g = Genome(*(np.array(x[0]) for x in g1))
        if self._kf:  # an unchanged frequency keeps the original ring, bit for bit
            ri, f = np.ix_(self.ring["index"], self.ring["index"]), self.frequency(theta)
            g.weights[ri] = (self.genome.weights[ri] if f == self.ring["freq_hz"] else
                             cpg.ring_weights(f, self.update_hz, self.ring["alpha"]))
        meta = {} if metadata is None else {"metadata": metadata}
        return export.to_dict(network.to_controller(g, self.spec), **meta)

    def describe(self, theta) -> dict:
        """{parameter name: raw value} at ``theta`` (one entry per theta component)."""
        return dict(zip(self.names, self.values(theta)[0, self._first].tolist()))
