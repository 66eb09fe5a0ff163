"""ENS³ variation: the six mutation operators of ENS3.md §3, jitted and vmappable.

``mutate(key, genome, params)`` mutates ONE genome of capacity ``N`` (fixed shapes, no
host control flow); mutate a population with ``jax.vmap(mutate, in_axes=(0, 0, None))``.
Every rate, width and limit lives in :class:`VariationParams` as a (traced) array, so
changing a value under ``jax.jit`` never recompiles.

Operators, in the ENS3.md §3 order (each probability is per element):

1. weight   -- each present non-STATIC synapse, with ``p_w``: ``w += d``, ``d ~ N(0, sigma_w)``;
               if that leaves ``[-limit_w, limit_w]`` shrink ``|w|`` by ``|d|`` instead
               (:func:`bounded_step`).
2. bias     -- each alive, non-STATIC, non-INPUT neuron, same rule with ``p_b, sigma_b,
               limit_b``. The shrink is sign-aware (ISEE's sign bug for negative biases,
               ENS3.md §3, is not copied): a negative bias moves *up* toward zero.
3. insert synapse -- each absent ordered pair ``j -> i`` (``weights[i, j]``) with ``j`` alive
               and not STATIC, ``i`` alive, not STATIC and not INPUT (self-loops allowed):
               with ``p_insert_synapse`` add it, ``w ~ N(0, sigma_w)``, mode DYNAMIC.
4. insert neuron -- loop over the slots; for each neuron alive *when the operator starts*
               (the "existing" neurons, so a neuron inserted now is not itself a trial),
               with ``p_insert_neuron`` put a new hidden neuron (theta = 0, DYNAMIC) in the
               lowest free slot, provided the hidden count is below ``max_hidden`` and a
               free slot exists (otherwise nothing happens, so ``max_hidden`` is
               effectively clipped to the capacity). The new neuron ``m`` gets an incoming
               synapse from each alive non-STATIC neuron (itself included: the self-loop)
               and an outgoing one to each alive non-STATIC non-INPUT neuron ``i != m``,
               each with ``p_connect``, weights ``N(0, sigma_w)``, all DYNAMIC. It is
               dropped (nothing changes) if it got no link other than its self-loop.
5. delete synapse -- each present DYNAMIC synapse with ``p_delete_synapse``. Then the
               *orphan rule* (our choice, see below).
6. delete neuron -- each *deletable* hidden neuron with ``p_delete_neuron``, together with
               all its synapses.

Design choices (documented deviations / precisions of ENS3.md §3)
------------------------------------------------------------------
* **Deletable neuron**: alive, role HIDDEN, mode DYNAMIC, and no present STATIC or
  CONSISTENT synapse attached to it. A DYNAMIC neuron carrying a protected synapse is
  kept, because deleting it would delete that protected synapse (ENS3.md §2: STATIC
  elements never change, CONSISTENT ones are never deleted).
* **Orphan rule (operator 5)**: after the synapse deletions, a deletable hidden neuron is
  removed if it *lost at least one synapse in this operator* and is now *isolated*: no
  incoming and no outgoing synapse other than its self-loop. ISEE instead deletes hidden
  neurons without input OR without output links. We use the AND form because (a) it is
  exactly the acceptance test of operator 4 (a neuron survives iff it has a non-self
  link), so insert-then-clean is consistent; (b) a neuron with only outgoing links is a
  constant (``tanh(theta)``) bias source and a neuron with only incoming links is a
  neutral dead end that a later synapse insertion can make useful -- both are already
  penalised by the neuron cost c_N in selection (ENS3.md §4), so variation does not have
  to be harsher than that. "Lost a synapse now" (rather than "is isolated") keeps
  ``p_delete_synapse = 0`` an exact no-op on genomes that carry isolated neurons.
* **Limits**: a new weight (operators 3 and 4) is clipped to ``[-limit_w, limit_w]``. In
  :func:`bounded_step` the shrunk value is clipped to ``±max(limit, |x|)``: this only
  matters when ``|d| > |x| + limit`` (the shrink would overshoot past zero to beyond the
  opposite limit), so values that start inside the limits always stay inside.
* **Consistency**: a deleted synapse has mask False, weight 0, mode DYNAMIC; a deleted
  neuron has alive False, bias 0, mode DYNAMIC, role HIDDEN and takes its synapses with
  it. Elements no operator touches are left bit-for-bit as they were (all probabilities
  0 => the genome is returned unchanged).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from neuroevo.core.network import DYNAMIC, HIDDEN, INPUT, STATIC, Genome

__all__ = [
    "VariationParams",
    "default_variation_params",
    "gentle_variation_params",
    "bounded_step",
    "mutate",
    "mutate_weights",
    "mutate_biases",
    "insert_synapses",
    "insert_neurons",
    "delete_synapses",
    "delete_neurons",
    "deletable_neurons",
]


class VariationParams(NamedTuple):
    """Rates, widths and limits of the six ENS³ operators (ENS3.md §3), all jnp arrays.

    Scalars (shape ``()``): float32 except ``max_hidden`` (int32). They are ordinary pytree
    leaves, so they are traced under ``jax.jit``: new values never recompile. Build them on
    the host with :func:`default_variation_params` / :func:`gentle_variation_params`
    (validated); ``params._replace(...)`` inside traced code is not validated.
    """

    p_w: jax.Array               # prob. per present non-STATIC synapse of a weight step
    sigma_w: jax.Array           # std of the weight step (also of new synapse weights)
    limit_w: jax.Array           # L_w: weights are kept in [-L_w, L_w]
    p_b: jax.Array               # prob. per non-STATIC non-INPUT alive neuron of a bias step
    sigma_b: jax.Array           # std of the bias step
    limit_b: jax.Array           # L_b: biases are kept in [-L_b, L_b]
    p_insert_synapse: jax.Array  # prob. per eligible absent ordered pair
    p_insert_neuron: jax.Array   # prob. per existing (alive) neuron
    p_connect: jax.Array         # prob. per eligible link of a newly inserted neuron
    max_hidden: jax.Array        # int32, max number of alive hidden neurons (capacity clips it)
    p_delete_synapse: jax.Array  # prob. per present DYNAMIC synapse
    p_delete_neuron: jax.Array   # prob. per deletable hidden neuron


# field -> kind; kinds give the allowed range checked on the host.
_VAR_KINDS = {
    "p_w": "prob", "sigma_w": "nonneg", "limit_w": "nonneg",
    "p_b": "prob", "sigma_b": "nonneg", "limit_b": "nonneg",
    "p_insert_synapse": "prob", "p_insert_neuron": "prob", "p_connect": "prob",
    "max_hidden": "count",
    "p_delete_synapse": "prob", "p_delete_neuron": "prob",
}
_RANGES = {
    "prob": (0.0, 1.0, "[0, 1]"),
    "nonneg": (0.0, math.inf, "[0, inf)"),   # widths and limits
    "count": (0, math.inf, "integers >= 0"),
}

#: ISEE defaults (ENS3.md §3 table). Very destructive for evolving robot controllers.
ISEE_DEFAULTS = dict(
    p_w=0.9, sigma_w=0.2, limit_w=20.0,
    p_b=0.4, sigma_b=0.3, limit_b=10.0,
    p_insert_synapse=0.3, p_insert_neuron=0.2, p_connect=0.5, max_hidden=100,
    p_delete_synapse=0.6, p_delete_neuron=0.4,
)

#: A gentle preset in the spirit of ISEE's shipped configurations (ENS3.md §3: structural
#: rates 0.1 or lower, weight sigma 0.5). Expected changes per mutation of a 7-neuron leg
#: module (3 in, 3 out, 1 connector; ~25 eligible absent pairs): ~0.5 new synapses,
#: ~0.35 new-neuron trials, ~5 % of the DYNAMIC synapses deleted.
GENTLE_DEFAULTS = dict(
    p_w=0.5, sigma_w=0.5, limit_w=20.0,
    p_b=0.3, sigma_b=0.3, limit_b=10.0,
    p_insert_synapse=0.02, p_insert_neuron=0.05, p_connect=0.25, max_hidden=100,
    p_delete_synapse=0.05, p_delete_neuron=0.02,
)


def _validated(cls, kinds: dict, ranges: dict, defaults: dict, overrides: dict,
               finite: bool = False):
    """Host-side: merge, validate (ValueError naming the field and range), convert.

    ``ranges``: kind -> (lo, hi, text); a text opening with "(" excludes ``lo``.
    ``finite``: inf is rejected too. Kind "count" is int32, the others float32.
    Shared by :func:`default_variation_params` and ``selection.default_selection_params``.
    """
    unknown = sorted(set(overrides) - set(kinds))
    if unknown:
        raise ValueError(
            f"unknown {cls.__name__} field(s) {unknown}; valid fields: {list(kinds)}")
    values = {**defaults, **overrides}
    out = {}
    for name in cls._fields:
        kind = kinds[name]
        lo, hi, text = ranges[kind]
        try:
            v = np.asarray(values[name], dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{cls.__name__}.{name} must be a number, got "
                             f"{values[name]!r}") from e
        ok = (v >= lo) & (v <= hi)  # also rejects NaN
        if finite:
            ok &= np.isfinite(v)
        if text.startswith("("):
            ok &= v > lo
        if not np.all(ok):
            fin = "finite and " if finite else ""
            raise ValueError(f"{cls.__name__}.{name} must be {fin}in {text}, got "
                             f"{values[name]!r}")
        if kind == "count":
            if not np.all(v == np.round(v)) or not np.all(v < 2**31):
                raise ValueError(
                    f"{cls.__name__}.{name} must be {text} (< 2**31), got {values[name]!r}")
            out[name] = jnp.asarray(v, jnp.int32)
        else:
            out[name] = jnp.asarray(v, jnp.float32)
    return cls(**out)


def default_variation_params(**overrides) -> VariationParams:
    """ISEE defaults of ENS3.md §3, with validated ``overrides`` (host function).

    Defaults: p_w 0.9, sigma_w 0.2, limit_w 20, p_b 0.4, sigma_b 0.3, limit_b 10,
    p_insert_synapse 0.3, p_insert_neuron 0.2, p_connect 0.5, max_hidden 100 (the genome
    capacity clips it), p_delete_synapse 0.6, p_delete_neuron 0.4. These are very
    destructive (most synapses deleted, ~0.3 N² inserted per mutation); see
    :func:`gentle_variation_params`.

    Raises ValueError for an unknown field name, a probability outside [0, 1], a negative
    (or NaN) width or limit, or a ``max_hidden`` that is not an integer >= 0.
    """
    return _validated(VariationParams, _VAR_KINDS, _RANGES, ISEE_DEFAULTS, overrides)


def gentle_variation_params(**overrides) -> VariationParams:
    """A gentle preset like ISEE's shipped configs (ENS3.md §3), validated overrides.

    p_w 0.5, sigma_w 0.5, limit_w 20, p_b 0.3, sigma_b 0.3, limit_b 10,
    p_insert_synapse 0.02, p_insert_neuron 0.05, p_connect 0.25, max_hidden 100,
    p_delete_synapse 0.05, p_delete_neuron 0.02 (all structural rates <= 0.1). A starting
    point for evolving from seeded leg structures (ENS3.md §6), meant to be tuned.
    """
    return _validated(VariationParams, _VAR_KINDS, _RANGES, GENTLE_DEFAULTS, overrides)


# --------------------------------------------------------------------------- helpers

def bounded_step(x: jax.Array, delta: jax.Array, limit: jax.Array) -> jax.Array:
    """The ENS³ bounded perturbation (ENS3.md §3, operators 1 and 2), elementwise.

    ``x + delta`` if ``|x + delta| <= limit``; otherwise ``|x|`` is shrunk by ``|delta|``:
    ``x - sign(x) * |delta|`` (sign-aware, so a negative value moves up toward zero), then
    clipped to ``±max(limit, |x|)`` (only active if the shrink overshoots past zero by more
    than ``limit``). Values that start in ``[-limit, limit]`` stay there. Any shapes that
    broadcast; returns ``x``'s shape.
    """
    cand = x + delta
    shrunk = x - jnp.sign(x) * jnp.abs(delta)
    bound = jnp.maximum(limit, jnp.abs(x))
    shrunk = jnp.clip(shrunk, -bound, bound)
    return jnp.where(jnp.abs(cand) <= limit, cand, shrunk)


def _as_jnp(g: Genome) -> Genome:
    return Genome(*(jnp.asarray(x) for x in g))


def _new_weights(key, shape, params: VariationParams, dtype):
    w = params.sigma_w * jax.random.normal(key, shape, dtype)
    return jnp.clip(w, -params.limit_w, params.limit_w).astype(dtype)


def deletable_neurons(g: Genome) -> jax.Array:
    """(N,) bool: alive HIDDEN DYNAMIC neurons with no present STATIC/CONSISTENT synapse
    attached (in or out). Only these may be deleted (operators 5 and 6, ENS3.md §2-3)."""
    protected = g.syn_mask & (g.syn_mode != DYNAMIC)
    has_protected = protected.any(axis=-1) | protected.any(axis=-2)
    return g.alive & (g.role == HIDDEN) & (g.neuron_mode == DYNAMIC) & ~has_protected


def _set_synapses(g: Genome, where: jax.Array, weights, present: bool) -> Genome:
    """The synapses at ``where`` (N, N) get ``weights``, mask ``present``, mode DYNAMIC."""
    return g._replace(
        weights=jnp.where(where, jnp.asarray(weights, g.weights.dtype), g.weights),
        syn_mask=(g.syn_mask | where) if present else (g.syn_mask & ~where),
        syn_mode=jnp.where(where, jnp.asarray(DYNAMIC, g.syn_mode.dtype), g.syn_mode))


def _perturb(key: jax.Array, x: jax.Array, eligible: jax.Array, p, sigma, limit):
    """Operators 1 and 2: each ``eligible`` element of ``x``, with prob. ``p``, gets
    ``bounded_step(x, N(0, sigma), limit)``."""
    ku, kd = jax.random.split(key)
    sel = eligible & (jax.random.uniform(ku, x.shape) < p)
    delta = sigma * jax.random.normal(kd, x.shape, x.dtype)
    return jnp.where(sel, bounded_step(x, delta, limit).astype(x.dtype), x)


def _remove_neurons(g: Genome, kill: jax.Array) -> Genome:
    """Delete the neurons in ``kill`` (N,) and every synapse touching them."""
    return _set_synapses(g, kill[:, None] | kill[None, :], 0, False)._replace(
        bias=jnp.where(kill, jnp.zeros((), g.bias.dtype), g.bias),
        alive=g.alive & ~kill,
        role=jnp.where(kill, jnp.asarray(HIDDEN, g.role.dtype), g.role),
        neuron_mode=jnp.where(kill, jnp.asarray(DYNAMIC, g.neuron_mode.dtype),
                              g.neuron_mode),
    )


# --------------------------------------------------------------------------- operators

def mutate_weights(key: jax.Array, genome: Genome, params: VariationParams) -> Genome:
    """Operator 1 (ENS3.md §3): each present non-STATIC synapse, with ``p_w``, gets
    ``bounded_step(w, N(0, sigma_w), limit_w)``. One genome, weights (N, N)."""
    g = _as_jnp(genome)
    return g._replace(weights=_perturb(key, g.weights, g.syn_mask & (g.syn_mode != STATIC),
                                       params.p_w, params.sigma_w, params.limit_w))


def mutate_biases(key: jax.Array, genome: Genome, params: VariationParams) -> Genome:
    """Operator 2 (ENS3.md §3): each alive non-STATIC non-INPUT neuron, with ``p_b``, gets
    ``bounded_step(theta, N(0, sigma_b), limit_b)`` (sign-aware shrink). bias (N,)."""
    g = _as_jnp(genome)
    eligible = g.alive & (g.neuron_mode != STATIC) & (g.role != INPUT)
    return g._replace(bias=_perturb(key, g.bias, eligible, params.p_b, params.sigma_b,
                                    params.limit_b))


def insert_synapses(key: jax.Array, genome: Genome, params: VariationParams) -> Genome:
    """Operator 3 (ENS3.md §3): each absent ordered pair j -> i (``weights[i, j]``), source
    alive and not STATIC, target alive, not STATIC, not INPUT (self-loops allowed), with
    ``p_insert_synapse`` becomes a DYNAMIC synapse, weight N(0, sigma_w) clipped to ±L_w."""
    g = _as_jnp(genome)
    n = g.bias.shape[-1]
    ku, kw = jax.random.split(key)
    src_ok = g.alive & (g.neuron_mode != STATIC)
    tgt_ok = src_ok & (g.role != INPUT)
    add = (~g.syn_mask & tgt_ok[:, None] & src_ok[None, :]
           & (jax.random.uniform(ku, (n, n)) < params.p_insert_synapse))
    return _set_synapses(g, add, _new_weights(kw, (n, n), params, g.weights.dtype), True)


def insert_neurons(key: jax.Array, genome: Genome, params: VariationParams) -> Genome:
    """Operator 4 (ENS3.md §3), a ``lax.fori_loop`` over the N slots.

    Trial k happens if slot k was alive when the operator started and ``u_k <
    p_insert_neuron``. It inserts a hidden DYNAMIC neuron (theta = 0) into the lowest
    free slot ``m`` iff the alive hidden count is ``< max_hidden``, a free slot exists and
    the new neuron got at least one non-self link: incoming from each alive non-STATIC
    neuron (``m`` itself included -> self-loop) and outgoing to each alive non-STATIC
    non-INPUT ``i != m``, each with ``p_connect``; weights N(0, sigma_w) clipped to ±L_w.
    Later trials see earlier insertions (sequential, like ISEE). O(N) work per trial.
    """
    g = _as_jnp(genome)
    n = g.bias.shape[-1]
    k_t, k_in, k_out, k_win, k_wout = jax.random.split(key, 5)
    trials = g.alive & (jax.random.uniform(k_t, (n,)) < params.p_insert_neuron)
    u_in = jax.random.uniform(k_in, (n, n))
    u_out = jax.random.uniform(k_out, (n, n))
    w_in = _new_weights(k_win, (n, n), params, g.weights.dtype)
    w_out = _new_weights(k_wout, (n, n), params, g.weights.dtype)
    idx = jnp.arange(n)
    dyn_s = jnp.asarray(DYNAMIC, g.syn_mode.dtype)

    def body(k, g: Genome) -> Genome:
        free = ~g.alive
        m = jnp.argmax(free)                       # lowest free slot (0 if none)
        room = jnp.sum(g.alive & (g.role == HIDDEN)) < params.max_hidden
        is_m = idx == m
        non_static = g.alive & (g.neuron_mode != STATIC)
        src_ok = non_static | is_m                 # the new neuron is alive and DYNAMIC
        tgt_ok = non_static & (g.role != INPUT) & ~is_m
        in_links = src_ok & (u_in[k] < params.p_connect)     # weights[m, j]
        out_links = tgt_ok & (u_out[k] < params.p_connect)   # weights[i, m]
        has_link = (in_links & ~is_m).any() | out_links.any()
        commit = trials[k] & free.any() & room & has_link

        def put(a, col, row):
            a = a.at[:, m].set(jnp.where(commit, col, a[:, m]))
            return a.at[m, :].set(jnp.where(commit, row, a[m, :]))

        def put1(a, v):
            return a.at[m].set(jnp.where(commit, jnp.asarray(v, a.dtype), a[m]))

        zero_w = jnp.zeros((), g.weights.dtype)
        return Genome(
            weights=put(g.weights, jnp.where(out_links, w_out[k], zero_w),
                        jnp.where(in_links, w_in[k], zero_w)),
            syn_mask=put(g.syn_mask, out_links, in_links),
            syn_mode=put(g.syn_mode, jnp.full((n,), dyn_s), jnp.full((n,), dyn_s)),
            bias=put1(g.bias, 0),
            alive=put1(g.alive, True),
            role=put1(g.role, HIDDEN),
            neuron_mode=put1(g.neuron_mode, DYNAMIC),
        )

    return jax.lax.fori_loop(0, n, body, g)


def delete_synapses(key: jax.Array, genome: Genome, params: VariationParams) -> Genome:
    """Operator 5 (ENS3.md §3): each present DYNAMIC synapse deleted with
    ``p_delete_synapse``; then the orphan rule: a deletable hidden neuron (see
    :func:`deletable_neurons`) that lost a synapse here and now has no incoming and no
    outgoing synapse other than its self-loop is deleted too (module docstring)."""
    g = _as_jnp(genome)
    n = g.bias.shape[-1]
    dele = (g.syn_mask & (g.syn_mode == DYNAMIC)
            & (jax.random.uniform(key, (n, n)) < params.p_delete_synapse))
    g = _set_synapses(g, dele, 0, False)
    lost = dele.any(axis=0) | dele.any(axis=1)
    off = g.syn_mask & ~jnp.eye(n, dtype=bool)
    linked = off.any(axis=0) | off.any(axis=1)
    return _remove_neurons(g, lost & ~linked & deletable_neurons(g))


def delete_neurons(key: jax.Array, genome: Genome, params: VariationParams) -> Genome:
    """Operator 6 (ENS3.md §3): each deletable hidden neuron (:func:`deletable_neurons`)
    deleted with ``p_delete_neuron``, with all its synapses."""
    g = _as_jnp(genome)
    n = g.bias.shape[-1]
    kill = deletable_neurons(g) & (jax.random.uniform(key, (n,)) < params.p_delete_neuron)
    return _remove_neurons(g, kill)


def mutate(key: jax.Array, genome: Genome, params: VariationParams) -> Genome:
    """Apply the six ENS³ operators of ENS3.md §3 in order to ONE genome.

    key: a PRNG key. genome: a :class:`~neuroevo.core.network.Genome` of capacity N
    (weights/syn_mask/syn_mode (N, N), bias/alive/role/neuron_mode (N,)). params:
    :class:`VariationParams` (traced). Returns a genome of the same shapes and dtypes.
    Pure and jit-able; for a population use ``jax.vmap(mutate, in_axes=(0, 0, None))``
    with one key per genome.
    """
    ops = (mutate_weights, mutate_biases, insert_synapses, insert_neurons, delete_synapses,
           delete_neurons)
    for k, op in zip(jax.random.split(key, 6), ops):
        genome = op(k, genome, params)
    return genome
