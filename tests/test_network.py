"""Eq. 1 against a plain numpy loop, single and batched, under jit, vmap and lax.scan."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neuroevo.core import controller, network
from neuroevo.core.network import HIDDEN, INPUT, OUTPUT


def step(g, a):
    """Eq. 1 of a genome (one or a population): ``controller.update`` on the genome's
    effective weights, as ``network.to_controller`` gives them to the tick."""
    return controller.update(network.effective_weights(g), g.bias, g.role == INPUT, g.alive,
                             a, jnp)


def random_genome(rng, n=10):
    g = network.empty_genome(n)
    alive = rng.random(n) < 0.8
    role = rng.choice([INPUT, OUTPUT, HIDDEN], size=n).astype(np.int8)
    mask = (rng.random((n, n)) < 0.5) & alive[:, None] & alive[None, :] & (role != INPUT)[:, None]
    w = np.where(mask, rng.normal(0, 1.5, (n, n)), 0).astype(np.float32)
    b = np.where(alive & (role != INPUT), rng.normal(0, 0.5, n), 0).astype(np.float32)
    return g._replace(weights=w, syn_mask=mask, bias=b, alive=alive, role=role)


def numpy_step(g, a):
    """The reference: a plain loop over neurons and synapses (paper eq. 1)."""
    n = len(a)
    out = np.zeros(n, np.float64)
    for j in range(n):
        if g.alive[j]:
            out[j] = a[j] if g.role[j] == INPUT else np.tanh(a[j])
    new = np.zeros(n, np.float64)
    for i in range(n):
        if not g.alive[i]:
            continue
        if g.role[i] == INPUT:
            new[i] = a[i]
            continue
        s = float(g.bias[i])
        for j in range(n):
            if g.syn_mask[i, j] and g.alive[j]:
                s += float(g.weights[i, j]) * out[j]
        new[i] = s
    return new


@pytest.mark.parametrize("seed", range(5))
def test_single_step_matches_numpy(seed):
    rng = np.random.default_rng(seed)
    g = random_genome(rng)
    a = np.where(g.alive, rng.normal(0, 1, g.bias.shape), 0).astype(np.float32)
    got = np.asarray(jax.jit(step)(network.as_jax(g), jnp.asarray(a)))
    np.testing.assert_allclose(got, numpy_step(g, a), rtol=1e-5, atol=1e-5)


def test_dead_neurons_and_stray_synapses_are_ignored():
    rng = np.random.default_rng(7)
    g = random_genome(rng)
    # a synapse weight on an absent neuron's row/column must not matter
    dead = np.flatnonzero(~g.alive)
    assert dead.size, "the seed must produce at least one dead neuron"
    w = g.weights.copy()
    w[:, dead] = 99.0
    w[dead, :] = 99.0
    g2 = g._replace(weights=w, syn_mask=g.syn_mask | True)
    g2 = g2._replace(syn_mask=g2.syn_mask & (g.role != INPUT)[:, None])
    a = rng.normal(0, 1, g.bias.shape).astype(np.float32)
    ref = numpy_step(g2, a)
    got = np.asarray(step(network.as_jax(g2), jnp.asarray(a)))
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-5)
    assert np.all(got[dead] == 0.0)


def test_batched_vmap_and_population_match_numpy():
    rng = np.random.default_rng(1)
    gs = [random_genome(rng) for _ in range(6)]
    pop = network.stack(gs)
    a = rng.normal(0, 1, (6, 10)).astype(np.float32)
    ref = np.stack([numpy_step(g, x) for g, x in zip(gs, a)])
    got_vmap = np.asarray(jax.jit(jax.vmap(step))(pop, jnp.asarray(a)))
    got_batch = np.asarray(jax.jit(step)(pop, jnp.asarray(a)))
    np.testing.assert_allclose(got_vmap, ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(got_batch, ref, rtol=1e-5, atol=1e-5)


def test_scan_over_time_with_inputs_matches_numpy_loop():
    """Activations are kept from step to step; input buffers are rewritten every tick."""
    rng = np.random.default_rng(3)
    g = random_genome(rng, n=12)
    inputs = np.flatnonzero(g.alive & (g.role == INPUT))
    assert inputs.size
    T = 40
    sensors = rng.normal(0, 1, (T, inputs.size)).astype(np.float32)

    a = np.zeros(12, np.float64)
    ref = []
    for t in range(T):
        a[inputs] = sensors[t]
        a = numpy_step(g, a)
        ref.append(a.copy())
    ref = np.stack(ref)

    gj = network.as_jax(g)
    idx = jnp.asarray(inputs)

    def body(a, s):
        a = step(gj, a.at[idx].set(s))
        return a, a

    _, traj = jax.jit(lambda s: jax.lax.scan(body, jnp.zeros(12), s))(jnp.asarray(sensors))
    np.testing.assert_allclose(np.asarray(traj), ref, rtol=1e-4, atol=1e-4)


def test_counts():
    rng = np.random.default_rng(11)
    g = random_genome(rng)
    assert int(network.count_hidden(network.as_jax(g))) == int(np.sum(g.alive & (g.role == HIDDEN)))
    live = g.syn_mask & g.alive[:, None] & g.alive[None, :]
    assert int(network.count_synapses(network.as_jax(g))) == int(live.sum())
    assert network.check_invariants(g) == []


def test_empty_genome_rejects_bad_capacity():
    with pytest.raises(ValueError, match="capacity"):
        network.empty_genome(0)
