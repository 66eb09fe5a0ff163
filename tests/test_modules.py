"""Leg / coordination modules and their assembly into one robot network."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neuroevo.core import controller, cpg, network
from neuroevo.core.network import CONSISTENT, DYNAMIC, HIDDEN, INPUT, OUTPUT, STATIC
from neuroevo.simulation import modules
from neuroevo.simulation.modules import CPG_LEG_ORDER, LEGS

LAYOUT = modules.LegLayout(max_hidden=3)
ROBOT = modules.RobotLayout(LAYOUT)


# ----------------------------------------------------------------------------- layouts

def test_leg_layout():
    assert modules.LegLayout().capacity == 7 + modules.LegLayout().max_hidden
    assert LAYOUT.capacity == 10
    assert modules.LegLayout.from_capacity(10) == LAYOUT
    assert LAYOUT.names == ("S1", "S2", "S3", "M1", "M2", "M3", "C", "H7", "H8", "H9")
    assert hash(LAYOUT) == hash(modules.LegLayout(3))
    with pytest.raises(ValueError, match="max_hidden"):
        modules.LegLayout(-1)
    with pytest.raises(ValueError, match="capacity"):
        modules.LegLayout.from_capacity(6)


def test_robot_layout_indices():
    nl = LAYOUT.capacity
    assert ROBOT.capacity == 4 * nl + 4
    # joint order LF_j1, LF_j2, LF_j3, RF_j1, ..., RH_j3
    assert ROBOT.input_index.tolist() == [b * nl + s for b in range(4) for s in (0, 1, 2)]
    assert ROBOT.output_index.tolist() == [b * nl + m for b in range(4) for m in (3, 4, 5)]
    assert ROBOT.connector_index.tolist() == [b * nl + 6 for b in range(4)]
    assert ROBOT.cpg_index.tolist() == [4 * nl + k for k in range(4)]
    # C1 = RH, C2 = RF, C3 = LH, C4 = LF
    assert ROBOT.coord_index[:4].tolist() == [3 * nl + 6, 1 * nl + 6, 2 * nl + 6, 6]
    names = ROBOT.names
    assert len(names) == ROBOT.capacity and len(set(names)) == len(names)
    assert [names[i] for i in ROBOT.input_index[:3]] == ["LF_S1", "LF_S2", "LF_S3"]
    assert [names[i] for i in ROBOT.output_index[-3:]] == ["RH_M1", "RH_M2", "RH_M3"]
    assert [names[i] for i in ROBOT.connector_index] == ["LF_C", "RF_C", "LH_C", "RH_C"]
    assert [names[i] for i in ROBOT.cpg_index] == ["CPG5", "CPG6", "CPG7", "CPG8"]
    assert names[7] == "LF_H7"
    assert hash(ROBOT) == hash(modules.RobotLayout(modules.LegLayout(3)))


def test_initial_activation():
    a = modules.initial_activation(ROBOT)
    assert a.shape == (ROBOT.capacity,) and a.dtype == np.float32
    np.testing.assert_array_equal(a[ROBOT.cpg_index], cpg.kick())
    mask = np.ones(ROBOT.capacity, bool)
    mask[ROBOT.cpg_index] = False
    assert np.all(a[mask] == 0)
    np.testing.assert_array_equal(modules.initial_activation(LAYOUT), a)


# ----------------------------------------------------------------------------- seeds

@pytest.mark.parametrize("kind", ["fore", "hind"])
def test_seed_leg_genome_structure(kind):
    g = modules.seed_leg_genome(kind, LAYOUT)
    assert network.check_invariants(g) == []
    assert g.bias.shape == (LAYOUT.capacity,)
    assert g.alive.tolist() == [True] * 7 + [False] * 3
    assert g.role[:7].tolist() == [INPUT] * 3 + [OUTPUT] * 3 + [HIDDEN]
    assert np.all(g.neuron_mode[:7] == CONSISTENT)
    assert np.all(g.bias == 0)
    s = 1.0 if kind == "fore" else -1.0
    C, S1, M1, M2, M3 = 6, 0, 3, 4, 5
    expect = {(M1, C): (2.0, CONSISTENT), (M3, M1): (2.0 * s, DYNAMIC),
              (M3, S1): (-2.0 * s, DYNAMIC), (M2, C): (0.2, DYNAMIC)}
    assert int(g.syn_mask.sum()) == len(expect)
    for (i, j), (w, mode) in expect.items():
        assert g.syn_mask[i, j] and g.weights[i, j] == pytest.approx(w)
        assert g.syn_mode[i, j] == mode
    # also accepts a plain capacity
    g2 = modules.seed_leg_genome(kind, 10)
    for a, b in zip(g, g2):
        np.testing.assert_array_equal(a, b)


def test_seed_leg_genome_bad_kind():
    with pytest.raises(ValueError, match="kind"):
        modules.seed_leg_genome("middle", LAYOUT)


def test_coordination_genome_structure():
    g = modules.coordination_genome(2.2, 125.0, 1.05)
    assert g.bias.shape == (8,)
    assert np.all(g.alive) and np.all(g.role == HIDDEN) and np.all(g.neuron_mode == CONSISTENT)
    np.testing.assert_array_equal(g.weights[4:, 4:], cpg.ring_weights(2.2, 125.0, 1.05))
    assert np.all(g.syn_mask[4:, 4:]) and np.all(g.syn_mode[4:, 4:] == STATIC)
    for k in range(4):
        assert g.syn_mask[k, 4 + k] and g.weights[k, 4 + k] == 1.0
        assert g.syn_mode[k, 4 + k] == STATIC
        assert g.syn_mask[4 + k, k] and g.weights[4 + k, k] == 0.0
        assert g.syn_mode[4 + k, k] == CONSISTENT
    assert int(g.syn_mask.sum()) == 16 + 8
    assert not g.syn_mask[:4, :4].any()
    g = modules.coordination_genome(cpg_bias=modules.TABLE1_ORIGINAL_CPG_BIAS,
                                    connector_bias=(1, 2, 3, 4))
    np.testing.assert_allclose(g.bias, [1, 2, 3, 4, 0.01, 0, 0, 0])


# ----------------------------------------------------------------------------- assembly

def random_module(rng, n, n_inputs):
    """A random genome with some dead neurons, random masks, modes and biases."""
    g = network.empty_genome(n)
    alive = rng.random(n) < 0.8
    role = np.full(n, HIDDEN, np.int8)
    role[:n_inputs] = INPUT
    mask = (rng.random((n, n)) < 0.5) & alive[:, None] & alive[None, :]
    mask &= (role != INPUT)[:, None]
    w = rng.normal(0, 1, (n, n)).astype(np.float32)  # garbage where mask is False
    return g._replace(
        weights=w, syn_mask=mask,
        syn_mode=rng.integers(0, 3, (n, n)).astype(np.int8),
        bias=rng.normal(0, 1, n).astype(np.float32), alive=alive, role=role,
        neuron_mode=rng.integers(0, 3, n).astype(np.int8))


def random_triple(rng, nl):
    fore = random_module(rng, nl, 3)
    hind = random_module(rng, nl, 3)
    coord = random_module(rng, 8, 0)
    # make sure the connector self-loops overlap in some draws
    for g in (fore, hind):
        g.alive[6] = True
        g.syn_mask[6, 6] = rng.random() < 0.7
    coord.alive[:4] |= rng.random(4) < 0.7
    for k in range(4):
        coord.syn_mask[k, k] = coord.alive[k] and rng.random() < 0.7
    return fore, hind, coord


def numpy_assemble(fore, hind, coord):
    """Reference: explicit loops over the flat indices."""
    nl = fore.bias.shape[0]
    n = 4 * nl + 4
    W = np.zeros((n, n), np.float32)
    M = np.zeros((n, n), bool)
    SM = np.full((n, n), DYNAMIC, np.int8)
    b = np.zeros(n, np.float32)
    al = np.zeros(n, bool)
    ro = np.full(n, HIDDEN, np.int8)
    nm = np.full(n, DYNAMIC, np.int8)
    for blk, leg in enumerate(LEGS):
        g = fore if leg in ("LF", "RF") else hind
        o = blk * nl
        for i in range(nl):
            b[o + i], al[o + i] = g.bias[i], g.alive[i]
            ro[o + i], nm[o + i] = g.role[i], g.neuron_mode[i]
            for j in range(nl):
                if g.syn_mask[i, j]:
                    W[o + i, o + j] = g.weights[i, j]
                    M[o + i, o + j] = True
                SM[o + i, o + j] = g.syn_mode[i, j]

    def flat(k):  # coordination slot -> robot index
        if k < 4:
            return LEGS.index(CPG_LEG_ORDER[k]) * nl + 6
        return 4 * nl + (k - 4)

    for k in range(8):
        f = flat(k)
        b[f] = coord.bias[k]
        if k < 4:
            al[f] = al[f] and coord.alive[k]
        else:
            al[f], ro[f], nm[f] = coord.alive[k], coord.role[k], coord.neuron_mode[k]
    for i in range(8):
        for j in range(8):
            fi, fj = flat(i), flat(j)
            if coord.syn_mask[i, j]:
                if M[fi, fj]:  # a leg connector self-loop: parallel synapses, summed
                    W[fi, fj] += coord.weights[i, j]
                else:
                    W[fi, fj] = coord.weights[i, j]
                    SM[fi, fj] = coord.syn_mode[i, j]
                    M[fi, fj] = True
            elif not M[fi, fj]:
                SM[fi, fj] = coord.syn_mode[i, j]
    return network.Genome(W, M, SM, b, al, ro, nm)


def assert_genome_equal(a, b, rtol=0):
    for name, x, y in zip(network.Genome._fields, a, b):
        x, y = np.asarray(x), np.asarray(y)
        assert x.shape == y.shape and x.dtype == y.dtype, name
        if rtol:
            np.testing.assert_allclose(x, y, rtol=rtol, atol=1e-6, err_msg=name)
        else:
            np.testing.assert_array_equal(x, y, err_msg=name)


def test_assemble_matches_numpy_reference_single_and_jit():
    rng = np.random.default_rng(0)
    assemble_j = jax.jit(modules.assemble)
    n_overlap = 0
    for t in range(8):
        fore, hind, coord = random_triple(rng, LAYOUT.capacity)
        ref = numpy_assemble(fore, hind, coord)
        if t == 0:  # eagerly, from numpy genomes
            assert_genome_equal(modules.assemble(fore, hind, coord), ref)
        assert_genome_equal(assemble_j(*(network.as_jax(g) for g in (fore, hind, coord))), ref)
        n_overlap += int(sum(fore.syn_mask[6, 6] and coord.syn_mask[k, k]
                             for k in (1, 3)))
    assert n_overlap > 0  # the summed-self-loop path was exercised


def test_assemble_vmap_batched():
    rng = np.random.default_rng(1)
    triples = [random_triple(rng, LAYOUT.capacity) for _ in range(5)]
    batched = [network.stack([t[i] for t in triples]) for i in range(3)]
    out = jax.jit(jax.vmap(modules.assemble))(*batched)
    for e, t in enumerate(triples):
        assert_genome_equal(jax.tree.map(lambda x: x[e], out), numpy_assemble(*t))
    # only the fore module batched
    out = jax.jit(jax.vmap(modules.assemble, in_axes=(0, None, None)))(
        batched[0], triples[0][1], triples[0][2])
    assert_genome_equal(jax.tree.map(lambda x: x[3], out),
                        numpy_assemble(triples[3][0], triples[0][1], triples[0][2]))


def test_assemble_shape_errors():
    f = modules.seed_leg_genome("fore", LAYOUT)
    h = modules.seed_leg_genome("hind", modules.LegLayout(2))
    c = modules.coordination_genome()
    with pytest.raises(ValueError, match="same capacity"):
        modules.assemble(f, h, c)
    with pytest.raises(ValueError, match="capacity 8"):
        modules.assemble(f, f, f)
    with pytest.raises(ValueError, match="vmap"):
        modules.assemble(*(network.stack([g, g]) for g in (f, f, c)))


def test_assembled_seed_places_cpg_links():
    g = modules.assemble(modules.seed_leg_genome("fore", LAYOUT),
                         modules.seed_leg_genome("hind", LAYOUT),
                         modules.coordination_genome())
    g = jax.tree.map(np.asarray, g)
    assert network.check_invariants(g) == []
    nl = LAYOUT.capacity
    for k, leg in enumerate(CPG_LEG_ORDER):
        c = LEGS.index(leg) * nl + 6
        p = 4 * nl + k
        assert g.syn_mask[c, p] and g.weights[c, p] == 1.0 and g.syn_mode[c, p] == STATIC
        assert g.syn_mask[p, c] and g.weights[p, c] == 0.0 and g.syn_mode[p, c] == CONSISTENT
        assert g.syn_mask[c - 3, c] and g.weights[c - 3, c] == 2.0  # C -> M1
    # 4 legs x 4 seed synapses + 16 ring + 4 drive + 4 feedback
    assert int(g.syn_mask.sum()) == 16 + 24
    assert np.all(g.alive[ROBOT.cpg_index]) and np.all(g.neuron_mode[ROBOT.cpg_index] == CONSISTENT)


# ----------------------------------------------------------------------------- dynamics

def run_network(g, n_ticks, a0):
    """Step the robot network with eq. 1, inputs fed with zeros; returns (T, N)."""
    idx = jnp.asarray(ROBOT.input_index)
    w = network.effective_weights(g)

    def body(a, _):
        a = controller.update(w, g.bias, g.role == INPUT, g.alive, a.at[idx].set(0.0), jnp)
        return a, a

    _, traj = jax.jit(lambda a: jax.lax.scan(body, a, None, length=n_ticks))(a0)
    return np.asarray(traj)


def crossings(x):
    i = np.where((x[:-1] < 0) & (x[1:] >= 0))[0]
    return i + x[i] / (x[i] - x[i + 1])


@pytest.mark.parametrize("freq", [2.2, 1.8])
def test_assembled_network_oscillates(freq):
    g = modules.assemble(modules.seed_leg_genome("fore", LAYOUT),
                         modules.seed_leg_genome("hind", LAYOUT),
                         modules.coordination_genome(freq, 125.0, 1.05))
    # the zero state is a fixed point ...
    assert np.all(run_network(g, 200, jnp.zeros(ROBOT.capacity)) == 0)
    # ... the kick starts it
    traj = run_network(g, 6000, jnp.asarray(modules.initial_activation(ROBOT)))
    o = np.tanh(traj[1000:, ROBOT.cpg_index])          # after transients, 40 s
    t = [crossings(o[:, k]) for k in range(4)]
    period = np.mean([(tk[-1] - tk[0]) / (len(tk) - 1) for tk in t])
    assert abs(125.0 / period / freq - 1) < 0.02
    assert abs(125.0 / period / freq - 1) < 1e-3        # in fact much better
    for k in range(1, 4):                                # 90 deg apart: k leads 0 by k/4
        lag = (t[0][10] - t[k]) % period
        assert np.min(np.abs(lag - k * period / 4)) < 0.02 * period
    np.testing.assert_allclose(o.max(axis=0), o.max(), rtol=1e-3)  # equal amplitudes
    # the legs follow: RH, RF, LH, LF reach forward in turn (lateral-sequence walk)
    m1 = np.tanh(traj[1000:, ROBOT.output_index[0::3]])
    fwd = m1 * np.array([1, 1, -1, -1])  # OPEN-R: hind J1 positive = backward
    peak = [int(np.argmax(fwd[: int(period) + 1, b])) for b in range(4)]
    order = [LEGS[b] for b in np.argsort([(p - peak[LEGS.index("RH")]) % period for p in peak])]
    assert order == ["RH", "RF", "LH", "LF"]
    assert fwd.max() > 0.5  # the seed swing reaches a useful amplitude


def test_original_cpg_bias_still_oscillates():
    g = modules.assemble(modules.seed_leg_genome("fore", LAYOUT),
                         modules.seed_leg_genome("hind", LAYOUT),
                         modules.coordination_genome(
                             cpg_bias=modules.TABLE1_ORIGINAL_CPG_BIAS))
    traj = run_network(g, 3000, jnp.asarray(modules.initial_activation(ROBOT)))
    o = np.tanh(traj[1000:, ROBOT.cpg_index[0]])
    t = crossings(o)
    assert abs(125.0 * (len(t) - 1) / (t[-1] - t[0]) / 2.2 - 1) < 0.02
    assert o.max() > 0.3


def test_feedback_weights_change_the_cpg():
    coord = modules.coordination_genome()
    coord.weights[4, 0] = 0.08   # C1 -> CPG5
    g0 = modules.assemble(modules.seed_leg_genome("fore", LAYOUT),
                          modules.seed_leg_genome("hind", LAYOUT),
                          modules.coordination_genome())
    g1 = modules.assemble(modules.seed_leg_genome("fore", LAYOUT),
                          modules.seed_leg_genome("hind", LAYOUT), coord)
    a0 = jnp.asarray(modules.initial_activation(ROBOT))
    d = run_network(g1, 500, a0) - run_network(g0, 500, a0)
    assert np.abs(d[:, ROBOT.cpg_index]).max() > 1e-3
