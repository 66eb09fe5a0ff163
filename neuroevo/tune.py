"""Machine tuning of an evolved controller's continuous parameters (paper section 3).

The paper tuned the CPG frequency (2.2 Hz -> 1.8 Hz) and the leg posture (output biases)
by hand after evolution, and equalised the legs' signals so that the robot walked
straight; it noted that "this was done manually, but could have been done using
evolution". This module does it with an evolution strategy:

* :func:`controller_to_genome` turns a flat ``neuroevo-controller/1`` controller into
  the padded :class:`neuroevo.network.Genome` + :class:`neuroevo.rollout.ControllerSpec`
  form of the population rollout (exact round trip with
  :func:`neuroevo.export.genome_to_controller`, see :func:`genome_to_controller_dict`).
* :class:`ParamSpace` picks continuous parameters theta of that genome in named groups
  (:data:`GROUPS`) and maps a batch of theta vectors to a batch of genomes. Theta is in
  normalised units: ``value = base + scale[group] * theta`` (theta = 0 is the original
  controller).
* :func:`es_optimize`: OpenAI-ES (Salimans et al. 2017): antithetic Gaussian samples,
  centred-rank fitness shaping, the gradient estimate fed to ``optax.adam`` (ascent:
  the negated estimate is the "gradient" of a minimisation). Pure numpy/optax, any
  objective ``f(thetas (P, D), key) -> scores (P,)`` -- tested without physics.
* :func:`make_speed_objective`: the physics objective, a batch of perturbed controllers
  run through :func:`neuroevo.backends.make_population_rollout` (``backend="auto"``:
  batched MJX on an accelerator, C MuJoCo on a CPU) on the flat scene; common random
  numbers (one reset key per iteration for the whole population).
* :func:`tune`: all of it -> (tuned controller dict, history).

Objective (per candidate, one episode of ``episode_s`` s, or the mean of ``episodes``)::

    speed = (x(T) - x(T_runup)) / (T - T_runup)           flying start, cm/s
    score = speed - drift_weight * drift                   walking
    score = FALL_SCORE + 10 * ticks_alive / T              fallen (below every walker)
    score = WORST_SCORE                                    simulation diverged

``rollout.RolloutResult`` reports the distance at the END of the run only, so the
distance at the end of the run-up comes from a second rollout of ``T_runup`` ticks
with the same genomes and key (both backends are deterministic, so it is the same
trajectory prefix; costs ``runup_s / episode_s`` extra). ``drift`` = ``100 * |y(T) -
y(T_runup)| / (x(T) - x(T_runup))`` cm of sideways (world y) displacement per metre
walked, penalised through the lateral speed ``100 |y(T) - y(T_runup)| / (T - T_runup)``
cm/s (= speed * drift / 100, well behaved for slow candidates); RolloutResult has no y, so it is read from the C MuJoCo backend's worlds after
each call (``fn.worlds(P).qpos``, the final states); with the MJX backend drift is not
available and the penalty is skipped (reported in the history).

Domain randomisation (issue 12, ``randomization``: a :class:`neuroevo.randomization.Ranges`
or a dict like ``randomization.DEFAULT_RANGES``): every rollout call passes the ranges
to the backend, which draws one robot per reset key (``randomization.sample``); the ES
keeps common random numbers, so within an iteration every candidate meets the same
``episodes`` robots (keys split from the iteration key; the run-up rollout reuses the
episode's key, hence its robot), and each iteration meets new ones. The score is the
mean over those robots (a fall on any of them costs ``FALL_SCORE / episodes``). With
``dr_nominal`` the first of the ``episodes`` robots is the nominal one (the score then
weighs the nominal robot 1 / episodes, the random ones the rest).
"""
from __future__ import annotations

import dataclasses
import functools
import math
import re
import time
from typing import Callable, Mapping, Sequence

import numpy as np

from neuroevo import cpg, export
from neuroevo.network import CONSISTENT, DYNAMIC, HIDDEN, INPUT, OUTPUT, Genome

__all__ = [
    "GROUPS", "DEFAULT_GROUPS", "DEFAULT_SCALES", "FALL_SCORE", "WORST_SCORE",
    "controller_to_genome", "genome_to_controller_dict", "ring_info", "ParamSpace",
    "centered_ranks", "es_optimize", "make_speed_objective", "tune",
]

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
#: Score of a fallen individual (plus up to 10 for the time it stayed up).
FALL_SCORE = -1000.0
#: Score of a diverged simulation.
WORST_SCORE = -1.0e6
#: Frequency range (Hz) a tuned CPG may take.
FREQ_BOUNDS = (1.0, 3.5)
_PHI_GRID_STEP = 0.25

_CPG_NAME = re.compile(r"^CPG\d+$")
_LEG_PREFIX = re.compile(r"^(LF|RF|LH|RH)_")


# ======================================================================================
# Controller <-> genome
# ======================================================================================

def _joint_names():
    from neuroevo.envs import ers7
    return ers7.JOINT_NAMES


def controller_to_genome(ctrl, capacity: int | None = None):
    """A flat controller -> ``(Genome, ControllerSpec)`` for the population rollout.

    ctrl: Controller, controller dict or JSON path. Its inputs must be the 12 joint
    sensors ``{joint}_pos`` and its outputs the 12 actuators of the ERS-7 (any order in
    the file; the spec lists them in ``ers7.JOINT_NAMES`` order, as the rollout needs).
    capacity: pad the genome to this many slots (default: the controller's neurons).

    The genome is numpy with canonical dtypes (float32 weights/biases): neuron ``i`` of
    the file is slot ``i``; every listed synapse is present (``syn_mask``), including
    zero-weight ones; roles from the kinds; protection modes (not stored in the file)
    are CONSISTENT for neurons and DYNAMIC for synapses -- they do not affect a rollout.
    The spec's scales / offsets / initial activation are float32.

    Round trip: ``genome_to_controller_dict(genome, spec, ctrl)`` gives back the
    controller's dict exactly when its numbers are float32-representable (true for
    every controller written by :func:`export.genome_to_controller`) and its synapses
    are listed in (to, from) order (the exporter's order).
    """
    from neuroevo import rollout

    c = export.as_controller(ctrl)
    n = c.n
    cap = n if capacity is None else int(capacity)
    if cap < n:
        raise ValueError(f"capacity {cap} is smaller than the controller's {n} neurons")
    joints = _joint_names()
    sens = {s: k for k, s in enumerate(c.input_sensor)}
    acts = {a: k for k, a in enumerate(c.output_actuator)}
    missing = [f"{j}_pos" for j in joints if f"{j}_pos" not in sens] + \
              [j for j in joints if j not in acts]
    if missing or len(sens) != 12 or len(acts) != 12:
        raise ValueError(f"{c.source}: the rollout needs exactly the 12 ERS-7 joint sensors "
                         f"and actuators as inputs/outputs; missing or extra: "
                         f"{missing or 'extra entries'}")
    ik = np.array([sens[f"{j}_pos"] for j in joints])
    ok = np.array([acts[j] for j in joints])

    w = np.zeros((cap, cap), np.float32)
    mask = np.zeros((cap, cap), bool)
    for s in c.raw["synapses"]:
        w[s["to"], s["from"]] = s["weight"]
        mask[s["to"], s["from"]] = True
    bias = np.zeros(cap, np.float32)
    bias[:n] = c.bias  # (input biases are ignored by eq. 1 but kept for the round trip)
    role = np.full(cap, HIDDEN, np.int8)
    role[:n] = [{"input": INPUT, "output": OUTPUT, "hidden": HIDDEN}[k] for k in c.kinds]
    alive = np.zeros(cap, bool)
    alive[:n] = True
    g = Genome(weights=w, syn_mask=mask, syn_mode=np.full((cap, cap), DYNAMIC, np.int8),
               bias=bias, alive=alive, role=role,
               neuron_mode=np.where(alive, CONSISTENT, DYNAMIC).astype(np.int8))
    a0 = np.zeros(cap, np.float32)
    a0[:n] = c.a0
    import jax.numpy as jnp
    spec = rollout.ControllerSpec(
        input_index=jnp.asarray(c.input_neuron[ik], jnp.int32),
        output_index=jnp.asarray(c.output_neuron[ok], jnp.int32),
        input_scale=jnp.asarray(c.input_scale[ik], jnp.float32),
        input_offset=jnp.asarray(c.input_offset[ik], jnp.float32),
        output_scale=jnp.asarray(c.output_scale[ok], jnp.float32),
        output_offset=jnp.asarray(c.output_offset[ok], jnp.float32),
        initial_activation=jnp.asarray(a0, jnp.float32))
    return g, spec


def genome_to_controller_dict(genome, spec, like, metadata: Mapping | None = None) -> dict:
    """The inverse of :func:`controller_to_genome`: a controller dict of ``genome``.

    like: the controller it came from (names, model, update_hz, the order of its inputs
    and outputs in the file); metadata: replaces the controller's metadata (default:
    keep it). Slots beyond the controller's neurons must be unused.
    """
    c = export.as_controller(like)
    n = c.n
    g = Genome(*(np.asarray(x) for x in genome))
    if g.alive[n:].any():
        raise ValueError("genome has alive slots beyond the controller's neurons")
    g = Genome(g.weights[:n, :n], g.syn_mask[:n, :n], g.syn_mode[:n, :n], g.bias[:n],
               g.alive[:n], g.role[:n], g.neuron_mode[:n])
    joints = list(_joint_names())
    # File order of the inputs / outputs: spec lists them in JOINT_NAMES order.
    ik = [joints.index(s[:-4]) for s in c.input_sensor]
    ok = [joints.index(a) for a in c.output_actuator]

    class _IO:
        input_scale = np.asarray(spec.input_scale, np.float64)[ik]
        input_offset = np.asarray(spec.input_offset, np.float64)[ik]
        output_scale = np.asarray(spec.output_scale, np.float64)[ok]
        output_offset = np.asarray(spec.output_offset, np.float64)[ok]

    meta = c.raw.get("metadata") if metadata is None else metadata
    return export.genome_to_controller(
        g, c.names, np.asarray(spec.input_index)[ik], np.asarray(spec.output_index)[ok], _IO,
        np.asarray(spec.initial_activation)[:n], model=c.model, update_hz=c.raw["update_hz"],
        sensor_names=c.input_sensor, actuator_names=c.output_actuator, metadata=meta)


# ======================================================================================
# CPG ring
# ======================================================================================

def cpg_indices(ctrl) -> np.ndarray:
    """Neuron ids of the CPG ring (names ``CPG5``..``CPG8``), in name order."""
    c = export.as_controller(ctrl)
    idx = [i for i, nm in enumerate(c.names) if _CPG_NAME.match(nm)]
    idx.sort(key=lambda i: int(c.names[i][3:]))
    return np.array(idx, np.int64)


def ring_info(ctrl) -> dict | None:
    """The CPG ring of a controller: ``{"index", "alpha", "phi", "freq_hz"}`` or None.

    alpha and phi from the circulant weights ``W[i, j] = a[(j - i) mod 4]``, ``a = 1/2
    (alpha cos phi, alpha sin phi, ...)``; the frequency is measured by simulating the
    2-neuron map (:func:`cpg.so2_frequency`, biases and feedback ignored).
    """
    c = export.as_controller(ctrl)
    idx = cpg_indices(c)
    if len(idx) != 4:
        return None
    a0, a1 = c.W[idx[0], idx[0]], c.W[idx[0], idx[1]]
    alpha = 2.0 * math.hypot(a0, a1)
    phi = math.atan2(a1, a0)
    if not (1.0 < alpha <= cpg.ALPHA_MAX) or phi <= 0:
        return {"index": idx, "alpha": alpha, "phi": phi, "freq_hz": None}
    f = cpg.so2_frequency(phi, c.update_hz, alpha)
    return {"index": idx, "alpha": alpha, "phi": phi, "freq_hz": f}


@functools.lru_cache(maxsize=16)
def _phi_table(update_hz: float, alpha: float, lo: float, hi: float):
    grid = np.arange(lo, hi + 1e-9, _PHI_GRID_STEP)
    if grid[-1] < hi - 1e-9:
        grid = np.r_[grid, hi]
    return grid, np.array([cpg.so2_phi(float(f), update_hz, alpha) for f in grid])


def _ring_batch(freqs, update_hz, alpha, bounds, anchor=None) -> np.ndarray:
    """(P, 4, 4) ring weights for frequencies ``freqs``: phi linearly interpolated in a
    table of exact :func:`cpg.so2_phi` values every 0.25 Hz (error < 1e-5 rad);
    ``anchor=(f0, phi0)`` shifts the table so that ``f0`` maps exactly to ``phi0`` (the
    controller's own ring at theta = 0)."""
    grid, phis = _phi_table(float(update_hz), round(float(alpha), 6),
                            float(bounds[0]), float(bounds[1]))
    phi = np.interp(np.asarray(freqs, np.float64), grid, phis)
    if anchor is not None:
        phi = phi + (anchor[1] - np.interp(anchor[0], grid, phis))
    a = 0.5 * alpha * np.stack([np.cos(phi), np.sin(phi), -np.cos(phi), -np.sin(phi)], -1)
    i = np.arange(4)[:, None]
    j = np.arange(4)[None, :]
    return a[:, (j - i) % 4].astype(np.float32)


# ======================================================================================
# Parameter space
# ======================================================================================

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
        names = c.names
        kinds = c.kinds
        ring = ring_info(c)
        self.ring = ring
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
            if kinds[i] == "output":
                grp = "posture"
            elif is_conn[i]:
                grp = "conn_bias"
            elif i in cpg_set:
                grp = "cpg_bias"
            else:
                grp = "hidden"
            if grp in groups:
                nm = f"bias:{names[i]}"
                entries.append(_Entry(grp, "bias", (i,), float(c.bias[i]), nm,
                                      _tie_key(nm, tie)))
        for s in c.raw["synapses"]:
            frm, to = s["from"], s["to"]
            if frm in cpg_set and to in cpg_set:
                continue  # the ring: only via freq
            if kinds[to] == "output" and kinds[frm] != "input":
                grp = "drive"
            elif kinds[frm] == "input":
                grp = "sensor"
            elif is_conn[frm] and to in cpg_set:
                grp = "feedback"
            elif frm in cpg_set and is_conn[to]:
                grp = "coupling"
            else:
                grp = "hidden"
            if grp in groups:
                nm = f"w:{names[frm]}->{names[to]}"
                entries.append(_Entry(grp, "weight", (to, frm), float(s["weight"]), nm,
                                      _tie_key(nm, tie)))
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


# ======================================================================================
# Evolution strategy
# ======================================================================================

def centered_ranks(x) -> np.ndarray:
    """Centred ranks in [-0.5, 0.5] (ties broken by position; Salimans et al. 2017)."""
    x = np.asarray(x, np.float64).reshape(-1)
    r = np.empty(len(x), np.float64)
    r[np.argsort(x, kind="stable")] = np.arange(len(x))
    return r / max(len(x) - 1, 1) - 0.5


def _scores(out) -> tuple[np.ndarray, dict]:
    if isinstance(out, Mapping):
        extra = {k: np.asarray(v) for k, v in out.items() if k != "score"}
        return np.asarray(out["score"], np.float64), extra
    return np.asarray(out, np.float64), {}


def es_optimize(objective: Callable, theta0, iterations: int, pop_size: int = 16,
                sigma: float = 0.1, lr: float = 0.05, seed: int = 0, *,
                weight_decay: float = 0.0, callback: Callable | None = None,
                select: str = "final", lr_final: float | None = None,
                sigma_final: float | None = None):
    """Maximise ``objective`` with OpenAI-ES + Adam.

    objective: ``f(thetas (M, D) float64, key) -> scores (M,)`` or a dict with "score"
      (M,) and optional diagnostics (M,) each; ``key`` is the iteration's jax PRNG key
      (common random numbers: the same for every candidate of an iteration). Row M-1 is
      the current centre theta (evaluated with the same key, for the history).
    pop_size: even number of perturbations (antithetic pairs +-eps).
    sigma: perturbation std (normalised units); lr: Adam step size.
    weight_decay: L2 pull of theta towards 0 (= the original controller), added to the
      ES gradient.
    lr_final, sigma_final: if given, lr follows a cosine decay from ``lr`` to ``lr_final``
      over the iterations (optax.cosine_decay_schedule) and sigma decays geometrically
      from ``sigma`` to ``sigma_final``.
    select: ``"final"`` returns the last centre, ``"best"`` the centre with the best
      score seen (each centre is scored with one iteration's key, so "best" is optimistic).
    callback(row): called after every iteration with the history row.

    Deterministic for a seed (numpy Generator for eps, jax key per iteration).
    Returns (theta (D,) float64, list of history rows).
    """
    import jax
    import jax.numpy as jnp
    import optax

    if pop_size < 2 or pop_size % 2:
        raise ValueError(f"pop_size must be an even number >= 2 (antithetic pairs), "
                         f"got {pop_size}")
    if select not in ("final", "best"):
        raise ValueError(f"select must be 'final' or 'best', got {select!r}")
    theta = np.asarray(theta0, np.float64).reshape(-1).copy()
    d = theta.shape[0]
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7E5]))
    base_key = jax.random.PRNGKey(int(seed))
    n_it = max(int(iterations), 1)
    sched = lr if lr_final is None else optax.cosine_decay_schedule(
        float(lr), n_it, alpha=float(lr_final) / float(lr))
    opt = optax.adam(sched)
    sig_ratio = 1.0 if sigma_final is None else (float(sigma_final) / float(sigma)) ** (
        1.0 / max(n_it - 1, 1))
    state = opt.init(jnp.asarray(theta, jnp.float32))
    half = pop_size // 2
    rows = []
    best = (-math.inf, theta.copy(), -1)
    for it in range(int(iterations)):
        t0 = time.perf_counter()
        sig = float(sigma) * sig_ratio ** it
        eps = rng.standard_normal((half, d))
        eps = np.concatenate([eps, -eps])
        cand = np.concatenate([theta + sig * eps, theta[None]])
        key = jax.random.fold_in(base_key, it)
        scores, extra = _scores(objective(cand, key))
        if scores.shape != (pop_size + 1,):
            raise ValueError(f"objective returned scores of shape {scores.shape}, "
                             f"expected ({pop_size + 1},)")
        s_pop, s_center = scores[:pop_size], float(scores[-1])
        if s_center > best[0]:
            best = (s_center, theta.copy(), it)
        r = centered_ranks(s_pop)
        grad = (r @ eps) / (pop_size * sig) - weight_decay * theta
        upd, state = opt.update(jnp.asarray(-grad, jnp.float32), state,
                                jnp.asarray(theta, jnp.float32))
        theta = theta + np.asarray(upd, np.float64)
        row = {"iteration": it, "center_score": s_center,
               "mean_score": float(s_pop.mean()), "max_score": float(s_pop.max()),
               "min_score": float(s_pop.min()), "grad_norm": float(np.linalg.norm(grad)),
               "theta_norm": float(np.linalg.norm(theta)), "sigma": sig,
               "wall_s": time.perf_counter() - t0}
        for k, v in extra.items():
            v = np.asarray(v, np.float64).reshape(-1)
            if v.shape == (pop_size + 1,):
                row[f"center_{k}"] = float(v[-1])
                row[f"mean_{k}"] = float(np.nanmean(v[:pop_size])) \
                    if np.isfinite(v[:pop_size]).any() else None
        rows.append(row)
        if callback is not None:
            callback(row)
    if select == "best" and best[2] >= 0:
        return best[1], rows
    return theta, rows


# ======================================================================================
# Physics objective
# ======================================================================================

def _yaw(q):
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))


class SpeedObjective:
    """``f(thetas, key) -> {"score", "speed_cm_s", "fallen", "drift_cm_per_m", ...}``.

    See the module docstring for the score. Built by :func:`make_speed_objective`.
    """

    def __init__(self, space: ParamSpace, backend="auto", episode_s=5.0, runup_s=1.5,
                 drift_weight=0.0, init_noise=0.05, episodes=1, scene="ers7_scene.xml",
                 nthread=None, env=None, randomization=None, dr_nominal=False):
        from neuroevo import backends
        from neuroevo.envs import ers7

        if not 0 <= runup_s < episode_s:
            raise ValueError(f"need 0 <= runup_s < episode_s, got {runup_s}, {episode_s}")
        self.space = space
        self.backend = backends.resolve_backend(backend)
        self.env = env if env is not None else ers7.ERS7Env(scene=scene,
                                                            init_noise=float(init_noise))
        dt = self.env.dt
        self.n_ticks = int(round(episode_s / dt))
        self.n_runup = int(round(runup_s / dt))
        self.measure_s = (self.n_ticks - self.n_runup) * dt
        self.drift_weight = float(drift_weight)
        self.episodes = int(episodes)
        kw = {"nthread": nthread} if (self.backend == "cmujoco" and nthread) else {}
        self.full = backends.make_population_rollout(self.backend, self.env, space.spec,
                                                     self.n_ticks, **kw)
        self.runup = (backends.make_population_rollout(self.backend, self.env, space.spec,
                                                       self.n_runup, **kw)
                      if self.n_runup > 0 else None)
        self.has_pose = hasattr(self.full, "worlds")
        self.evaluations = 0
        self.randomization = _as_ranges(randomization)
        self._rkw = {} if self.randomization is None else {
            "randomization": self.randomization}
        self.dr_nominal = bool(dr_nominal)

    def _pose(self, fn, p):
        if not self.has_pose:
            return None
        w = fn.worlds(p)
        r = self.env.root_qpos_adr
        q = np.array(w.qpos[:, r:r + 7], np.float64)
        return q[:, 0], q[:, 1], _yaw(q[:, 3:7])

    def episode(self, genomes, key, randomize=True):
        import jax
        p = int(np.shape(genomes.bias)[0])
        g = jax.tree.map(np.ascontiguousarray, genomes)
        rkw = self._rkw if randomize else {}
        full = self.full(g, key, 0.0, **rkw)
        x1, y1, yaw1 = self._pose(self.full, p) or (None, None, None)
        if self.runup is not None:
            ru = self.runup(g, key, 0.0, **rkw)
            d0 = np.asarray(ru.distance, np.float64)
            x0, y0, yaw0 = self._pose(self.runup, p) or (None, None, None)
        else:
            d0 = np.zeros(p)
            x0 = y0 = yaw0 = np.zeros(p) if self.has_pose else None
        d1 = np.asarray(full.distance, np.float64)
        fallen = np.asarray(full.fallen, bool)
        valid = np.asarray(full.valid, bool)
        ticks = np.asarray(full.ticks, np.float64)
        speed = 100.0 * (d1 - d0) / self.measure_s
        out = {"speed_cm_s": np.where(fallen | ~valid, np.nan, speed),
               "fallen": fallen.astype(np.float64)}
        score = speed.copy()
        if self.has_pose:
            dx = x1 - x0
            drift = 100.0 * np.abs(y1 - y0) / np.maximum(dx, 0.05)
            turn = np.degrees(np.angle(np.exp(1j * (yaw1 - yaw0)))) / np.maximum(dx, 0.05)
            out["drift_cm_per_m"] = np.where(fallen | ~valid, np.nan, drift)
            out["turn_deg_per_m"] = np.where(fallen | ~valid, np.nan, turn)
            if self.drift_weight:  # lateral speed, cm/s: drift_weight * speed * drift/100
                score = score - self.drift_weight * 100.0 * np.abs(y1 - y0) / self.measure_s
        score = np.where(fallen, FALL_SCORE + 10.0 * ticks / self.n_ticks, score)
        score = np.where(valid, score, WORST_SCORE)
        out["score"] = score
        self.evaluations += p
        return out

    def __call__(self, thetas, key):
        import jax
        genomes = self.space.genomes(thetas)
        if self.episodes == 1:
            return self.episode(genomes, key)
        outs = [self.episode(genomes, k, randomize=not (i == 0 and self.dr_nominal))
                for i, k in enumerate(jax.random.split(key, self.episodes))]
        res = {}
        for k in outs[0]:
            v = np.stack([o[k] for o in outs])
            if k == "score":
                res[k] = v.mean(0)
            elif k == "fallen":
                res[k] = v.max(0)
            else:
                with np.errstate(all="ignore"):
                    res[k] = np.nanmean(v, 0) if np.isfinite(v).any() else v[0]
        return res


def _as_ranges(r):
    """None, a randomization.Ranges or a dict of (lo, hi) -> Ranges of arrays or None."""
    if r is None:
        return None
    from neuroevo import randomization as R
    return R.as_arrays(r if isinstance(r, R.Ranges) else R.Ranges(**dict(r)))


def ranges_dict(r) -> dict | None:
    """JSON-ready ``{field: [lo, hi]}`` of Ranges / dict (None stays None)."""
    r = _as_ranges(r)
    return None if r is None else {k: np.asarray(v).tolist()
                                   for k, v in r._asdict().items() if v is not None}


def make_speed_objective(space: ParamSpace, **kw) -> SpeedObjective:
    """The physics objective of :func:`tune` (keyword arguments: see SpeedObjective)."""
    return SpeedObjective(space, **kw)


# ======================================================================================
# tune
# ======================================================================================

def _device_info(backend: str) -> str:
    import os
    import platform

    import jax
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    devs = ", ".join(sorted({d.device_kind for d in jax.devices()}))
    return (f"backend {backend}; jax {jax.__version__} on {jax.default_backend()} "
            f"({devs}); CPU {cpu} x{os.cpu_count()}")


def tune(ctrl, iterations: int = 150, pop_size: int = 32, sigma: float = 0.2,
         lr: float = 0.1, seed: int = 0, backend: str = "auto", episode_s: float = 5.0,
         runup_s: float = 1.5, *, groups: Sequence[str] = DEFAULT_GROUPS,
         scales: Mapping[str, float] | None = None, tie: str = "pairs",
         drift_weight: float = 0.5, init_noise: float = 0.05, episodes: int = 1,
         weight_decay: float = 0.0, select: str = "final",
         lr_final: float | None = 0.02, sigma_final: float | None = None,
         objective: Callable | None = None, nthread: int | None = None,
         callback: Callable | None = None, verbose: bool = False, randomization=None,
         dr_nominal: bool = False):
    """Tune a controller's continuous parameters with OpenAI-ES + Adam.

    ctrl: Controller / dict / JSON path (flat-scene controller of the ERS-7).
    iterations, pop_size (even), sigma (normalised units), lr (Adam), seed: the ES
      (:func:`es_optimize`). backend: ``"auto"``, ``"mjx"`` or ``"cmujoco"``.
    episode_s, runup_s: episode length and flying-start run-up (s); init_noise: rad,
      joint-angle reset noise (the speed protocol's 0.05); episodes: episodes per
      candidate per iteration (different keys, averaged); drift_weight: score penalty
      per cm/s of sideways (world y) speed, i.e. ``speed * drift_cm_per_m / 100`` (C MuJoCo
      backend only).
    groups, scales, tie: the :class:`ParamSpace` (default ``tie="pairs"``: left and right
      legs of a pair share their parameters, like the paper's modules; the connector ->
      CPG feedback weights stay per leg, so the tuner can still straighten the walk).

    The defaults (150 x 32, sigma 0.2, lr 0.1 -> 0.02) took the seed controller from
    0 to 38 cm/s (speed protocol) in ~5 min on 2 CPU cores (C MuJoCo).
    objective: replaces the physics objective, ``f(thetas (M, D), key) -> scores``
      (for tests / other criteria); theta is still the ParamSpace's.
    weight_decay, select, lr_final, sigma_final: see :func:`es_optimize`.
    randomization: domain randomisation of the objective (module docstring; Ranges or a
      dict like ``randomization.DEFAULT_RANGES``; None = the nominal robot); use
      ``episodes`` > 1 to average over several robots per iteration; ``dr_nominal``: the
      first of them is the nominal robot.

    Returns (tuned controller dict, history dict with "rows" per iteration, "theta",
    "params" (raw values), "param_names", "config", "wall_s", "freq_hz_before/after").
    """
    t0 = time.perf_counter()
    c = export.as_controller(ctrl)
    space = ParamSpace(c, groups=groups, scales=scales, tie=tie)
    used_backend = "custom objective"
    if objective is None:
        objective = make_speed_objective(space, backend=backend, episode_s=episode_s,
                                         runup_s=runup_s, drift_weight=drift_weight,
                                         init_noise=init_noise, episodes=episodes,
                                         nthread=nthread, randomization=randomization,
                                         dr_nominal=dr_nominal)
        used_backend = objective.backend

    def cb(row):
        if verbose:
            print(f"it {row['iteration']:3d}  centre {row['center_score']:8.2f}  "
                  f"mean {row['mean_score']:8.2f}  max {row['max_score']:8.2f}  "
                  f"|theta| {row['theta_norm']:.2f}  {row['wall_s']:.1f}s", flush=True)
        if callback is not None:
            callback(row)

    theta, rows = es_optimize(objective, np.zeros(space.dim), iterations, pop_size, sigma,
                              lr, seed, weight_decay=weight_decay, callback=cb,
                              select=select, lr_final=lr_final, sigma_final=sigma_final)
    wall = time.perf_counter() - t0
    config = {"iterations": int(iterations), "pop_size": int(pop_size),
              "sigma": float(sigma), "lr": float(lr), "seed": int(seed),
              "backend": used_backend, "episode_s": float(episode_s),
              "runup_s": float(runup_s), "groups": list(groups),
              "scales": {g: space.scales[g] for g in groups}, "tie": tie,
              "drift_weight": float(drift_weight), "init_noise": float(init_noise),
              "episodes": int(episodes), "weight_decay": float(weight_decay),
              "select": select, "lr_final": lr_final, "sigma_final": sigma_final,
              "randomization": ranges_dict(randomization),
              "dr_nominal": bool(dr_nominal),
              "optimizer": "OpenAI-ES (antithetic, centred ranks) + "
                                             "optax.adam",
              "device": _device_info(used_backend)}
    meta = dict(c.metadata)
    if "tuned" in meta:  # tuning an already tuned controller: keep the earlier stages
        meta["tuning_stages"] = list(meta.get("tuning_stages", [])) + [meta.pop("tuned")]
    meta["tuned"] = {"from": export.repo_relative(c.source), "freq_hz": space.frequency(theta),
                     "freq_hz_before": space.frequency(np.zeros(space.dim)),
                     "final_center_score": rows[-1]["center_score"] if rows else None,
                     "wall_s": wall, **{k: v for k, v in config.items()
                                        if k not in ("scales",)}}
    tuned = space.controller(theta, metadata=meta)
    history = {"rows": rows, "theta": theta.tolist(), "param_names": list(space.names),
               "param_groups": list(space.group_of),
               "params": space.describe(theta), "params_before": space.describe(
                   np.zeros(space.dim)),
               "freq_hz_before": space.frequency(np.zeros(space.dim)),
               "freq_hz_after": space.frequency(theta), "config": config, "wall_s": wall,
               "evaluations": int(getattr(objective, "evaluations", 0))}
    return tuned, history
