"""The tropism sensor (neuroevo/simulation/tropism.py) against hand-computed camera geometry."""
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from neuroevo.simulation import tropism as tr
from neuroevo.simulation.envs import ers7

BALL_SCENE = ers7.MODELS_DIR / "ers7_ball.xml"
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def pitched_mount(theta, pos=(0.2, 0.0, 0.2)):
    """A camera at ``pos`` on the trunk looking along +x, pitched ``theta`` down."""
    s, c = math.sin(theta), math.cos(theta)
    # columns: camera x = right (-y), y = up, z = backwards
    rot = np.array([[0.0, s, -c], [-1.0, 0.0, 0.0], [0.0, c, s]])
    return tr.CameraMount(np.array(pos), rot)


def test_straight_camera_angles_are_bearing_and_elevation():
    m = pitched_mount(0.0)
    for phi_deg, dist in ((0.0, 1.5), (20.0, 1.0), (-25.0, 0.7)):
        phi = math.radians(phi_deg)
        ball = np.array([0.2 + dist * math.cos(phi), dist * math.sin(phi), 0.2])
        r, ang = tr.measure(np.zeros(3), LEVEL, ball, m)
        assert ang[0] == pytest.approx(phi, abs=1e-12)
        assert r[0] == pytest.approx(phi / math.radians(tr.FOV_H_DEG / 2), abs=1e-12)
        assert r[1] == pytest.approx(0.0, abs=1e-12)
        assert r[2] == pytest.approx(2 * math.asin(0.04 / dist) / math.radians(tr.FOV_V_DEG))
        assert r[3] == 1.0


def test_pitched_camera_hand_computed():
    theta = math.radians(20.0)
    m = pitched_mount(theta)
    ball = np.array([1.3, 0.4, 0.04])
    dx, dy, dz = ball - np.array([0.2, 0.0, 0.2])
    depth = dx * math.cos(theta) - dz * math.sin(theta)
    up = dx * math.sin(theta) + dz * math.cos(theta)
    h, e = math.atan(dy / depth), math.atan(up / depth)
    r, ang = tr.measure(np.zeros(3), LEVEL, ball, m)
    np.testing.assert_allclose(ang, [h, e], atol=1e-12)
    np.testing.assert_allclose(r[:2], [h / math.radians(28.45), e / math.radians(22.6)],
                               atol=1e-12)
    # yawed trunk: the same ball rotated with it gives the same reading
    yaw = 0.7
    q = np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
    rz = tr.quat_to_mat(q)
    pos = np.array([0.3, -0.2, 0.0])
    r2, _ = tr.measure(pos, q, pos + rz @ ball, m)
    np.testing.assert_allclose(r2, r, atol=1e-12)


def test_field_of_view_edges_and_behind():
    m = pitched_mount(0.0)
    half = math.radians(tr.FOV_H_DEG / 2)
    inside = [math.tan(half - 1e-4), math.tan(half + 1e-4)]
    balls = np.array([[1.2, 1.0 * t, 0.2] for t in inside] + [[-0.8, 0.0, 0.2]])
    r, _ = tr.measure(np.zeros((3, 3)), np.tile(LEVEL, (3, 1)), balls, m)
    assert r[0, 3] == 1.0 and r[0, 0] == pytest.approx(1.0, abs=1e-3)
    np.testing.assert_array_equal(r[1:], 0.0)      # outside / behind: all inputs 0
    vhalf = math.radians(tr.FOV_V_DEG / 2)
    low = np.array([[1.2, 0.0, 0.2 - math.tan(vhalf - 1e-4)],
                    [1.2, 0.0, 0.2 - math.tan(vhalf + 1e-4)]])
    r, _ = tr.measure(np.zeros((2, 3)), np.tile(LEVEL, (2, 1)), low, m)
    assert r[0, 3] == 1.0 and r[0, 1] == pytest.approx(-1.0, abs=1e-3)
    np.testing.assert_array_equal(r[1], 0.0)


def test_mount_matches_mujoco_camera():
    mm = mujoco.MjModel.from_xml_path(str(BALL_SCENE))
    mount = tr.camera_mount(mm)
    d = mujoco.MjData(mm)
    rng = np.random.default_rng(1)
    q = rng.normal(size=4)
    d.qpos[:3] = [0.4, -0.3, 0.15]
    d.qpos[3:7] = q / np.linalg.norm(q)
    mujoco.mj_forward(mm, d)
    cid = mujoco.mj_name2id(mm, mujoco.mjtObj.mjOBJ_CAMERA, "nose")
    pos, axes = tr.camera_pose(d.qpos[:3], d.qpos[3:7], mount)
    np.testing.assert_allclose(pos, d.cam_xpos[cid], atol=1e-12)
    np.testing.assert_allclose(axes, d.cam_xmat[cid].reshape(3, 3), atol=1e-12)
    # the model's camera: at the muzzle front, pitched 20 deg down, 0.10 m before the head
    np.testing.assert_allclose(mount.pos, [0.0675 + 0.0604 + 0.100, 0, 0.0195 + 0.0525],
                               atol=1e-12)
    assert math.degrees(math.asin(mount.rot[0, 1])) == \
        pytest.approx(20.0, abs=1e-6)


def test_numpy_and_jax_agree():
    m = pitched_mount(math.radians(20.0))
    rng = np.random.default_rng(0)
    q = rng.normal(size=(64, 4)) * [1, 0.1, 0.1, 1]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    pos = rng.uniform(-0.5, 0.5, (64, 3)) * [1, 1, 0] + [0, 0, 0.14]
    ball = rng.uniform(-2, 2, (64, 3)) * [1, 1, 0] + [0, 0, 0.04]
    rn, _ = tr.measure(pos, q, ball, m)
    rj, _ = jax.jit(lambda a, b, c: tr.measure(a, b, c, m, xp=jnp))(
        jnp.asarray(pos, jnp.float32), jnp.asarray(q, jnp.float32),
        jnp.asarray(ball, jnp.float32))
    rj = np.asarray(rj)
    seen = (rn[:, 3] > 0) & (rj[:, 3] > 0)
    assert seen.sum() > 5 and (rn[:, 3] != rj[:, 3]).sum() <= 1   # a FOV edge may differ
    np.testing.assert_allclose(rj[seen], rn[seen], atol=2e-5)


def test_frames_delay_and_noise():
    # 30 frames/s at 125 Hz: frames start at ticks 0, 5, 9, 13, 17, 21, 25 (ceil(125 k / 30))
    cap = [bool(tr.frame_captured(t, 30.0)) for t in range(26)]
    assert [t for t, c in enumerate(cap) if c] == [math.ceil(125 * k / 30) for k in range(7)]
    fifo = tr.fifo_init(np.zeros((2, 4)))
    seen = []
    for t in range(26):
        frame = np.full((2, 4), float(t))
        fifo = tr.fifo_push(fifo, np.array([cap[t]] * 2), frame)
        seen.append(tr.fifo_read(fifo, np.array([0, 1]))[:, 0].copy())
    seen = np.array(seen)
    assert seen[7, 0] == 5 and seen[9, 0] == 9 and seen[12, 0] == 9   # held between frames
    assert seen[7, 1] == 0 and seen[9, 1] == 5 and seen[13, 1] == 9   # one frame older
    r = np.array([[0.5, -0.2, 0.1, 1.0], [0.0, 0.0, 0.0, 0.0]])
    n = tr.add_noise(r, np.full((2, 2), math.radians(1.0)))
    np.testing.assert_allclose(n[0, :2], [0.5 + 1 / 28.45, -0.2 + 1 / 22.6])
    np.testing.assert_array_equal(n[1], 0.0)      # unseen: no noise
    with pytest.raises(ValueError, match="delay_frames"):
        tr.CameraOptions(delay_frames=9).checked()
    o = tr.draw_options(np.random.default_rng(0), tr.CameraRanges(), 100)
    assert 25 <= o.fps.min() and o.fps.max() <= 30 and set(o.delay_frames) == {0, 1, 2}
