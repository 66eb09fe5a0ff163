"""The island-model generation program (neuroevo.evolution.generation) against hand-built cases.

A fake rollout (fitness = a function of the network plus a key-dependent noise) makes
every expectation computable by hand; the real physics is covered by test_engine."""
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neuroevo.evolution import coevolution, generation, migration, selection, variation
from neuroevo.simulation import modules, rollout
from neuroevo.simulation import randomization as R

LAYOUT = modules.LegLayout(max_hidden=2)


def _seeds():
    return modules.seed_genomes(LAYOUT, 2.2, 125.0, 1.05)


@functools.lru_cache(maxsize=None)
def _state(islands=2, slots=6, memory=4.0, **sel):
    seeds = _seeds()
    var = {n: variation.gentle_variation_params() for n in coevolution.POPULATIONS}
    var["coord"] = var["coord"]._replace(max_hidden=jnp.asarray(0, jnp.int32))
    for n in ("fore", "hind"):
        var[n] = var[n]._replace(max_hidden=jnp.asarray(3, jnp.int32))
    sp = {n: selection.default_selection_params(memory=memory, mean_size=3.0, **sel)
          for n in coevolution.POPULATIONS}
    evo = generation.init_islands(jax.random.PRNGKey(3), seeds, islands, slots, 4, var)
    params = generation.island_params(coevolution.Params(var, sp), islands)
    return generation.init_run_state(evo, params, seeds, 0.05)


_prepare = jax.jit(generation.prepare, static_argnums=2)


def fake_rollout(noise=1.0):
    """fitness = 100 * sum of the network's biases + noise * U(key), rounded to 1/64 so
    that the value does not depend on how XLA fuses the sum; traceable."""
    def fn(genomes, keys, alpha, randomization=None, slot_mask=None):
        base = jnp.round(6400.0 * jnp.sum(genomes.bias, axis=-1)) / 64.0
        u = jax.vmap(lambda k: jax.random.uniform(k))(keys)
        f = base + jnp.round(64.0 * noise * u) / 64.0
        n = f.shape[0]
        return rollout.RolloutResult(
            fitness=f, sum_x2=f, direction_changes=jnp.zeros(n, jnp.int32),
            distance=f / 1000.0, fallen=jnp.zeros(n, bool), valid=jnp.ones(n, bool),
            ticks=jnp.ones(n, jnp.int32))
    return fn


# --------------------------------------------------------------------------- running mean

def test_running_fitness_hand_computed():
    st = _state(islands=1)
    pop = jax.tree.map(lambda x: x[0], st.evo.populations["fore"])
    P = pop.alive.shape[0]
    alive = jnp.arange(P) < 4
    prev = jnp.array([10.0, 10.0, jnp.nan, 10.0, 0, 0], jnp.float32)
    n = jnp.array([2, 5, 0, 1, 0, 0], jnp.int32)
    pop = pop._replace(alive=alive, fitness=prev, evaluations=n)
    new = jnp.array([4.0, 4.0, 7.0, selection.WORST_FITNESS, 1.0, 1.0], jnp.float32)
    f, c = coevolution.running_fitness(pop, new, st.params.selection["fore"].memory[0])
    # n=2: mean of three draws, 10 + (4 - 10)/3; n=5 with memory 4: weight 1/4
    np.testing.assert_allclose(np.asarray(f[:2]), [8.0, 8.5], rtol=1e-6)
    assert float(f[2]) == 7.0 and int(c[2]) == 1            # new offspring: its own draw
    assert f[3] == np.float32(selection.WORST_FITNESS) and int(c[3]) == 0   # diverged now
    np.testing.assert_array_equal(np.asarray(c[:2]), [3, 6])
    assert int(c[4]) == 0 and int(c[5]) == 0                 # dead slots


def test_memory_one_is_the_last_draw_bit_for_bit():
    st = _state(islands=1, memory=1.0)
    pop = jax.tree.map(lambda x: x[0], st.evo.populations["hind"])
    pop = pop._replace(fitness=jnp.full_like(pop.fitness, 3.3),
                       evaluations=jnp.full_like(pop.evaluations, 7))
    new = jnp.linspace(-2.0, 5.0, pop.alive.shape[0]).astype(jnp.float32)
    f, _ = coevolution.running_fitness(pop, new, st.params.selection["hind"].memory[0])
    np.testing.assert_array_equal(np.asarray(f), np.asarray(new))


# --------------------------------------------------------------------------- rows

def test_rows_common_starts_and_fresh_confirmation_keys():
    st = _state(islands=2)
    plan = generation.Plan(islands=2, starts=3, confirm_starts=4, seed=1)
    rows = _prepare(st, jnp.asarray(5), plan)
    E = rows.pairing.valid.shape[1]
    T = 2 * E
    keys = np.asarray(rows.keys)
    assert keys.shape[0] == generation.n_rows(st.evo, plan) == T * 3 + 4
    starts = keys[:T * 3].reshape(T, 3, 2)
    assert (starts == starts[:1]).all()                      # same K starts for every team
    assert len({tuple(k) for k in starts[0]}) == 3           # K different starts
    conf = {tuple(k) for k in keys[T * 3:]}
    assert len(conf) == 4 and not conf & {tuple(k) for k in starts[0]}
    # no candidate yet: the confirmation rows do not count
    assert not np.asarray(rows.mask[T * 3:]).any()
    # another generation: other starts
    other = np.asarray(_prepare(st, jnp.asarray(6), plan).keys[0])
    assert not (other == keys[0]).all()


def test_padding_to_the_mesh():
    st = _state(islands=1)
    plan = generation.Plan(islands=1, starts=1, confirm_starts=3, pad_multiple=8)
    rows = _prepare(st, jnp.asarray(0), plan)
    assert rows.mask.shape[0] % 8 == 0 and rows.mask.shape[0] == generation.n_rows(st.evo, plan)


# --------------------------------------------------------------------------- finish

def test_team_fitness_is_the_mean_over_starts_and_worst_if_any_diverged():
    f = jnp.array([[0.0, 1.0], [2.0, 3.0], [4.0, 5.0]], jnp.float32)
    ok = jnp.array([[True, True], [True, False], [True, True]])
    m, sd, good = generation.team_fitness(f, ok)
    np.testing.assert_array_equal(np.asarray(m), np.float32([0.5, rollout.WORST_FITNESS, 4.5]))
    np.testing.assert_allclose(np.asarray(sd), [0.5, 0.0, 0.5])
    np.testing.assert_array_equal(np.asarray(good), [True, False, True])


@pytest.mark.parametrize("objective,k,q", [("mean", 1.0, 0.25), ("mean-std", 1.0, 0.25),
                                           ("mean-std", 2.5, 0.25), ("quantile", 1.0, 0.25),
                                           ("quantile", 1.0, 0.0), ("quantile", 1.0, 0.5)])
def test_team_fitness_objectives_match_numpy(objective, k, q):
    """Hand cases of 4 starts: the objective over the starts as numpy computes it (mean,
    mean - k * population std, numpy's linear quantile); worst where a start failed."""
    f = np.array([[10.0, 20.0, 30.0, 40.0], [5.0, 5.0, 5.0, 5.0], [-3.0, 7.0, 1.0, 100.0],
                  [1.0, 2.0, 3.0, 4.0]], np.float32)
    ok = np.ones_like(f, bool)
    ok[3, 2] = False
    v, sd, good = generation.team_fitness(jnp.asarray(f), jnp.asarray(ok), objective, k, q)
    want = {"mean": f.mean(1), "mean-std": f.mean(1) - k * f.std(1),
            "quantile": np.quantile(f, q, axis=1)}[objective]
    want[3] = rollout.WORST_FITNESS
    np.testing.assert_allclose(np.asarray(v), want, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(sd)[:3], f.std(1)[:3], rtol=1e-6)
    assert np.asarray(good).tolist() == [True, True, True, False]
    # the plan's objective reaches finish's team fitness: a lone start is its own value
    if objective == "quantile" and q == 0.0:
        np.testing.assert_array_equal(np.asarray(v)[:3], f.min(1)[:3])
    with pytest.raises(ValueError, match="objective"):
        generation.team_fitness(jnp.asarray(f), jnp.asarray(ok), "median")


def test_finish_uses_the_plan_objective():
    """The same rollout results give the generation's best team by the plan's objective:
    finish's candidate fitness is team_fitness of that team's starts."""
    st = _state(islands=1)
    best = {}
    for objective in ("mean", "quantile"):
        plan = generation.Plan(islands=1, starts=3, confirm_starts=2, objective=objective,
                              objective_q=0.0)
        fn = generation.make_host_generation(plan, fake_rollout(noise=1.0))
        _, m = fn(st, 0)
        best[objective] = m["best_fitness"]
    # every team meets the same 3 starts (common random numbers): the same team is best
    # by both, and its values differ by mean(noise) - min(noise) of those starts
    k_eval = generation._keys(plan, 0)[1]
    u = np.array([float(jax.random.uniform(k)) for k in jax.random.split(k_eval, 3)])
    u = np.round(64.0 * u) / 64.0
    np.testing.assert_allclose(best["mean"] - best["quantile"], u.mean() - u.min(), atol=1e-3)


def test_best_record_changes_only_on_a_confirmed_improvement():
    st = _state(islands=1)
    plan = generation.Plan(islands=1, starts=2, confirm_starts=3)
    fn = generation.make_host_generation(plan, fake_rollout(noise=0.0))
    st1, m0 = fn(st, 0)
    # generation 0 proposes a candidate; nothing is confirmed yet
    assert int(st1.candidate.generation) == 0
    assert int(st1.best.generation) == -1 and st1.best.fitness == np.float32(rollout.WORST_FITNESS)
    st2, m1 = fn(st1, 1)
    # generation 1 confirms it: without noise the confirmed value is its estimate
    assert int(st2.best.generation) == 0
    np.testing.assert_allclose(float(st2.best.fitness), float(st1.candidate.fitness), rtol=1e-6)
    assert float(m1["confirmed_fitness"]) == pytest.approx(float(st1.candidate.fitness), rel=1e-6)
    # a candidate whose confirmation is worse than the record does not replace it
    worse = st2._replace(candidate=st2.candidate._replace(
        fore=jax.tree.map(lambda x: x, st2.candidate.fore)._replace(
            bias=st2.candidate.fore.bias - 5.0),
        generation=jnp.asarray(1, jnp.int32)))
    st3, m2 = fn(worse, 2)
    assert int(st3.best.generation) == 0
    assert float(st3.best.fitness) == float(st2.best.fitness)
    assert float(m2["confirmed_fitness"]) < float(st2.best.fitness)


def test_widening_schedule_narrows_the_ranges_and_the_record_follows_the_candidates():
    """With ``widen_generations`` W, generation g's rollout gets the ranges narrowed by
    g / W (``randomization.scheduled``) and, while the confirmations run at narrowed
    ranges, a worse confirmed candidate replaces the record; from W on, the plain rule."""
    seen = []
    base_fn = fake_rollout(noise=0.0)

    def recording(genomes, keys, alpha, randomization=None, slot_mask=None):
        seen.append(np.asarray(randomization.torque))
        return base_fn(genomes, keys, alpha, randomization, slot_mask)

    ranges = R.as_arrays(R.Ranges(torque=(0.8, 1.2)))
    st = _state(islands=1)
    plan = generation.Plan(islands=1, starts=2, confirm_starts=3, widen_generations=4)
    fn = generation.make_host_generation(plan, recording)
    st1, _ = fn(st, 0, ranges)
    st2, _ = fn(st1, 1, ranges)
    worse = st2._replace(candidate=st2.candidate._replace(
        fore=st2.candidate.fore._replace(bias=st2.candidate.fore.bias - 5.0),
        generation=jnp.asarray(1, jnp.int32)))
    st3, m = fn(worse, 2, ranges)
    assert float(m["confirmed_fitness"]) < float(st2.best.fitness)
    assert int(st3.best.generation) == 1          # taken although worse: widening
    late = worse._replace(candidate=worse.candidate._replace(
        generation=jnp.asarray(3, jnp.int32)))
    st4, _ = fn(late, 4, ranges)                  # confirmed at full ranges: plain rule
    assert int(st4.best.generation) == 0
    np.testing.assert_allclose(np.stack(seen), [[1.0, 1.0], [0.95, 1.05], [0.9, 1.1],
                                                [0.8, 1.2]], rtol=1e-6)


def test_noisy_lucky_draw_is_not_kept():
    """With noise, the kept value is the confirmed mean, never above what fresh starts
    give: the generation's max over teams (the estimate) is optimistic, the record not."""
    st = _state(islands=1)
    plan = generation.Plan(islands=1, starts=1, confirm_starts=16)
    fn = generation.make_host_generation(plan, fake_rollout(noise=50.0))
    s = st
    for g in range(3):
        s, m = fn(s, g)
    assert int(s.best.generation) >= 0
    # the record is the mean over 16 fresh starts of ITS network: base + 50 * mean(U),
    # i.e. base + 25 +- 3.6 (one sigma), with the spread of the draws (50 / sqrt(12))
    b = s.best
    base = float(jnp.round(6400.0 * jnp.sum(modules.assemble(b.fore, b.hind, b.coord).bias)) / 64.0)
    assert 10.0 < float(b.fitness) - base < 40.0
    assert 8.0 < float(b.spread) < 22.0


# --------------------------------------------------------------------------- migration

def test_ring_migration_moves_each_islands_best_to_the_next():
    st = _state(islands=3)
    evo = st.evo
    pops = dict(evo.populations)
    for n in coevolution.POPULATIONS:
        p = pops[n]
        # mark each island's best genome by a distinct bias
        bg = p.best_genome._replace(bias=p.best_genome.bias.at[:, 0].set(
            jnp.array([11.0, 22.0, 33.0])))
        pops[n] = p._replace(best_genome=bg)
    moved = migration.migrate(evo._replace(populations=pops))
    for n in coevolution.POPULATIONS:
        p0, p1 = pops[n], moved.populations[n]
        for i, src in enumerate([33.0, 11.0, 22.0]):        # island i gets island i-1's
            alive0 = np.asarray(p0.alive[i])
            t = int(np.argmax(~alive0)) if not alive0.all() else alive0.shape[0] - 1
            assert float(p1.genomes.bias[i, t, 0]) == src
            assert bool(p1.alive[i, t]) and int(p1.evaluations[i, t]) == 0
            assert np.isnan(float(p1.fitness[i, t]))
            # nothing else changed
            others = np.arange(alive0.shape[0]) != t
            np.testing.assert_array_equal(np.asarray(p1.genomes.bias[i])[others],
                                          np.asarray(p0.genomes.bias[i])[others])


# --------------------------------------------------------------------------- programs

def test_device_program_equals_host_path_and_scan_equals_loop():
    st = _state(islands=2)
    plan = generation.Plan(islands=2, starts=2, confirm_starts=2, migrate_every=2, seed=4)
    roll = fake_rollout(noise=3.0)
    dev = generation.make_generation(plan, roll)
    host = generation.make_host_generation(plan, roll)
    many = generation.make_generation(plan, roll, scan=3)
    a, b = st, st
    ms = []
    for g in range(3):
        a, _ = dev(a, jnp.asarray(g, jnp.int32))
        b, m = host(b, g)
        ms.append(m)
    c, mc = many(st, jnp.asarray(0, jnp.int32))
    for x, y, z in zip(jax.tree.leaves(a), jax.tree.leaves(b), jax.tree.leaves(c)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        np.testing.assert_array_equal(np.asarray(x), np.asarray(z))
    np.testing.assert_array_equal(np.asarray(mc["best_fitness"]),
                                  np.asarray([float(m["best_fitness"]) for m in ms]))
    assert bool(mc["migrated"][1]) and not bool(mc["migrated"][0])


def test_settings_change_params_without_recompiling(tmp_path):
    """settings.yaml's values reach the generation program as traced arguments: other
    variation / selection values and alpha give another result and no new compilation."""
    from neuroevo.evolution import settings
    st = _state(islands=2)
    plan = generation.Plan(islands=2, starts=2, confirm_starts=2, seed=4)
    dev = generation.make_generation(plan, fake_rollout(noise=3.0))
    a, _ = dev(st, jnp.asarray(0, jnp.int32))
    n = dev._cache_size()
    p = tmp_path / "settings.yaml"
    p.write_text("alpha: 2.5\nfore.sigma_w: 0.7\np_w: 0.9\ncost_synapse: 0.25\n")
    params, alpha = settings.apply_settings(st.params, st.alpha,
                                            settings.parse_settings(p, coevolution.POPULATIONS))
    assert float(params.variation["fore"].sigma_w[1]) == np.float32(0.7)
    assert float(params.selection["coord"].cost_synapse[0]) == 0.25
    assert float(params.variation["hind"].sigma_w[0]) == float(st.params.variation["hind"].sigma_w[0])
    b, _ = dev(st._replace(params=params, alpha=alpha), jnp.asarray(0, jnp.int32))
    assert dev._cache_size() == n
    assert not np.array_equal(np.asarray(a.evo.populations["fore"].genomes.weights),
                              np.asarray(b.evo.populations["fore"].genomes.weights))
    assert float(b.alpha) == 2.5 and b.params is not None


def test_population_mean_climbs_on_a_learnable_fake_task():
    """ENS3 + K starts + memory on a task whose fitness is the networks' bias sum plus
    noise: the population mean must rise (the algorithm climbs, not only its max)."""
    st = _state(islands=2, slots=12, memory=4.0, gamma=2.0)
    plan = generation.Plan(islands=2, starts=2, confirm_starts=2, migrate_every=5)
    fn = generation.make_generation(plan, fake_rollout(noise=20.0))
    means = []
    s = st
    for g in range(30):
        s, m = fn(s, jnp.asarray(g, jnp.int32))
        means.append(float(m["mean_fitness"]))
    assert np.mean(means[-3:]) > np.mean(means[:3]) + 10.0
