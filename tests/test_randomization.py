"""neuroevo.simulation.randomization: latency and domain randomisation in both backends.

Population and tolerances: tests/test_backends.py (8 networks, flat scene, 150 ticks).
Measured MJX vs C under randomisation (jax 0.10.2 CPU, C MuJoCo 4.0.1): with the fixed
draw FIXED and with DEFAULT_RANGES drawn per row, the 6 ordinary controllers agree to
|dF| <= 1e-5, |d distance| <= 2.3e-6 m, same falls and fall ticks (the tiers of
test_backends hold unchanged); the chaotic network differs by 0.5-3.5 % in F.
"""
import math
import sys
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_backends import ALPHA, P, T, _assert_close, _equal, _population  # noqa: E402

from neuroevo.core import controller, network  # noqa: E402
from neuroevo.core.network import INPUT, OUTPUT  # noqa: E402
from neuroevo.simulation import dr_latency, dr_model, randomization as R, rollout  # noqa: E402
from neuroevo.simulation.backends import cmujoco, cmujoco_parts  # noqa: E402
from neuroevo.simulation.envs import ers7  # noqa: E402
from neuroevo.run import config  # noqa: E402

#: A fixed, non-trivial draw: every physical parameter off nominal, both delays set.
FIXED = dict(torque=0.85, speed=0.95, kp=0.8, armature=1.2, friction=0.7, payload=0.08,
             slope=math.radians(1.5), latency_cmd=2, latency_sensor=1)
#: The identity: zero delays and nominal factors (must change nothing, bit for bit).
IDENTITY = dict(torque=1.0, speed=1.0, kp=1.0, armature=1.0, friction=1.0, payload=0.0,
                latency_cmd=0, latency_sensor=0, com=0.0, sensor_noise=0.0)


@pytest.fixture(scope="module")
def setup():
    env = ers7.ERS7Env(scene="ers7_scene.xml", init_noise=0.02)
    genomes, layout = _population()
    spec = rollout.make_spec(layout, ers7.default_io())
    return env, spec, genomes, jax.random.PRNGKey(11)


@pytest.fixture(scope="module")
def c_fn(setup):
    env, spec, _, _ = setup
    return cmujoco.make_rollout_cmujoco(env, spec, T, common_random_numbers=False,
                                        controller="jax")


@pytest.fixture(scope="module")
def mjx_fn(setup):
    env, spec, _, _ = setup
    return rollout.make_rollout(env, spec, T, common_random_numbers=False)


def _np(res):
    return jax.tree.map(np.asarray, res)


# ------------------------------------------------------------------ the draws
def test_sample_same_key_same_draw_and_ranges():
    ranges = R.as_arrays(R.Ranges(**R.DEFAULT_RANGES))
    keys = jax.random.split(jax.random.PRNGKey(0), 500)
    a = R.sample_batch(keys, ranges)
    b = R.sample_batch(keys, ranges)
    assert a.obstacle is None                        # not among the default ranges
    for name in R.DEFAULT_RANGES:
        x = np.asarray(getattr(a, name))
        np.testing.assert_array_equal(x, np.asarray(getattr(b, name)), err_msg=name)
        lo, hi = R.DEFAULT_RANGES[name]
        assert x.min() >= lo and x.max() <= hi, name
        assert np.unique(x).size > 2, name          # really drawn
    for name in ("latency_cmd", "latency_sensor"):
        lo, hi = R.DEFAULT_RANGES[name]
        assert set(np.unique(getattr(a, name))) == set(range(lo, hi + 1)), name
    # common random numbers: the broadcast key gives every row the same robot
    crn = R.sample_batch(jnp.broadcast_to(keys[0], (5, 2)), ranges)
    for x in crn:
        if x is not None:                           # obstacle: not drawn here
            assert (np.asarray(x) == np.asarray(x)[0]).all()
    # switching a field off does not change the draws of the others
    part = R.sample_batch(keys, ranges._replace(kp=None, latency_cmd=None))
    assert part.kp is None and part.latency_cmd is None
    np.testing.assert_array_equal(part.torque, a.torque)
    np.testing.assert_array_equal(part.latency_sensor, a.latency_sensor)


def test_ranges_validation():
    with pytest.raises(ValueError, match="'torque'.*lo <= hi"):
        R.as_arrays(R.Ranges(torque=(1.2, 0.8)))
    with pytest.raises(ValueError, match="'latency_cmd'.*0 .. 8"):
        R.as_arrays(R.Ranges(latency_cmd=(0, 9)))
    with pytest.raises(ValueError, match="'kp'.*> 0"):
        R.as_arrays(R.Ranges(kp=(0.0, 1.0)))


def test_from_config_defaults_contain_the_single_changes():
    # the default robot is randomised: servos, floor, load, sensors, delays 0 .. 40 ms
    r = R.from_config(config.RunConfig().validate())
    assert all(getattr(r, n) is not None for n in R.Ranges._fields)
    assert list(map(int, r.latency_cmd)) == [0, 5] and list(map(int, r.latency_sensor)) == [0, 5]
    # --nominal (and the paper preset): only the obstacles' height is drawn
    nominal = config.RunConfig(**config.NOMINAL).validate()
    r = R.from_config(nominal)
    assert r.obstacle is not None and r.latency_cmd is None
    assert all(getattr(r, n) is None for n in R.Ranges._fields if n != "obstacle")
    assert R.from_config(config.from_preset("paper")) is None
    assert R.from_config(config.RunConfig(**config.NOMINAL, obstacle_height_min=1.0)
                         .validate()) is None
    r = R.from_config(config.from_preset("cpu", latency="openr", obstacle_height_min=1.0,
                                         dr=False))
    assert not R.physical(r)
    assert list(map(int, r.latency_cmd)) == [4, 4] and list(map(int, r.latency_sensor)) == [1, 1]
    r = R.from_config(config.from_preset("cpu", dr=True))
    inside = lambda name, v: float(r[R.Ranges._fields.index(name)][0]) <= v <= \
        float(r[R.Ranges._fields.index(name)][1])  # noqa: E731
    assert inside("torque", 0.8 + 1e-6)            # motor 20 % weaker
    assert inside("kp", 0.7)                       # softer position loop
    assert inside("friction", 0.5 + 1e-6)          # slippery floor
    assert inside("payload", 0.10)                 # 10 % payload
    assert inside("latency_cmd", 4)                # 32 ms latency
    assert inside("latency_cmd", 0) and inside("latency_sensor", 1)
    r = R.from_config(config.from_preset("cpu", dr=True, dr_kp=0.0, latency="openr"))
    assert r.kp is None and list(map(int, r.latency_cmd)) == [4, 5]
    with pytest.raises(ValueError, match="latency_sensor_ticks"):
        config.from_preset("cpu", latency_sensor_ticks=9)
    with pytest.raises(ValueError, match="dr_torque"):
        config.from_preset("cpu", dr_torque=1.0)


def test_apply_mjmodel_single_change_copy(setup):
    env = setup[0]
    m0 = env.mj_model
    before = m0.actuator_forcerange.copy()
    m = R.apply_mjmodel(m0, R.Params(torque=0.8))
    np.testing.assert_array_equal(m0.actuator_forcerange, before)     # not modified
    np.testing.assert_allclose(m.actuator_forcerange, 0.8 * before)
    np.testing.assert_allclose(m.dof_damping, m0.dof_damping * np.where(
        np.isin(np.arange(m0.nv), env.dof_adr), 0.8, 1.0))           # same no-load speed
    np.testing.assert_array_equal(m.actuator_gainprm, m0.actuator_gainprm)
    m = R.apply_mjmodel(m0, R.Params(friction=0.5, payload=0.1))
    feet = env.foot_geom_ids
    np.testing.assert_allclose(m.geom_friction[feet, 0], 0.5 * m0.geom_friction[feet, 0])
    np.testing.assert_allclose(m.geom_friction[env.floor_geom_id, 0], 0.5)
    np.testing.assert_allclose(m.body_mass.sum(), 1.1 * m0.body_mass.sum())


def test_delay_line():
    d = dr_latency.DelayLine(np.zeros((3, 2)), [0, 1, 3])
    out = []
    for t in range(6):
        d.push(t, np.full((3, 2), t + 1.0))
        out.append(d.read(t)[:, 0])
    np.testing.assert_array_equal(np.array(out).T, [[1, 2, 3, 4, 5, 6], [0, 1, 2, 3, 4, 5],
                                                    [0, 0, 0, 1, 2, 3]])
    with pytest.raises(ValueError, match="delays"):
        dr_latency.DelayLine(np.zeros((1, 2)), [9])


# ------------------------------------------------------------------ both backends
def test_same_key_same_applied_model_in_both_backends(setup, c_fn):
    """The C worlds run on exactly the parameters apply_mjx gives the MJX worlds."""
    env, _, genomes, key = setup
    ranges = R.as_arrays(R.Ranges(**R.DEFAULT_RANGES))
    rows = jax.random.split(jax.random.PRNGKey(4), P)
    c_fn(genomes, rows, ALPHA, ranges)
    params = R.sample_batch(rows, ranges)
    mm = jax.vmap(R.apply_mjx, in_axes=(None, 0, None))(env.mjx_model, params,
                                                        dr_model.indices(env.mj_model))
    w = c_fn.worlds(P)
    for f in R.model_fields(params):
        mj = np.asarray(mm.opt.gravity if f == "opt.gravity" else getattr(mm, f))
        np.testing.assert_allclose(w.batch.expanded(f), mj, rtol=2e-6, atol=1e-9, err_msg=f)
        # ... and the simulations' own models carry them
        got = w.batch.get_model(3)
        np.testing.assert_allclose(got.opt.gravity if f == "opt.gravity" else getattr(got, f),
                                   mj[3], rtol=2e-6, atol=1e-9, err_msg=f)
    assert len(set(np.asarray(params.torque).tolist())) == P        # per-row draws
    np.testing.assert_array_equal(c_fn.last_params.latency_cmd, params.latency_cmd)


def test_off_and_identity_are_bit_identical(setup, c_fn):
    """Randomisation off, and an identity 'draw' (zero delays, unit factors, no payload),
    give the results of the plain rollout bit for bit (C MuJoCo); switching off after a
    randomised call restores the nominal worlds."""
    _, _, genomes, key = setup
    ident = R.fixed(**IDENTITY)
    base_c = _np(c_fn(genomes, key, ALPHA))
    _equal(_np(c_fn(genomes, key, ALPHA, ident)), base_c)
    c_fn(genomes, key, ALPHA, R.fixed(**FIXED))
    _equal(_np(c_fn(genomes, key, ALPHA, None)), base_c)


@pytest.mark.slow
def test_identity_draw_in_mjx_equals_the_plain_rollout(setup, mjx_fn):
    """The MJX half of test_off_and_identity_are_bit_identical."""
    _, _, genomes, key = setup
    # MJX: the identity runs on a per-world (vmapped) model, which XLA compiles into
    # other code than the shared model: equal within the MJX-vs-C tolerances, not bit
    # for bit (zero delays alone are bit-identical: test_latency_hand_checked).
    base_m = _np(mjx_fn(genomes, key, ALPHA))
    _assert_close(_np(mjx_fn(genomes, key, ALPHA, R.fixed(**IDENTITY, slope=0.0))), base_m)


def test_weaker_motor_lowers_max_force_in_c(setup):
    env, spec, genomes, _ = setup
    two = jax.tree.map(lambda x: x[:2], genomes)
    fn = cmujoco.make_rollout_cmujoco(env, spec, 100)
    peak = {}
    for name, rg in (("nominal", None), ("weak", R.fixed(torque=0.6)),
                     ("drawn", R.as_arrays(R.Ranges(torque=(0.5, 0.7))))):
        mx = np.zeros(2)

        def hook(t, w):
            mx[:] = np.maximum(mx, np.abs(w.batch.bind("actuator_force")).max(axis=1))

        fn(two, jax.random.PRNGKey(0), ALPHA, rg, _hook=hook)
        peak[name] = mx.copy()
    assert (peak["nominal"] >= 0.43 - 1e-9).all()                 # the gait saturates
    np.testing.assert_allclose(peak["weak"], 0.6 * 0.43, rtol=1e-6)   # float32 0.6
    drawn = 0.43 * np.asarray(fn.last_params.torque, np.float64)
    assert (drawn < 0.7 * 0.43).all()
    np.testing.assert_allclose(peak["drawn"], drawn, rtol=1e-6)


def test_mjx_matches_c_under_randomisation(setup, c_fn, mjx_fn):
    """A fixed non-trivial draw, and per-row draws from the default ranges: MJX and C
    agree within test_backends' tolerances; changing the ranges does not recompile."""
    _, _, genomes, key = setup
    fixed = R.fixed(**FIXED)
    c = _np(c_fn(genomes, key, ALPHA, fixed))
    m = _np(mjx_fn(genomes, key, ALPHA, fixed))
    _assert_close(c, m)
    base = _np(c_fn(genomes, key, ALPHA))
    assert (c.ticks != base.ticks).any() and (c.fitness != base.fitness)[:-1].all()  # it acts
    default = R.as_arrays(R.Ranges(**R.DEFAULT_RANGES))
    c2 = _np(c_fn(genomes, key, ALPHA, default))
    m2 = _np(mjx_fn(genomes, key, ALPHA, default))
    _assert_close(c2, m2)
    n = mjx_fn.jitted._cache_size()         # compiled for the ranges' pytree and dtypes
    wide = default._replace(torque=jnp.asarray([0.5, 0.9]), latency_cmd=jnp.asarray([3, 3]))
    mjx_fn(genomes, key, ALPHA, wide)
    assert mjx_fn.jitted._cache_size() == n                   # no retrace for new values


# ------------------------------------------------------------------ latency by hand
class ClockState(NamedTuple):
    obs: jax.Array
    x: jax.Array
    fallen: jax.Array
    valid: jax.Array
    t: jax.Array


class ClockEnv:
    """obs = the tick count t on every sensor; x advances by the applied set point 0."""

    home_ctrl = np.zeros(12, np.float32)

    def reset(self, key):
        return ClockState(obs=jnp.zeros(12), x=jnp.zeros(()), fallen=jnp.zeros((), bool),
                          valid=jnp.ones((), bool), t=jnp.zeros((), jnp.int32))

    def step(self, s, action):
        t = s.t + 1
        return ClockState(obs=jnp.full(12, t, jnp.float32), x=s.x + action[0],
                          fallen=s.fallen, valid=s.valid, t=t)


def _reader_net():
    """Output 0 = tanh(input neuron 13) one eq. 1 step later: u0(t) = tanh(0.01 q_in(t))."""
    n = 14
    g = network.empty_genome(n)
    role = np.full(n, OUTPUT, np.int8)
    role[13] = INPUT
    w = np.zeros((n, n), np.float32)
    m = np.zeros((n, n), bool)
    w[0, 13], m[0, 13] = 1.0, True
    return g._replace(weights=w, syn_mask=m, bias=np.zeros(n, np.float32),
                      alive=np.ones(n, bool), role=role)


@pytest.mark.parametrize("d_cmd,d_sen", [(0, 0), (3, 0), (0, 2), (4, 1)])
def test_latency_hand_checked(d_cmd, d_sen):
    """The set point computed at tick t reaches the plant at t + d_cmd; the network at
    tick t reads the sensors of tick max(t - d_sen, 0)."""
    spec = controller.Controller(None, None, None, None,  # a wiring: no network arrays
        input_index=jnp.full((12,), 13, jnp.int32), output_index=jnp.arange(12, dtype=jnp.int32),
        input_scale=jnp.full((12,), 0.01), input_offset=jnp.zeros(12),
        output_scale=jnp.ones(12), output_offset=jnp.zeros(12),
        initial_activation=jnp.zeros(14))
    Tn = 12
    fn = rollout.make_rollout(ClockEnv(), spec, Tn)
    pop = network.stack([network.as_jax(_reader_net())] * 2)
    rg = None if d_cmd == d_sen == 0 else R.fixed(latency_cmd=d_cmd, latency_sensor=d_sen)
    res = _np(fn(pop, jax.random.PRNGKey(0), 0.0, rg))
    u = np.tanh(np.float32(0.01) * np.maximum(np.arange(Tn) - d_sen, 0)).astype(np.float32)
    applied = np.concatenate([np.zeros(d_cmd, np.float32), u[:Tn - d_cmd]])
    x = np.cumsum(applied, dtype=np.float32)
    np.testing.assert_allclose(res.distance, x[-1], rtol=1e-6)
    np.testing.assert_allclose(res.sum_x2, np.sum(x * np.abs(x)), rtol=1e-5)
    if rg is None:   # zero delays through the latency code path: bit for bit
        _equal(_np(fn(pop, jax.random.PRNGKey(0), 0.0, R.fixed(latency_cmd=0))), res)
    else:            # ranges traced by an outer jit (as the engine passes them)
        outer = jax.jit(lambda r: fn(pop, jax.random.split(jax.random.PRNGKey(0), 2), 0.0, r))
        _equal(_np(outer(rg)), res)


def test_c_command_latency_delays_set_points_exactly(setup):
    """C backend, open loop (sensor inputs scaled by 0): the set points reaching the
    servos with a delay of k ticks are those of the undelayed run k ticks earlier (home
    before); the network's own commands, hence eq. 2's direction count, are unchanged."""
    env, spec, genomes, key = setup
    spec0 = spec._replace(input_scale=jnp.zeros(12), input_offset=jnp.zeros(12))
    three = jax.tree.map(lambda x: x[:3], genomes)
    fn = cmujoco.make_rollout_cmujoco(env, spec0, 30, mask_done=False)
    got = {}
    for k in (0, 3):
        rec = []
        fn(three, key, ALPHA, R.fixed(latency_cmd=k), _hook=lambda t, w: rec.append(w.ctrl.copy()))
        got[k] = np.array(rec)
    np.testing.assert_array_equal(got[3][3:], got[0][:-3])
    np.testing.assert_array_equal(got[3][:3], np.broadcast_to(env.home_ctrl, (3, 3, 12)))
    assert not np.array_equal(got[0][1], got[0][0])               # the set points move


# ------------------------------------------------------------------ obstacle height
@pytest.fixture(scope="module")
def obstacle_env():
    return ers7.ERS7Env(scene="ers7_obstacles.xml")


def test_obstacle_height_changes_only_the_obstacles(obstacle_env):
    """Factor f: every obstacle capsule gets radius f r and centre height f r (it still
    lies on the floor), nothing else changes; the same numbers in apply_mjx, apply_mjmodel
    and the C batch's per-world models; a scene without obstacles is left as it is."""
    env = obstacle_env
    m0 = env.mj_model
    idx = dr_model.indices(m0)
    names = [m0.geom(i).name for i in idx.obstacles]
    assert len(names) == 20 and all(n.startswith(ers7.OBSTACLE_PREFIX) for n in names)
    assert (m0.geom_bodyid[idx.obstacles] == 0).all()
    r0 = m0.geom_size[idx.obstacles, 0]
    np.testing.assert_allclose(r0, 0.008)                          # the scene's 16 mm
    m = R.apply_mjmodel(m0, R.Params(obstacle=0.4))
    want_size, want_pos = m0.geom_size.copy(), m0.geom_pos.copy()
    want_size[idx.obstacles, 0] = 0.4 * 0.008
    want_pos[idx.obstacles, 2] = 0.4 * 0.008
    np.testing.assert_allclose(m.geom_size, want_size, rtol=1e-7)
    np.testing.assert_allclose(m.geom_pos, want_pos, rtol=1e-7)
    np.testing.assert_array_equal(m0.geom_size[idx.obstacles, 0], r0)   # a copy
    mm = R.apply_mjx(env.mjx_model, R.Params(obstacle=jnp.float32(0.4)), idx)
    np.testing.assert_allclose(np.asarray(mm.geom_size), want_size, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(mm.geom_pos), want_pos, rtol=1e-6)
    # the C batch: per-world values from a drawn range, reset by a draw without it
    draw = R.sample_batch(jax.random.split(jax.random.PRNGKey(3), 3),
                          R.as_arrays(R.Ranges(obstacle=(0.25, 1.0))))
    f = np.asarray(draw.obstacle, np.float64)
    assert len(set(f.tolist())) == 3 and ((0.25 <= f) & (f <= 1.0)).all()
    w = cmujoco_parts.Worlds(m0, 3, 1)
    w.set_params(m0, draw, idx)
    for i in range(3):
        got = w.batch.get_model(i)
        np.testing.assert_allclose(got.geom_size[idx.obstacles, 0], f[i] * r0, rtol=1e-7)
        np.testing.assert_allclose(got.geom_pos[idx.obstacles, 2], f[i] * r0, rtol=1e-7)
    w.set_params(m0, R.Params(torque=np.ones(3)), idx)             # obstacle off again
    np.testing.assert_array_equal(w.batch.get_model(2).geom_size, m0.geom_size)
    flat = ers7.ERS7Env(scene="ers7_scene.xml").mj_model
    assert dr_model.indices(flat).obstacles.size == 0
    np.testing.assert_array_equal(R.apply_mjmodel(flat, R.Params(obstacle=0.4)).geom_size,
                                  flat.geom_size)


def test_obstacle_height_contact_hand_checked_in_both_backends(obstacle_env):
    """A foot ball held 12 mm above the floor right over the first obstacle: it
    penetrates the 16 mm capsule by 4 mm, clears an 8 mm one (f = 0.5) by 4 mm and a
    flattened one (f = 0) by 12 mm.
    C MuJoCo and MJX both give the hand-computed foot-obstacle distance."""
    from mujoco import mjx
    import mujoco
    env = obstacle_env
    m0 = env.mj_model
    idx = dr_model.indices(m0)
    obst, foot = int(idx.obstacles[0]), int(env.foot_geom_ids[0])
    r_foot = float(m0.geom_size[foot, 0])
    d = mujoco.MjData(m0)
    d.qpos[:] = env.home_qpos
    d.qpos[2] += 0.05                                  # lift clear, then place the foot
    mujoco.mj_kinematics(m0, d)
    x_o = float(m0.geom_pos[obst, 0])
    d.qpos[0] += x_o - d.geom_xpos[foot, 0]
    d.qpos[2] += (0.012 + r_foot) - d.geom_xpos[foot, 2]
    qpos = d.qpos.copy()

    def hand(f):                                       # capsule axis along y at x_o
        mujoco.mj_kinematics(m0, d)
        fx, fz = d.geom_xpos[foot, 0], d.geom_xpos[foot, 2]
        return math.hypot(fx - x_o, fz - f * 0.008) - r_foot - f * 0.008

    def c_dist(f):
        m = R.apply_mjmodel(m0, R.Params(obstacle=f))
        dd = mujoco.MjData(m)
        dd.qpos[:] = qpos
        mujoco.mj_forward(m, dd)
        hits = [c.dist for c in dd.contact[:dd.ncon]
                if {int(c.geom[0]), int(c.geom[1])} == {foot, obst}]
        return hits[0] if hits else None

    fwd = jax.jit(mjx.forward)

    def mjx_dist(f):
        m = R.apply_mjx(env.mjx_model, R.Params(obstacle=jnp.float32(f)), idx)
        dd = fwd(m, mjx.make_data(env.mjx_model).replace(qpos=jnp.asarray(qpos)))
        con = dd._impl.contact                          # (MJX's fixed candidate list)
        g, dist = np.asarray(con.geom), np.asarray(con.dist)
        sel = ((g[:, 0] == foot) & (g[:, 1] == obst)) | ((g[:, 0] == obst) & (g[:, 1] == foot))
        assert sel.sum() == 1
        return float(dist[sel][0])

    d.qpos[:] = qpos
    full, half = hand(1.0), hand(0.5)
    assert full == pytest.approx(-0.004, abs=2e-4) and half == pytest.approx(0.004, abs=2e-4)
    assert c_dist(1.0) == pytest.approx(full, abs=1e-9)
    assert c_dist(0.5) is None                         # no contact: it clears
    assert mjx_dist(1.0) == pytest.approx(full, abs=1e-6)
    assert mjx_dist(0.5) == pytest.approx(half, abs=1e-6)
    # the range's end f = 0 (the cpu preset draws from 0): a capsule of radius 0 on the
    # floor, a line; the foot ball is 12 mm above it: no C contact, MJX's distance 12 mm
    flat = hand(0.0)
    assert flat == pytest.approx(0.012, abs=2e-4)
    assert c_dist(0.0) is None
    assert mjx_dist(0.0) == pytest.approx(flat, abs=1e-6)


def test_obstacle_height_config_and_ranges():
    r = R.from_config(config.from_preset("cpu", obstacle_height_min=0.25, dr=False))
    assert r.latency_cmd is None and r.torque is None and R.physical(r)
    np.testing.assert_allclose(np.asarray(r.obstacle), [0.25, 1.0])
    r = R.from_config(config.from_preset("cpu", obstacle_height_min=0.5, dr=True,
                                         latency="openr"))
    np.testing.assert_allclose(np.asarray(r.obstacle), [0.5, 1.0])
    assert r.torque is not None and list(map(int, r.latency_cmd)) == [4, 5]
    r = R.from_config(config.from_preset("cpu", obstacle_height_min=0.5, latency="openr",
                                         dr=False))
    assert list(map(int, r.latency_cmd)) == [4, 4] and r.obstacle is not None
    with pytest.raises(ValueError, match="obstacle_height_min"):
        config.from_preset("cpu", obstacle_height_min=1.5)
    with pytest.raises(ValueError, match="'obstacle'.*0 .. 1"):
        R.as_arrays(R.Ranges(obstacle=(0.5, 1.2)))
    # switching the obstacle draw on leaves every other field's draw as it was
    keys = jax.random.split(jax.random.PRNGKey(8), 4)
    base = R.as_arrays(R.Ranges(**R.DEFAULT_RANGES))
    a = R.sample_batch(keys, base)
    b = R.sample_batch(keys, base._replace(obstacle=jnp.asarray([0.0, 1.0])))
    for name in R.Ranges._fields:
        if name != "obstacle":
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.obstacle is None and b.obstacle.shape == (4,)


def test_com_shift_and_sensor_noise_hand_checked(setup):
    """com moves the trunk's centre of mass by (dx, dy) and nothing else; the sensor noise
    of a row is std * N(0, 1) from its key, per tick, the same in the batch function the
    C backend uses; a zero std adds exactly nothing."""
    env = setup[0]
    m0 = env.mj_model
    idx = dr_model.indices(m0)
    m = R.apply_mjmodel(m0, R.Params(com=np.array([0.004, -0.002])))
    want = m0.body_ipos.copy()
    want[idx.trunk] += [0.004, -0.002, 0.0]
    np.testing.assert_allclose(m.body_ipos, want, atol=1e-12)
    for f in ("body_mass", "body_inertia", "geom_friction", "actuator_forcerange"):
        np.testing.assert_array_equal(getattr(m, f), getattr(m0, f))
    with pytest.raises(ValueError, match="'com'"):
        R.as_arrays(R.Ranges(com=(-0.1, 0.0)))
    keys = jax.random.split(jax.random.PRNGKey(3), 4)
    sig = jnp.asarray([0.0, 0.01, 0.02, 0.01], jnp.float32)
    batch = np.asarray(dr_latency.sensor_noise_batch(keys, sig, 5))
    assert batch.shape == (5, 4, 12)
    for t in (0, 4):
        for i in range(4):
            # the same draw; the batched program's normal may round 1 ulp apart from the
            # single call's (XLA fuses the two programs differently): 2 ulp of float32
            one = dr_latency.sensor_noise(keys[i], sig[i], t)
            np.testing.assert_allclose(batch[t, i], np.asarray(one), rtol=2.4e-7, atol=0)
    assert not batch[:, 0].any()
    z = np.asarray(jax.random.normal(jax.random.fold_in(jax.random.fold_in(
        keys[1], dr_latency._SENSOR_NOISE_TICKS), 4), (12,), jnp.float32))
    np.testing.assert_allclose(batch[4, 1], 0.01 * z, rtol=1e-6)
    assert not np.array_equal(batch[3, 1], batch[4, 1])          # a new draw every tick
    assert 0.005 < batch[:, 3].std() < 0.02 and 0.01 < batch[:, 2].std() < 0.04


def test_widened_ranges_hand_checked():
    """widened(r, s): each end moves to p + s (end - p), p the nominal value (factors 1,
    shifts 0, the delays' lower end); s = 1 is the ranges bit for bit, obstacles kept."""
    r = R.as_arrays(R.Ranges(torque=(0.8, 1.2), payload=(0.0, 0.12), slope=(-0.04, 0.04),
                             latency_cmd=(1, 5), latency_sensor=(0, 5), obstacle=(0.0, 1.0),
                             friction=(1.1, 1.5)))
    full = R.widened(r, 1.0)
    for name in R.Ranges._fields:
        a, b = getattr(r, name), getattr(full, name)
        assert (a is None) == (b is None)
        if a is not None:
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
            assert np.asarray(b).dtype == np.asarray(a).dtype
    zero, half = R.widened(r, 0.0), R.widened(r, 0.5)
    np.testing.assert_allclose(np.asarray(zero.torque), [1.0, 1.0])
    np.testing.assert_allclose(np.asarray(half.torque), [0.9, 1.1], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(half.payload), [0.0, 0.06], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(half.slope), [-0.02, 0.02], rtol=1e-6)
    # a range without the nominal value narrows toward its nearest end
    np.testing.assert_allclose(np.asarray(zero.friction), [1.1, 1.1], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(half.friction), [1.1, 1.3], rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(zero.latency_cmd), [1, 1])
    np.testing.assert_array_equal(np.asarray(half.latency_cmd), [1, 3])
    np.testing.assert_array_equal(np.asarray(half.latency_sensor), [0, 2])   # 2.5 rounds to even
    assert np.asarray(half.latency_cmd).dtype == np.int32
    for w in (zero, half):
        np.testing.assert_array_equal(np.asarray(w.obstacle), [0.0, 1.0])
    assert R.scheduled(r, 7, 0) is r and R.scheduled(None, 3, 10) is None
    np.testing.assert_allclose(np.asarray(R.scheduled(r, 5, 10).torque), [0.9, 1.1], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(R.scheduled(r, 50, 10).torque), [0.8, 1.2])
    with pytest.raises(ValueError, match="dr_widen_generations"):
        config.from_preset("tiny", dr_widen_generations=-1)
