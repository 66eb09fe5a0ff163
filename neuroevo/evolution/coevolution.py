"""Co-evolution of the leg and coordination modules (paper section 2, ENS3.md section 6).

Three populations, one per module kind, evolve at the same time: ``"fore"`` and
``"hind"`` (leg modules, :func:`modules.seed_leg_genome`) and ``"coord"`` (the CPG
coordination module, :func:`modules.coordination_genome`). Each is a padded array of
``P`` slots with an alive mask (ENS3.md section 4), with its own variation and selection
settings (:class:`Params`, kept apart from the :class:`PopulationState`). One generation::

    pairing = pairing(k1, state, scheme)            # who is evaluated with whom, (E,)
    batch   = assemble_batch(state, pairing)        # (E, ...) robot networks
    F       = rollout(batch, ...)                   # eq. 2 composite fitness, (E,)
    state   = tell(k2, state, F, pairing, params)   # fitness per individual, ENS3
                                                    # selection + variation per population

Pairing schemes (:func:`pairing`)
---------------------------------
* ``"best"`` (default, recommended): every alive individual of every population is
  evaluated once, together with the current best individuals of the other two
  populations (the best of the previous generation, which is kept unmutated and
  re-evaluated, ENS3.md section 4). ``E = sum of the slots``. Each individual is judged
  with the strongest partners available, so its fitness measures its own contribution
  and not the luck of a random team; the champion team is re-evaluated every generation.
  This is the stronger scheme and the default.
* ``"index"`` (ISEE): the k-th alive individuals of all populations form team k. Sizes
  differ (ENS3 sizes fluctuate), so the smaller populations are reused cyclically, i.e.
  synchronised to the largest alive size. ``E = max slots``. An individual that takes
  part in several teams gets the best of their fitnesses (ISEE would evaluate copies and
  let them compete separately; the max is what the best copy contributes). Cheapest,
  but an individual's fitness depends on random partners.
* ``"random"`` (``"random-k"``, e.g. ``"random-3"``; plain ``"random"`` uses ``k``):
  every alive individual is evaluated in ``k`` teams with partners drawn uniformly from
  the alive individuals of the other populations; it gets the max over its ``k``
  evaluations. ``E = k * sum of the slots``.

In every scheme each entry refers to an alive slot of each population; entries whose
``valid`` is False (dead focus slots, padding) point at alive slots too (the best) so
they assemble into real networks, and they are ignored by :func:`tell`. Only the
evaluations an individual is the *focus* of are credited to it (``Pairing.focus``), so
a best individual partnering others does not collect the max over many teams.

Fitness assignment and bookkeeping (:func:`tell`)
-------------------------------------------------
An individual's fitness is the max of the composite fitnesses of the valid, finite
evaluations credited to it ("index": the one, or max over its cyclic repeats); an alive
individual without any such evaluation (e.g. a diverged simulation) gets
``selection.WORST_FITNESS``, which the selection module excludes from ranking. Then per
population: the selection fitness ``s`` (ENS3.md section 4, costs), the best of the
generation by ``s`` becomes ``best_genome`` / ``best_index`` (the partner of the next
"best" pairing; it always survives unmutated, ENS3.md section 4), Poisson selection and
variation with the population's own params.

Everything here is pure JAX; ``jax.jit(tell)`` is one compiled generation, and all
params are traced arrays in the state, so changing them never recompiles.
"""
from __future__ import annotations

import re
from typing import Mapping, NamedTuple

import jax
import jax.numpy as jnp

from neuroevo.core import network
from neuroevo.core.network import Genome
from neuroevo.evolution import selection, variation
from neuroevo.simulation import modules

#: Population names, in the order used for keys and ``Pairing.focus``.
POPULATIONS = ("fore", "hind", "coord")
#: Default pairing scheme (see the module docstring).
DEFAULT_SCHEME = "best"
SCHEMES = ("best", "index", "random")

__all__ = ["POPULATIONS", "DEFAULT_SCHEME", "SCHEMES", "PopulationState", "CoevoState",
           "Pairing", "init_population", "init_state", "pairing", "pairing_indices",
           "n_evaluations", "assemble_batch", "assign_fitness", "running_fitness", "tell",
           "COORD_VARIATION", "variation_params", "selection_params"]

#: The coordination (connector -> CPG) module's variation on top of the preset: the
#: CPG's structure is fixed (paper section 2), only its biases and the connector -> CPG
#: feedback weights change, in small steps (|b| <= 0.05; |w| <= coord_weight_limit).
COORD_VARIATION = dict(sigma_w=0.01, sigma_b=0.003, limit_b=0.05, p_insert_synapse=0.0,
                       p_insert_neuron=0.0, p_delete_synapse=0.0, p_delete_neuron=0.0,
                       max_hidden=0)


def variation_params(name: str, max_hidden: int, preset: str = "gentle",
                     coord_weight_limit: float = 0.08, **leg_overrides):
    """The :class:`variation.VariationParams` of population ``name`` (host function).

    Leg modules ("fore", "hind"): the preset ("gentle" or "isee") with ``max_hidden + 1``
    (variation counts the connector as a hidden neuron) and ``leg_overrides`` (e.g.
    ``p_w=0.3``; None values are ignored). "coord": the preset with
    :data:`COORD_VARIATION` and ``limit_w=coord_weight_limit``.
    """
    make = {"gentle": variation.gentle_variation_params,
            "isee": variation.default_variation_params}.get(preset)
    if make is None:
        raise ValueError(f"variation preset must be 'gentle' or 'isee', got {preset!r}")
    if name == "coord":
        return make(**COORD_VARIATION, limit_w=coord_weight_limit)
    if name not in POPULATIONS:
        raise ValueError(f"unknown population {name!r}; allowed: {POPULATIONS}")
    return make(max_hidden=max_hidden + 1,
                **{k: v for k, v in leg_overrides.items() if v is not None})


def selection_params(name: str, **kw):
    """The :class:`selection.SelectionParams` of population ``name``: ``kw`` over the
    ISEE defaults; the coordination module pays no size cost (its structure is fixed)."""
    if name == "coord":
        kw = {**kw, "cost_neuron": 0.0, "cost_synapse": 0.0}
    return selection.default_selection_params(**kw)


class PopulationState(NamedTuple):
    """One population of ``P`` slots (genomes of capacity ``N``).

    genomes: Genome with leading axis (P,).
    alive: (P,) bool.
    fitness: (P,) float32, the composite fitness last assigned to the slot's individual
      (survivors keep theirs); NaN where not evaluated yet (new offspring, dead slots,
      initial population).
    best_genome: Genome (single), the best of the last evaluated generation by selection
      fitness (the seed before the first generation); equals ``genomes[best_index]``.
    best_fitness: () float32, its composite fitness (NaN before the first generation).
    best_index: () int32, the (alive, unmutated) slot holding ``best_genome``.
    evaluations: (P,) int32, how many evaluations ``fitness`` averages (0 for new
      offspring and dead slots; see :func:`tell`, ``SelectionParams.memory``).
    Its variation and selection parameters are not part of the state: :class:`Params`.
    """

    genomes: Genome
    alive: jax.Array
    fitness: jax.Array
    best_genome: Genome
    best_fitness: jax.Array
    best_index: jax.Array
    evaluations: jax.Array


class Params(NamedTuple):
    """The variation and selection parameters of every population (dicts keyed by
    :data:`POPULATIONS`), apart from the state (evosax's split): arguments of
    :func:`init_population` and :func:`tell`, traced, so other values never recompile
    (``settings.apply_settings`` changes them between generations)."""

    variation: dict      # name -> variation.VariationParams
    selection: dict      # name -> selection.SelectionParams


class CoevoState(NamedTuple):
    """populations: dict name -> PopulationState (names :data:`POPULATIONS`);
    generation: () int32, number of completed :func:`tell` calls."""

    populations: dict
    generation: jax.Array


class Pairing(NamedTuple):
    """E evaluations (teams). Index arrays are slot indices into each population.

    fore, hind, coord: (E,) int32, always alive slots.
    focus: (E,) int32, the population credited with the evaluation's fitness (index in
      :data:`POPULATIONS`), or -1: every member is credited ("index").
    valid: (E,) bool, False for padding / dead focus slots (ignored by :func:`tell`).
    """

    fore: jax.Array
    hind: jax.Array
    coord: jax.Array
    focus: jax.Array
    valid: jax.Array


def pairing_indices(p: Pairing) -> dict:
    """``{"fore": (E,), "hind": (E,), "coord": (E,)}`` slot indices of a Pairing."""
    return {name: getattr(p, name) for name in POPULATIONS}


# --------------------------------------------------------------------------- init

#: (P,) keys, one genome, params -> P mutated copies (compiled once per shape).
_mutate_copies = jax.jit(jax.vmap(variation.mutate, in_axes=(0, None, None)))


def init_population(key: jax.Array, seed_genome: Genome, slots: int, initial_size: int,
                    var_params: variation.VariationParams) -> PopulationState:
    """A population of ``slots`` slots: ``initial_size`` alive copies of the seed, the
    first kept exact, the others mutated once (``variation.mutate``); the remaining
    slots are dead (exact seed copies, so every slot holds a valid genome).

    seed_genome: one Genome (numpy or jax) of capacity N. slots, initial_size: Python
    ints, ``1 <= initial_size <= slots``.
    """
    slots, initial_size = int(slots), int(initial_size)
    if slots < 1:
        raise ValueError(f"slots must be >= 1, got {slots}")
    if not 1 <= initial_size <= slots:
        raise ValueError(f"initial_size must be in [1, slots = {slots}], got {initial_size}")
    seed = network.as_jax(seed_genome)
    mutated = _mutate_copies(jax.random.split(key, slots), seed, var_params)
    k = jnp.arange(slots)
    return PopulationState(
        genomes=network.where_slots((k >= 1) & (k < initial_size), mutated, seed),
        alive=k < initial_size,
        fitness=jnp.full((slots,), jnp.nan, jnp.float32),
        best_genome=seed,
        best_fitness=jnp.asarray(jnp.nan, jnp.float32),
        best_index=jnp.asarray(0, jnp.int32),
        evaluations=jnp.zeros((slots,), jnp.int32),
    )


def init_state(populations: Mapping[str, PopulationState]) -> CoevoState:
    """The co-evolution state from the three populations (keys :data:`POPULATIONS`)."""
    missing = set(POPULATIONS) - set(populations)
    extra = set(populations) - set(POPULATIONS)
    if missing or extra:
        raise ValueError(f"populations must be exactly {POPULATIONS}; missing "
                         f"{sorted(missing)}, unknown {sorted(extra)}")
    return CoevoState(populations={n: populations[n] for n in POPULATIONS},
                      generation=jnp.asarray(0, jnp.int32))


# --------------------------------------------------------------------------- pairing

def _parse_scheme(scheme: str, k: int) -> tuple[str, int]:
    m = re.fullmatch(r"random-(\d+)", scheme)
    if m:
        scheme, k = "random", int(m.group(1))
    if scheme not in SCHEMES:
        raise ValueError(f"pairing scheme must be one of {SCHEMES} or 'random-<k>', "
                         f"got {scheme!r}")
    if scheme == "random" and int(k) < 1:
        raise ValueError(f"random pairing needs k >= 1 partners, got {k}")
    return scheme, int(k)


def n_evaluations(state: CoevoState, scheme: str = DEFAULT_SCHEME, k: int = 2) -> int:
    """E, the (static) number of evaluations of :func:`pairing` for this state."""
    scheme, k = _parse_scheme(scheme, k)
    slots = [state.populations[n].alive.shape[-1] for n in POPULATIONS]
    return {"index": max(slots), "best": sum(slots), "random": k * sum(slots)}[scheme]


def _alive_order(alive: jax.Array):
    """Alive slots first (in slot order), and the alive count."""
    order = jnp.argsort(~alive, stable=True).astype(jnp.int32)
    return order, jnp.sum(alive).astype(jnp.int32)


def pairing(key: jax.Array, state: CoevoState, scheme: str = DEFAULT_SCHEME,
            k: int = 2) -> Pairing:
    """Who is evaluated with whom (module docstring). ``scheme`` and ``k`` are static.

    Returns a :class:`Pairing` of E evaluations: "best" ``E = sum P``, "index"
    ``E = max P``, "random" ``E = k * sum P``. Within "best" and "random" the entries
    are grouped by focus population (fore, hind, coord), then by slot (then repeat).
    ``key`` is only used by "random".
    """
    scheme, k = _parse_scheme(scheme, k)
    pops = [state.populations[n] for n in POPULATIONS]
    slots = [p.alive.shape[-1] for p in pops]
    best = [jnp.asarray(p.best_index, jnp.int32) for p in pops]
    orders = [_alive_order(p.alive) for p in pops]

    if scheme == "index":
        E = max(slots)
        e = jnp.arange(E, dtype=jnp.int32)
        idx = [order[e % jnp.maximum(n, 1)] for order, n in orders]
        n_max = jnp.max(jnp.stack([n for _, n in orders]))
        return Pairing(*idx, focus=jnp.full((E,), -1, jnp.int32), valid=e < n_max)

    reps = 1 if scheme == "best" else k
    keys = jax.random.split(key, len(pops))
    cols = [[] for _ in pops]
    focus, valid = [], []
    for f, pf in enumerate(pops):
        P = slots[f]
        own = jnp.repeat(jnp.arange(P, dtype=jnp.int32), reps)          # (P * reps,)
        ok = jnp.repeat(pf.alive, reps)
        own = jnp.where(ok, own, best[f])
        kq = jax.random.split(keys[f], len(pops))
        for q, (order, n) in enumerate(orders):
            if q == f:
                cols[q].append(own)
            elif scheme == "best":
                cols[q].append(jnp.full((P * reps,), best[q], jnp.int32))
            else:
                r = jax.random.randint(kq[q], (P * reps,), 0, jnp.maximum(n, 1))
                cols[q].append(order[r])
        focus.append(jnp.full((P * reps,), f, jnp.int32))
        valid.append(ok)
    idx = [jnp.concatenate(c) for c in cols]
    return Pairing(*idx, focus=jnp.concatenate(focus), valid=jnp.concatenate(valid))


# --------------------------------------------------------------------------- assembly

def assemble_batch(state: CoevoState, p: Pairing) -> Genome:
    """The E robot networks of a pairing: ``vmap(modules.assemble)`` of the paired
    genomes. Returns Genome with leading axis (E,), capacity ``4 Nl + 4``."""
    g = {n: network.take(state.populations[n].genomes, getattr(p, n)) for n in POPULATIONS}
    return jax.vmap(modules.assemble)(g["fore"], g["hind"], g["coord"])


# --------------------------------------------------------------------------- tell

def assign_fitness(state: CoevoState, composite_fitness: jax.Array, p: Pairing) -> dict:
    """Each individual's fitness from the evaluations it was credited with.

    composite_fitness: (E,) eq. 2 fitness of the E teams of ``p``. Returns
    ``{name: (P,) float32}``: the max over the valid, finite evaluations credited to the
    slot (``Pairing.focus``); ``selection.WORST_FITNESS`` for alive slots without one
    and for dead slots.
    """
    F = jnp.asarray(composite_fitness, jnp.float32)
    ok = jnp.asarray(p.valid, bool) & jnp.isfinite(F)
    out = {}
    for i, name in enumerate(POPULATIONS):
        pop = state.populations[name]
        P = pop.alive.shape[-1]
        idx = getattr(p, name)
        credit = ok & ((p.focus < 0) | (p.focus == i))
        best = jnp.full((P,), -jnp.inf, jnp.float32).at[idx].max(
            jnp.where(credit, F, -jnp.inf))
        has = jnp.zeros((P,), bool).at[idx].max(credit)
        out[name] = jnp.where(has & pop.alive, best, selection.WORST_FITNESS).astype(
            jnp.float32)
    return out


def running_fitness(pop: PopulationState, new: jax.Array, memory
                    ) -> tuple[jax.Array, jax.Array]:
    """Combine this generation's fitness ``new`` (P,) with a survivor's earlier ones.

    A survivor (alive, with ``evaluations > 0``) that is re-evaluated gets the running
    mean of its evaluations, ``f + (new - f) / min(n + 1, memory)``: the exact mean of
    up to ``memory`` draws, then a moving average that still follows a changed context
    (the partners of "best" pairing change). New offspring, and any slot whose new draw
    is not viable (diverged: ``WORST_FITNESS``), take ``new`` as it is. With
    ``memory == 1`` (``SelectionParams.memory``, ISEE) the result is ``new``, bit for bit.
    Returns (fitness (P,) float32, evaluations (P,) int32).
    """
    new = jnp.asarray(new, jnp.float32)
    viable = new > 0.5 * selection.WORST_FITNESS
    n = pop.evaluations
    have = pop.alive & viable & (n > 0) & jnp.isfinite(pop.fitness)
    mem = memory
    w = 1.0 / jnp.minimum(n.astype(jnp.float32) + 1.0, jnp.maximum(mem, 1.0))
    avg = jnp.where(have & (mem > 1.0), pop.fitness + (new - pop.fitness) * w, new)
    count = jnp.where(have, n + 1, jnp.where(viable & pop.alive, 1, 0)).astype(jnp.int32)
    return avg.astype(jnp.float32), count


def _tell_population(pop: PopulationState, key: jax.Array, new_fit: jax.Array,
                     var_params: variation.VariationParams,
                     sel_params: selection.SelectionParams) -> PopulationState:
    """Running fitness, selection fitness, best, ENS3 selection and variation of one
    population."""
    fit, count = running_fitness(pop, new_fit, sel_params.memory)
    s = selection.selection_fitness(fit, pop.genomes, sel_params)
    k_sel, k_var = jax.random.split(key)
    sel = selection.select(k_sel, s, pop.alive, sel_params)
    genomes = selection.apply_selection(k_var, pop.genomes, sel, variation.mutate,
                                        var_params)
    # The best of the generation always survives unmutated (ENS3.md section 4): locate
    # the surviving copy with the highest parent s (robust to the slot layout).
    survivor = sel.alive & ~sel.is_offspring
    parent_s = jnp.take(s, sel.parent_index)
    best_new = jnp.argmax(jnp.where(survivor, parent_s, -jnp.inf)).astype(jnp.int32)
    best_old = sel.parent_index[best_new]
    fitness = jnp.where(survivor, jnp.take(fit, sel.parent_index), jnp.nan)
    evaluations = jnp.where(survivor, jnp.take(count, sel.parent_index), 0)
    return pop._replace(
        genomes=genomes,
        alive=sel.alive,
        fitness=fitness.astype(jnp.float32),
        best_genome=network.take(genomes, best_new),
        best_fitness=fit[best_old].astype(jnp.float32),
        best_index=best_new,
        evaluations=evaluations.astype(jnp.int32),
    )


def tell(key: jax.Array, state: CoevoState, composite_fitness: jax.Array,
         p: Pairing, params: Params) -> CoevoState:
    """One generation after the evaluations: fitness assignment (combined with a
    survivor's earlier evaluations by :func:`running_fitness`), then ENS3 selection and
    variation in every population with its own params (module docstring).

    key: PRNG key (split per population in :data:`POPULATIONS` order); state:
    CoevoState; composite_fitness: (E,) eq. 2 fitness of the teams of ``p``; params:
    :class:`Params` (traced). Pure and
    jittable as a whole (``jax.jit(tell)``); same inputs give bit-identical results.
    """
    fits = assign_fitness(state, composite_fitness, p)
    pops = {n: _tell_population(state.populations[n], k, fits[n], params.variation[n],
                                params.selection[n])
            for n, k in zip(POPULATIONS, jax.random.split(key, len(POPULATIONS)))}
    return CoevoState(populations=pops,
                      generation=(jnp.asarray(state.generation) + 1).astype(jnp.int32))
