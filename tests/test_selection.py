"""ENS³ selection (ENS3.md §4): the offspring numbers against the formula (statistics),
the sigma = 0 guard, the deterministic overflow rule, dead slots, non-finite fitness,
no recompilation, and apply_selection."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neuroevo.core import network
from neuroevo.core.network import HIDDEN, INPUT, OUTPUT
from neuroevo.evolution import selection as S
from neuroevo.evolution import variation as V

# Compilation dominates on CPU: every select call below uses P = 96 slots and a batch of
# either K or KS keys, so the whole file compiles select only a handful of times.
P = 96          # slot capacity of every test population
K = 4000        # keys for the offspring-distribution statistics
KS = 400        # keys for the other many-key tests


def ref_lambda(s, alive, gamma, mean_size):
    """ENS3.md §4 in float64 numpy (alive, finite s only)."""
    s = np.asarray(s, np.float64)
    x = alive & np.isfinite(s)
    d = s[x].max() - s[x]
    sigma = d.std()
    z = d / sigma if sigma > 0 else np.zeros_like(d)
    e = np.exp(-gamma * z)
    lam = np.zeros(len(s))
    lam[x] = mean_size * e / e.sum()
    return lam


def ref_layout(s, alive, n, cap):
    """The documented slot layout / overflow rule, in plain Python."""
    s = np.where(np.isfinite(s), s, S.WORST_FITNESS)
    surv = [i for i in range(len(s)) if alive[i] and n[i] >= 1]
    order = sorted(surv, key=lambda i: (-s[i], i))
    parent, off = list(order), [False] * len(order)
    for i in order:
        for _ in range(int(n[i])):
            if len(parent) < cap:
                parent.append(i)
                off.append(True)
    n_alive = len(parent)
    overflow = int(sum(n[i] for i in surv)) - (n_alive - len(order))
    return np.array(parent), np.array(off), n_alive, overflow


_select = jax.jit(S.select)
_vselect = jax.jit(jax.vmap(S.select, in_axes=(0, None, None, None)))
_rates = jax.jit(S.offspring_rates)


def keys(k, seed=0):
    return jax.random.split(jax.random.key(seed), k)


def vselect(seed, s, alive, params, k=KS):
    assert len(s) == P
    return jax.tree.map(np.asarray, _vselect(keys(k, seed), s, alive, params))


def rates(s, alive, params):
    assert len(s) == P
    return np.asarray(_rates(s, alive, params))


def padded(s, alive, fill=-5.0):
    """Put a short population into the first slots of P (the rest dead)."""
    m = len(s)
    return (np.concatenate([np.asarray(s, np.float32), np.full(P - m, fill, np.float32)]),
            np.concatenate([np.asarray(alive, bool), np.zeros(P - m, bool)]))


@pytest.fixture(scope="module")
def pop20():
    rng = np.random.default_rng(0)
    s = np.full(P, np.nan, np.float32)
    alive = np.zeros(P, bool)
    idx = rng.choice(P, 20, replace=False)          # alive slots scattered in the array
    alive[idx] = True
    s[idx] = rng.normal(0, 10, 20)
    s[~alive] = 1e6                                  # dead slots look attractive
    return s, alive


# --------------------------------------------------------------------------- formula

def test_rates_match_formula(pop20):
    s, alive = pop20
    for gamma, ns in ((0.55, 50.0), (0.0, 10.0), (3.0, 20.0)):
        p = S.default_selection_params(gamma=gamma, mean_size=ns)
        lam = rates(s, alive, p)
        np.testing.assert_allclose(lam, ref_lambda(s, alive, gamma, ns), rtol=2e-5,
                                   atol=1e-6)
        assert lam.sum() == pytest.approx(ns, rel=1e-5)
        assert np.all(lam[~alive] == 0)
    # gamma = 0: uniform
    lam = rates(s, alive, S.default_selection_params(gamma=0.0))
    np.testing.assert_allclose(lam[alive], 50.0 / 20, rtol=1e-5)


def test_offspring_distribution_statistics(pop20):
    """Mean and variance of n_x over K keys against Poisson(lambda_x) (ENS3.md §4)."""
    s, alive = pop20
    p = S.default_selection_params(mean_size=20.0)
    sel = vselect(0, s, alive, p, k=K)
    assert np.all(sel.overflow == 0)              # P = 96 is ample for N̄ = 20
    lam = ref_lambda(s, alive, 0.55, 20.0)
    n = sel.n_offspring.astype(np.float64)        # (K, P)
    best = int(np.argmax(np.where(alive, s, -np.inf)))
    mean = n.mean(0)
    expect = lam.copy()
    expect[best] = lam[best] + math.exp(-lam[best])  # E[max(X, 1)]
    se = np.sqrt(np.maximum(lam, 1e-12) / K)
    assert np.all(np.abs(mean - expect)[alive] <= 5 * se[alive] + 1e-9)
    assert np.all(n[:, ~alive] == 0)
    # Poisson variance (not for the best, whose count is max(X, 1))
    var = n.var(0, ddof=1)
    other = alive & (lam > 0.3)
    other[best] = False
    assert other.sum() >= 5
    se_var = np.sqrt((lam + 2 * lam ** 2) / K)
    assert np.all(np.abs(var - lam)[other] <= 5 * se_var[other])
    # the population total: E = N̄ + P(X_best = 0) approximately
    tot = n.sum(1)
    assert abs(tot.mean() - (20 + math.exp(-lam[best]))) < 5 * math.sqrt(20 / K)


def test_new_population_matches_counts(pop20):
    """Survivors + n_x offspring each, dead slots never parents (no overflow here)."""
    s, alive = pop20
    p = S.default_selection_params(mean_size=20.0)
    sel = vselect(1, s, alive, p)
    for k in range(KS):
        n = sel.n_offspring[k]
        surv = alive & (n >= 1)
        pi, off, na = sel.parent_index[k], sel.is_offspring[k], sel.alive[k]
        assert na.sum() == surv.sum() + n[surv].sum()
        assert np.all(alive[pi[na]])
        np.testing.assert_array_equal(np.bincount(pi[na & off], minlength=P), n * surv)
        np.testing.assert_array_equal(np.sort(pi[na & ~off]), np.nonzero(surv)[0])
        assert not np.any(off & ~na)


# --------------------------------------------------------------------------- guards

def test_best_always_survives():
    rng = np.random.default_rng(2)
    s, alive = padded(rng.normal(0, 1, 32), rng.random(32) < 0.7)
    best = int(np.argmax(np.where(alive, s, -np.inf)))
    for ns in (0.01, 0.5, 5.0):
        sel = vselect(3, s, alive, S.default_selection_params(mean_size=ns))
        assert np.all(sel.n_offspring[:, best] >= 1)
        assert np.all(sel.parent_index[:, 0] == best) and np.all(sel.alive[:, 0])
        assert not np.any(sel.is_offspring[:, 0])
        assert ((sel.parent_index == best) & sel.is_offspring).any(1).all()


def test_sigma_zero_equal_lambda_no_nan():
    alive = np.array([1, 1, 0, 1, 1, 1, 0, 1] + [0] * (P - 8), bool)
    s = np.where(alive, 3.25, -7.0).astype(np.float32)
    p = S.default_selection_params(mean_size=12.0)
    lam = rates(s, alive, p)
    assert np.all(np.isfinite(lam))
    np.testing.assert_allclose(lam[alive], 12.0 / alive.sum(), rtol=1e-6)
    assert np.all(lam[~alive] == 0)
    sel = _select(jax.random.key(0), s, alive, p)
    assert np.all(np.isfinite(np.asarray(sel.lam)))
    # a single alive individual: sigma = 0 too, it gets everything
    one = np.zeros(P, bool); one[5] = True
    lam1 = rates(s, one, p)
    assert lam1[5] == pytest.approx(12.0) and lam1.sum() == pytest.approx(12.0)
    # statistically equal offspring numbers
    sel = vselect(4, s, alive, S.default_selection_params(mean_size=6.0))
    m = sel.n_offspring[:, alive].mean(0)
    lam = 1.0
    best = 0
    expect = np.full(alive.sum(), lam)
    expect[best] = lam + math.exp(-lam)
    assert np.all(np.abs(m - expect) <= 5 * math.sqrt(lam / KS))


def test_non_finite_fitness():
    g = network.empty_genome(6)
    alive = np.array([1, 1, 1, 1, 0, 0], bool)
    role = np.array([INPUT, OUTPUT, HIDDEN, HIDDEN, HIDDEN, HIDDEN], np.int8)
    mask = np.zeros((6, 6), bool); mask[1, 0] = mask[2, 0] = mask[1, 2] = True
    g = g._replace(alive=alive, role=role, syn_mask=mask,
                   weights=np.where(mask, 0.3, 0).astype(np.float32))
    pop = network.stack([g] * 8)
    F = jnp.array([10.0, np.nan, np.inf, -np.inf, 3.0, 20.0, -1e35, 0.0], jnp.float32)
    p = S.default_selection_params()
    s = np.asarray(S.selection_fitness(F, pop, p))
    assert np.all(np.isfinite(s))
    cost = 2.5 * 2 + 4.5 * 3                        # 2 hidden alive, 3 synapses
    np.testing.assert_allclose(s[[0, 4, 5, 7]], np.array([10.0, 3.0, 20.0, 0.0]) - cost)
    assert np.all(s[[1, 2, 3, 6]] == np.float32(S.WORST_FITNESS))
    # such slots get no offspring and do not disturb the others' lambda
    sp, alive_p = padded(s, np.ones(8, bool))
    lam = rates(sp, alive_p, p)
    assert np.all(np.isfinite(lam)) and np.all(lam[[1, 2, 3, 6]] == 0)
    _, finite = padded(s, np.array([1, 0, 0, 0, 1, 1, 0, 1], bool))
    np.testing.assert_allclose(lam, rates(sp, finite, p), rtol=1e-6)
    # select also accepts raw NaN / inf directly
    raw, alive_p = padded(np.asarray(F), np.ones(8, bool))
    sel = vselect(5, raw, alive_p, p)
    assert np.all(np.isfinite(sel.lam))
    assert np.all(sel.n_offspring[:, [1, 2, 3, 6]] == 0)
    assert np.all(sel.parent_index[:, 0] == 5)      # the best finite one
    # everything non-finite: all alive equal (no information), no NaN
    lam = rates(np.full(P, np.nan, np.float32), alive_p, p)
    np.testing.assert_allclose(lam[:8], 50.0 / 8, rtol=1e-6)
    assert np.all(lam[8:] == 0)


def test_nobody_alive():
    p = S.default_selection_params()
    sel = jax.tree.map(np.asarray, _select(jax.random.key(0), np.zeros(P, np.float32),
                                           np.zeros(P, bool), p))
    assert not sel.alive.any() and not sel.is_offspring.any()
    assert np.all(sel.lam == 0) and np.all(sel.n_offspring == 0) and sel.overflow == 0


def test_dead_slots_never_selected(pop20):
    s, alive = pop20
    p = S.default_selection_params(mean_size=60.0)   # with some overflow too
    sel = vselect(6, s, alive, p)
    assert np.all(alive[sel.parent_index[sel.alive]])
    assert np.all(sel.n_offspring[:, ~alive] == 0) and np.all(sel.lam[:, ~alive] == 0)


# --------------------------------------------------------------------------- overflow

def test_overflow_rule_matches_reference(pop20):
    s, alive = pop20
    for ns in (20.0, 60.0, 120.0):
        p = S.default_selection_params(mean_size=ns)
        sel = vselect(int(ns), s, alive, p)
        if ns > 100:
            assert np.all(sel.overflow > 0)
        for k in range(0, KS, 2):
            parent, off, na, ovf = ref_layout(s, alive, sel.n_offspring[k], P)
            assert sel.alive[k].sum() == na and int(sel.overflow[k]) == ovf
            np.testing.assert_array_equal(sel.parent_index[k][:na], parent)
            np.testing.assert_array_equal(sel.is_offspring[k][:na], off)
            assert not sel.alive[k][na:].any() and not sel.is_offspring[k][na:].any()


def test_overflow_keeps_best_offspring_and_is_deterministic():
    rng = np.random.default_rng(7)
    cap = P
    s = rng.normal(0, 1, cap).astype(np.float32)
    alive = rng.random(cap) < 0.8
    p = S.default_selection_params(mean_size=200.0)
    key = jax.random.key(11)
    a = jax.tree.map(np.asarray, _select(key, s, alive, p))
    b = jax.tree.map(np.asarray, _select(key, s, alive, p))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert a.overflow > 0 and a.alive.all()
    best = int(np.argmax(np.where(alive, s, -np.inf)))
    n_surv = int((alive & (a.n_offspring >= 1)).sum())
    kept_best = int(((a.parent_index == best) & a.is_offspring).sum())
    assert kept_best == min(int(a.n_offspring[best]), cap - n_surv)
    # every survivor is kept, unmutated, best first
    surv = np.nonzero(alive & (a.n_offspring >= 1))[0]
    order = surv[np.lexsort((surv, -s[surv]))]
    np.testing.assert_array_equal(a.parent_index[:n_surv], order)
    assert not a.is_offspring[:n_surv].any()
    assert int(a.overflow) == int(a.n_offspring[surv].sum()) - (cap - n_surv)


# --------------------------------------------------------------------------- jit / keys

def test_jit_no_recompilation_and_same_key():
    traces = []

    def f(key, s, alive, params):
        traces.append(1)
        return S.select(key, s, alive, params)

    jf = jax.jit(f)
    rng = np.random.default_rng(8)
    s = rng.normal(0, 1, P).astype(np.float32)
    alive = rng.random(P) < 0.8
    a = jf(jax.random.key(1), s, alive, S.default_selection_params())
    b = jf(jax.random.key(1), s, alive, S.default_selection_params(
        gamma=2.0, mean_size=10.0, cost_neuron=0.0))
    c = jf(jax.random.key(1), s, alive, S.default_selection_params())
    jax.block_until_ready((a, b, c))
    assert len(traces) == 1 and jf._cache_size() == 1
    for x, y in zip(a, c):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert not np.array_equal(np.asarray(a.lam), np.asarray(b.lam))

    ftraces = []

    def fit(F, g, params):
        ftraces.append(1)
        return S.selection_fitness(F, g, params)

    jfit = jax.jit(fit)
    g = network.stack([network.empty_genome(5)] * 3)
    jfit(jnp.zeros(3), g, S.default_selection_params())
    jfit(jnp.ones(3), g, S.default_selection_params(cost_synapse=1.0))
    assert len(ftraces) == 1


# --------------------------------------------------------------------------- apply

def _genomes(rng, n_slots, cap=12):
    gs = []
    for _ in range(n_slots):
        g = network.empty_genome(cap)
        alive = np.zeros(cap, bool); alive[:7] = True
        role = np.array([INPUT] * 3 + [OUTPUT] * 3 + [HIDDEN] * (cap - 6), np.int8)
        mask = (rng.random((cap, cap)) < 0.4) & alive[:, None] & alive[None, :] \
            & (role != INPUT)[:, None]
        gs.append(g._replace(
            alive=alive, role=role, syn_mask=mask,
            weights=np.where(mask, rng.normal(0, 1, (cap, cap)), 0).astype(np.float32),
            bias=np.where(alive & (role != INPUT), rng.normal(0, 1, cap), 0)
            .astype(np.float32)))
    return network.stack(gs)


_apply = jax.jit(S.apply_selection, static_argnums=3)


@pytest.fixture(scope="module")
def apply_case():
    rng = np.random.default_rng(9)
    genomes = _genomes(rng, P)
    s = rng.normal(0, 1, P).astype(np.float32)
    alive = rng.random(P) < 0.5
    sel = _select(jax.random.key(2), s, alive, S.default_selection_params(mean_size=30.0))
    old = jax.tree.map(np.asarray, genomes)
    gathered = jax.tree.map(lambda x: x[np.asarray(sel.parent_index)], old)
    return genomes, sel, gathered


def test_apply_selection(apply_case):
    genomes, sel, gathered = apply_case
    vp = V.default_variation_params(p_w=1.0)
    # mutate_fn=None is variation.mutate
    new = jax.tree.map(np.asarray, _apply(jax.random.key(3), genomes, sel, None, vp))
    sel = jax.tree.map(np.asarray, sel)
    copy = ~sel.is_offspring
    assert copy.sum() > 0 and sel.is_offspring.sum() > 0 and (~sel.alive).sum() > 0
    for x, y in zip(new, gathered):
        assert x.dtype == y.dtype and x.shape == y.shape
        np.testing.assert_array_equal(x[copy], y[copy])     # survivors, dead: bit-exact
    for k in np.nonzero(sel.is_offspring)[0]:                # offspring were mutated
        assert not np.array_equal(new.weights[k], gathered.weights[k])
        assert network.check_invariants(jax.tree.map(lambda x: x[k], new)) == []
    # p = 0 everywhere: the result is exactly the gather (same compiled program)
    zero = V.default_variation_params(p_w=0, p_b=0, p_insert_synapse=0, p_insert_neuron=0,
                                      p_delete_synapse=0, p_delete_neuron=0)
    new0 = _apply(jax.random.key(3), genomes, S.Selection(*map(jnp.asarray, sel)), None,
                  zero)
    for x, y in zip(new0, gathered):
        np.testing.assert_array_equal(np.asarray(x), y)


def _noisy_bias(key, g, scale):
    """A cheap stand-in mutate_fn: adds scale * U(0, 1) to every bias."""
    return g._replace(bias=g.bias + scale * jax.random.uniform(key, g.bias.shape))


def test_apply_selection_custom_mutate_fn(apply_case):
    genomes, sel, gathered = apply_case
    new = jax.tree.map(np.asarray, _apply(jax.random.key(4), genomes, sel, _noisy_bias,
                                          jnp.float32(1.0)))
    off = np.asarray(sel.is_offspring)
    np.testing.assert_array_equal(new.bias[~off], gathered.bias[~off])
    d = new.bias[off] - gathered.bias[off]
    assert np.all((d > 0) & (d < 1.0001))
    # one distinct key per slot: no two offspring got the same noise
    assert len(np.unique(d[:, 0])) == off.sum()
    np.testing.assert_array_equal(new.weights, gathered.weights)


# --------------------------------------------------------------------------- params

def test_default_selection_params():
    p = S.default_selection_params()
    assert float(p.cost_neuron) == 2.5 and float(p.cost_synapse) == 4.5
    assert float(p.gamma) == pytest.approx(0.55) and float(p.mean_size) == 50.0
    for name in p._fields:
        assert isinstance(getattr(p, name), jax.Array)
        assert getattr(p, name).dtype == jnp.float32
    assert float(S.default_selection_params(mean_size=30).mean_size) == 30.0


@pytest.mark.parametrize("kw, words", [
    (dict(cost_hidden=1.0), ["cost_hidden"]),
    (dict(cost_neuron=-1.0), ["cost_neuron", "[0, inf)"]),
    (dict(cost_synapse=float("nan")), ["cost_synapse"]),
    (dict(gamma=-0.1), ["gamma", "[0, inf)"]),
    (dict(mean_size=0.0), ["mean_size", "(0, inf)"]),
    (dict(mean_size=float("inf")), ["mean_size"]),
    (dict(gamma="high"), ["gamma"]),
])
def test_selection_param_validation(kw, words):
    with pytest.raises(ValueError) as e:
        S.default_selection_params(**kw)
    for w in words:
        assert w in str(e.value)
