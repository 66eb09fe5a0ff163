"""The C MuJoCo population rollout (neuroevo.simulation.backends.cmujoco) against the MJX rollout.

Population: 8 assembled robot networks: the seed (seed legs + coordination genome), a
mild bias mutant, two posture mutants that fall (after 86 and 104 ticks), a mild and a
strong weight mutant, one random dense network, and one network whose huge weights
overflow to NaN set points; flat scene, init_noise 0.02 rad, 150 ticks (1.2 s), one
reset key per individual (``common_random_numbers=False``, so the per-world reset noise
of both backends must agree).

MEASURED MJX-vs-C differences (jax 0.10.2 CPU float32 MJX vs C MuJoCo 4.0.1 float64,
this population, 150 ticks, eq. 2 as of rollout.py baa79d7: set-point direction changes
over the whole episode, x summed only until the fall; validity, falls and fall ticks
identical for all 8):

* the 6 ordinary controllers (indices SMOOTH: 31 .. 379 direction changes, 2 fallers):
  |dF| <= 7.6e-6 (|F| 15 .. 190), |d sum_x2| <= 6.7e-6 m^2, |d distance| <= 2.3e-6 m,
  direction changes identical, same ranking. Tolerances (>= 20x): FITNESS_ATOL =
  SUM_X2_ATOL = 5e-4, DISTANCE_ATOL = 5e-5 m, direction changes equal, ranking equal.
* the random dense network (index CHAOTIC; N(0, 1) weights, a chaotic recurrent net)
  amplifies the float32 (MJX) / float64 (C) rounding difference exponentially, like any
  chaotic system: |dF| = 13.4 (2.0 %), direction changes 1335 vs 1362, distances 7.6 vs
  2.3 cm. Only validity, falls, fall ticks and F and c to CHAOTIC_RTOL = 15 % are
  asserted.
* the NaN network: WORST_FITNESS, valid False, after 1 tick, in both.

Longer episodes drift further apart (contacts and such networks are chaotic): over 750
ticks (6 s, 16 individuals of seed + weight/bias mutants, 3 keys each on the flat and the
obstacle scene) we measured |dF| <= 1.22 (<= 0.13 % relative; up to 2 direction changes
near the 1e-3 rad dead band, alpha each), |d sum_x2| <= 0.22, |d distance| <= 4.7 mm,
still identical falls, fall ticks and ranking.
These numbers are for the C backend with ``controller="jax"``: MJX and the C backend then
run the bit-identical jitted JAX network tick, so the physics is the only difference.
The default ``controller="numpy"`` adds float32 rounding of the network (libm vs XLA
tanh, matmul summation order): against MJX (and against the JAX tick) the same tiers
hold with a looser distance tolerance NUMPY_TICK_DISTANCE_ATOL (measured vs MJX: ordinary
controllers |dF| <= 7.6e-6, |d distance| <= 6.1e-5 m; the chaotic one |dF| = 4.0).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neuroevo.core import network
from neuroevo.simulation import backends, modules, rollout
from neuroevo.simulation.backends import cmujoco
from neuroevo.simulation.envs import ers7

P = 8
T = 150
ALPHA = 0.5
MAX_HIDDEN = 3
#: MJX vs C tolerances (see the module docstring for what was measured).
FITNESS_ATOL = 5e-4
SUM_X2_ATOL = 5e-4
DISTANCE_ATOL = 5e-5
CHAOTIC_RTOL = 0.15
#: The default numpy network tick (vs the JAX tick, and vs MJX): measured |d distance| <=
#: 6.1e-5 m (the strong weight mutant amplifies libm-vs-XLA tanh rounding), |dF| <= 7.6e-6.
NUMPY_TICK_DISTANCE_ATOL = 5e-4
SMOOTH = [0, 1, 2, 3, 4, 5]  # seed, bias mutant, 2 fallers, weight mutants s = 0.3, 1.0
CHAOTIC = [6]                # random dense network
NAN_INDEX = P - 1           # the genome whose set points become NaN


def _population():
    leg = modules.LegLayout(max_hidden=MAX_HIDDEN)
    layout = modules.RobotLayout(leg)
    base = modules.assemble(network.as_jax(modules.seed_leg_genome("fore", leg)),
                            network.as_jax(modules.seed_leg_genome("hind", leg)),
                            network.as_jax(modules.coordination_genome(2.2, 125.0, 1.05)))
    rng = np.random.default_rng(7)
    w0, m0 = np.asarray(base.weights), np.asarray(base.syn_mask)
    b0, alive = np.asarray(base.bias), np.asarray(base.alive)
    gs = [base]
    # a mild bias mutant (posture)
    gs.append(base._replace(bias=jnp.asarray(b0 + rng.normal(size=b0.shape) * 0.2 * alive,
                                             jnp.float32)))
    # two posture mutants that fall (output biases ~ N(0, 2.5^2); these seeds fall)
    out = np.asarray(layout.output_index)
    for seed in (109, 111):
        b = b0.copy()
        b[out] += np.random.default_rng(seed).normal(size=12) * 2.5
        gs.append(base._replace(bias=jnp.asarray(b, jnp.float32)))
    # weight mutants: mild, strong
    for s in (0.3, 1.0):
        gs.append(base._replace(weights=jnp.asarray(w0 + rng.normal(size=w0.shape) * s * m0,
                                                    jnp.float32)))
    # a random dense network between all alive non-input neurons (+ the inputs as sources)
    n = w0.shape[0]
    is_in = np.asarray(base.role) == network.INPUT
    dense = alive[:, None] & alive[None, :] & ~is_in[:, None]
    gs.append(base._replace(weights=jnp.asarray(np.where(dense, rng.normal(size=(n, n)), 0),
                                                jnp.float32),
                            syn_mask=jnp.asarray(dense)))
    # huge weights of both signs: inf - inf = NaN activations -> NaN set points
    huge = np.where(dense, np.sign(rng.normal(size=(n, n))) * 3e38, 0).astype(np.float32)
    gs.append(base._replace(weights=jnp.asarray(huge), syn_mask=jnp.asarray(dense),
                            bias=jnp.asarray(np.where(alive, 1.0, 0.0), jnp.float32)))
    assert len(gs) == P
    return network.stack(gs), layout


@pytest.fixture(scope="module")
def setup():
    env = ers7.ERS7Env(scene="ers7_scene.xml", init_noise=0.02)
    genomes, layout = _population()
    spec = rollout.make_spec(layout, ers7.default_io())
    key = jax.random.PRNGKey(11)
    return env, spec, genomes, key


@pytest.fixture(scope="module")
def c_fn(setup):
    env, spec, _, _ = setup
    """The C backend with the jitted JAX network tick: the MJX rollout's own eq. 1 code, so
    physics is the only difference to MJX."""
    return cmujoco.make_rollout_cmujoco(env, spec, T, common_random_numbers=False,
                                        controller="jax")


@pytest.fixture(scope="module")
def c_result(setup, c_fn):
    _, _, genomes, key = setup
    return jax.tree.map(np.asarray, c_fn(genomes, key, ALPHA))


@pytest.fixture(scope="module")
def c_numpy_result(setup):
    """The C backend as configured by default (numpy network tick)."""
    env, spec, genomes, key = setup
    fn = cmujoco.make_rollout_cmujoco(env, spec, T, common_random_numbers=False)
    assert fn.controller == "numpy"
    return jax.tree.map(np.asarray, fn(genomes, key, ALPHA))


@pytest.fixture(scope="module")
def mjx_fn(setup):
    env, spec, _, _ = setup
    return rollout.make_rollout(env, spec, T, common_random_numbers=False)


@pytest.fixture(scope="module")
def mjx_result(setup, mjx_fn):
    _, _, genomes, key = setup
    return jax.tree.map(np.asarray, mjx_fn(genomes, key, ALPHA))


def _no_nan(res):
    for name, v in res._asdict().items():
        v = np.asarray(v)
        if v.dtype.kind == "f":
            assert np.isfinite(v).all(), f"{name} has non-finite values: {v}"


def _equal(a, b):
    for name in a._fields:
        np.testing.assert_array_equal(np.asarray(getattr(a, name)),
                                      np.asarray(getattr(b, name)), err_msg=name)


# ------------------------------------------------------------------ MJX vs C MuJoCo
POSE_FIELDS = ("end_pose", "mark_pose")


def test_result_types_match_mjx(c_result, mjx_result):
    for name in rollout.RolloutResult._fields:
        c, m = getattr(c_result, name), getattr(mjx_result, name)
        assert c.shape == m.shape == ((P, 3) if name in POSE_FIELDS else (P,)), name
        if name in POSE_FIELDS:   # each backend's own precision
            assert (c.dtype, m.dtype) == (np.float64, np.float32), name
        else:
            assert c.dtype == m.dtype, (name, c.dtype, m.dtype)


def test_poses_match_mjx(c_result, mjx_result):
    """End pose (x, y, heading) and the reset pose (mark 0) agree like the distances."""
    s, c, m = SMOOTH, c_result, mjx_result
    np.testing.assert_allclose(c.end_pose[s, :2], m.end_pose[s, :2], rtol=0,
                               atol=DISTANCE_ATOL)
    np.testing.assert_allclose(c.mark_pose, m.mark_pose, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(c.mark_distance, 0.0)
    # end x - reset x is the distance (float rounding)
    np.testing.assert_allclose(c_result.end_pose[s, 0] - c_result.mark_pose[s, 0],
                               c_result.distance[s], rtol=0, atol=1e-6)


@pytest.mark.parametrize("backend", ["cmujoco", pytest.param("mjx", marks=pytest.mark.slow)])
def test_mark_is_the_prefix_rollout(setup, backend):
    """``mark_tick = k``: mark_distance / mark_pose equal the distance / end pose of a
    rollout of k ticks (the same trajectory prefix), bit for bit."""
    env, spec, genomes, key = setup
    g = jax.tree.map(lambda x: x[:4], genomes)
    k = T // 2
    full = backends.make_population_rollout(backend, env, spec, T, mark_tick=k,
                                            common_random_numbers=False)(g, key, ALPHA)
    short = backends.make_population_rollout(backend, env, spec, k,
                                             common_random_numbers=False)(g, key, ALPHA)
    np.testing.assert_array_equal(np.asarray(full.mark_distance), np.asarray(short.distance))
    np.testing.assert_array_equal(np.asarray(full.mark_pose), np.asarray(short.end_pose))
    assert np.all(np.asarray(full.mark_distance) != np.asarray(full.distance))


def _assert_close(c, m, distance_atol=DISTANCE_ATOL):
    """The tiered tolerances of the module docstring (c, m: two RolloutResults)."""
    _no_nan(c)
    np.testing.assert_array_equal(c.valid, m.valid)
    np.testing.assert_array_equal(c.fallen, m.fallen)
    np.testing.assert_array_equal(c.ticks, m.ticks)
    s, k = SMOOTH, CHAOTIC
    np.testing.assert_array_equal(c.direction_changes[s], m.direction_changes[s])
    np.testing.assert_allclose(c.fitness[s], m.fitness[s], rtol=0, atol=FITNESS_ATOL)
    np.testing.assert_allclose(c.sum_x2[s], m.sum_x2[s], rtol=0, atol=SUM_X2_ATOL)
    np.testing.assert_allclose(c.distance[s], m.distance[s], rtol=0, atol=distance_atol)
    np.testing.assert_allclose(c.fitness[k], m.fitness[k], rtol=CHAOTIC_RTOL)
    np.testing.assert_allclose(c.direction_changes[k], m.direction_changes[k],
                               rtol=CHAOTIC_RTOL)
    np.testing.assert_array_equal(c.fitness[NAN_INDEX], m.fitness[NAN_INDEX])


def test_fitness_matches_mjx(c_result, mjx_result):
    _assert_close(c_result, mjx_result)


def test_default_numpy_tick_matches_mjx(c_numpy_result, mjx_result):
    _assert_close(c_numpy_result, mjx_result, distance_atol=NUMPY_TICK_DISTANCE_ATOL)


@pytest.mark.parametrize("which", ["jax_tick", "numpy_tick"])
def test_ranking_matches_mjx(c_result, c_numpy_result, mjx_result, which):
    """Same ranking of the non-chaotic individuals (SMOOTH and the NaN network)."""
    c = c_result if which == "jax_tick" else c_numpy_result
    idx = np.array(SMOOTH + [NAN_INDEX])
    np.testing.assert_array_equal(np.argsort(-c.fitness[idx], kind="stable"),
                                  np.argsort(-mjx_result.fitness[idx], kind="stable"))


def test_population_is_informative(c_result):
    """The comparison means something: walkers and fallers, NaN genome caught."""
    ok = np.arange(P) != NAN_INDEX
    assert c_result.valid[ok].all()
    assert not c_result.valid[NAN_INDEX]
    assert c_result.fitness[NAN_INDEX] == rollout.WORST_FITNESS
    assert c_result.distance[NAN_INDEX] == 0.0
    assert c_result.fallen[ok].any() and not c_result.fallen[ok].all()
    assert (c_result.fitness[ok] > rollout.WORST_FITNESS).all()
    assert len(np.unique(c_result.fitness[ok])) == ok.sum()


# ------------------------------------------------------------------ per-row reset keys
def test_population_keys():
    key = jax.random.PRNGKey(3)
    np.testing.assert_array_equal(rollout.population_keys(key, 4, True),
                                  np.broadcast_to(np.asarray(key), (4, 2)))
    np.testing.assert_array_equal(rollout.population_keys(key, 4, False),
                                  jax.random.split(key, 4))
    rows = jax.random.split(key, 4)
    for crn in (True, False):
        np.testing.assert_array_equal(rollout.population_keys(rows, 4, crn), rows)
    with pytest.raises(ValueError, match="3 keys for a population of 4"):
        rollout.population_keys(rows[:3], 4)
    with pytest.raises(ValueError, match="per-row keys"):
        rollout.population_keys(jnp.zeros((4, 3), jnp.uint32), 4)


def test_per_row_keys_reproduce_single_key(setup, c_fn, c_result, mjx_fn, mjx_result):
    """Per-row keys equal to what one key expands to give bit-identical results (both
    backends): split keys for common_random_numbers=False, the broadcast key for True."""
    env, spec, genomes, key = setup
    rows = jax.random.split(key, P)
    _equal(jax.tree.map(np.asarray, c_fn(genomes, rows, ALPHA)), c_result)
    _equal(jax.tree.map(np.asarray, mjx_fn(genomes, rows, ALPHA)), mjx_result)
    assert mjx_fn.jitted._cache_size() == 1      # one program for both key forms
    crn = cmujoco.make_rollout_cmujoco(env, spec, 40)
    _equal(jax.tree.map(np.asarray, crn(genomes, key, ALPHA)),
           jax.tree.map(np.asarray, crn(genomes, jnp.broadcast_to(key, (P, 2)), ALPHA)))


def test_per_row_keys_same_key_same_result(setup):
    """Two rows with the same genome and key are identical; the same genome with another
    key differs (the key reaches the reset noise)."""
    env, spec, genomes, key = setup
    same = jax.tree.map(lambda x: jnp.broadcast_to(x[0], (4,) + x.shape[1:]), genomes)
    k = jax.random.split(jax.random.PRNGKey(5), 3)
    rows = jnp.stack([k[0], k[1], k[0], k[2]])
    fn = cmujoco.make_rollout_cmujoco(env, spec, 40)   # crn=True is overridden by rows
    r = jax.tree.map(np.asarray, fn(same, rows, ALPHA))
    for name in r._fields:
        np.testing.assert_array_equal(getattr(r, name)[0], getattr(r, name)[2], name)
    assert np.unique(r.distance[[0, 1, 3]]).size == 3


def test_per_row_keys_mjx_matches_c(setup, c_fn, mjx_fn):
    """MJX and C agree for arbitrary per-row keys (not a split of one key; one repeated)."""
    _, _, genomes, _ = setup
    rows = jnp.stack([jax.random.fold_in(jax.random.PRNGKey(99), i % 5) for i in range(P)])
    c = jax.tree.map(np.asarray, c_fn(genomes, rows, ALPHA))
    m = jax.tree.map(np.asarray, mjx_fn(genomes, rows, ALPHA))
    _assert_close(c, m)


# ------------------------------------------------------------------ C backend alone
def test_deterministic(setup, c_fn, c_result):
    _, _, genomes, key = setup
    _equal(jax.tree.map(np.asarray, c_fn(genomes, key, ALPHA)), c_result)


def test_thread_count_and_numpy_controller(setup, c_result, c_numpy_result):
    """1 thread gives bit-identical results; the numpy network tick agrees to float32."""
    env, spec, genomes, key = setup
    one = cmujoco.make_rollout_cmujoco(env, spec, T, common_random_numbers=False, nthread=1,
                                       controller="jax")
    _equal(jax.tree.map(np.asarray, one(genomes, key, ALPHA)), c_result)
    _assert_close(c_numpy_result, c_result, distance_atol=NUMPY_TICK_DISTANCE_ATOL)


def test_mask_done_changes_nothing_here(setup, c_result):
    """Not stepping fallen worlds gives the same results (no post-fall divergence)."""
    env, spec, genomes, key = setup
    full = cmujoco.make_rollout_cmujoco(env, spec, T, common_random_numbers=False,
                                        mask_done=False, controller="jax")
    _equal(jax.tree.map(np.asarray, full(genomes, key, ALPHA)), c_result)


def test_common_random_numbers(setup):
    """One reset key for all: identical genomes give identical results; others differ."""
    env, spec, genomes, key = setup
    same = jax.tree.map(lambda x: jnp.broadcast_to(x[0], (4,) + x.shape[1:]), genomes)
    fn = cmujoco.make_rollout_cmujoco(env, spec, 40)
    r = jax.tree.map(np.asarray, fn(same, key, ALPHA))
    assert np.unique(r.fitness).size == 1 and np.unique(r.distance).size == 1
    fn2 = cmujoco.make_rollout_cmujoco(env, spec, 40, common_random_numbers=False)
    r2 = jax.tree.map(np.asarray, fn2(same, key, ALPHA))
    assert np.unique(r2.distance).size == 4
    q = np.asarray(fn2._initial_joints(key, 4))
    keys = jax.random.split(key, 4)
    noise = np.stack([np.asarray(jax.random.uniform(k, (12,), jnp.float32, -0.02, 0.02))
                      for k in keys])
    np.testing.assert_array_equal(q, np.clip(env.home_qpos[env.qpos_adr] + noise,
                                             env.jnt_range[:, 0], env.jnt_range[:, 1]))


@pytest.mark.parametrize("mask_done", [True, False])
def test_nonfinite_world_gets_worst_fitness(setup, c_fn, c_result, mask_done):
    """A world whose state turns non-finite (NaN qvel: C MuJoCo resets it and warns) or
    whose |qvel| exceeds the env's 1e4 bound is invalid: WORST_FITNESS, distance 0, no NaN;
    the other worlds are untouched."""
    env, spec, genomes, key = setup
    fn = c_fn if mask_done else cmujoco.make_rollout_cmujoco(
        env, spec, T, common_random_numbers=False, mask_done=False, controller="jax")

    def corrupt(t, w):
        if t == 20:
            w.qvel[0, :] = np.nan
            w.qvel[4, 8] = 2.0e4
            w.qpos[5, 0] = np.inf

    r = jax.tree.map(np.asarray, fn(genomes, key, ALPHA, _hook=corrupt))
    _no_nan(r)
    bad = np.zeros(P, bool)
    bad[[0, 4, 5, NAN_INDEX]] = True
    assert not r.valid[bad].any() and r.valid[~bad].all()
    assert (r.fitness[bad] == rollout.WORST_FITNESS).all()
    assert (r.distance[bad] == 0).all() and (r.sum_x2[bad] == 0).all()
    assert (r.ticks[[0, 4, 5]] == np.minimum(20, c_result.ticks[[0, 4, 5]])).all()
    for name in r._fields:
        np.testing.assert_array_equal(getattr(r, name)[~bad], getattr(c_result, name)[~bad],
                                      err_msg=name)


def test_slot_mask_mjx_as_c(setup, c_fn, mjx_fn, mjx_result):
    """Both backends take slot_mask and report a skipped slot alike."""
    _, _, genomes, key = setup
    mask = np.ones(P, bool)
    mask[[1, 3]] = False
    m = jax.tree.map(np.asarray, mjx_fn(genomes, key, ALPHA, slot_mask=mask))
    c = jax.tree.map(np.asarray, c_fn(genomes, key, ALPHA, slot_mask=mask))
    for r in (m, c):
        assert (r.fitness[~mask] == rollout.WORST_FITNESS).all()
        assert (r.ticks[~mask] == 0).all() and not r.valid[~mask].any()
        assert (r.distance[~mask] == 0).all() and (r.mark_distance[~mask] == 0).all()
    for name in m._fields:
        np.testing.assert_array_equal(getattr(m, name)[mask], getattr(mjx_result, name)[mask],
                                      err_msg=name)


def test_slot_mask(setup, c_fn, c_result):
    _, _, genomes, key = setup
    mask = np.ones(P, bool)
    mask[[1, 3]] = False
    r = jax.tree.map(np.asarray, c_fn(genomes, key, ALPHA, slot_mask=mask))
    _no_nan(r)
    assert (r.fitness[~mask] == rollout.WORST_FITNESS).all()
    assert (r.ticks[~mask] == 0).all() and not r.valid[~mask].any()
    for name in r._fields:
        np.testing.assert_array_equal(getattr(r, name)[mask], getattr(c_result, name)[mask],
                                      err_msg=name)


def test_rejects_bad_arguments(setup):
    env, spec, _, _ = setup
    with pytest.raises(ValueError, match="square"):
        cmujoco.make_rollout_cmujoco(env, spec, 10, square="cubic")
    with pytest.raises(ValueError, match="n_ticks"):
        cmujoco.make_rollout_cmujoco(env, spec, 0)
    with pytest.raises(ValueError, match="controller"):
        cmujoco.make_rollout_cmujoco(env, spec, 10, controller="torch")
    with pytest.raises(TypeError, match="ERS7Env"):
        cmujoco.make_rollout_cmujoco(object(), spec, 10)


# ------------------------------------------------------------------ the chooser
def test_backend_chooser(setup):
    env, spec, _, _ = setup
    expect = "mjx" if jax.default_backend() != "cpu" else "cmujoco"
    assert backends.resolve_backend("auto") == expect
    assert backends.resolve_backend("mjx") == "mjx"
    with pytest.raises(ValueError, match="backend"):
        backends.resolve_backend("warp")
    fn = backends.make_population_rollout("cmujoco", env, spec, 10, square="plain", nthread=1)
    assert isinstance(fn, cmujoco.CMujocoRollout) and fn.square == "plain" and fn.nthread == 1
    with pytest.raises(TypeError, match="mjx"):
        backends.make_population_rollout("mjx", env, spec, 10, nthread=2)
    with pytest.raises(TypeError, match="sharding"):
        backends.make_population_rollout("cmujoco", env, spec, 10, sharding=object())


# ------------------------------------------------------------------ live rows only
@pytest.mark.parametrize("live", [[1, 0, 1, 1, 0, 1, 1, 0], [0, 0, 1, 0, 0, 1, 0, 1]],
                         ids=["second-batch", "first-batch-only"])
def test_compacted_rollout_is_the_full_one_on_live_rows(setup, mjx_fn, live):
    """The compacted rollout (a 4-row batch, then the other 4 rows when more than 4 are
    live) gives each live row the full batch's result bit for bit, within a jitted
    program with dr and latency; the other rows as the C backend reports a skipped slot;
    with capacity 1 the masked full rollout."""
    from neuroevo.simulation import compaction, randomization

    _, _, genomes, key = setup
    keys = jax.random.split(key, P)
    mask = np.asarray(live, bool)
    rnd = randomization.as_arrays(randomization.Ranges(
        torque=(0.8, 1.2), friction=(0.6, 1.4), latency_cmd=(0, 3)))
    full = jax.jit(lambda g, k: mjx_fn(g, k, ALPHA, rnd))(genomes, keys)
    fn = compaction.compacted(mjx_fn, 0.5)
    part = jax.jit(lambda g, k, m: fn(g, k, ALPHA, rnd, slot_mask=m))(genomes, keys, mask)
    whole = compaction.compacted(mjx_fn, 1.0)(genomes, keys, ALPHA, rnd, slot_mask=mask)
    for name in rollout.RolloutResult._fields:
        a, b = np.asarray(getattr(full, name)), np.asarray(getattr(part, name))
        np.testing.assert_array_equal(b[mask], a[mask], err_msg=name)
        dead = (rollout.WORST_FITNESS if name == "fitness" else 0)
        np.testing.assert_array_equal(b[~mask], np.full_like(a[~mask], dead), err_msg=name)
        np.testing.assert_array_equal(np.asarray(getattr(whole, name)), b, err_msg=name)
    with pytest.raises(ValueError, match="capacity"):
        compaction.capacity_rows(0.0, 8)
    assert [compaction.capacity_rows(0.8, 16136, m) for m in (1, 2, 8)] == [12909, 12910, 12912]
    assert compaction.capacity_rows(0.01, 16, 4) == 4 and compaction.capacity_rows(1.0, 16, 4) == 16
