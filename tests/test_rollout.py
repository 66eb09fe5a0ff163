"""Population rollout and eq. 2 against hand-computed cases, with a toy environment."""
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neuroevo.core import controller, network
from neuroevo.core.network import HIDDEN, INPUT, OUTPUT
from neuroevo.simulation import rollout


class ToyState(NamedTuple):
    obs: jax.Array
    x: jax.Array
    fallen: jax.Array
    valid: jax.Array
    t: jax.Array


class ToyEnv:
    """A perfect servo (obs = last set point) and x advancing by set point 0 each tick.

    ``fall_at``: the world falls at that tick; ``nan_at``: x becomes NaN at that tick.
    """

    def __init__(self, fall_at=10**9, nan_at=10**9):
        self.fall_at, self.nan_at = fall_at, nan_at

    def reset(self, key):
        return ToyState(obs=jnp.zeros(12), x=jnp.zeros(()), fallen=jnp.zeros((), bool),
                        valid=jnp.ones((), bool), t=jnp.zeros((), jnp.int32))

    def step(self, s, action):
        t = s.t + 1
        x = s.x + action[0]
        x = jnp.where(t >= self.nan_at, jnp.nan, x)
        return ToyState(obs=action, x=x, fallen=s.fallen | (t >= self.fall_at),
                        valid=s.valid & jnp.isfinite(x), t=t)


def square_wave_net(period_ticks=None, bias=0.2):
    """Output 0 of a 13-neuron net: constant bias (tanh(0.2)); optional 2-neuron flip-flop
    (self-inhibiting pair) drives output 1 so that it alternates sign every tick."""
    n = 14
    g = network.empty_genome(n)
    role = np.full(n, HIDDEN, np.int8)
    role[:12] = OUTPUT
    role[13] = INPUT
    alive = np.ones(n, bool)
    w = np.zeros((n, n), np.float32)
    m = np.zeros((n, n), bool)
    b = np.zeros(n, np.float32)
    b[0] = bias
    # neuron 12: a_12(t+1) = -5 tanh(a_12(t)) + ... flips sign every tick once started
    w[12, 12], m[12, 12] = -5.0, True
    b[12] = 0.0
    w[1, 12], m[1, 12] = 1.0, True
    return g._replace(weights=w, syn_mask=m, bias=b, alive=alive, role=role)


def spec_for(n=14, a0=None):
    a0 = np.zeros(n, np.float32) if a0 is None else a0
    return controller.Controller(None, None, None, None,  # a wiring: no network arrays
        # all 12 sensors land (scaled by 0) in input neuron 13, which feeds nothing
        input_index=jnp.full((12,), 13, jnp.int32),
        output_index=jnp.arange(12, dtype=jnp.int32),
        input_scale=jnp.zeros((12,)), input_offset=jnp.zeros((12,)),
        output_scale=jnp.ones(12), output_offset=jnp.zeros(12),
        initial_activation=jnp.asarray(a0))


def reference(net, T, fall_at=10**9, signed=True, alpha=0.5):
    """Plain numpy re-implementation of the rollout and eq. 2."""
    n = net.bias.shape[0]
    a = np.zeros(n)
    a[12] = 1.0
    x, x_last, sx2, changes = 0.0, 0.0, 0.0, 0
    last_dir = np.zeros(12, int)
    prev_u = np.zeros(12)
    done = False
    for t in range(1, T + 1):
        o = np.tanh(a)
        a = np.where(net.alive, net.bias + (net.weights * net.syn_mask) @ o, 0.0)
        u = np.tanh(a[:12])
        x = x + u[0]
        if not done:
            x_last = x
        if not done:
            sx2 += x_last * abs(x_last) if signed else x_last ** 2
        du = u - prev_u
        d = np.where(du > rollout.DIRECTION_DEADBAND, 1, np.where(du < -rollout.DIRECTION_DEADBAND, -1, 0))
        changes += int(np.sum((d != 0) & (last_dir != 0) & (d != last_dir)))
        last_dir = np.where(d != 0, d, last_dir)
        prev_u = u
        if t >= fall_at:
            done = True
    return sx2 - alpha * changes, sx2, changes, x_last


@pytest.mark.parametrize("fall_at", [10**9, 7])
@pytest.mark.parametrize("signed", [True, False])
def test_eq2_matches_numpy_reference(fall_at, signed):
    net = square_wave_net()
    a0 = np.zeros(14, np.float32)
    a0[12] = 1.0
    T = 20
    fn = rollout.make_rollout(ToyEnv(fall_at=fall_at), spec_for(a0=a0), T,
                              square="signed" if signed else "plain")
    pop = network.stack([network.as_jax(net)] * 2)
    res = jax.tree.map(np.asarray, fn(pop, jax.random.PRNGKey(0), 0.5))
    f, sx2, c, x_last = reference(net, T, fall_at, signed)
    # the flip-flop output (set point 1) reverses every tick after the first one
    assert c == T - 1
    np.testing.assert_allclose(res.fitness, f, rtol=1e-5)
    np.testing.assert_allclose(res.sum_x2, sx2, rtol=1e-5)
    assert list(res.direction_changes) == [c, c]
    np.testing.assert_allclose(res.distance, x_last, rtol=1e-5)
    assert bool(res.fallen[0]) == (fall_at <= T)
    assert int(res.ticks[0]) == min(T, fall_at)


def test_falling_early_does_not_save_the_penalty():
    net = square_wave_net(bias=0.0)
    a0 = np.zeros(14, np.float32)
    a0[12] = 1.0
    pop = network.stack([network.as_jax(net)])
    T = 30
    standing = rollout.make_rollout(ToyEnv(), spec_for(a0=a0), T)(pop, jax.random.PRNGKey(0), 1.0)
    falling = rollout.make_rollout(ToyEnv(fall_at=3), spec_for(a0=a0), T)(pop, jax.random.PRNGKey(0), 1.0)
    assert int(falling.direction_changes[0]) == int(standing.direction_changes[0]) > 0
    assert float(falling.fitness[0]) <= float(standing.fitness[0])


def test_diverged_world_gets_worst_fitness_and_no_nan():
    net = square_wave_net()
    pop = network.stack([network.as_jax(net)] * 3)
    res = rollout.make_rollout(ToyEnv(nan_at=5), spec_for(), 12)(pop, jax.random.PRNGKey(0), 0.5)
    res = jax.tree.map(np.asarray, res)
    assert np.all(res.fitness == rollout.WORST_FITNESS)
    assert not res.valid.any()
    for leaf in res:
        assert np.all(np.isfinite(leaf.astype(float)))


def test_bad_arguments():
    with pytest.raises(ValueError, match="square"):
        rollout.make_rollout(ToyEnv(), spec_for(), 5, square="cubed")
    with pytest.raises(ValueError, match="n_ticks"):
        rollout.make_rollout(ToyEnv(), spec_for(), 0)


def test_pad_and_shard_single_device():
    net = network.stack([network.as_jax(square_wave_net())] * 3)
    padded, n = rollout.pad_population(net, 4)
    assert n == 3 and padded.bias.shape[0] == 4
    sharded = rollout.shard_population(padded)
    assert sharded.bias.shape == (4, 14)
