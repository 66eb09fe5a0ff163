"""ENS³ selection (ENS3.md §4): size costs, Poisson offspring numbers, fixed slots.

A population is a padded array of ``P`` slots with an ``alive`` mask (ENS3.md §4, last
item). One generation of selection:

1. :func:`selection_fitness`: ``s = F - c_N * #hidden - c_S * #synapses``; a non-finite
   ``F`` becomes :data:`WORST_FITNESS` (a large negative finite number).
2. :func:`select`: parents and offspring compete together; with ``s_max`` the best and
   ``sigma`` the (population, ddof 0) standard deviation of ``s`` over the ranked slots,
   ``lambda_x = N̄ exp(-gamma (s_max - s_x)/sigma) / sum_y exp(-gamma (s_max - s_y)/sigma)``,
   ``n_x ~ Poisson(lambda_x)``, the best gets ``n >= 1``, individuals with ``n_x = 0`` die.
   The new population: the survivors (copied unmutated; re-evaluated next generation)
   plus ``n_x`` offspring of each survivor.
3. :func:`apply_selection`: gathers ``genomes[parent_index]`` and mutates the offspring.

Which slots are ranked
----------------------
Alive slots with ``s > WORST_FITNESS / 2`` ("viable"). Alive slots at or below that
(non-finite or absurdly bad fitness) get ``lambda = 0`` and take no part in ``s_max`` and
``sigma`` -- otherwise one failed rollout would inflate ``sigma`` and flatten the selection
pressure for everyone. If no alive slot is viable, all alive slots are ranked (they are
then all equal: equal lambda). Dead slots never get offspring and never survive.

sigma = 0 guard
---------------
If ``sigma == 0`` (all ranked ``s`` equal, or a single ranked slot) every ranked slot gets
the exponent 0, i.e. equal ``lambda = N̄ / #ranked``. No NaN can arise: the best has weight
``exp(0) = 1``, so the normaliser is >= 1.

Slot layout and the overflow rule (deterministic)
-------------------------------------------------
Rank the survivors by ``s`` descending, ties by lower old slot index (rank 0 = the best).
New slots ``0 .. S-1`` hold the survivors in rank order (so new slot 0 is always the
best); then come the offspring, grouped by parent in the same rank order (all offspring of
rank 0, then rank 1, ...); then dead slots. Survivors always fit (``S <= #alive <= P``).
If ``S + sum n_x > P``, offspring are kept in that order until the ``P`` slots are full and
the rest are dropped, i.e. the offspring of the best parents are kept first, a
lower-ranked parent may get only part of its offspring, and ``overflow`` counts the
dropped ones. Every survivor has ``n_x >= 1``, so the demand ``S + sum n_x <= 2 sum n_x``
with ``sum n_x ~ Poisson(N̄)`` (plus at most 1 for the best): ``P >= 2 (N̄ + 5 sqrt(N̄)) + 1``
(170 slots for N̄ = 50) makes overflow practically impossible; a smaller P is fine and
simply caps the population. Dead new slots copy the best (``parent_index = best``) so every slot holds a valid
genome, with ``alive = is_offspring = False``.
"""
from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from neuroevo.core.network import Genome, count_hidden, count_synapses, take, where_slots
from neuroevo.evolution.variation import _validated, mutate
from neuroevo.simulation.rollout import WORST_FITNESS  # stand-in for a non-finite fitness

__all__ = [
    "WORST_FITNESS",
    "SelectionParams",
    "default_selection_params",
    "Selection",
    "selection_fitness",
    "offspring_rates",
    "select",
    "apply_selection",
]

_VIABLE_CUTOFF = 0.5 * WORST_FITNESS


class SelectionParams(NamedTuple):
    """Selection constants of ENS3.md §4, float32 scalar arrays (traced under jit)."""

    cost_neuron: jax.Array   # c_N, cost per alive hidden neuron
    cost_synapse: jax.Array  # c_S, cost per present synapse between alive neurons
    gamma: jax.Array         # birth gamma (selection pressure; 0 = uniform)
    mean_size: jax.Array     # N̄, expected number of offspring per generation
    memory: jax.Array        # evaluations a survivor's fitness averages (1 = last draw,
                             # ISEE; see coevolution.tell: running mean, then a moving
                             # average with weight 1/memory)


_SEL_KINDS = {"cost_neuron": "nonneg", "cost_synapse": "nonneg", "gamma": "nonneg",
              "mean_size": "size", "memory": "memory"}
_SEL_RANGES = {
    "nonneg": (0.0, math.inf, "[0, inf)"),   # costs and gamma
    "size": (0.0, math.inf, "(0, inf)"),
    "memory": (1.0, math.inf, "[1, inf)"),
}
#: ISEE defaults (ENS3.md §4).
ISEE_SELECTION_DEFAULTS = dict(cost_neuron=2.5, cost_synapse=4.5, gamma=0.55, mean_size=50.0,
                               memory=1.0)


def default_selection_params(**overrides) -> SelectionParams:
    """ISEE defaults of ENS3.md §4 (c_N 2.5, c_S 4.5, gamma 0.55, N̄ 50, memory 1: the last
    evaluation decides) with validated ``overrides`` (host function). Raises ValueError
    for an unknown field, a negative or NaN cost or gamma, a mean_size that is not > 0
    and finite, or a memory below 1."""
    return _validated(SelectionParams, _SEL_KINDS, _SEL_RANGES, ISEE_SELECTION_DEFAULTS,
                      overrides, finite=True)


class Selection(NamedTuple):
    """Result of :func:`select` for a population of P slots (old and new have P slots)."""

    parent_index: jax.Array  # (P,) int32, old slot each new slot copies
    alive: jax.Array         # (P,) bool, new slot alive
    is_offspring: jax.Array  # (P,) bool, True: mutate this slot; False: unmutated copy/dead
    n_offspring: jax.Array   # (P,) int32 per OLD slot, n_x drawn (best >= 1), before overflow
    overflow: jax.Array      # () int32, offspring dropped because the P slots were full
    lam: jax.Array           # (P,) float32 per OLD slot, lambda_x (0 for dead / not ranked)


def _clean(s: jax.Array) -> jax.Array:
    s = jnp.asarray(s, jnp.float32)
    return jnp.where(jnp.isfinite(s), jnp.maximum(s, WORST_FITNESS), WORST_FITNESS)


def selection_fitness(F: jax.Array, genomes: Genome, params: SelectionParams) -> jax.Array:
    """ENS3.md §4: ``s = F - c_N * #hidden - c_S * #synapses``.

    F: (...,) raw fitness; genomes: Genome with the same leading axes (e.g. (P,)); uses
    :func:`network.count_hidden` / :func:`network.count_synapses` (input and output
    neurons are free). Returns float32 (...,); non-finite results become
    :data:`WORST_FITNESS`, so no NaN/inf reaches :func:`select`.
    """
    F = jnp.asarray(F, jnp.float32)
    cost = (params.cost_neuron * count_hidden(genomes).astype(jnp.float32)
            + params.cost_synapse * count_synapses(genomes).astype(jnp.float32))
    return _clean(F - cost)   # a non-finite F gives a non-finite s


def _ranking(s: jax.Array, alive: jax.Array):
    """(cleaned s, ranked mask, best index) -- see the module docstring."""
    s = _clean(s)
    alive = jnp.asarray(alive, bool)
    viable = alive & (s > _VIABLE_CUTOFF)
    ranked = jnp.where(viable.any(), viable, alive)
    best = jnp.argmax(jnp.where(ranked, s, -jnp.inf))  # first maximum; 0 if none ranked
    return s, ranked, best


def offspring_rates(s: jax.Array, alive: jax.Array, params: SelectionParams) -> jax.Array:
    """lambda_x of ENS3.md §4 for P slots: s (P,) float, alive (P,) bool -> (P,) float32.

    0 for dead / unranked slots; sums to ``mean_size`` when any slot is alive.
    """
    s, ranked, best = _ranking(s, alive)
    cnt = jnp.maximum(jnp.sum(ranked), 1).astype(jnp.float32)
    d = jnp.where(ranked, s[best] - s, 0.0)             # >= 0, exactly 0 for ties
    mean_d = jnp.sum(d) / cnt
    sigma = jnp.sqrt(jnp.sum(jnp.where(ranked, (d - mean_d) ** 2, 0.0)) / cnt)
    pos = sigma > 0
    z = jnp.where(pos, d / jnp.where(pos, sigma, 1.0), 0.0)
    e = jnp.where(ranked, jnp.exp(-params.gamma * z), 0.0)
    tot = jnp.sum(e)
    return jnp.where(tot > 0, params.mean_size * e / jnp.where(tot > 0, tot, 1.0), 0.0)


def select(key: jax.Array, s: jax.Array, alive: jax.Array,
           params: SelectionParams) -> Selection:
    """Poisson selection of ENS3.md §4 into the same P slots.

    key: PRNG key; s: (P,) selection fitness (see :func:`selection_fitness`; non-finite
    values are treated as worst); alive: (P,) bool; params: :class:`SelectionParams`.
    Returns a :class:`Selection`. Layout and overflow rule: module docstring. Pure,
    jit-able with traced params; the same key gives the same result.
    """
    alive = jnp.asarray(alive, bool)
    s, ranked, best = _ranking(s, alive)
    P = s.shape[-1]
    lam = offspring_rates(s, alive, params)   # re-cleaning s changes nothing
    n = jax.random.poisson(key, lam, shape=(P,), dtype=jnp.int32)
    n = jnp.where(ranked, n, 0)
    n = n.at[best].max(jnp.where(alive.any(), 1, 0).astype(jnp.int32))
    surv = alive & (n >= 1)

    order = jnp.argsort(-jnp.where(surv, s, -jnp.inf), stable=True)  # survivors, best first
    n_surv = jnp.sum(surv).astype(jnp.int32)
    c = jnp.where(surv, n, 0)[order]                  # offspring per rank
    start = jnp.cumsum(c) - c
    kept = jnp.clip(P - n_surv - start, 0, c)         # offspring of the best parents first
    total_kept = jnp.sum(kept)
    overflow = (jnp.sum(c) - total_kept).astype(jnp.int32)

    k = jnp.arange(P, dtype=jnp.int32)
    off_rank = jnp.searchsorted(jnp.cumsum(kept), k - n_surv, side="right")
    rank = jnp.clip(jnp.where(k < n_surv, k, off_rank), 0, P - 1)
    new_alive = k < n_surv + total_kept
    is_off = new_alive & (k >= n_surv)
    parent = jnp.where(new_alive, order[rank], best).astype(jnp.int32)
    return Selection(parent_index=parent, alive=new_alive, is_offspring=is_off,
                     n_offspring=n.astype(jnp.int32), overflow=overflow,
                     lam=lam.astype(jnp.float32))


def apply_selection(key: jax.Array, genomes: Genome, selection: Selection,
                    mutate_fn: Callable | None, var_params) -> Genome:
    """Build the new population's genomes (ENS3.md §3-4).

    genomes: Genome with leading axis (P,); selection: from :func:`select`;
    ``mutate_fn(key, genome, var_params) -> genome`` for ONE genome (default, if None:
    :func:`neuroevo.evolution.variation.mutate`), vmapped with one split key per slot. Returns
    ``genomes[parent_index]`` with the offspring slots mutated; survivors and dead slots
    are bit-exact copies. Under ``jax.jit`` pass ``mutate_fn`` as a static argument
    (``static_argnums=3``) or close over it.
    """
    if mutate_fn is None:
        mutate_fn = mutate
    idx = selection.parent_index
    parents = take(genomes, idx)
    keys = jax.random.split(key, idx.shape[0])
    children = jax.vmap(mutate_fn, in_axes=(0, 0, None))(keys, parents, var_params)
    return where_slots(selection.is_offspring, children, parents)
