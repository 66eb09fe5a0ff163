"""MuJoCo Warp physics (``physics="warp"``) against MJX's JAX physics, on the CPU.

Warp runs its kernels on the CPU here (slowly: tens of ms a physics step), so the
populations are small. Skipped when warp-lang is not installed.
"""
import dataclasses
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from neuroevo.core import physics

if not physics.warp_available():
    pytest.skip("warp-lang (MuJoCo Warp) is not installed", allow_module_level=True)

import mujoco  # noqa: E402
from mujoco import mjx  # noqa: E402

from neuroevo.run import config  # noqa: E402
from neuroevo.simulation import randomization, rollout  # noqa: E402
from neuroevo.simulation.envs import ers7  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from test_backends import _population  # noqa: E402

T = 100                      # control ticks (0.8 s) compared
#: the genomes compared: the seed, a bias mutant, a faller, a strong weight mutant and the
#: one whose set points go NaN (test_backends._population's order)
ROWS = [0, 1, 2, 5, 7]
#: agreement of the two physics over 100 ticks, float32 (measured on the CPU: 4e-7 m on
#: the distances, the same fall ticks; the bound leaves room for another CPU's rounding)
DIST_ATOL = 1e-4             # m: distance, end pose x / y
FIT_RTOL = 1e-4              # eq. 2 fitness
#: the strong weight mutant (row 3 here) under --dr: 0.89 mm apart after 100 ticks (its
#: network amplifies the float32 differences of the two physics); bound 2 mm
CHAOTIC_ATOL = 2e-3


@pytest.fixture(scope="module")
def population():
    genomes, layout = _population()
    genomes = jax.tree.map(lambda x: x[np.array(ROWS)], genomes)
    return genomes, rollout.make_spec(layout, ers7.default_io())


def _run(impl, genomes, spec, ranges, **env_kw):
    env = ers7.ERS7Env(scene="ers7_obstacles.xml", init_noise=0.02, physics=impl, **env_kw)
    fn = rollout.make_rollout(env, spec, T, common_random_numbers=False)
    return jax.tree.map(np.asarray, fn(genomes, jax.random.PRNGKey(3), 0.05, ranges))


def _assert_agree(a, b, loose=()):
    """Same validity, falls and fall ticks; distances, end poses and fitness within the
    stated tolerances (rows ``loose``: distance within CHAOTIC_ATOL only)."""
    np.testing.assert_array_equal(a.valid, b.valid)
    np.testing.assert_array_equal(a.fallen, b.fallen)
    np.testing.assert_array_equal(a.ticks, b.ticks)
    rows = np.arange(len(a.valid))
    lo = np.isin(rows, loose)
    np.testing.assert_allclose(b.distance[lo], a.distance[lo], rtol=0, atol=CHAOTIC_ATOL)
    ok = a.valid & ~lo
    np.testing.assert_allclose(b.distance[ok], a.distance[ok], rtol=0, atol=DIST_ATOL)
    np.testing.assert_allclose(b.end_pose[ok][:, :2], a.end_pose[ok][:, :2], rtol=0,
                               atol=DIST_ATOL)
    np.testing.assert_allclose(b.fitness[ok], a.fitness[ok], rtol=FIT_RTOL, atol=1e-5)
    np.testing.assert_array_equal(a.fitness[~a.valid], b.fitness[~a.valid])   # WORST_FITNESS


def test_warp_model_runs_without_x64():
    """The cause of the OverflowError: the contact sensors' type bit (1 << 42) in
    mujoco_warp's Python-int sensor masks; held as int64 it steps without x64."""
    assert not jax.config.read("jax_enable_x64")
    m = mujoco.MjModel.from_xml_path(str(ers7.resolve_model_path("ers7_obstacles.xml")))
    assert mujoco.mjtSensor.mjSENS_CONTACT in set(m.sensor_type)
    raw = mjx.put_model(m, impl="warp")._impl
    big = [f.name for f in dataclasses.fields(raw)
           if type(getattr(raw, f.name)) is int and getattr(raw, f.name) >= 2 ** 31]
    assert "sensor_plain_types" in big
    mx = physics.put_model_warp(m)
    assert int(mx._impl.sensor_plain_types) == raw.sensor_plain_types   # the same mask
    d = mjx.make_data(m, impl="warp", naconmax=18, njmax=84)
    d = jax.jit(mjx.step)(mx, d.replace(qpos=m.key_qpos[0].astype(np.float32),
                                        ctrl=m.key_ctrl[0].astype(np.float32)))
    assert np.all(np.isfinite(np.asarray(d.qpos)))


def test_warp_agrees_with_jax(population):
    genomes, spec = population
    a = _run("jax", genomes, spec, None)
    b = _run("warp", genomes, spec, None)
    assert not a.valid[-1] and a.fallen.any() and (a.valid & ~a.fallen).sum() >= 3
    _assert_agree(a, b)


@pytest.mark.slow
def test_warp_agrees_with_jax_randomized(population):
    """--dr with obstacle heights and latency: the same draws (made from the same keys
    outside the physics) reach Warp's per-world (batched) model fields."""
    genomes, spec = population
    cfg = config.from_preset("cpu", dr=True, latency="openr", obstacle_height_min=0.0)
    ranges = randomization.from_config(cfg)
    a = _run("jax", genomes, spec, ranges)
    b = _run("warp", genomes, spec, ranges)
    base = _run("jax", genomes, spec, None)
    assert np.abs(a.distance - base.distance)[a.valid].max() > 10 * DIST_ATOL  # draws matter
    _assert_agree(a, b, loose=[ROWS.index(5)])


def test_buffer_overflow_marks_worlds_invalid(population):
    genomes, spec = population
    env = ers7.ERS7Env(scene="ers7_obstacles.xml", physics="warp", contacts_per_world=1)
    s = jax.jit(env.reset)(jax.random.PRNGKey(0))
    d = jax.jit(mjx.step)(env.mjx_model, s.data)       # standing: 4 feet, room for 1
    assert bool(env.overflowed(d))
    assert not bool(jax.jit(env.step)(s, env.home_ctrl.astype(np.float32)).valid)
    res = _run("warp", jax.tree.map(lambda x: x[:2], genomes), spec, None,
               contacts_per_world=1)
    assert not res.valid.any()
    assert np.all(res.fitness == rollout.WORST_FITNESS)
    full = ers7.ERS7Env(scene="ers7_obstacles.xml", physics="warp")
    assert (full.contacts_per_world, full.constraints_per_world) == physics.buffer_sizes(
        full.mj_model)


def test_contact_sensor_matches_sized_and_overflow_reported():
    """Warp's contact sensors match at most a world's contacts (the scene's, or the
    env's contacts_per_world); more matches set an overflow bit the env reports."""
    from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType

    env = ers7.ERS7Env(scene="ers7_scene.xml", physics="warp")
    assert int(env.mjx_model.opt._impl.contact_sensor_maxmatch) == env.contacts_per_world
    assert env.contacts_per_world == physics.buffer_sizes(env.mj_model)[0]
    assert physics.buffer_overflow_bits() & int(OverflowType.CONTACT_MATCH)
    m = env.mj_model
    q = m.key_qpos[0].astype(np.float32).copy()
    q[2] = 0.03                # trunk capsule on the floor: two contacts for its sensor
    for most, over in ((1, True), (env.contacts_per_world, False)):
        mx = physics.put_model_warp(m, contacts_per_world=most)
        d = mjx.make_data(m, impl="warp", naconmax=env.contacts_per_world,
                          njmax=env.constraints_per_world)
        d = jax.jit(mjx.step)(mx, d.replace(qpos=q, ctrl=m.key_ctrl[0].astype(np.float32)))
        assert np.asarray(d.sensordata)[env.world.trunk_contact_adr] == 2
        assert bool(env.overflowed(d)) == over


def test_physics_choice():
    assert physics.resolve("jax") == "jax"
    assert physics.resolve("warp") == "warp"
    assert physics.resolve("auto", jax.devices("cpu")[0]) == "jax"    # no GPU: jax
    with pytest.raises(ValueError, match="physics 'cuda'"):
        physics.resolve("cuda")
    with pytest.raises(ValueError, match="'physics'"):
        config.from_preset("tiny", physics="cuda")


def test_missing_warp_message(monkeypatch):
    monkeypatch.setattr(physics, "warp_available", lambda: False)
    with pytest.raises(ImportError, match="warp-lang"):
        physics.resolve("warp")
    assert physics.resolve("auto") == "jax"


@pytest.mark.slow
def test_tiny_preset_evolves_with_warp(tmp_path, capsys):
    """The tiny preset (shortened to 0.4 s episodes: Warp is slow on a CPU) evolves two
    generations on MJX with Warp physics, and says so."""
    import json

    from neuroevo.run import engine

    cfg = config.from_preset("tiny", run_dir=str(tmp_path / "run"), backend="mjx",
                             physics="warp", generations=2, episode_s=0.4, progress=False)
    engine.run(cfg, finish=False, log=lambda *a: None)
    assert "physics: warp (MuJoCo Warp)" in capsys.readouterr().err
    rows = [json.loads(line) for line in
            (tmp_path / "run" / "log.jsonl").read_text().splitlines() if line]
    assert len(rows) == 2
    assert all(r["diverged"] == 0 for r in rows)
    assert np.isfinite(rows[-1]["best_fitness"])
    assert config.load_config(tmp_path / "run" / "config.yaml").physics == "warp"


def test_one_env_serves_two_programs(population):
    """Two jitted rollouts of one Warp env at a new batch size (the second with obstacle
    heights drawn per robot): the batch's buffers are built eagerly, so the second program
    does not reuse the first one's tracers."""
    genomes, spec = population
    g = jax.tree.map(lambda x: x[:2], genomes)
    env = ers7.ERS7Env(scene="ers7_obstacles.xml", init_noise=0.02, physics="warp")
    key = jax.random.PRNGKey(0)
    a = rollout.make_rollout(env, spec, 3, common_random_numbers=False)(g, key, 0.05, None)
    ranges = randomization.from_config(config.RunConfig(obstacle_height_min=0.0))
    b = rollout.make_rollout(env, spec, 3, common_random_numbers=False)(g, key, 0.05, ranges)
    assert np.isfinite(np.asarray(a.distance)).all() and np.isfinite(np.asarray(b.distance)).all()


def test_compacted_rollout_with_warp(population):
    """The live rows in a smaller batch, the rest in a second one under lax.cond, with
    Warp physics (each batch its own contact buffers): each live row's result as in the
    full Warp batch (Warp on the CPU: the same bits here)."""
    from neuroevo.simulation import compaction

    genomes, spec = population
    env = ers7.ERS7Env(scene="ers7_obstacles.xml", init_noise=0.02, physics="warp")
    fn = rollout.make_rollout(env, spec, 20, common_random_numbers=False)
    keys = jax.random.split(jax.random.PRNGKey(3), len(ROWS))
    full = jax.tree.map(np.asarray, fn(genomes, keys, 0.05))
    for live in ([1, 0, 1, 1, 1], [0, 1, 0, 0, 1]):     # the second batch runs / skips
        mask = np.asarray(live, bool)
        part = jax.jit(lambda g, k, m: compaction.compacted(fn, 0.6)(
            g, k, 0.05, slot_mask=m))(genomes, keys, mask)
        for name in ("fitness", "distance", "direction_changes", "end_pose", "ticks"):
            np.testing.assert_array_equal(np.asarray(getattr(part, name))[mask],
                                          getattr(full, name)[mask], err_msg=name)
        assert not np.asarray(part.valid)[~mask].any()
