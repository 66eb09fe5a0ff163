"""The tuning stage's parameter space: which continuous parameters of a flat controller
the ES changes (named groups, :data:`GROUPS`) and how a batch of normalised theta
vectors becomes a batch of genomes (:class:`ParamSpace`): ``value = base + scale[group]
* theta``, theta = 0 is the original controller.
"""
from __future__ import annotations

import dataclasses
import re
from typing import Mapping, Sequence

import numpy as np

from neuroevo import cpg, export
from neuroevo.convert import controller_to_genome, genome_to_controller_dict
from neuroevo.network import Genome
from neuroevo.tuning.ring import _ring_batch, cpg_indices, ring_info

__all__ = ["GROUPS", "DEFAULT_GROUPS", "DEFAULT_SCALES", "FREQ_BOUNDS", "ParamSpace"]

#: Parameter groups (see :class:`ParamSpace`).
GROUPS = ("freq", "posture", "drive", "sensor", "conn_bias", "feedback", "cpg_bias",
          "coupling", "hidden")
#: Groups tuned by default: frequency, posture, amplitudes, sensor links, connector
#: biases, connector -> CPG feedback.
DEFAULT_GROUPS = ("freq", "posture", "drive", "sensor", "conn_bias", "feedback")
#: Raw change per unit of theta, per group (Hz for "freq", weight / bias units else).
DEFAULT_SCALES = {"freq": 0.2, "posture": 0.15, "drive": 0.25, "sensor": 0.25,
                  "conn_bias": 0.05, "feedback": 0.02, "cpg_bias": 0.002,
                  "coupling": 0.1, "hidden": 0.1}
#: Frequency range (Hz) a tuned CPG may take.
FREQ_BOUNDS = (1.0, 3.5)


@dataclasses.dataclass(frozen=True)
class _Entry:
    group: str
    kind: str            # "bias" | "weight" | "freq"
    index: tuple         # (i,) or (to, from) or ()
    base: float
    name: str
    tie: str             # entries with the same tie key share one theta component


def _tie_key(name: str, tie: str) -> str:
    if tie == "none":
        return name
    # "pairs": LF/RF share, LH/RH share (the paper's module structure)
    return re.sub(r"\b(LF|RF)_", "F_", re.sub(r"\b(LH|RH)_", "H_", name))


def _bias_group(i: int, kind: str, is_conn, cpg_set) -> str:
    """The group of neuron ``i``'s bias (inputs have none: their bias is unused)."""
    if kind == "output":
        return "posture"
    if is_conn[i]:
        return "conn_bias"
    if i in cpg_set:
        return "cpg_bias"
    return "hidden"


def _weight_group(frm: int, to: int, kinds, is_conn, cpg_set) -> str:
    """The group of synapse ``frm -> to`` (not called for the ring's own synapses)."""
    if kinds[to] == "output" and kinds[frm] != "input":
        return "drive"
    if kinds[frm] == "input":
        return "sensor"
    if is_conn[frm] and to in cpg_set:
        return "feedback"
    if frm in cpg_set and is_conn[to]:
        return "coupling"
    return "hidden"


def _entries(c, groups, tie: str, ring) -> list[_Entry]:
    """The tuned parameters of controller ``c`` in ``groups``: the frequency first, then
    biases in neuron order, then weights in the file's synapse order."""
    names, kinds = c.names, c.kinds
    cpg_set = set(ring["index"].tolist()) if ring else set(cpg_indices(c).tolist())
    is_conn = np.array([nm.endswith("_C") and k == "hidden" for nm, k in zip(names, kinds)])

    entries: list[_Entry] = []
    if "freq" in groups:
        if ring is None or ring["freq_hz"] is None:
            raise ValueError(f"{c.source}: no oscillating CPG ring (CPG5..CPG8) found; "
                             f"drop 'freq' from the groups")
        entries.append(_Entry("freq", "freq", (), float(ring["freq_hz"]), "freq_hz",
                              "freq_hz"))
    for i in range(c.n):
        if kinds[i] == "input":
            continue
        grp = _bias_group(i, kinds[i], is_conn, cpg_set)
        if grp in groups:
            nm = f"bias:{names[i]}"
            entries.append(_Entry(grp, "bias", (i,), float(c.bias[i]), nm,
                                  _tie_key(nm, tie)))
    for s in c.raw["synapses"]:
        frm, to = s["from"], s["to"]
        if frm in cpg_set and to in cpg_set:
            continue  # the ring: only via freq
        grp = _weight_group(frm, to, kinds, is_conn, cpg_set)
        if grp in groups:
            nm = f"w:{names[frm]}->{names[to]}"
            entries.append(_Entry(grp, "weight", (to, frm), float(s["weight"]), nm,
                                  _tie_key(nm, tie)))
    return entries


class ParamSpace:
    """Continuous parameters theta of a controller, in normalised units.

    Groups (a parameter belongs to the first group that matches):

    ======== ===========================================================================
    freq     CPG frequency (Hz): the ring CPG5..CPG8 is rebuilt, :func:`cpg.ring_weights`
             at the ring's own alpha (1 value)
    posture  biases of the output neurons M1-M3 (set point offsets), one per output
    drive    weights of synapses into output neurons from non-input neurons (amplitude:
             connector -> M, M1 -> M3, ...)
    sensor   weights of synapses from input neurons (sensor feedback)
    conn_bias biases of the connector neurons (names ``*_C``)
    feedback weights connector -> CPG
    cpg_bias biases of CPG neurons (small: biases ~0.01 can stop the ring)
    coupling weights CPG -> connector
    hidden   all other synapses between non-ring neurons and other hidden biases
    ======== ===========================================================================

    ``value = base + scales[group] * theta``; ``tie="pairs"`` shares one theta component
    between the left and right leg of a pair (names ``LF_``/``RF_`` and ``LH_``/``RH_``),
    ``tie="none"`` (default) gives every leg its own. Synapses among the CPG ring are
    never tuned directly (only through ``freq``).
    """

    def __init__(self, ctrl, groups: Sequence[str] = DEFAULT_GROUPS,
                 scales: Mapping[str, float] | None = None, tie: str = "none",
                 freq_bounds=FREQ_BOUNDS):
        c = export.as_controller(ctrl)
        bad = [g for g in groups if g not in GROUPS]
        if bad:
            raise ValueError(f"unknown parameter group(s) {bad} (allowed: {GROUPS})")
        if tie not in ("none", "pairs"):
            raise ValueError(f"tie must be 'none' or 'pairs', got {tie!r}")
        self.ctrl = c
        self.groups = tuple(groups)
        self.scales = dict(DEFAULT_SCALES, **(scales or {}))
        self.tie = tie
        self.freq_bounds = tuple(float(x) for x in freq_bounds)
        self.genome, self.spec = controller_to_genome(c)
        self.ring = ring_info(c)
        entries = _entries(c, self.groups, tie, self.ring)
        self.entries = tuple(entries)
        keys = list(dict.fromkeys(e.tie for e in entries))
        self.names = tuple(keys)
        self.dim = len(keys)
        col = {k: n for n, k in enumerate(keys)}
        self._col = np.array([col[e.tie] for e in entries], np.int64)
        self._scale = np.array([self.scales[e.group] for e in entries], np.float64)
        self._base = np.array([e.base for e in entries], np.float64)
        self.group_of = tuple(entries[[e.tie for e in entries].index(k)].group for k in keys)
        kb = [n for n, e in enumerate(entries) if e.kind == "bias"]
        kw = [n for n, e in enumerate(entries) if e.kind == "weight"]
        self._kb = np.array(kb, np.int64)
        self._kw = np.array(kw, np.int64)
        self._bias_idx = np.array([entries[n].index[0] for n in kb], np.int64)
        self._w_to = np.array([entries[n].index[0] for n in kw], np.int64)
        self._w_from = np.array([entries[n].index[1] for n in kw], np.int64)
        self._kf = [n for n, e in enumerate(entries) if e.kind == "freq"]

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
        p = v.shape[0]
        g = self.genome
        w = np.broadcast_to(g.weights, (p,) + g.weights.shape).copy()
        b = np.broadcast_to(g.bias, (p,) + g.bias.shape).copy()
        if len(self._kb):
            b[:, self._bias_idx] = v[:, self._kb]
        if len(self._kw):
            w[:, self._w_to, self._w_from] = v[:, self._kw]
        if self._kf:
            ring = _ring_batch(v[:, self._kf[0]], self.ctrl.update_hz, self.ring["alpha"],
                               self.freq_bounds,
                               anchor=(self.ring["freq_hz"], self.ring["phi"]))
            ri = self.ring["index"]
            w[:, ri[:, None], ri[None, :]] = ring
        rep = lambda x: np.broadcast_to(x, (p,) + x.shape)  # noqa: E731
        return Genome(weights=w, syn_mask=rep(g.syn_mask), syn_mode=rep(g.syn_mode),
                      bias=b, alive=rep(g.alive), role=rep(g.role),
                      neuron_mode=rep(g.neuron_mode))

    def controller(self, theta, metadata: Mapping | None = None) -> dict:
        """The controller dict at ``theta`` (exact :func:`cpg.ring_weights` ring)."""
        g1 = self.genomes(np.asarray(theta)[None])
        g = Genome(*(np.array(x[0]) for x in g1))
        if self._kf and self.frequency(theta) == self.ring["freq_hz"]:
            ri = self.ring["index"]  # unchanged frequency: the original ring, bit for bit
            g.weights[ri[:, None], ri[None, :]] = self.genome.weights[ri[:, None], ri[None, :]]
        elif self._kf:
            f = self.frequency(theta)
            ri = self.ring["index"]
            g.weights[ri[:, None], ri[None, :]] = cpg.ring_weights(
                f, self.ctrl.update_hz, self.ring["alpha"])
        return genome_to_controller_dict(g, self.spec, self.ctrl, metadata)

    def describe(self, theta) -> dict:
        """{parameter name: raw value} at ``theta`` (one entry per theta component)."""
        v = self.values(theta)[0]
        first = {}
        for n, e in enumerate(self.entries):
            first.setdefault(e.tie, float(v[n]))
        return first
