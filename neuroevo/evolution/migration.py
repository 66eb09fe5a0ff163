"""Ring migration between the islands of a run (:mod:`neuroevo.evolution.generation`): every
``migrate_every`` generations each island's best team moves to the next island."""
from __future__ import annotations

import jax
import jax.numpy as jnp

from neuroevo.evolution import coevolution
from neuroevo.evolution.coevolution import POPULATIONS

__all__ = ["migrate"]


def migrate(evo: coevolution.CoevoState) -> coevolution.CoevoState:
    """Ring migration: island i receives island (i - 1) mod I's best team (the best
    genome of each of its populations). The migrant takes the first dead slot of each
    population, or if none is dead the last slot (after ENS3 selection the last slot is
    the lowest-ranked offspring; the best is slot 0). It arrives unevaluated
    (fitness NaN, 0 evaluations) and alive."""
    pops = {}
    for n in POPULATIONS:
        p = evo.populations[n]
        incoming = jax.tree.map(lambda x: jnp.roll(x, 1, axis=0), p.best_genome)

        def put(alive, genomes, fitness, count, best_index, mig):
            P = alive.shape[0]
            t = jnp.where(jnp.all(alive), P - 1, jnp.argmax(~alive)).astype(jnp.int32)
            t = jnp.where(t == best_index, (t + P - 1) % P, t)
            genomes = jax.tree.map(lambda g, m: g.at[t].set(m.astype(g.dtype)), genomes, mig)
            return (alive.at[t].set(True), genomes, fitness.at[t].set(jnp.nan),
                    count.at[t].set(0))

        alive, genomes, fitness, count = jax.vmap(put)(p.alive, p.genomes, p.fitness,
                                                       p.evaluations, p.best_index, incoming)
        pops[n] = p._replace(alive=alive, genomes=genomes, fitness=fitness, evaluations=count)
    return evo._replace(populations=pops)
