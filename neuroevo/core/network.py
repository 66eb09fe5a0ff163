"""Padded recurrent networks: the genome pytree and the eq. 1 update.

A network of capacity ``N`` is a fixed-shape pytree. Evolvable structure is expressed
by masks, so a population of different topologies is the same pytree with a leading
axis and runs under one ``vmap``.

Conventions
-----------
* ``weights[i, j]`` is the synapse *from* neuron ``j`` *to* neuron ``i`` (paper eq. 1,
  ``w_ij``).
* ``role``: ``INPUT`` (sensor buffer), ``OUTPUT`` (drives a motor), ``HIDDEN``.
* Protection modes (ENS3.md section 2), per neuron and per synapse:

  ========== ============= ============== ======================
  mode        value mutated  can be deleted  new synapses attach
  ========== ============= ============== ======================
  STATIC      no             no             no
  CONSISTENT  yes            no             yes
  DYNAMIC     yes            yes            yes
  ========== ============= ============== ======================

  Everything evolution inserts is DYNAMIC. The mode of an absent element is
  meaningless and kept at DYNAMIC.

Eq. 1 (discrete-time additive neurons, sigma = tanh)::

    a_i(t+1) = theta_i + sum_j w_ij * o_j(t),   o_j = a_j (inputs), tanh(a_j) otherwise

Input neurons are buffers: their activation is set to the (scaled) sensor value before
the update and their output is that value itself (not its tanh).
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from neuroevo.core import controller

jax.tree_util.register_static(controller.Info)   # a controller's names, kinds, model...
# Roles
INPUT, OUTPUT, HIDDEN = 0, 1, 2
# Protection modes
STATIC, CONSISTENT, DYNAMIC = 0, 1, 2


class Genome(NamedTuple):
    """One network (or, with a leading axis, a population of networks).

    Shapes are for a single network of capacity ``N``; a population adds ``(P,)`` in front.
    """

    weights: jax.Array      # (N, N) float32, weights[i, j]: from j to i
    syn_mask: jax.Array     # (N, N) bool, synapse present
    syn_mode: jax.Array     # (N, N) int8, protection mode of each synapse
    bias: jax.Array         # (N,) float32, theta_i
    alive: jax.Array        # (N,) bool, neuron present
    role: jax.Array         # (N,) int8, INPUT / OUTPUT / HIDDEN
    neuron_mode: jax.Array  # (N,) int8, protection mode of each neuron

    @property
    def capacity(self) -> int:
        return self.bias.shape[-1]


def empty_genome(capacity: int) -> Genome:
    """A genome of ``capacity`` slots with no neurons and no synapses (numpy arrays)."""
    n = int(capacity)
    if n <= 0:
        raise ValueError(f"network capacity must be a positive integer, got {capacity!r}")
    return Genome(
        weights=np.zeros((n, n), np.float32),
        syn_mask=np.zeros((n, n), bool),
        syn_mode=np.full((n, n), DYNAMIC, np.int8),
        bias=np.zeros((n,), np.float32),
        alive=np.zeros((n,), bool),
        role=np.full((n,), HIDDEN, np.int8),
        neuron_mode=np.full((n,), DYNAMIC, np.int8),
    )


def as_jax(g: Genome) -> Genome:
    """Convert a (numpy) genome to jax arrays with canonical dtypes."""
    return Genome(*(jnp.asarray(x, dt) for x, dt in zip(g, (
        jnp.float32, bool, jnp.int8, jnp.float32, bool, jnp.int8, jnp.int8))))


def stack(genomes) -> Genome:
    """Stack a sequence of equal-capacity genomes into a population ``(P, ...)`` (works on
    any sequence of equal-shaped pytrees: island states too)."""
    return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *genomes)


def take(tree, idx):
    """Every leaf of ``tree`` (a population) indexed by ``idx`` along its leading axis."""
    return jax.tree.map(lambda x: jnp.take(jnp.asarray(x), idx, axis=0), tree)


def where_slots(mask: jax.Array, a, b):
    """Per slot: the leaves of ``a`` (leading axis (P,)) where ``mask`` (P,), else those of
    ``b`` (same shapes, or without the slot axis), in ``b``'s dtypes."""
    return jax.tree.map(lambda x, y: jnp.where(
        mask.reshape(mask.shape + (1,) * (x.ndim - 1)), x.astype(y.dtype), y), a, b)


def effective_weights(g: Genome) -> jax.Array:
    """Weights with absent synapses and synapses touching absent neurons zeroed. (N, N)."""
    live = g.syn_mask & g.alive[..., :, None] & g.alive[..., None, :]
    return jnp.where(live, g.weights, 0.0)


def to_controller(g: Genome, wiring: controller.Controller) -> controller.Controller:
    """The :class:`neuroevo.core.controller.Controller` of a genome (one, or a population
    (P, ...)) and a ``wiring`` (a Controller whose maps, initial activation, roles and
    info are kept, e.g. ``rollout.make_spec``'s): effective weights, jax float32 biases,
    input flags from the roles, the live synapses not onto inputs as ``syn_mask``;
    traceable."""
    is_input = g.role == INPUT
    live = g.syn_mask & g.alive[..., :, None] & g.alive[..., None, :] & ~is_input[..., :, None]
    return wiring._replace(weights=effective_weights(g),
                           bias=jnp.asarray(g.bias, jnp.float32), is_input=is_input,
                           alive=jnp.asarray(g.alive, bool), syn_mask=live)


def from_controller(c: controller.Controller) -> Genome:
    """The genome (numpy, canonical dtypes) of ONE controller (pad it first to a larger
    capacity: ``controller.pad``): neuron ``i`` is slot ``i``, every synapse of its
    ``syn_mask`` is present (zero weights too), roles from ``info.kinds``, protection
    modes (not part of a controller) CONSISTENT for neurons and DYNAMIC for synapses.
    ``to_controller(from_controller(c), c)`` has ``c``'s tick in float32."""
    alive = np.asarray(c.alive, bool)
    n = alive.shape[0]
    role = np.array([{"input": INPUT, "output": OUTPUT, "hidden": HIDDEN}[k]
                     for k in c.info.kinds], np.int8)
    return Genome(weights=np.asarray(c.weights).astype(np.float32),
                  syn_mask=np.asarray(c.syn_mask, bool),
                  syn_mode=np.full((n, n), DYNAMIC, np.int8),
                  bias=np.asarray(c.bias).astype(np.float32), alive=alive, role=role,
                  neuron_mode=np.where(alive, CONSISTENT, DYNAMIC).astype(np.int8))


def count_hidden(g: Genome) -> jax.Array:
    """Number of alive hidden neurons (works with or without a population axis)."""
    return jnp.sum(g.alive & (g.role == HIDDEN), axis=-1)


def count_synapses(g: Genome) -> jax.Array:
    """Number of present synapses between alive neurons."""
    live = g.syn_mask & g.alive[..., :, None] & g.alive[..., None, :]
    return jnp.sum(live, axis=(-2, -1))


def check_invariants(g: Genome) -> list[str]:
    """Host-side structural checks for one genome (numpy); returns a list of problems."""
    g = jax.tree.map(np.asarray, g)
    bad = (("touch absent neurons", g.syn_mask & ~(g.alive[:, None] & g.alive[None, :])),
           ("end on input neurons", g.syn_mask & (g.role == INPUT)[:, None]))
    return [f"{int(m.sum())} synapses {what}" for what, m in bad if m.any()]
