"""One generation of island-model ENS3 co-evolution as a device program.

A run holds ``I`` independent *islands*, each a complete co-evolution
(:class:`coevolution.CoevoState`: its own fore, hind and coord populations), stacked on
a leading island axis and ``vmap``-ped. One generation (:func:`prepare`, the rollout,
:func:`finish`; on MJX all three in one jitted :func:`make_generation`)::

    key_g = fold_in(PRNGKey(seed), g)            # a resumed run repeats exactly
    pairing = vmap(coevolution.pairing)          # (I, E) teams per island
    batch   = vmap(coevolution.assemble_batch)   # (I * E, ...) robot networks
    rows    = every team x K starts               # common random numbers: the K start
              + the last candidate x Kc starts   #   keys are the same for every team;
                                                 #   Kc fresh keys to confirm the best
    result  = rollout(rows, row_keys, alpha)     # eq. 2 per row, one call
    F_team  = objective over its K rows          # mean, mean - k std or a low quantile
                                                 #   (WORST_FITNESS if any start diverged)
    evo     = vmap(coevolution.tell)(..., params)  # ENS3 selection + variation; survivors
                                                 #   keep a running mean (sel memory)
    best    = the candidate if its confirmed F beats the record
    every M generations: ring migration          # island i's best team -> island i+1

Noise-robust evaluation (why): a gait's eq. 2 fitness depends strongly on the start
(the 0.02 rad joint perturbation decides whether a marginal gait falls), so one draw
per individual makes selection follow luck and the kept best a lucky draw (winner's
curse). Averaging K common starts compares individuals on the same starts; the running
mean of survivors accumulates evidence; and the run's best record is replaced only by a
team whose mean over ``Kc`` *fresh* starts (never used for selection) beats it. The
record's ``fitness`` is that confirmed value, ``spread`` its standard deviation across
the fresh starts.

The candidate of generation g is confirmed in generation g + 1's rollout (same call,
``Kc`` extra rows), so the device runs one program per generation; the last
generation's candidate is confirmed by :func:`confirm_last` (the engine calls it at the
end of a run).
"""
from __future__ import annotations

from typing import Callable, Mapping, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from neuroevo.core import network
from neuroevo.core.network import Genome
from neuroevo.evolution import coevolution, migration
from neuroevo.evolution.coevolution import POPULATIONS
from neuroevo.evolution.config import OBJECTIVES
from neuroevo.simulation import modules, rollout
from neuroevo.simulation import randomization as randomization_lib

__all__ = ["Plan", "Candidate", "BestRecord", "RunState", "Rows", "init_islands", "island_params",
           "init_run_state", "team_fitness", "confirm", "prepare", "finish", "make_generation",
           "make_host_generation", "confirm_last", "n_rows", "metrics_to_host"]

_VIABLE = 0.5 * rollout.WORST_FITNESS


class Plan(NamedTuple):
    """The static shape of a generation (Python values: they fix the compiled code).

    islands: I. starts: K starts per team evaluation. confirm_starts: Kc fresh starts
    for the candidate. migrate_every: M generations between ring migrations (0 = never).
    scheme: co-evolution pairing (``coevolution.pairing``). pad_multiple: the row count
    is padded to a multiple of this (the MJX mesh size). seed: the run's seed.
    objective, objective_k, objective_q: how a team's fitness over its starts is formed
    (:func:`team_fitness`), for selection, the candidate and its confirmation alike.
    widen_generations: the randomisation ranges widen from the nominal robot to their
    full width over this many generations (``randomization.scheduled``); meanwhile the
    record takes every confirmed candidate (their confirmations ran at narrower ranges).
    """

    islands: int = 1
    starts: int = 1
    confirm_starts: int = 4
    migrate_every: int = 0
    scheme: str = coevolution.DEFAULT_SCHEME
    pad_multiple: int = 1
    seed: int = 0
    objective: str = "mean"
    objective_k: float = 1.0
    objective_q: float = 0.25
    widen_generations: int = 0


class Candidate(NamedTuple):
    """The best team of the last generation, to be confirmed on fresh starts."""

    fore: Genome
    hind: Genome
    coord: Genome
    fitness: jax.Array      # () its K-start mean F in the generation it was found
    generation: jax.Array   # () int32, -1 = no candidate yet


class BestRecord(NamedTuple):
    """The run's best team, by confirmed fitness (mean eq. 2 over fresh starts)."""

    fore: Genome
    hind: Genome
    coord: Genome
    fitness: jax.Array      # () confirmed mean F over confirm_starts fresh starts
    spread: jax.Array       # () std of F across those starts
    distance: jax.Array     # () mean distance over those starts, m
    estimate: jax.Array     # () its K-start mean F in the generation it was found
    generation: jax.Array   # () int32, the generation it was found (-1: the seed)


class RunState(NamedTuple):
    """Everything a checkpoint holds (all arrays)."""

    evo: coevolution.CoevoState     # every leaf with a leading island axis (I, ...)
    params: coevolution.Params      # variation / selection parameters, (I, ...) as evo
    best: BestRecord
    candidate: Candidate
    alpha: jax.Array                # () eq. 2 alpha in force


class Rows(NamedTuple):
    """The rollout input of one generation (R rows)."""

    genomes: Genome         # (R, ...) assembled robot networks
    keys: jax.Array         # (R, 2) reset keys
    mask: jax.Array         # (R,) bool: rows that count (False: padding, dead slots,
                            #   no candidate yet); the C backend does not simulate them
    pairing: coevolution.Pairing    # (I, E) per island


# --------------------------------------------------------------------------- init

def init_islands(key: jax.Array, seeds: Mapping[str, Genome], islands: int, slots: int,
                 initial_size: int, var_params: Mapping) -> coevolution.CoevoState:
    """``islands`` independent co-evolution states stacked on a leading axis.

    seeds, var_params: dicts keyed by population name. Island i's
    populations are initialised from ``fold_in(key, i)`` (island 0 of a one-island run
    is the single-population run of ``coevolution.init_state``).
    """
    states = []
    for i in range(int(islands)):
        ki = key if islands == 1 else jax.random.fold_in(key, i)
        ks = jax.random.split(ki, len(POPULATIONS))
        pops = {n: coevolution.init_population(ks[j], network.as_jax(seeds[n]), slots,
                                               initial_size, var_params[n])
                for j, n in enumerate(POPULATIONS)}
        states.append(coevolution.init_state(pops))
    return network.stack(states)


def island_params(params: coevolution.Params, islands: int) -> coevolution.Params:
    """``params`` (one set for every island) with a leading island axis (I, ...)."""
    return network.stack([jax.tree.map(jnp.asarray, params)] * int(islands))


def init_run_state(evo: coevolution.CoevoState, params: coevolution.Params,
                   seeds: Mapping[str, Genome], alpha: float) -> RunState:
    """The run state before generation 0: record and candidate hold the seed team;
    ``params`` with the island axis (:func:`island_params`)."""
    g = {n: network.as_jax(seeds[n]) for n in POPULATIONS}
    worst = jnp.asarray(rollout.WORST_FITNESS, jnp.float32)
    none = jnp.asarray(-1, jnp.int32)
    best = BestRecord(**g, fitness=worst, spread=jnp.zeros((), jnp.float32),
                      distance=jnp.zeros((), jnp.float32), estimate=worst, generation=none)
    cand = Candidate(**g, fitness=worst, generation=none)
    return RunState(evo=evo, params=params, best=best, candidate=cand,
                    alpha=jnp.asarray(alpha, jnp.float32))


# --------------------------------------------------------------------------- keys

def _keys(plan: Plan, gen):
    """(pairing, evaluation, confirmation, tell) keys of generation ``gen``."""
    return jax.random.split(jax.random.fold_in(jax.random.PRNGKey(plan.seed), gen), 4)


def n_rows(evo: coevolution.CoevoState, plan: Plan) -> int:
    """R, rows of one generation's rollout (padded; E teams per island, static)."""
    E = coevolution.n_evaluations(jax.tree.map(lambda x: x[0], evo), plan.scheme)
    r = plan.islands * E * plan.starts + plan.confirm_starts
    return r + (-r) % plan.pad_multiple


# --------------------------------------------------------------------------- prepare

def prepare(state: RunState, gen, plan: Plan) -> Rows:
    """Pairing, assembly and the rollout rows of generation ``gen`` (pure, jittable)."""
    k_pair, k_eval, k_conf, _ = _keys(plan, gen)
    I, K, Kc = plan.islands, plan.starts, plan.confirm_starts
    evo = state.evo
    pair = jax.vmap(lambda k, s: coevolution.pairing(k, s, plan.scheme))(
        jax.random.split(k_pair, I), evo)
    teams = jax.vmap(coevolution.assemble_batch)(evo, pair)            # (I, E, ...)
    E = pair.valid.shape[1]
    teams = jax.tree.map(lambda x: x.reshape((I * E,) + x.shape[2:]), teams)
    genomes = jax.tree.map(lambda x: jnp.repeat(x, K, axis=0), teams)  # row = t * K + k
    keys = jnp.tile(jax.random.split(k_eval, K), (I * E, 1))
    mask = jnp.repeat(pair.valid.reshape(-1), K)
    c = state.candidate
    cand = modules.assemble(c.fore, c.hind, c.coord)
    genomes = jax.tree.map(
        lambda a, b: jnp.concatenate([a, jnp.broadcast_to(b, (Kc,) + b.shape).astype(a.dtype)]),
        genomes, cand)
    keys = jnp.concatenate([keys, jax.random.split(k_conf, Kc)])
    mask = jnp.concatenate([mask, jnp.full((Kc,), c.generation >= 0)])
    pad = (-mask.shape[0]) % plan.pad_multiple
    if pad:
        genomes = jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[:1], pad, 0)]), genomes)
        keys = jnp.concatenate([keys, jnp.repeat(keys[:1], pad, 0)])
        mask = jnp.concatenate([mask, jnp.zeros((pad,), bool)])
    return Rows(genomes=genomes, keys=keys, mask=mask, pairing=pair)


# --------------------------------------------------------------------------- finish


def team_fitness(f, ok, objective: str = "mean", k: float = 1.0, q: float = 0.25):
    """A team's fitness from its K starts: f, ok (..., K) -> (value, std, all ok), each
    (...,). ``objective`` (static): ``"mean"`` the mean over the starts, ``"mean-std"``
    the mean minus ``k`` times the (population) standard deviation, ``"quantile"`` the
    ``q`` quantile (numpy's default, linear interpolation; q = 0: the worst start). The
    value is ``WORST_FITNESS`` (std 0) where any start is not ok (diverged or not
    viable): a controller that blows up from some starts is not averaged away."""
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    good = jnp.all(ok, axis=-1)
    fz = jnp.where(ok, f, 0.0)
    m = jnp.mean(fz, axis=-1)
    sd = jnp.sqrt(jnp.maximum(jnp.mean(fz * fz, axis=-1) - m * m, 0.0))
    if objective == "mean-std":
        m = m - jnp.asarray(k, fz.dtype) * sd
    elif objective == "quantile":
        m = jnp.quantile(fz, jnp.asarray(q, fz.dtype), axis=-1)
    return jnp.where(good, m, rollout.WORST_FITNESS), jnp.where(good, sd, 0.0), good


def _team_fitness(plan: Plan, f, ok):
    """:func:`team_fitness` with the plan's objective."""
    return team_fitness(f, ok, plan.objective, plan.objective_k, plan.objective_q)


def _pick(pops, island, pairing, e):
    """The three module genomes of team e of an island."""
    return {n: jax.tree.map(lambda x: x[island, getattr(pairing, n)[island, e]],
                            pops[n].genomes) for n in POPULATIONS}


def confirm(best: BestRecord, cand: Candidate, f, ok, distance, plan: Plan = Plan()):
    """The record after confirming ``cand`` on fresh starts: f, ok, distance (Kc,) of
    its rows. The candidate replaces the record only if it exists (generation >= 0),
    no start failed and its mean beats the record. Returns (record, confirmed mean,
    its std, confirmed?) -- one rule for the in-program and the final confirmation; the
    mean is the plan's objective (:func:`team_fitness`) over the fresh starts."""
    cf, csd, cgood = _team_fitness(plan, f, ok)
    confirmed = (cand.generation >= 0) & cgood
    widening = cand.generation + 1 < plan.widen_generations
    better = confirmed & ((cf > best.fitness) | widening)
    new = BestRecord(
        **{n: jax.tree.map(lambda a, c: jnp.where(better, a, c), getattr(cand, n),
                           getattr(best, n)) for n in POPULATIONS},
        fitness=jnp.where(better, cf, best.fitness),
        spread=jnp.where(better, csd, best.spread),
        distance=jnp.where(better, jnp.mean(distance), best.distance),
        estimate=jnp.where(better, cand.fitness, best.estimate),
        generation=jnp.where(better, cand.generation, best.generation).astype(jnp.int32))
    return new, cf, csd, confirmed


def finish(state: RunState, gen, plan: Plan, rows: Rows, res) -> tuple[RunState, dict]:
    """Fitness per team, ENS3 tell per island, best record, migration, metrics."""
    _, _, _, k_tell = _keys(plan, gen)
    I, K, Kc = plan.islands, plan.starts, plan.confirm_starts
    pair = rows.pairing
    E = pair.valid.shape[1]
    T = I * E
    f = jnp.asarray(res.fitness, jnp.float32)
    ok_row = jnp.asarray(res.valid, bool) & (f > _VIABLE) & rows.mask
    F, sd, good = _team_fitness(plan, f[:T * K].reshape(T, K), ok_row[:T * K].reshape(T, K))
    dist_row = jnp.asarray(res.distance, jnp.float32)
    dist = jnp.mean(dist_row[:T * K].reshape(T, K), axis=-1)
    chg = jnp.mean(jnp.asarray(res.direction_changes, jnp.float32)[:T * K].reshape(T, K), -1)
    team_valid = pair.valid.reshape(-1)
    scored = team_valid & good

    new_evo = jax.vmap(coevolution.tell)(jax.random.split(k_tell, I), state.evo, F.reshape(I, E),
                                         pair, state.params)

    # candidate: the generation's best team by its K-start mean
    cand, Fs, t, has = _next_candidate(state, gen, pair, F, scored)
    old = state.candidate

    # confirmation of the previous candidate on Kc fresh starts
    c = slice(T * K, T * K + Kc)
    best, cf, csd, confirmed = confirm(state.best, old, f[c], ok_row[c], dist_row[c], plan)

    migrated = jnp.asarray(False)
    if I > 1 and plan.migrate_every > 0:
        migrated = (jnp.asarray(gen) + 1) % plan.migrate_every == 0
        new_evo = jax.tree.map(lambda a, c: jnp.where(migrated, a, c),
                               migration.migrate(new_evo), new_evo)

    n_scored = jnp.maximum(jnp.sum(scored), 1)
    island_F = jnp.max(Fs.reshape(I, E), axis=1)
    metrics = {
        "generation": jnp.asarray(gen, jnp.int32),
        "evaluations": jnp.sum(team_valid).astype(jnp.int32),
        "rollout_rows": jnp.sum(rows.mask).astype(jnp.int32),
        "best_fitness": jnp.where(has, F[t], jnp.nan),
        "best_spread": jnp.where(has, sd[t], jnp.nan),
        "mean_fitness": jnp.where(has, jnp.sum(jnp.where(scored, F, 0.0)) / n_scored, jnp.nan),
        "mean_spread": jnp.where(has, jnp.sum(jnp.where(scored, sd, 0.0)) / n_scored, jnp.nan),
        "best_distance_m": dist[t],
        "best_direction_changes": chg[t],
        "falls": jnp.sum(jnp.asarray(res.fallen, bool) & rows.mask).astype(jnp.int32),
        "diverged": jnp.sum(~jnp.asarray(res.valid, bool) & rows.mask).astype(jnp.int32),
        "alpha": state.alpha,
        "confirmed_fitness": jnp.where(confirmed, cf, jnp.nan),
        "confirmed_spread": jnp.where(confirmed, csd, jnp.nan),
        "confirmed_generation": old.generation,
        "best_so_far": best.fitness,
        "best_so_far_spread": best.spread,
        "best_so_far_generation": best.generation,
        "island_best_fitness": jnp.where(jnp.isfinite(island_F), island_F, jnp.nan),
        "migrated": migrated,
    }
    metrics.update(_population_metrics(new_evo))
    return state._replace(evo=new_evo, best=best, candidate=cand), metrics


def _next_candidate(state: RunState, gen, pair, F, scored):
    """The generation's best scored team as the next candidate (the old candidate where no
    team scored): (candidate, F with -inf for unscored teams, the team's index, any
    scored?)."""
    E = pair.valid.shape[1]
    Fs = jnp.where(scored, F, -jnp.inf)
    t = jnp.argmax(Fs)
    has = jnp.any(scored)
    team = _pick(state.evo.populations, t // E, pair, t % E)
    old = state.candidate
    cand = Candidate(**{n: jax.tree.map(lambda a, b: jnp.where(has, a.astype(b.dtype), b),
                                        team[n], getattr(old, n)) for n in POPULATIONS},
                     fitness=jnp.where(has, F[t], rollout.WORST_FITNESS).astype(jnp.float32),
                     generation=jnp.where(has, jnp.asarray(gen, jnp.int32), -1).astype(jnp.int32))
    return cand, Fs, t, has


def _population_metrics(evo: coevolution.CoevoState) -> dict:
    """Per population: its size and, for the leg modules, the mean hidden neurons and
    synapses of its living members."""
    metrics = {}
    for n in POPULATIONS:
        p = evo.populations[n]
        alive = p.alive
        metrics[f"{n}_size"] = jnp.sum(alive).astype(jnp.int32)
        if n != "coord":
            na = jnp.maximum(jnp.sum(alive), 1)
            metrics[f"{n}_hidden_mean"] = jnp.sum(
                jnp.where(alive, network.count_hidden(p.genomes), 0)) / na
            metrics[f"{n}_synapses_mean"] = jnp.sum(
                jnp.where(alive, network.count_synapses(p.genomes), 0)) / na
    return metrics


# --------------------------------------------------------------------------- programs

def make_generation(plan: Plan, rollout_fn: Callable, scan: int = 1, masked: bool = False):
    """The whole generation as ONE jitted device program (MJX path).

    ``rollout_fn(genomes (R, ...), keys (R, 2), alpha, randomization) -> RolloutResult``
    must be traceable (``rollout.make_rollout``; with ``masked`` it also gets
    ``slot_mask=`` the live rows, as ``compaction.compacted`` takes it). Returns
    ``fn(state, gen, randomization=None) -> (state, metrics)``; ``randomization`` (a
    ``randomization.Ranges`` of arrays, or None) is traced, so other ranges never
    recompile. With ``scan > 1``, ``fn`` runs generations ``gen .. gen + scan - 1`` in
    one ``lax.scan`` and returns metrics stacked on a leading axis.
    """
    def one(state, gen, randomization=None):
        rows = prepare(state, gen, plan)
        res = rollout_fn(rows.genomes, rows.keys, state.alpha, randomization_lib.scheduled(
            randomization, gen, plan.widen_generations), **(
                {"slot_mask": rows.mask} if masked else {}))
        return finish(state, gen, plan, rows, res)

    if scan <= 1:
        return jax.jit(one)

    @jax.jit
    def many(state, gen0, randomization=None):
        gens = jnp.asarray(gen0, jnp.int32) + jnp.arange(scan, dtype=jnp.int32)
        return jax.lax.scan(lambda s, g: one(s, g, randomization), state, gens)

    return many


def make_host_generation(plan: Plan, rollout_fn: Callable):
    """The generation with a host rollout (C MuJoCo): jitted ``prepare`` and ``finish``
    around ``rollout_fn(genomes, keys, alpha, randomization, slot_mask=mask)``. Same
    results as :func:`make_generation` given the same rollout results."""
    prep = jax.jit(lambda s, g: prepare(s, g, plan))
    fin = jax.jit(lambda s, g, rows, res: finish(s, g, plan, rows, res))

    def fn(state, gen, randomization=None):
        rows = prep(state, gen)
        res = rollout_fn(rows.genomes, rows.keys, state.alpha, randomization_lib.scheduled(
            randomization, gen, plan.widen_generations), slot_mask=np.asarray(rows.mask))
        res = jax.tree.map(jnp.asarray, res)
        return fin(state, gen, rows, res)

    return fn


def confirm_last(state: RunState, plan: Plan, gen: int, rollout_fn: Callable,
                 host: bool, randomization=None) -> RunState:
    """Confirm the last generation's candidate (on the Kc fresh starts generation
    ``gen`` would use) and update the record; the populations are untouched."""
    c = state.candidate
    if int(c.generation) < 0:
        return state
    _, _, k_conf, _ = _keys(plan, gen)
    Kc = plan.confirm_starts
    net = modules.assemble(c.fore, c.hind, c.coord)
    n = Kc + (-Kc) % plan.pad_multiple
    genomes = jax.tree.map(lambda x: jnp.broadcast_to(x, (n,) + x.shape), net)
    keys = jax.random.split(k_conf, Kc)
    keys = jnp.concatenate([keys, jnp.repeat(keys[:1], n - Kc, 0)])
    kw = {"slot_mask": np.arange(n) < Kc} if host else {}
    res = rollout_fn(genomes, keys, state.alpha,
                     randomization_lib.scheduled(randomization, gen, plan.widen_generations), **kw)
    f = jnp.asarray(res.fitness, jnp.float32)[:Kc]
    ok = jnp.asarray(res.valid, bool)[:Kc] & (f > _VIABLE)
    best, _, _, _ = confirm(state.best, c, f, ok,
                            jnp.asarray(res.distance, jnp.float32)[:Kc], plan)
    return state._replace(best=best)


def metrics_to_host(m: dict, index=None) -> dict:
    """Device metrics -> JSON-able Python values (``index``: one of a scanned stack)."""
    out = {}
    for k, v in m.items():
        v = np.asarray(v if index is None else v[index])
        if v.ndim:
            out[k] = [None if not np.isfinite(x) else float(x) for x in v.tolist()]
        elif v.dtype == bool:
            out[k] = bool(v)
        elif np.issubdtype(v.dtype, np.integer):
            out[k] = int(v)
        else:
            x = float(v)
            out[k] = x if np.isfinite(x) else None
    return out
