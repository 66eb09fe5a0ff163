"""ENS³ variation (ENS3.md §3): invariants as properties over many random genomes,
hand-computed shrink cases, binomial checks of the per-element rates, no recompilation."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neuroevo.core import network
from neuroevo.core.network import CONSISTENT, DYNAMIC, HIDDEN, INPUT, OUTPUT, STATIC
from neuroevo.evolution import variation as V

L_W, L_B = 2.0, 1.5
MAX_HIDDEN = 8
ZERO = dict(p_w=0.0, p_b=0.0, p_insert_synapse=0.0, p_insert_neuron=0.0, p_connect=0.0,
            p_delete_synapse=0.0, p_delete_neuron=0.0)


# --------------------------------------------------------------------------- generator

def random_genome(rng, n, p_alive=None, full=False):
    """A consistent random genome: random roles, modes, masks; values inside ±L."""
    g = network.empty_genome(n)
    if full:
        alive = np.ones(n, bool)
    else:
        alive = rng.random(n) < (rng.uniform(0.3, 0.95) if p_alive is None else p_alive)
    role = rng.choice([INPUT, OUTPUT, HIDDEN], size=n, p=[0.25, 0.25, 0.5]).astype(np.int8)
    role = np.where(alive, role, HIDDEN).astype(np.int8)
    nmode = rng.choice([STATIC, CONSISTENT, DYNAMIC], size=n, p=[0.2, 0.2, 0.6])
    nmode = np.where(alive, nmode, DYNAMIC).astype(np.int8)
    possible = alive[:, None] & alive[None, :] & (role != INPUT)[:, None]
    mask = possible & (rng.random((n, n)) < rng.uniform(0.1, 0.6))
    smode = rng.choice([STATIC, CONSISTENT, DYNAMIC], size=(n, n), p=[0.15, 0.15, 0.7])
    smode = np.where(mask, smode, DYNAMIC).astype(np.int8)
    w = rng.uniform(-L_W, L_W, (n, n))
    edge = rng.random((n, n)) < 0.2                      # some weights right at the limit
    w = np.where(edge, np.sign(w) * L_W * 0.999, w)
    w = np.where(mask, w, 0).astype(np.float32)
    b = rng.uniform(-L_B, L_B, n)
    b = np.where(rng.random(n) < 0.2, np.sign(b) * L_B * 0.999, b)
    b = np.where(alive, b, 0).astype(np.float32)
    return g._replace(weights=w, syn_mask=mask, syn_mode=smode, bias=b, alive=alive,
                      role=role, neuron_mode=nmode)


def population(seed, n, count, **kw):
    """``count`` random genomes stacked into numpy arrays (count, ...)."""
    rng = np.random.default_rng(seed)
    gs = [random_genome(rng, n, **kw) for _ in range(count)]
    return network.Genome(*(np.stack(xs) for xs in zip(*gs)))


# Every population test uses P = 70 and N in {12, 16, 20}: compilation dominates the
# runtime on CPU, so all of them share three compiled programs (params are traced).
P = 70
_vmutate = jax.jit(jax.vmap(V.mutate, in_axes=(0, 0, None)))


def run(pop, params, seed=0):
    assert pop.bias.shape[0] == P and pop.bias.shape[1] in (12, 16, 20)
    keys = jax.random.split(jax.random.key(seed), P)
    return jax.tree.map(np.asarray, _vmutate(keys, pop, params))


def unstack(pop):
    return [jax.tree.map(lambda x: np.asarray(x)[i], pop) for i in range(pop.bias.shape[0])]


AGGRESSIVE = [
    # everything at once, deletions strong
    dict(p_w=0.9, sigma_w=3.0, limit_w=L_W, p_b=0.9, sigma_b=3.0, limit_b=L_B,
         p_insert_synapse=0.3, p_insert_neuron=0.5, p_connect=0.5, max_hidden=MAX_HIDDEN,
         p_delete_synapse=0.5, p_delete_neuron=0.4),
    # insertion heavy: fills up to max_hidden / capacity
    dict(p_w=1.0, sigma_w=1.0, limit_w=L_W, p_b=1.0, sigma_b=1.0, limit_b=L_B,
         p_insert_synapse=0.5, p_insert_neuron=1.0, p_connect=0.3, max_hidden=100,
         p_delete_synapse=0.1, p_delete_neuron=0.1),
    # deletion heavy
    dict(p_w=0.5, sigma_w=0.5, limit_w=L_W, p_b=0.5, sigma_b=0.5, limit_b=L_B,
         p_insert_synapse=0.05, p_insert_neuron=0.2, p_connect=0.5, max_hidden=MAX_HIDDEN,
         p_delete_synapse=1.0, p_delete_neuron=1.0),
]


@pytest.fixture(scope="module")
def cases():
    """(before, after, params dict) for ~210 random genomes x 3 aggressive param sets."""
    out = []
    for ci, n in enumerate((12, 16, 20)):
        pop = population(100 + ci, n, P - 10)
        full = population(200 + ci, n, 10, full=True)
        pop = jax.tree.map(lambda a, b: np.concatenate([a, b]), pop, full)
        for pi, kw in enumerate(AGGRESSIVE):
            after = run(pop, V.default_variation_params(**kw), seed=10 * ci + pi)
            out.append((jax.tree.map(np.asarray, pop), after, kw))
    return out


# --------------------------------------------------------------------------- properties

def test_invariants_network_check(cases):
    for before, after, _ in cases:
        for g in unstack(after):
            assert network.check_invariants(g) == []


def test_dtypes_and_shapes_preserved(cases):
    before, after, _ = cases[0]
    for a, b in zip(before, after):
        assert a.shape == b.shape and a.dtype == b.dtype


def test_static_elements_never_change(cases):
    for b, a, _ in cases:
        st_syn = b.syn_mask & (b.syn_mode == STATIC)
        assert np.all(a.syn_mask[st_syn]) and np.all(a.syn_mode[st_syn] == STATIC)
        assert np.array_equal(a.weights[st_syn], b.weights[st_syn])
        st_n = b.alive & (b.neuron_mode == STATIC)
        assert np.all(a.alive[st_n]) and np.all(a.neuron_mode[st_n] == STATIC)
        assert np.array_equal(a.bias[st_n], b.bias[st_n])
        assert np.array_equal(a.role[st_n], b.role[st_n])
        # no synapse is ever attached to a STATIC neuron
        new = a.syn_mask & ~b.syn_mask
        touches_static = st_n[..., :, None] | st_n[..., None, :]
        assert not np.any(new & touches_static)


def test_consistent_elements_never_deleted(cases):
    for b, a, _ in cases:
        c_syn = b.syn_mask & (b.syn_mode == CONSISTENT)
        assert np.all(a.syn_mask[c_syn]) and np.all(a.syn_mode[c_syn] == CONSISTENT)
        c_n = b.alive & (b.neuron_mode == CONSISTENT)
        assert np.all(a.alive[c_n]) and np.all(a.neuron_mode[c_n] == CONSISTENT)
        # inputs and outputs are never deleted, roles of surviving neurons never change
        io = b.alive & (b.role != HIDDEN)
        assert np.all(a.alive[io])
        keep = b.alive & a.alive
        assert np.array_equal(a.role[keep], b.role[keep])
        assert np.array_equal(a.neuron_mode[keep], b.neuron_mode[keep])


def test_capacity_and_max_hidden(cases):
    for b, a, kw in cases:
        hb = network.count_hidden(b)
        ha = np.asarray(network.count_hidden(a))
        limit = np.maximum(kw["max_hidden"], np.asarray(hb))
        assert np.all(ha <= limit)
        # when the hidden count or the capacity is already at its limit, nothing is born
        full = (np.asarray(hb) >= kw["max_hidden"]) | b.alive.all(-1)
        born = a.alive & ~b.alive
        assert not born[full].any()
    # the insertion-heavy set must actually reach the limits sometimes
    _, a, kw = cases[1]
    assert np.any(a.alive.all(-1) & ~cases[1][0].alive.all(-1))


def test_consistency_of_absent_elements(cases):
    for b, a, _ in cases:
        absent = ~a.syn_mask
        assert np.all(a.weights[absent] == 0) and np.all(a.syn_mode[absent] == DYNAMIC)
        dead = ~a.alive
        assert np.all(a.bias[dead] == 0) and np.all(a.neuron_mode[dead] == DYNAMIC)
        assert np.all(a.role[dead] == HIDDEN)
        # a deleted neuron took its synapses with it
        died = b.alive & ~a.alive
        for i, k in zip(*np.nonzero(died)):
            assert not a.syn_mask[i, k, :].any() and not a.syn_mask[i, :, k].any()


def test_new_elements_are_dynamic_and_hidden(cases):
    for b, a, _ in cases:
        new_syn = a.syn_mask & ~b.syn_mask
        assert np.all(a.syn_mode[new_syn] == DYNAMIC)
        born = a.alive & ~b.alive
        assert np.all(a.role[born] == HIDDEN) and np.all(a.neuron_mode[born] == DYNAMIC)
        # deletions only ever remove DYNAMIC synapses
        gone = b.syn_mask & ~a.syn_mask
        assert np.all(b.syn_mode[gone] == DYNAMIC)
        # only deletable (hidden, DYNAMIC) neurons die
        died = b.alive & ~a.alive
        assert np.all(b.role[died] == HIDDEN) and np.all(b.neuron_mode[died] == DYNAMIC)


def test_values_stay_within_limits(cases):
    for b, a, kw in cases:
        assert np.all(np.abs(a.weights) <= kw["limit_w"])
        assert np.all(np.abs(a.bias) <= kw["limit_b"])
        # input neurons' biases are not mutated
        inp = b.alive & (b.role == INPUT)
        assert np.array_equal(a.bias[inp], b.bias[inp])
    # and the aggressive sigma really hits the limits (the shrink branch is exercised)
    b, a, _ = cases[0]
    changed = b.syn_mask & (a.weights != b.weights) & a.syn_mask
    assert changed.sum() > 300


def test_all_probabilities_zero_is_identity():
    pop = population(7, 16, P)
    params = V.default_variation_params(**ZERO, sigma_w=5.0, sigma_b=5.0)
    after = run(pop, params)
    for x, y in zip(pop, after):
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(x, y)


def test_weight_mutation_only_keeps_structure():
    pop = population(8, 16, P)
    params = V.default_variation_params(**{**ZERO, "p_w": 1.0}, sigma_w=1.0, limit_w=L_W)
    after = run(pop, params)
    for f in ("syn_mask", "syn_mode", "bias", "alive", "role", "neuron_mode"):
        np.testing.assert_array_equal(getattr(pop, f), getattr(after, f))
    movable = pop.syn_mask & (pop.syn_mode != STATIC)
    assert np.all(after.weights[movable] != pop.weights[movable])
    np.testing.assert_array_equal(after.weights[~movable], pop.weights[~movable])


def test_insertion_when_full_does_nothing():
    only = {**ZERO, "p_insert_neuron": 1.0, "p_connect": 1.0}
    full = population(9, 12, P, full=True)
    after = run(full, V.default_variation_params(**only))
    for x, y in zip(full, after):
        np.testing.assert_array_equal(x, y)
    # at max_hidden (but with free slots): nothing is born; below it, up to max_hidden
    pop = population(10, 16, P, p_alive=0.6)
    hidden = np.asarray(network.count_hidden(pop))
    for mh in (0, int(np.median(hidden))):
        after = run(pop, V.default_variation_params(**only, max_hidden=mh))
        at_limit = hidden >= mh
        np.testing.assert_array_equal(after.alive[at_limit], np.asarray(pop.alive)[at_limit])
        assert np.all(np.asarray(network.count_hidden(after)) <= np.maximum(hidden, mh))
        if mh > 0:
            below = ~at_limit & ~np.asarray(pop.alive).all(-1)
            assert below.any()
            # p_in = p_connect = 1: one trial per existing neuron, each succeeds while
            # there is room and a free slot (and something non-STATIC to link to)
            alive0 = np.asarray(pop.alive)
            linkable = (alive0 & (np.asarray(pop.neuron_mode) != STATIC)).any(-1)
            n_new = np.minimum.reduce([mh - hidden, (~alive0).sum(-1), alive0.sum(-1)])
            want = hidden + np.where(linkable, n_new, 0)
            np.testing.assert_array_equal(np.asarray(network.count_hidden(after))[below],
                                          want[below])


def test_inserted_neurons():
    """Operator 4 alone: new hidden neurons, theta 0, a non-self link, eligible ends."""
    pop = population(11, 20, P, p_alive=0.5)
    kw = {**ZERO, "p_insert_neuron": 0.5, "p_connect": 0.3, "max_hidden": 100}
    after = run(pop, V.default_variation_params(**kw))
    born = after.alive & ~pop.alive
    assert born.sum() > 50
    n = pop.bias.shape[-1]
    eye = np.eye(n, dtype=bool)
    for p in range(pop.bias.shape[0]):
        for m in np.nonzero(born[p])[0]:
            assert after.bias[p, m] == 0
            row, col = after.syn_mask[p, m], after.syn_mask[p, :, m]
            assert (row & ~eye[m]).any() or (col & ~eye[m]).any()
            ok_src = after.alive[p] & (after.neuron_mode[p] != STATIC)
            assert np.all(ok_src[row])
            assert np.all((ok_src & (after.role[p] != INPUT))[col])
        # old synapses untouched
        old = pop.syn_mask[p]
        np.testing.assert_array_equal(after.syn_mask[p][old], True)
        np.testing.assert_array_equal(after.weights[p][old], pop.weights[p][old])
    # no trials exceed the number of existing neurons
    assert np.all(born.sum(-1) <= pop.alive.sum(-1))


# --------------------------------------------------------------------------- shrink rule

def test_bounded_step_hand_computed():
    L = 20.0
    x = jnp.array([19.5, -19.5, -19.5, 3.0, 0.0, -9.8, 15.0, 19.0, 25.0, 0.5])
    d = jnp.array([1.0, -1.0, 1.0, -2.0, 30.0, -0.5, 10.0, -50.0, 1.0, -30.0])
    want = [18.5,  # 20.5 leaves: 19.5 - 1
            -18.5,  # -20.5 leaves: |w| shrinks, i.e. -19.5 + 1 (ISEE's bug: -20.5)
            -18.5,  # inside: plain step
            1.0,  # inside
            0.0,  # sign(0) = 0: stays 0
            -9.8 - 0.5,  # inside L = 20
            5.0,  # 25 leaves: 15 - 10
            -20.0,  # 19 - 50 = -31 would overshoot: clipped to -L
            24.0,  # started outside (25): moves toward the range, 25 - 1
            -20.0]  # 0.5 - 30 = -29.5 leaves: 0.5 - 30 = -29.5 -> clipped to -L
    np.testing.assert_allclose(np.asarray(V.bounded_step(x, d, L)), want, rtol=1e-6)
    # the bias limit 10: -9.8 - 0.5 = -10.3 leaves, shrink toward zero: -9.3
    np.testing.assert_allclose(float(V.bounded_step(jnp.float32(-9.8), -0.5, 10.0)), -9.3,
                               rtol=1e-6)
    np.testing.assert_allclose(float(V.bounded_step(jnp.float32(9.8), 0.5, 10.0)), 9.3,
                               rtol=1e-6)


def test_negative_biases_near_limit_move_toward_zero():
    """ENS3.md §3: ISEE's sign bug for negative biases is not copied."""
    g = network.empty_genome(12)
    g = g._replace(alive=np.ones(12, bool), role=np.full(12, HIDDEN, np.int8),
                   bias=np.full(12, -9.95, np.float32))
    pop = network.Genome(*(np.stack([x] * P) for x in g))
    kw = {**ZERO, "p_b": 1.0, "sigma_b": 1.0, "limit_b": 10.0}
    after = run(pop, V.default_variation_params(**kw))
    assert np.all(after.bias >= -10.0) and np.all(after.bias <= 10.0)
    moved_up = after.bias > -9.95
    # plain steps go up w.p. ~0.5+, every rejected (outward) step also goes up: ~96 %
    assert moved_up.mean() > 0.9


# --------------------------------------------------------------------------- statistics

def _binomial_ok(k, n, p, z=5.0):
    return abs(k / n - p) <= z * np.sqrt(p * (1 - p) / n) + 1e-12


def test_weight_rate_binomial():
    pop = population(12, 20, P, p_alive=0.9)
    p = 0.3
    after = run(pop, V.default_variation_params(**{**ZERO, "p_w": p}, sigma_w=0.5))
    movable = pop.syn_mask & (pop.syn_mode != STATIC)
    changed = (after.weights != pop.weights) & movable
    n, k = int(movable.sum()), int(changed.sum())
    assert n > 3000
    assert _binomial_ok(k, n, p), (k, n)


def test_bias_rate_binomial():
    pop = population(13, 20, P, p_alive=0.9)
    p = 0.4
    after = run(pop, V.default_variation_params(**{**ZERO, "p_b": p}, sigma_b=0.3))
    movable = pop.alive & (pop.neuron_mode != STATIC) & (pop.role != INPUT)
    n, k = int(movable.sum()), int(((after.bias != pop.bias) & movable).sum())
    assert n > 400
    assert _binomial_ok(k, n, p), (k, n)
    assert not np.any((after.bias != pop.bias) & ~movable)


def test_insert_synapse_rate_binomial():
    pop = population(14, 20, P, p_alive=0.9)
    p = 0.2
    after = run(pop, V.default_variation_params(**{**ZERO, "p_insert_synapse": p}))
    src = pop.alive & (pop.neuron_mode != STATIC)
    tgt = src & (pop.role != INPUT)
    elig = ~pop.syn_mask & tgt[..., :, None] & src[..., None, :]
    new = after.syn_mask & ~pop.syn_mask
    assert not np.any(new & ~elig)
    n, k = int(elig.sum()), int(new.sum())
    assert n > 3000
    assert _binomial_ok(k, n, p), (k, n)
    assert np.all(np.abs(after.weights[new]) <= 20.0)
    # new weights ~ N(0, sigma_w = 0.2)
    assert abs(np.std(after.weights[new]) - 0.2) < 0.02


def test_delete_synapse_rate_binomial():
    pop = population(15, 20, P, p_alive=0.9)
    p = 0.6
    after = run(pop, V.default_variation_params(**{**ZERO, "p_delete_synapse": p}))
    off = ~np.eye(20, dtype=bool)  # orphans can take only their self-loops with them
    dyn = pop.syn_mask & (pop.syn_mode == DYNAMIC) & off
    gone = pop.syn_mask & ~after.syn_mask & off
    assert not np.any(gone & ~dyn)
    n, k = int(dyn.sum()), int(gone.sum())
    assert _binomial_ok(k, n, p), (k, n)


def test_orphan_rule_hand_case():
    """p_ds = 1: a deletable hidden neuron that loses its last non-self link is removed
    (with its self-loop); a DYNAMIC neuron with a protected synapse stays; an isolated
    neuron that lost nothing stays."""
    n = 12
    g = network.empty_genome(n)
    alive = np.array([1, 1, 1, 1, 1, 1] + [0] * 6, bool)
    role = np.array([INPUT, OUTPUT] + [HIDDEN] * 10, np.int8)
    mask = np.zeros((n, n), bool)
    mode = np.full((n, n), DYNAMIC, np.int8)
    mask[2, 0] = True                       # 0 -> 2 (only link of 2) + self-loop 2 -> 2
    mask[2, 2] = True
    mask[3, 0] = True; mask[1, 3] = True    # 3: in 0->3, out 3->1 (CONSISTENT)
    mode[1, 3] = CONSISTENT
    mask[4, 0] = True; mask[4, 4] = True    # 4: in 0->4 and a STATIC self-loop
    mode[4, 4] = STATIC                     # 5: alive, hidden, no links at all
    w = np.where(mask, 0.5, 0).astype(np.float32)
    g = g._replace(weights=w, syn_mask=mask, syn_mode=mode, alive=alive, role=role)
    kw = {**ZERO, "p_delete_synapse": 1.0}
    pop = network.Genome(*(np.stack([x] * P) for x in g))
    outs = run(pop, V.default_variation_params(**kw))  # P different keys
    for out in unstack(outs):                  # deterministic: p_ds = 1, rest 0
        np.testing.assert_array_equal(out.alive, [1, 1, 0, 1, 1, 1] + [0] * 6)
        assert not out.syn_mask[2].any() and not out.syn_mask[:, 2].any()
        assert out.weights[2, 2] == 0 and out.role[2] == HIDDEN
        assert out.syn_mask[1, 3] and not out.syn_mask[3, 0]  # 3 protected, keeps out-link
        assert out.syn_mask[4, 4] and not out.syn_mask[4, 0]  # 4 protected by STATIC loop
        assert network.check_invariants(out) == []


def test_orphan_rule_property():
    """Operator 5 alone over random genomes: a neuron dies iff it is deletable, lost a
    synapse and has no non-self link left (the AND rule, variation.py docstring)."""
    pop = population(18, 16, P, p_alive=0.8)
    after = run(pop, V.default_variation_params(**{**ZERO, "p_delete_synapse": 0.8}))
    b = jax.tree.map(np.asarray, pop)
    deletable = np.asarray(jax.vmap(V.deletable_neurons)(pop))
    gone = b.syn_mask & ~after.syn_mask
    lost = gone.any(-1) | gone.any(-2)
    off = ~np.eye(16, dtype=bool)
    # links left after the synapse deletions (a dead neuron's self-loop goes with it)
    left = after.syn_mask & off
    linked = left.any(-1) | left.any(-2)
    died = b.alive & ~after.alive
    np.testing.assert_array_equal(died, deletable & lost & ~linked)
    assert died.sum() >= 5
    # some deletable neurons lost a synapse but kept another link, and stayed
    assert np.any(deletable & lost & linked & after.alive)


def test_delete_neuron_rate_binomial():
    pop = population(16, 20, P, p_alive=0.9)
    pop = pop._replace(syn_mode=np.where(np.arange(P)[:, None, None] % 2 == 0,
                                         pop.syn_mode, np.int8(DYNAMIC)))
    p = 0.4
    after = run(pop, V.default_variation_params(**{**ZERO, "p_delete_neuron": p}))
    d = np.asarray(jax.vmap(V.deletable_neurons)(pop))
    died = pop.alive & ~after.alive
    assert not np.any(died & ~d)
    n, k = int(d.sum()), int(died.sum())
    assert n > 150
    assert _binomial_ok(k, n, p), (k, n)


def test_insert_neuron_count_binomial():
    """With p_connect 1 and room everywhere, #new = Binomial(#alive, p_in)."""
    rng = np.random.default_rng(17)
    gs = []
    for _ in range(P):
        g = network.empty_genome(20)
        alive = np.zeros(20, bool); alive[:8] = True
        role = np.array([INPUT] * 3 + [OUTPUT] * 3 + [HIDDEN] * 14, np.int8)
        gs.append(g._replace(alive=alive, role=role,
                             bias=np.where(alive, rng.normal(0, .3, 20), 0).astype(np.float32)))
    pop = network.Genome(*(np.stack(xs) for xs in zip(*gs)))
    p = 0.3
    kw = {**ZERO, "p_insert_neuron": p, "p_connect": 1.0, "max_hidden": 100}
    after = jax.tree.map(np.asarray, run(pop, V.default_variation_params(**kw)))
    k = int((after.alive & ~np.asarray(pop.alive)).sum())
    assert _binomial_ok(k, 8 * P, p), k


# --------------------------------------------------------------------------- jit / params

def test_no_recompilation_when_params_change():
    traces = []

    def f(key, g, params):
        traces.append(1)
        return V.mutate(key, g, params)

    jf = jax.jit(f)
    g = random_genome(np.random.default_rng(0), 12)
    a = jf(jax.random.key(0), g, V.default_variation_params())
    b = jf(jax.random.key(0), g, V.gentle_variation_params(p_w=0.1, max_hidden=3))
    jax.block_until_ready((a, b))
    assert len(traces) == 1
    assert jf._cache_size() == 1
    assert not np.array_equal(np.asarray(a.syn_mask), np.asarray(b.syn_mask)) or \
        not np.array_equal(np.asarray(a.weights), np.asarray(b.weights))


def test_same_key_same_result_and_keys_matter():
    pop = population(1, 12, P)
    p = V.default_variation_params()
    a, b, c = run(pop, p, seed=3), run(pop, p, seed=3), run(pop, p, seed=4)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert any(not np.array_equal(x, y) for x, y in zip(a, c))


# --------------------------------------------------------------------------- params

def test_defaults():
    p = V.default_variation_params()
    assert isinstance(p, V.VariationParams)
    assert float(p.p_w) == pytest.approx(0.9) and float(p.sigma_w) == pytest.approx(0.2)
    assert float(p.limit_w) == 20 and float(p.limit_b) == 10
    assert float(p.p_b) == pytest.approx(0.4) and float(p.sigma_b) == pytest.approx(0.3)
    assert float(p.p_insert_synapse) == pytest.approx(0.3)
    assert float(p.p_insert_neuron) == pytest.approx(0.2)
    assert float(p.p_connect) == pytest.approx(0.5)
    assert int(p.max_hidden) == 100 and p.max_hidden.dtype == jnp.int32
    assert float(p.p_delete_synapse) == pytest.approx(0.6)
    assert float(p.p_delete_neuron) == pytest.approx(0.4)
    for name in p._fields:
        assert isinstance(getattr(p, name), jax.Array)
    gentle = V.gentle_variation_params()
    for name in ("p_insert_synapse", "p_insert_neuron", "p_delete_synapse",
                 "p_delete_neuron"):
        assert float(getattr(gentle, name)) <= 0.1
    assert float(gentle.sigma_w) == pytest.approx(0.5)
    assert float(V.default_variation_params(p_w=0.25).p_w) == pytest.approx(0.25)


@pytest.mark.parametrize("kw, words", [
    (dict(p_whatever=0.1), ["p_whatever"]),
    (dict(p_w=1.5), ["p_w", "[0, 1]"]),
    (dict(p_delete_neuron=-0.1), ["p_delete_neuron", "[0, 1]"]),
    (dict(p_connect=float("nan")), ["p_connect"]),
    (dict(sigma_w=-1.0), ["sigma_w", "[0, inf)"]),
    (dict(limit_b=-2.0), ["limit_b", "[0, inf)"]),
    (dict(max_hidden=-1), ["max_hidden"]),
    (dict(max_hidden=2.5), ["max_hidden", "integer"]),
    (dict(sigma_b="wide"), ["sigma_b"]),
])
def test_validation(kw, words):
    with pytest.raises(ValueError) as e:
        V.default_variation_params(**kw)
    for w in words:
        assert w in str(e.value)
    with pytest.raises(ValueError):
        V.gentle_variation_params(**kw)
