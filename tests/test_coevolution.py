"""Co-evolution: populations, pairing schemes, fitness assignment, the jitted generation."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neuroevo.evolution import coevolution as co
from neuroevo.evolution import selection, variation
from neuroevo.simulation import modules

LAYOUT = modules.LegLayout(max_hidden=2)
ROBOT = modules.RobotLayout(LAYOUT)
SLOTS, INITIAL, MEAN = 16, 6, 6.0
M1 = jnp.asarray(ROBOT.output_index[0::3])
CONN = jnp.asarray(ROBOT.connector_index)
CPG = jnp.asarray(ROBOT.cpg_index)
FEEDBACK_SRC = jnp.asarray(ROBOT.coord_index[:4])   # C1..C4 -> CPG5..8


def make_params(coord_frozen=False):
    """The populations' Params: the gentle preset, the coordination module frozen (no
    variation at all) with ``coord_frozen``."""
    vp = variation.gentle_variation_params(max_hidden=3)
    frozen = variation.gentle_variation_params(
        **{f: 0.0 for f in variation.VariationParams._fields if f.startswith("p_")})
    sp = selection.default_selection_params(cost_neuron=0.0, cost_synapse=0.0, mean_size=MEAN)
    return co.Params({n: frozen if (coord_frozen and n == "coord") else vp
                      for n in co.POPULATIONS}, {n: sp for n in co.POPULATIONS})


PARAMS = make_params()


def make_state(key, coord_frozen=False):
    seeds = {"fore": modules.seed_leg_genome("fore", LAYOUT),
             "hind": modules.seed_leg_genome("hind", LAYOUT),
             "coord": modules.coordination_genome()}
    var = make_params(coord_frozen).variation
    pops = {}
    for i, name in enumerate(co.POPULATIONS):
        pops[name] = co.init_population(jax.random.fold_in(key, i), seeds[name], SLOTS,
                                        INITIAL, var[name])
    return co.init_state(pops)


def toy_fitness(batch):
    """No physics: sum of the connector -> M1 drives plus the connector -> CPG feedback."""
    drive = jnp.sum(jnp.where(batch.syn_mask[:, M1, CONN], batch.weights[:, M1, CONN], 0.0), -1)
    fb = jnp.sum(jnp.where(batch.syn_mask[:, CPG, FEEDBACK_SRC],
                           batch.weights[:, CPG, FEEDBACK_SRC], 0.0), -1)
    return drive + 10.0 * fb


@jax.jit
def evaluate(state, key):
    p = co.pairing(key, state, "best")
    return p, toy_fitness(co.assemble_batch(state, p))


ASSEMBLE = jax.jit(modules.assemble)
TRACES = {"tell": 0}


def counted_tell(*args):
    TRACES["tell"] += 1
    return co.tell(*args)


TELL = jax.jit(counted_tell)


@pytest.fixture(scope="module")
def state0():
    return make_state(jax.random.PRNGKey(0))


def run_loop(state, key, n, params=PARAMS):
    out = []
    for g in range(n):
        kp, kt = jax.random.split(jax.random.fold_in(key, g))
        p, F = evaluate(state, kp)
        state = TELL(kt, state, F, p, params)
        out.append(state)
    return state, out


def leaves_equal(a, b):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def alive_set(pop):
    return set(np.flatnonzero(np.asarray(pop.alive)).tolist())


# ------------------------------------------------------------------------ init

def test_init_population(state0):
    for name in co.POPULATIONS:
        pop = state0.populations[name]
        assert pop.alive.shape == (SLOTS,)
        assert np.asarray(pop.alive).tolist() == [True] * INITIAL + [False] * (SLOTS - INITIAL)
        seed = pop.best_genome
        first = jax.tree.map(lambda x: x[0], pop.genomes)
        leaves_equal(first, seed)              # the first copy is exact
        for i in range(INITIAL, SLOTS):        # dead slots: seed copies
            leaves_equal(jax.tree.map(lambda x: x[i], pop.genomes), seed)
        assert np.all(np.isnan(pop.fitness)) and np.isnan(pop.best_fitness)
        assert int(pop.best_index) == 0
    fore = state0.populations["fore"]
    differs = [not np.array_equal(fore.genomes.weights[i], fore.genomes.weights[0])
               for i in range(1, INITIAL)]
    assert any(differs)                        # the others are mutated
    assert int(state0.generation) == 0


def test_init_validation():
    seed = modules.seed_leg_genome("fore", LAYOUT)
    vp, sp = variation.gentle_variation_params(), selection.default_selection_params()
    with pytest.raises(ValueError, match="initial_size"):
        co.init_population(jax.random.PRNGKey(0), seed, 4, 5, vp)
    with pytest.raises(ValueError, match="populations"):
        co.init_state({"fore": None})


# ------------------------------------------------------------------------ pairing

def random_alive_state(state, seed):
    """The same state with random alive masks of different sizes and random bests."""
    rng = np.random.default_rng(seed)
    pops = {}
    for name, pop in state.populations.items():
        alive = rng.random(SLOTS) < rng.uniform(0.2, 0.9)
        alive[rng.integers(SLOTS)] = True
        best = rng.choice(np.flatnonzero(alive))
        pops[name] = pop._replace(alive=jnp.asarray(alive), best_index=jnp.asarray(best, jnp.int32))
    return state._replace(populations=pops)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_best_pairing_covers_each_alive_once(state0, seed):
    st = random_alive_state(state0, seed)
    p = jax.tree.map(np.asarray, co.pairing(jax.random.PRNGKey(seed), st, "best"))
    assert p.valid.shape == (3 * SLOTS,) == (co.n_evaluations(st, "best"),)
    for f, name in enumerate(co.POPULATIONS):
        pop = st.populations[name]
        alive = alive_set(pop)
        for q in co.POPULATIONS:          # every index refers to an alive individual
            assert set(getattr(p, q).tolist()) <= alive_set(st.populations[q])
        sel = (p.focus == f) & p.valid
        own = getattr(p, name)[sel]
        assert sorted(own.tolist()) == sorted(alive)       # each alive exactly once
        for q in co.POPULATIONS:
            if q != name:                 # partners: the other populations' bests
                assert np.all(getattr(p, q)[p.focus == f]
                              == int(st.populations[q].best_index))
    assert int(p.valid.sum()) == sum(len(alive_set(st.populations[n])) for n in co.POPULATIONS)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_index_pairing(state0, seed):
    st = random_alive_state(state0, seed)
    p = jax.tree.map(np.asarray, co.pairing(jax.random.PRNGKey(0), st, "index"))
    sizes = {n: len(alive_set(st.populations[n])) for n in co.POPULATIONS}
    n_max = max(sizes.values())
    assert p.valid.shape == (SLOTS,) and int(p.valid.sum()) == n_max
    assert np.all(p.focus == -1)
    for name in co.POPULATIONS:
        idx = getattr(p, name)
        order = sorted(alive_set(st.populations[name]))
        assert set(idx.tolist()) <= set(order)
        # the k-th alive individuals together, cyclic for the smaller populations
        expect = [order[k % sizes[name]] for k in range(SLOTS)]
        assert idx.tolist() == expect
        assert set(idx[p.valid].tolist()) == set(order)   # everyone takes part


def test_random_pairing(state0):
    st = random_alive_state(state0, 3)
    k = 3
    p = jax.tree.map(np.asarray, co.pairing(jax.random.PRNGKey(5), st, f"random-{k}"))
    assert p.valid.shape == (k * 3 * SLOTS,) == (co.n_evaluations(st, "random", k),)
    for f, name in enumerate(co.POPULATIONS):
        for q in co.POPULATIONS:
            assert set(getattr(p, q).tolist()) <= alive_set(st.populations[q])
        own = getattr(p, name)[(p.focus == f) & p.valid]
        vals, counts = np.unique(own, return_counts=True)
        assert set(vals.tolist()) == alive_set(st.populations[name]) and np.all(counts == k)
    # partners vary
    assert len(set(p.hind[p.focus == 0].tolist())) > 1
    p2 = co.pairing(jax.random.PRNGKey(5), st, "random", k=3)
    leaves_equal(p, p2)


def test_pairing_bad_scheme(state0):
    with pytest.raises(ValueError, match="scheme"):
        co.pairing(jax.random.PRNGKey(0), state0, "tournament")


def test_assemble_batch(state0):
    st = random_alive_state(state0, 4)
    p = jax.jit(lambda s, k: co.pairing(k, s, "random-1"))(st, jax.random.PRNGKey(1))
    batch = jax.jit(co.assemble_batch)(st, p)
    assert batch.weights.shape == (3 * SLOTS, ROBOT.capacity, ROBOT.capacity)
    for e in (0, 17, 40):
        parts = [jax.tree.map(lambda x: x[int(getattr(p, n)[e])], st.populations[n].genomes)
                 for n in co.POPULATIONS]
        leaves_equal(jax.tree.map(lambda x: x[e], batch), ASSEMBLE(*parts))
    idx = co.pairing_indices(p)
    assert set(idx) == set(co.POPULATIONS)


# ------------------------------------------------------------------------ fitness

def test_assign_fitness_best_and_index(state0):
    st = random_alive_state(state0, 0)
    p = co.pairing(jax.random.PRNGKey(0), st, "best")
    E = p.valid.shape[0]
    F = jnp.arange(E, dtype=jnp.float32)
    F = F.at[1].set(jnp.nan)
    fit = co.assign_fitness(st, F, p)
    for f, name in enumerate(co.POPULATIONS):
        alive = np.asarray(st.populations[name].alive)
        got = np.asarray(fit[name])
        for i in range(SLOTS):
            e = f * SLOTS + i          # "best" entries: focus population, then slot
            if alive[i] and e != 1:
                assert got[i] == e
            else:                      # dead, or its only evaluation was NaN
                assert got[i] == selection.WORST_FITNESS
    # index: max over cyclic repeats
    p = co.pairing(jax.random.PRNGKey(0), st, "index")
    F = jnp.asarray(np.random.default_rng(0).normal(size=SLOTS), jnp.float32)
    fit = co.assign_fitness(st, F, p)
    for name in co.POPULATIONS:
        idx, valid = np.asarray(getattr(p, name)), np.asarray(p.valid)
        for i in alive_set(st.populations[name]):
            assert fit[name][i] == np.max(np.asarray(F)[(idx == i) & valid])


# ------------------------------------------------------------------------ tell

def test_tell_improves_toy_fitness(state0):
    st, hist = run_loop(state0, jax.random.PRNGKey(1), 20)
    first = [float(hist[0].populations[n].best_fitness) for n in co.POPULATIONS]
    last = [float(st.populations[n].best_fitness) for n in co.POPULATIONS]
    seed_f = 4 * modules.SEED_DRIVE  # toy fitness of the seed team
    assert all(f >= seed_f - 1e-6 for f in first)
    assert all(l > seed_f + 4.0 for l in last), (first, last)
    assert int(st.generation) == 20
    for name in co.POPULATIONS:
        pop = st.populations[name]
        b = int(pop.best_index)
        assert bool(pop.alive[b]) and not np.isnan(pop.fitness[b])
        leaves_equal(jax.tree.map(lambda x: x[b], pop.genomes), pop.best_genome)
        assert float(pop.fitness[b]) == float(pop.best_fitness)
        n_alive = int(pop.alive.sum())
        assert 1 <= n_alive <= SLOTS
        # survivors keep a fitness, offspring are not evaluated yet (NaN)
        assert np.all(np.isnan(np.asarray(pop.fitness)[~np.asarray(pop.alive)]))


def test_tell_deterministic_and_scan_equals_loop(state0):
    key = jax.random.PRNGKey(7)
    n = 4
    a, _ = run_loop(state0, key, n)
    b, _ = run_loop(state0, key, n)
    leaves_equal(a, b)                  # same seed -> same result, bit for bit
    c, _ = run_loop(state0, jax.random.PRNGKey(8), n)
    assert not np.array_equal(np.asarray(a.populations["fore"].genomes.weights),
                              np.asarray(c.populations["fore"].genomes.weights))

    def body(carry, g):
        state, params = carry
        kp, kt = jax.random.split(jax.random.fold_in(key, g))
        p, F = evaluate(state, kp)
        return (co.tell(kt, state, F, p, params), params), None

    # params traced, as in the loop (constants would let XLA fold them differently)
    (s, _), _ = jax.jit(lambda c: jax.lax.scan(body, c, jnp.arange(n)))((state0, PARAMS))
    leaves_equal(s, a)                  # lax.scan == Python loop


def test_no_retrace_when_params_change(state0):
    run_loop(state0, jax.random.PRNGKey(2), 1)
    before = TRACES["tell"]
    other = co.Params(
        {n: jax.tree.map(lambda x: x * 0 if x.dtype == jnp.int32 else x * 0.5, v)
         for n, v in PARAMS.variation.items()},
        {n: v._replace(gamma=jnp.asarray(1.5, jnp.float32),
                       cost_synapse=jnp.asarray(0.1, jnp.float32))
         for n, v in PARAMS.selection.items()})
    st = state0
    st2, _ = run_loop(st, jax.random.PRNGKey(2), 2, other)
    assert TRACES["tell"] == before
    a, _ = run_loop(state0, jax.random.PRNGKey(2), 2)
    assert TRACES["tell"] == before
    la = [np.asarray(x) for x in jax.tree.leaves(a.populations)]
    lb = [np.asarray(x) for x in jax.tree.leaves(st2.populations)]
    assert any(x.shape != y.shape or not np.array_equal(x, y, equal_nan=True)
               for x, y in zip(la, lb))   # the new values did take effect


def test_each_population_its_own_params():
    st = make_state(jax.random.PRNGKey(3), coord_frozen=True)
    seed = st.populations["coord"].best_genome
    st, _ = run_loop(st, jax.random.PRNGKey(4), 5, make_params(coord_frozen=True))
    coord = st.populations["coord"]
    for i in np.flatnonzero(np.asarray(coord.alive)):     # no variation in coord at all
        leaves_equal(jax.tree.map(lambda x: x[i], coord.genomes), seed)
    fore = st.populations["fore"]
    w = np.asarray(fore.genomes.weights)[np.asarray(fore.alive)]
    assert not np.all(w == np.asarray(seed_fore_weights()))


def seed_fore_weights():
    return modules.seed_leg_genome("fore", LAYOUT).weights


def test_population_params():
    """The per-population parameters: legs get the preset with +1 hidden (the
    connector) and their overrides; the CPG keeps its structure and pays no size cost."""
    import numpy as np

    from neuroevo.evolution import coevolution as co, variation

    leg = co.variation_params("fore", max_hidden=3, p_w=0.3, sigma_b=None)
    ref = variation.gentle_variation_params(max_hidden=4, p_w=0.3)
    assert all(np.array_equal(a, b) for a, b in zip(leg, ref))
    coord = co.variation_params("coord", max_hidden=3, coord_weight_limit=0.05)
    assert float(coord.limit_w) == np.float32(0.05) and int(coord.max_hidden) == 0
    assert float(coord.p_insert_neuron) == 0 and float(coord.p_delete_synapse) == 0
    isee = co.variation_params("hind", max_hidden=2, preset="isee")
    assert float(isee.p_w) == np.float32(0.9) and int(isee.max_hidden) == 3
    with pytest.raises(ValueError, match="preset"):
        co.variation_params("fore", 3, preset="wild")
    with pytest.raises(ValueError, match="population"):
        co.variation_params("tail", 3)
    s_leg = co.selection_params("fore", cost_neuron=2.5, gamma=2.0)
    s_coord = co.selection_params("coord", cost_neuron=2.5, gamma=2.0)
    assert float(s_leg.cost_neuron) == 2.5 and float(s_coord.cost_neuron) == 0.0
    assert float(s_coord.cost_synapse) == 0.0 and float(s_coord.gamma) == 2.0
