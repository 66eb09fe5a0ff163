"""Leg and coordination modules and their assembly into one robot network.

Paper section 2 and ENS3.md section 6: one leg module genome per leg *kind* (both fore
legs run the fore module, both hind legs the hind module) and one coordination module
(the SO(2) CPG ring of :mod:`neuroevo.core.cpg`); the three are co-evolved
(:mod:`neuroevo.evolution.coevolution`) and assembled into one flat padded network of
:class:`neuroevo.core.network.Genome` form that runs with eq. 1 (:func:`controller.tick`).

Leg module (capacity ``Nl = 7 + max_hidden``, :class:`LegLayout`)::

    slot 0-2  S1-S3  INPUT   CONSISTENT  joint-angle sensor buffers (no bias, no inputs)
    slot 3-5  M1-M3  OUTPUT  CONSISTENT  motors; bias = posture (evolvable, never deleted)
    slot 6    C      HIDDEN  CONSISTENT  connector to the coordination module
    slot 7..  H7..   free hidden slots for evolution

Inputs are CONSISTENT (not STATIC) so that evolution may attach outgoing synapses to
them; having no bias and receiving no synapses they have nothing else to mutate.

Coordination module (capacity 8, :func:`coordination_genome`)::

    slot 0-3  C1-C4   HIDDEN CONSISTENT  connector proxies; their biases are the
                                         connector biases of Table 1
    slot 4-7  CPG5-8  HIDDEN CONSISTENT  the SO(2) ring (paper neurons 5-8); biases
                                         evolvable (Table 1 column ba), ring STATIC

Tropism inputs (the follow-ball task, ``tropism = K > 0``; none by default)::

    slot 8..  T1-TK   INPUT  CONSISTENT  the sensor values of neuroevo/simulation/tropism.py
                                         (INPUT_NAMES order); each feeds C1-C4 through
                                         a CONSISTENT synapse of weight 0 that evolution
                                         weighs like the feedback weights, so left and
                                         right legs' connectors can differ (steering)

CPG output k drives leg ``CPG_LEG_ORDER[k]`` (C1 = RH, C2 = RF, C3 = LH, C4 = LF, the
paper's order). With the ring of :mod:`neuroevo.core.cpg` output k+1 leads output k by a
quarter period, so the drive signals peak in the order LF, LH, RF, RH; with the seed
legs (same drive sign, OPEN-R J1 convention) the legs reach forward in the order RH, RF,
LH, LF, a lateral-sequence walk (see :func:`seed_leg_genome`).

Robot network (capacity ``4 Nl + 4 + K``, :class:`RobotLayout`): leg block b (``LEGS``
order LF, RF, LH, RH) at ``b Nl .. b Nl + Nl - 1``, the CPG at ``4 Nl .. 4 Nl + 3``, the
K tropism inputs after it (their network inputs follow the 12 joint angles). Each
leg's connector takes its bias from the coordination genome, and the coordination
genome's synapses (CPG -> C drive, C -> CPG feedback, and any evolution inserts between
those eight neurons) are placed between the CPG neurons and the legs' connectors.

The left and right legs of a pair run identical networks: with the OPEN-R convention
equal angles on both sides are mirror-image motions (ERS7.md), so no sign flip is needed.
"""
from __future__ import annotations

import dataclasses
import functools
from typing import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from neuroevo.core import cpg
from neuroevo.core.controller import LEGS, Controller, Info, Roles  # LEGS: the robot leg order
from neuroevo.core.network import (CONSISTENT, DYNAMIC, HIDDEN, INPUT, OUTPUT, STATIC, Genome,
                              as_jax, empty_genome)

#: Leg driven by CPG output k (= connector proxy C(k+1)), the paper's order.
CPG_LEG_ORDER = ("RH", "RF", "LH", "LF")

# Leg module slots.
SENSOR_SLOTS = (0, 1, 2)
MOTOR_SLOTS = (3, 4, 5)
CONNECTOR_SLOT = 6
FIRST_FREE_SLOT = 7
#: Capacity of the coordination module.
COORD_CAPACITY = 8
#: Table 1 column "bo": biases of the originally used CPG, neurons 5-8 (C1-C4 were 0).
TABLE1_ORIGINAL_CPG_BIAS = (0.01, 0.0, 0.0, 0.0)

# Seed leg structure (see seed_leg_genome).
SEED_DRIVE = 2.0   # |C -> M1|
SEED_LIFT = 2.0    # |M1 -> M3| = |S1 -> M3|
SEED_SWAY = 0.2    # C -> M2


@dataclasses.dataclass(frozen=True)
class LegLayout:
    """Shape of a leg module: ``capacity = 7 + max_hidden`` (Python ints, hashable)."""

    max_hidden: int = 5

    def __post_init__(self):
        if not isinstance(self.max_hidden, (int, np.integer)) or int(self.max_hidden) < 0:
            raise ValueError(
                f"max_hidden must be a non-negative integer, got {self.max_hidden!r}")
        object.__setattr__(self, "max_hidden", int(self.max_hidden))

    @property
    def capacity(self) -> int:
        return FIRST_FREE_SLOT + self.max_hidden

    @classmethod
    def from_capacity(cls, capacity: int) -> "LegLayout":
        capacity = int(capacity)
        if capacity < FIRST_FREE_SLOT:
            raise ValueError(
                f"leg module capacity must be >= {FIRST_FREE_SLOT} (3 inputs, 3 outputs, "
                f"connector), got {capacity}")
        return cls(capacity - FIRST_FREE_SLOT)

    @property
    def names(self) -> tuple[str, ...]:
        """Slot names: S1-S3, M1-M3, C, H7, H8, ..."""
        return (("S1", "S2", "S3", "M1", "M2", "M3", "C")
                + tuple(f"H{k}" for k in range(FIRST_FREE_SLOT, self.capacity)))


def _as_leg_layout(layout) -> LegLayout:
    if isinstance(layout, LegLayout):
        return layout
    if isinstance(layout, RobotLayout):
        return layout.leg
    return LegLayout.from_capacity(layout)


def _base_leg_genome(layout: LegLayout) -> Genome:
    g = empty_genome(layout.capacity)   # every role HIDDEN (the connector's)
    fixed = list(SENSOR_SLOTS + MOTOR_SLOTS) + [CONNECTOR_SLOT]
    g.alive[fixed] = True
    g.neuron_mode[fixed] = CONSISTENT
    g.role[list(SENSOR_SLOTS)] = INPUT
    g.role[list(MOTOR_SLOTS)] = OUTPUT
    return g


def _add_synapse(g: Genome, src: int, tgt: int, w: float, mode: int) -> None:
    g.weights[tgt, src] = w
    g.syn_mask[tgt, src] = True
    g.syn_mode[tgt, src] = mode


def seed_leg_genome(kind: str, layout: LegLayout | int = LegLayout()) -> Genome:
    """The initial leg module of the run (numpy ``Genome`` of ``layout.capacity``).

    The paper started evolution from leg structures that "caused a pendulum like
    movement of the legs which was triggered by sensory input". Ours (``s = +1`` for the
    fore module, ``s = -1`` for the hind module)::

        C  -> M1   2.0       CONSISTENT  CPG drive of the fore/aft swing (never lost)
        M1 -> M3   s * 2.0   DYNAMIC     } knee lift reflex: M3 ~ 2 s (o_M1 - S1)
        S1 -> M3  -s * 2.0   DYNAMIC     }
        C  -> M2   0.2       DYNAMIC     small sideways sway in phase with the swing

    all biases 0 (home posture). Rationale:

    * Drive sign. OPEN-R (ERS7.md): J1 positive swings a fore leg forward and a hind leg
      backward. With the same drive sign on both kinds a leg's forward extreme comes at
      connector phase 0 (fore) or pi (hind); with the ring's phase order (output k+1
      leads k by 90 deg) the legs then reach forward in the order RH, RF, LH, LF -- the
      paper's listed order, a lateral-sequence walk, left and right of a pair in
      antiphase. (Opposite signs would give the diagonal sequence LF, LH, RF, RH.)
    * Reflex. ``o_M1 = tanh(a_M1)`` is the normalised J1 set point and S1 the normalised
      measured J1 angle in the same units (docs/ARCHITECTURE.md I/O convention). The
      servo lags its set point (paper Fig. 3), so ``o_M1 - S1`` is, like the tracking
      error of a first-order servo, proportional to the J1 velocity, and
      ``s (o_M1 - S1) > 0`` while the leg swings forward. J3 positive lifts the paw on
      every leg, so the knee flexes (the foot lifts) during swing and straightens during
      stance. The swing is the pendulum; the sensor decides when the foot goes up.
    * Modes. Only the drive is CONSISTENT; the reflex and sway links are DYNAMIC, so
      evolution may drop them (the paper's final network used almost no sensor).

    The leg module's own connector bias is inert: assembly takes the connector bias
    from the coordination genome.
    """
    if kind not in ("fore", "hind"):
        raise ValueError(f"kind must be 'fore' or 'hind', got {kind!r}")
    layout = _as_leg_layout(layout)
    s = 1.0 if kind == "fore" else -1.0
    g = _base_leg_genome(layout)
    S1, _, _ = SENSOR_SLOTS
    M1, M2, M3 = MOTOR_SLOTS
    C = CONNECTOR_SLOT
    _add_synapse(g, C, M1, SEED_DRIVE, CONSISTENT)
    _add_synapse(g, M1, M3, s * SEED_LIFT, DYNAMIC)
    _add_synapse(g, S1, M3, -s * SEED_LIFT, DYNAMIC)
    _add_synapse(g, C, M2, SEED_SWAY, DYNAMIC)
    return g


def coordination_genome(freq_hz: float = 2.2, update_hz: float = 125.0,
                        alpha: float = 1.05, *, cpg_bias=(0.0, 0.0, 0.0, 0.0),
                        connector_bias=(0.0, 0.0, 0.0, 0.0),
                        drive_weight: float = 1.0, tropism: int = 0) -> Genome:
    """The coordination module (numpy ``Genome`` of capacity ``8 + tropism``).

    Slots 0-3: connector proxies C1-C4 (HIDDEN, CONSISTENT; their biases are the legs'
    connector biases, Table 1, default 0 = column "bo"). Slots 4-7: the SO(2) ring
    (HIDDEN, CONSISTENT neurons with evolvable biases ``cpg_bias``, default 0; the
    original CPG of Table 1 had 0.01 on neuron 5, :data:`TABLE1_ORIGINAL_CPG_BIAS`),
    ring synapses :func:`cpg.ring_weights` STATIC (the paper fixed the CPG's structure and
    weights: small changes lost the periodicity).

    Synapses between ring and connectors, for k = 0..3:

    * CPG k -> C(k+1), weight ``drive_weight``, STATIC: the drive of leg
      ``CPG_LEG_ORDER[k]``. Static because it is part of the fixed CPG coupling and its
      gain is redundant with the leg's CONSISTENT C -> M1 weight, which evolves.
    * C(k+1) -> CPG k, weight 0.0, CONSISTENT: the feedback the paper evolved (it found
      ``|w| <= 0.08``). Evolution changes the value; the link is never deleted.

    ``tropism`` K > 0 adds slots 8 .. 7 + K, INPUT CONSISTENT neurons (module docstring),
    each with a CONSISTENT weight-0 synapse to C1-C4.

    To reproduce the paper, evolve the coordination population with zero structural
    insertion rates (ENS3 would otherwise let it insert synapses between these eight
    CONSISTENT neurons; assembly places any such synapse correctly).
    """
    ring = cpg.ring_weights(freq_hz, update_hz, alpha)
    cpg_bias = np.asarray(cpg_bias, np.float32).reshape(4)
    connector_bias = np.asarray(connector_bias, np.float32).reshape(4)
    g = empty_genome(COORD_CAPACITY + int(tropism))
    g.alive[:] = True   # every role HIDDEN (empty_genome's)
    g.neuron_mode[:] = CONSISTENT
    g.bias[:4] = connector_bias
    g.bias[4:8] = cpg_bias
    g.weights[4:8, 4:8] = ring
    g.syn_mask[4:8, 4:8] = True
    g.syn_mode[4:8, 4:8] = STATIC
    for k in range(4):
        _add_synapse(g, 4 + k, k, float(drive_weight), STATIC)   # CPG k -> C(k+1)
        _add_synapse(g, k, 4 + k, 0.0, CONSISTENT)               # C(k+1) -> CPG k
    for s in range(COORD_CAPACITY, COORD_CAPACITY + int(tropism)):
        g.role[s] = INPUT
        for k in range(4):
            _add_synapse(g, s, k, 0.0, CONSISTENT)               # T -> C(k+1)
    return g


@dataclasses.dataclass(frozen=True)
class RobotLayout:
    """Index maps of the assembled robot network (hashable; arrays are built on access).

    Attributes (all numpy int arrays of flat robot-network indices):
      tropism: K, the number of tropism inputs (0: the walk-straight network).
      capacity: ``4 Nl + 4 + K``.
      input_index (12 + K,): S1-S3 of each leg, joint order LF_j1, LF_j2, LF_j3, RF_j1,
        ..., then the tropism inputs T1-TK.
      output_index (12,): M1-M3 of each leg, same order.
      connector_index (4,): connector of each leg, LEGS order.
      cpg_index (4,): CPG neurons 5-8.
      coord_index (8 + K,): where coordination slot k lands (C1-C4 -> connectors of
        CPG_LEG_ORDER, then the CPG, then the tropism inputs).
      names: neuron names for export ("LF_S1", "LF_M1", "LF_C", "LF_H7", "CPG5", ...,
        "T1", ...).
      roles(): the network's ``controller.Roles`` (legs, connectors, CPG), from these.
    """

    leg: LegLayout = LegLayout()
    tropism: int = 0

    @property
    def leg_capacity(self) -> int:
        return self.leg.capacity

    @property
    def capacity(self) -> int:
        return 4 * self.leg.capacity + 4 + self.tropism

    @property
    def tropism_index(self) -> np.ndarray:
        return 4 * self.leg.capacity + 4 + np.arange(self.tropism)

    @property
    def input_index(self) -> np.ndarray:
        nl = self.leg.capacity
        legs = (np.arange(4)[:, None] * nl + np.asarray(SENSOR_SLOTS)).reshape(-1)
        return np.concatenate([legs, self.tropism_index]) if self.tropism else legs

    @property
    def output_index(self) -> np.ndarray:
        nl = self.leg.capacity
        return (np.arange(4)[:, None] * nl + np.asarray(MOTOR_SLOTS)).reshape(-1)

    @property
    def connector_index(self) -> np.ndarray:
        return np.arange(4) * self.leg.capacity + CONNECTOR_SLOT

    @property
    def cpg_index(self) -> np.ndarray:
        return 4 * self.leg.capacity + np.arange(4)

    @property
    def coord_index(self) -> np.ndarray:
        conn = self.connector_index[[LEGS.index(l) for l in CPG_LEG_ORDER]]
        return np.concatenate([conn, self.cpg_index, self.tropism_index])

    @property
    def names(self) -> tuple[str, ...]:
        return (tuple(f"{leg}_{n}" for leg in LEGS for n in self.leg.names)
                + tuple(f"CPG{k}" for k in range(5, 9))
                + tuple(f"T{k}" for k in range(1, self.tropism + 1)))

    def roles(self) -> Roles:
        i, nl = np.arange(self.capacity, dtype=np.int64), self.leg.capacity
        return Roles(np.where(i < 4 * nl, i // nl, -1), np.isin(i, self.connector_index),
                     np.isin(i, self.cpg_index))


def initial_activation(layout: RobotLayout | LegLayout | int = RobotLayout(),
                       kick_amplitude: float = 0.1) -> np.ndarray:
    """Start state of the robot network, (capacity,) float32: zeros except the CPG kick.

    ``layout`` is a RobotLayout, a LegLayout or a leg-module capacity.
    """
    layout = layout if isinstance(layout, RobotLayout) else RobotLayout(_as_leg_layout(layout))
    a = np.zeros((layout.capacity,), np.float32)
    a[layout.cpg_index] = cpg.kick(kick_amplitude)
    return a


def _check_modules(fore: Genome, hind: Genome, coord: Genome) -> int:
    """Nl, the leg capacity of :func:`assemble`'s genomes; ValueError unless they are single
    genomes, fore and hind alike, and coord has ``COORD_CAPACITY`` slots + tropism inputs."""
    nl = fore.bias.shape[-1]
    if fore.bias.ndim != 1:
        raise ValueError("assemble takes single genomes; use jax.vmap for populations")
    if hind.bias.shape[-1] != nl:
        raise ValueError(f"fore and hind modules must have the same capacity, "
                         f"got {nl} and {hind.bias.shape[-1]}")
    role = coord.role[COORD_CAPACITY:]
    if coord.bias.shape[-1] < COORD_CAPACITY or (
            not isinstance(role, jax.core.Tracer) and np.any(np.asarray(role) != INPUT)):
        raise ValueError(f"coordination genome must have capacity {COORD_CAPACITY} "
                         f"(+ tropism inputs, role INPUT), got {coord.bias.shape[-1]} slots")
    return nl


def assemble(fore: Genome, hind: Genome, coord: Genome) -> Genome:
    """Assemble one robot network from the three module genomes (pure JAX).

    Args:
      fore, hind: leg module genomes, capacity Nl each (single genomes; ``vmap`` for
        populations).
      coord: coordination genome, capacity ``8 + K`` (K tropism inputs).
    Returns:
      Genome of capacity ``4 Nl + 4 + K`` (layout :class:`RobotLayout`):

      * leg block b (LEGS order) is a copy of the fore (LF, RF) or hind (LH, RH) genome;
      * CPG neurons 4Nl..4Nl+3 are coordination slots 4-7 (bias, alive, role, mode),
        the tropism inputs 4Nl+4.. its slots 8..;
      * each connector keeps the leg's role and mode, is alive if alive in both modules,
        and takes its bias from its coordination proxy C_k (leg CPG_LEG_ORDER[k]);
      * the coordination synapses go to ``coord_index``. Only the connector self-loops can
        be present in both a leg and the coordination genome; there the two parallel
        synapses are merged into one with the summed weight (same eq. 1 effect), and
        the leg's mode is kept.

    Weights of absent synapses are 0 in the result. Protection modes are carried over
    for information (the assembled network is not varied).
    """
    nl = _check_modules(fore, hind, coord)
    layout = RobotLayout(LegLayout.from_capacity(nl), coord.bias.shape[-1] - COORD_CAPACITY)
    n = layout.capacity
    blocks = np.arange(4)[:, None] * nl + np.arange(nl)[None, :]   # (4, Nl)
    rows, cols = blocks[:, :, None], blocks[:, None, :]              # (4, Nl, 1), (4, 1, Nl)

    fore, hind, coord = as_jax(fore), as_jax(hind), as_jax(coord)   # canonical dtypes

    def legs(f, h, fill):   # one field: copies of fore (LF, RF) and hind (LH, RH), else fill
        at = (rows, cols) if f.ndim == 2 else blocks
        return jnp.full((n,) * f.ndim, fill, f.dtype).at[at].set(jnp.stack([f, f, h, h]))

    weights, syn_mask, syn_mode, bias, alive, role, neuron_mode = (
        legs(f, h, fill) for f, h, fill in zip(fore, hind, Genome(
            weights=0.0, syn_mask=False, syn_mode=DYNAMIC, bias=0.0, alive=False,
            role=HIDDEN, neuron_mode=DYNAMIC)))
    weights = jnp.where(syn_mask, weights, 0.0)   # absent synapses: weight 0

    # Coordination module.
    ci = layout.coord_index
    cr, cc = ci[:, None], ci[None, :]
    prev_mask = syn_mask[cr, cc]
    weights = weights.at[cr, cc].add(jnp.where(coord.syn_mask, coord.weights, 0.0))
    syn_mask = syn_mask.at[cr, cc].set(prev_mask | coord.syn_mask)
    syn_mode = syn_mode.at[cr, cc].set(jnp.where(prev_mask, syn_mode[cr, cc], coord.syn_mode))

    conn, cpgi = ci[:4], ci[4:]
    bias = bias.at[ci].set(coord.bias)
    alive = alive.at[conn].set(alive[conn] & coord.alive[:4]).at[cpgi].set(coord.alive[4:])
    role = role.at[cpgi].set(coord.role[4:])
    neuron_mode = neuron_mode.at[cpgi].set(coord.neuron_mode[4:])
    return Genome(weights=weights, syn_mask=syn_mask, syn_mode=syn_mode, bias=bias,
                  alive=alive, role=role, neuron_mode=neuron_mode)


def seed_genomes(layout: LegLayout | int = LegLayout(), freq_hz: float = 2.2,
                 update_hz: float = 125.0, alpha: float = 1.05, tropism: int = 0) -> dict:
    """The three starting genomes of co-evolution (numpy): ``{"fore", "hind", "coord"}``
    = :func:`seed_leg_genome` of each kind and :func:`coordination_genome` (with
    ``tropism`` inputs)."""
    return {"fore": seed_leg_genome("fore", layout), "hind": seed_leg_genome("hind", layout),
            "coord": coordination_genome(freq_hz, update_hz, alpha, tropism=tropism)}


def seed_controller(layout=None, freq_hz: float = 2.2, metadata: Mapping | None = None) -> dict:
    """The seed robot network (seed leg modules + the CPG at ``freq_hz``, the start of
    evolution) as a ``neuroevo-controller/1`` dict with the ERS-7 default I/O maps
    (:func:`neuroevo.core.export.to_dict` of ``network.to_controller`` on :func:`wiring`)."""
    from neuroevo.core import export, network

    lay = RobotLayout() if layout is None else layout
    s = seed_genomes(lay.leg, freq_hz)
    net = jax.tree.map(np.asarray, assemble(s["fore"], s["hind"], s["coord"]))
    return export.to_dict(network.to_controller(net, wiring(lay)), metadata)


def wiring(layout, io=None, a0=None) -> Controller:
    """The wiring of a population of robot networks of ``layout`` (a
    :class:`RobotLayout`): a :class:`neuroevo.core.controller.Controller` without network
    arrays (``network.to_controller`` adds a genome's). input_index / output_index (12,)
    int32 from the layout in joint order; the maps ``io`` (a mapping or an object with
    ``input_scale``, ``input_offset``, ``output_scale``, ``output_offset``, each (12,);
    default ``ers7.default_io()``) as float32; ``a0`` the (N,) initial activation
    (default :func:`initial_activation`, the CPG kick); the layout's roles; info: its neuron
    names, kinds from the index maps, the ERS-7's sensor and actuator names (a layout with
    K tropism inputs: the 12 joint sensors, then ``tropism.INPUT_NAMES[:K]``; io then
    (12 + K,) inputs)."""
    from neuroevo.simulation import tropism
    from neuroevo.simulation.envs import ers7

    io = ers7.default_io() if io is None else io
    get = io.__getitem__ if hasattr(io, "keys") else functools.partial(getattr, io)
    a0 = initial_activation(layout) if a0 is None else a0
    kinds = ["hidden"] * layout.capacity
    for i in np.asarray(layout.input_index):
        kinds[i] = "input"
    for i in np.asarray(layout.output_index):
        kinds[i] = "output"
    k = getattr(layout, "tropism", 0)
    if k > tropism.N_INPUTS:
        raise ValueError(f"layout.tropism = {k}: allowed 0 .. {tropism.N_INPUTS}")
    info = Info(names=tuple(layout.names), kinds=tuple(kinds),
                sensors=tuple(ers7.SENSOR_NAMES) + tuple(tropism.INPUT_NAMES[:k]),
                actuators=ers7.JOINT_NAMES)
    f32 = lambda k: jnp.asarray(get(k), jnp.float32)   # noqa: E731
    return Controller(
        weights=None, bias=None, is_input=None, alive=None,
        input_index=jnp.asarray(layout.input_index, jnp.int32),
        input_scale=f32("input_scale"), input_offset=f32("input_offset"),
        output_index=jnp.asarray(layout.output_index, jnp.int32),
        output_scale=f32("output_scale"), output_offset=f32("output_offset"),
        initial_activation=jnp.asarray(a0, jnp.float32), roles=layout.roles(), info=info)
