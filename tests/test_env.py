"""neuroevo.simulation.envs.ers7: the MJX environment (CPU, small).

Compiled functions are shared through module-scoped fixtures: one env (the default
obstacle scene), jit(reset), jit(step), and their vmapped versions for a batch of 3.
"""
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from neuroevo.simulation.envs import (CONTROL_HZ, HOME, JOINT_NAMES, LEGS, MODELS_DIR, OUTPUT_SCALE,
                           ERS7Env, EnvState, default_io, foot_contacts)

# MJX (float32) vs C MuJoCo (float64), same initial state and set points for 1 s:
# measured max |qpos difference| ~7e-7 (trunk position 5e-8 m, joints 7e-7 rad).
MJX_VS_C_ATOL = 1e-4

BATCH = 3


@pytest.fixture(scope="module")
def env():
    return ERS7Env("ers7_obstacles.xml", init_noise=0.03)


@pytest.fixture(scope="module")
def fns(env):
    return {
        "reset": jax.jit(env.reset),
        "step": jax.jit(env.step),
        "vreset": jax.jit(jax.vmap(env.reset)),
        "vstep": jax.jit(jax.vmap(env.step)),
    }


@pytest.fixture(scope="module")
def state0(fns):
    return fns["reset"](jax.random.PRNGKey(0))


def _gait(k, dt):
    """A sinusoidal set-point sequence (12,) at tick k, rad."""
    t = k * dt
    amp = np.array([0.4, 0.15, 0.4] * 4)
    ph = np.array([0.0, 0.0, math.pi / 2] * 4) + np.repeat([0.0, math.pi, math.pi, 0.0], 3)
    return (HOME + amp * np.sin(2 * math.pi * 1.8 * t + ph)).astype(np.float32)


# ------------------------------------------------------------------------------ constants
def test_constants_and_io():
    assert CONTROL_HZ == 125
    assert JOINT_NAMES[:3] == ("LF_j1", "LF_j2", "LF_j3") and JOINT_NAMES[-1] == "RH_j3"
    assert HOME.shape == OUTPUT_SCALE.shape == (12,)
    assert (MODELS_DIR / "ers7.xml").is_file()
    io = default_io()
    assert list(io) == ["input_scale", "input_offset", "output_scale", "output_offset"]
    for a in io.values():
        assert a.shape == (12,) and a.dtype == jnp.float32
    np.testing.assert_allclose(io["output_offset"], HOME)
    np.testing.assert_allclose(io["output_scale"], OUTPUT_SCALE)
    # input 0 means home: a_in = input_scale * HOME + input_offset = 0
    np.testing.assert_allclose(io["input_scale"] * HOME + io["input_offset"], 0.0, atol=1e-6)
    np.testing.assert_allclose(io["input_scale"] * io["output_scale"], 1.0, rtol=1e-6)


def test_home_plus_scale_mostly_inside_limits(env):
    lo, hi = env.jnt_range[:, 0], env.jnt_range[:, 1]
    j13 = np.array([k for k in range(12) if k % 3 != 1])
    assert np.all(HOME[j13] - OUTPUT_SCALE[j13] >= lo[j13])
    assert np.all(HOME + OUTPUT_SCALE <= hi)


def test_env_ids(env):
    m = env.mj_model
    assert env.substeps == 4 and env.dt == pytest.approx(0.008)
    assert m.opt.timestep == pytest.approx(0.002)
    for i, n in enumerate(JOINT_NAMES):
        assert env.qpos_adr[i] == m.jnt_qposadr[m.joint(n).id]
    assert [m.geom(int(g)).name for g in env.foot_geom_ids] == [f"{l}_foot" for l in LEGS]
    assert m.geom(env.floor_geom_id).name == "floor"
    assert m.body(env.trunk_body_id).name == "trunk"


def test_substeps_must_divide():
    with pytest.raises(ValueError, match="multiple"):
        ERS7Env("ers7_scene.xml", control_hz=130)


# ---------------------------------------------------------------------------- reset/step
def test_reset_state(env, state0):
    assert isinstance(state0, EnvState)
    assert state0.obs.shape == (12,) and state0.quat.shape == (4,)
    assert state0.t.dtype == jnp.int32 and int(state0.t) == 0
    assert bool(state0.valid) and not bool(state0.fallen)
    assert float(state0.height) == pytest.approx(env.home_qpos[2], abs=1e-6)
    # init_noise: joint angles within +-0.03 rad of the keyframe, not all equal to it
    dq = np.asarray(state0.obs) - env.home_qpos[env.qpos_adr]
    assert np.abs(dq).max() <= 0.03 + 1e-6 and np.abs(dq).max() > 1e-3
    np.testing.assert_allclose(state0.data.ctrl, HOME, atol=1e-6)
    assert foot_contacts(state0).shape == (4,) and foot_contacts(state0).dtype == bool


def test_same_key_same_result(fns):
    a = fns["reset"](jax.random.PRNGKey(7))
    b = fns["reset"](jax.random.PRNGKey(7))
    c = fns["reset"](jax.random.PRNGKey(8))
    np.testing.assert_array_equal(a.data.qpos, b.data.qpos)
    assert not np.array_equal(a.data.qpos, c.data.qpos)
    act = jnp.asarray(_gait(3, 0.008))
    sa, sb = fns["step"](a, act), fns["step"](b, act)
    for x, y in zip(jax.tree_util.tree_leaves(sa), jax.tree_util.tree_leaves(sb)):
        np.testing.assert_array_equal(x, y)
    assert int(sa.t) == 1


def test_vmap_matches_single(fns):
    keys = jax.random.split(jax.random.PRNGKey(3), BATCH)
    vs = fns["vreset"](keys)
    assert vs.obs.shape == (BATCH, 12) and vs.x.shape == (BATCH,)
    acts = jnp.stack([jnp.asarray(_gait(k, 0.008)) for k in range(BATCH)])
    vs1 = fns["vstep"](vs, acts)
    assert vs1.contacts.shape == (BATCH, 4)
    for i in range(BATCH):
        s = fns["reset"](keys[i])
        np.testing.assert_allclose(vs.obs[i], s.obs, atol=1e-6)
        s1 = fns["step"](s, acts[i])
        np.testing.assert_allclose(vs1.data.qpos[i], s1.data.qpos, atol=1e-5)
        np.testing.assert_allclose(vs1.obs[i], s1.obs, atol=1e-5)


def test_bad_action_shape(env, fns, state0):
    for shape in [(11,), (12, 1), (), (2, 12)]:
        with pytest.raises(ValueError, match=r"\(12,\)"):
            fns["step"](state0, jnp.zeros(shape))
        with pytest.raises(ValueError, match=r"\(12,\)"):
            env.step(state0, np.zeros(shape))


# ------------------------------------------------------------------------ physics checks
def test_mjx_matches_c_mujoco(env, fns):
    """Same initial state and set-point sequence for 1 s: MJX and C MuJoCo agree."""
    _mjx_vs_c(env, fns)


def test_mjx_matches_c_mujoco_at_4ms():
    """The same at the gpu preset's 4 ms step (2 substeps a tick): the env's MjModel and
    its MJX copy carry the step, and the two simulators still agree."""
    env4 = ERS7Env("ers7_obstacles.xml", init_noise=0.03, timestep=0.004)
    assert env4.substeps == 2 and np.float32(env4.mjx_model.opt.timestep) == np.float32(0.004)
    _mjx_vs_c(env4, {"reset": jax.jit(env4.reset), "step": jax.jit(env4.step)})


def _mjx_vs_c(env, fns):
    s = fns["reset"](jax.random.PRNGKey(1))
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(s.data.qpos)
    d.ctrl[:] = np.asarray(s.data.ctrl)
    worst = 0.0
    for k in range(CONTROL_HZ):
        a = _gait(k, env.dt)
        s = fns["step"](s, jnp.asarray(a))
        d.ctrl[:] = a
        for _ in range(env.substeps):
            mujoco.mj_step(m, d)
        worst = max(worst, float(np.abs(np.asarray(s.data.qpos) - d.qpos).max()))
    assert worst < MJX_VS_C_ATOL, worst
    assert bool(s.valid) and not bool(s.fallen)
    np.testing.assert_allclose(s.obs, d.sensordata[env.sensor_adr], atol=MJX_VS_C_ATOL)
    c_contacts = d.sensordata[env.foot_contact_adr] > 0
    assert np.array_equal(np.asarray(foot_contacts(s)), c_contacts)


def test_mjx_matches_c_on_obstacle(env, fns):
    """Fore feet resting on the first obstacle (sphere-capsule contacts, MJX culls the
    foot-obstacle pairs to the 8 nearest): MJX and C MuJoCo still agree."""
    s = fns["reset"](jax.random.PRNGKey(0))
    qpos = s.data.qpos.at[0].set(0.3 - 0.098).at[2].add(0.012)
    s = s._replace(data=s.data.replace(qpos=qpos))
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(qpos)
    d.ctrl[:] = np.asarray(s.data.ctrl)
    worst = 0.0
    for _ in range(40):
        s = fns["step"](s, jnp.asarray(HOME))
        for _ in range(env.substeps):
            mujoco.mj_step(m, d)
        worst = max(worst, float(np.abs(np.asarray(s.data.qpos) - d.qpos).max()))
    pairs = {(m.geom(c.geom1).name, m.geom(c.geom2).name) for c in d.contact[:d.ncon]}
    assert ("LF_foot", "obstacle_00") in pairs and ("RF_foot", "obstacle_00") in pairs
    assert worst < MJX_VS_C_ATOL, worst
    assert np.all(np.asarray(foot_contacts(s)))


def test_mjx_stands_still(fns):
    """Short MJX check of the home pose (the 5 s check is in C MuJoCo, test_model.py)."""
    s = fns["reset"](jax.random.PRNGKey(2))
    home = jnp.asarray(HOME)
    z0 = float(s.height)
    for _ in range(60):                               # 0.48 s
        s = fns["step"](s, home)
    assert bool(s.valid) and not bool(s.fallen)
    assert abs(float(s.height) - z0) < 0.005 and abs(float(s.x)) < 0.005
    up_z = 1 - 2 * (s.quat[1] ** 2 + s.quat[2] ** 2)
    assert float(up_z) > math.cos(math.radians(5))
    assert np.all(np.asarray(foot_contacts(s)))
    assert float(jnp.abs(s.data.qvel).max()) < 0.05


def test_fall_flag_is_sticky(fns):
    s = fns["reset"](jax.random.PRNGKey(4))
    # turn the robot upside down, 0.3 m above the floor
    qpos = s.data.qpos.at[2].set(0.3).at[3:7].set(jnp.array([0.0, 1.0, 0.0, 0.0]))
    s = s._replace(data=s.data.replace(qpos=qpos))
    s = fns["step"](s, jnp.asarray(HOME))
    assert bool(s.fallen) and bool(s.valid)
    # put it back upright: still fallen
    s0 = fns["reset"](jax.random.PRNGKey(4))
    s = s._replace(data=s0.data)
    s = fns["step"](s, jnp.asarray(HOME))
    assert bool(s.fallen)


def test_fall_by_trunk_contact(fns):
    """Sitting: pitched 45 deg nose up, origin 9 cm high (neither too low nor too tilted),
    the rear of the trunk capsule touches the floor -> fallen."""
    s = fns["reset"](jax.random.PRNGKey(6))
    a = math.radians(-45.0) / 2
    qpos = s.data.qpos.at[2].set(0.09).at[3:7].set(
        jnp.array([math.cos(a), 0.0, math.sin(a), 0.0]))
    s = s._replace(data=s.data.replace(qpos=qpos))
    s = fns["step"](s, jnp.asarray(HOME))
    up_z = 1 - 2 * (s.quat[1] ** 2 + s.quat[2] ** 2)
    assert float(s.height) > 0.07 and float(up_z) > 0.5
    assert bool(s.fallen)


def test_invalid_state_is_sticky_and_finite(fns):
    s = fns["reset"](jax.random.PRNGKey(5))
    qvel = s.data.qvel.at[:].set(1e6)                  # blows up the integration
    s = s._replace(data=s.data.replace(qvel=qvel))
    s1 = fns["step"](s, jnp.asarray(HOME))
    assert not bool(s1.valid)
    for a in (s1.obs, s1.x, s1.height, s1.quat, s1.data.qpos):
        assert np.all(np.isfinite(np.asarray(a)))
    s2 = fns["step"](s1, jnp.asarray(HOME))
    assert not bool(s2.valid) and int(s2.t) == 2
    assert np.all(np.isfinite(np.asarray(s2.obs)))


def test_hold_last_finite_keeps_the_integration_state(env):
    """An invalid world keeps MuJoCo's integration state (C MuJoCo's mj_stateSize counts
    the same numbers) and its sensors from the old data; a valid one takes the new data."""
    from mujoco import mjx

    from neuroevo.simulation.envs import mjx_env

    m = env.mj_model
    old = mjx.make_data(m)
    sizes = sum(int(np.size(getattr(old, f))) for f in mjx_env.INTEGRATION_STATE)
    assert sizes == mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_INTEGRATION)
    new = old.replace(qpos=old.qpos + 1, qvel=old.qvel + 2, ctrl=old.ctrl + 3,
                      qacc_warmstart=old.qacc_warmstart + 4, time=old.time + 5,
                      sensordata=old.sensordata + 6, xpos=old.xpos + 7)
    held = mjx_env.hold_last_finite(jnp.asarray(False), new, old)
    for f in ("qpos", "qvel", "ctrl", "qacc_warmstart", "time", "sensordata"):
        np.testing.assert_array_equal(getattr(held, f), getattr(old, f), err_msg=f)
    np.testing.assert_array_equal(held.xpos, new.xpos)      # not read once frozen
    kept = mjx_env.hold_last_finite(jnp.asarray(True), new, old)
    for a, b in zip(jax.tree_util.tree_leaves(kept), jax.tree_util.tree_leaves(new)):
        np.testing.assert_array_equal(a, b)
