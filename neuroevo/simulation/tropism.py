"""The visual tropism sensor: where the ball is in the ERS-7's nose camera, by geometry.

No rendering: the ball's centre is projected into the camera of ``models/ers7.xml``
(``<camera name="nose">`` on the head, welded to the trunk, so its pose is the trunk
pose composed with a fixed mount, :func:`camera_mount`). The same maths runs in numpy
(the C MuJoCo backend, the protocol) and in jax (``xp=jax.numpy``).

The sensor's four values (:data:`INPUT_NAMES`, the order of the network's tropism
inputs, after the 12 joint angles)::

    ball_bearing    horizontal image angle / half the horizontal FOV   [-1, 1], > 0: left
    ball_elevation  vertical image angle / half the vertical FOV       [-1, 1], > 0: up
    ball_size       apparent diameter 2 asin(r / distance) / vertical FOV   [0, 1]
    ball_seen       1 when the ball's centre is in front of the camera and inside the
                    field of view (|angles| <= half the FOV), else 0

all four 0 when the ball is not seen. Image angles are those of a pinhole camera:
``atan(x / depth)`` and ``atan(y / depth)`` with (x, y) the ball's offset across the
optical axis, right and up. Field of view: Sony's 56.9 x 45.2 deg for the ERS-7.

Timing (:class:`CameraOptions`): the camera takes a frame at ``fps`` (30 frames/s;
control ticks of 1/125 s whose start crosses a frame boundary, :func:`frame_captured`),
the network sees the frame ``delay_frames`` frames old (:func:`fifo_push`,
:func:`fifo_read`: a per-world queue, filled at reset with the reset frame) and holds it
between frames; Gaussian noise of ``noise_deg`` is added to both image angles of every
frame (before normalising; the seen flag and the size are the true ones). Each option is
a scalar or one value per world (leading axis P): :func:`draw_options` draws them per
world from :class:`CameraRanges`, for domain randomisation.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

__all__ = ["FOV_H_DEG", "FOV_V_DEG", "BALL_RADIUS", "CAMERA_NAME", "INPUT_NAMES",
           "N_INPUTS", "MAX_DELAY_FRAMES", "CameraMount", "camera_mount", "quat_to_mat",
           "camera_pose", "measure", "CameraOptions", "CameraRanges", "draw_options",
           "frame_captured", "fifo_init", "fifo_push", "fifo_read", "add_noise"]

#: Field of view of the ERS-7 camera (Sony), degrees.
FOV_H_DEG = 56.9
FOV_V_DEG = 45.2
#: m, the ball of models/ers7_ball.xml (8 cm across).
BALL_RADIUS = 0.04
#: The camera of models/ers7.xml that the sensor models.
CAMERA_NAME = "nose"
#: Sensor names of the tropism inputs, in the order the network and the C ABI get them.
INPUT_NAMES = ("ball_bearing", "ball_elevation", "ball_size", "ball_seen")
N_INPUTS = len(INPUT_NAMES)
#: Longest frame delay a queue holds (:func:`fifo_init`).
MAX_DELAY_FRAMES = 4


class CameraMount(NamedTuple):
    """The camera in the trunk frame: ``pos`` (3,) m, ``rot`` (3, 3) whose columns are
    the camera's x (right), y (up) and z (backwards: it looks along -z) axes."""

    pos: Any
    rot: Any


def camera_mount(m, camera: str = CAMERA_NAME, trunk: str = "trunk") -> CameraMount:
    """The :class:`CameraMount` of camera ``camera`` on body ``trunk`` of MjModel ``m``
    (float64). The camera must be welded to the trunk (the ERS-7's head has no joints):
    its pose relative to the trunk is read once at the model's reference configuration.
    Raises ValueError naming the camera / body when the model lacks them."""
    import mujoco

    cid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, trunk)
    if cid < 0 or bid < 0:
        raise ValueError(f"model has no camera {camera!r} or no body {trunk!r} "
                         f"(the tropism sensor needs models/ers7.xml's nose camera)")
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    rt = d.xmat[bid].reshape(3, 3)
    rc = d.cam_xmat[cid].reshape(3, 3)
    return CameraMount(pos=rt.T @ (d.cam_xpos[cid] - d.xpos[bid]), rot=rt.T @ rc)


def quat_to_mat(q, xp=np):
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4) (w, x, y, z)."""
    w, x, y, z = (q[..., i] for i in range(4))
    rows = [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]
    return xp.stack([xp.stack(r, axis=-1) for r in rows], axis=-2)


def camera_pose(root_pos, root_quat, mount: CameraMount, xp=np):
    """World position (..., 3) and axes (..., 3, 3) (columns x, y, z) of the camera from
    the trunk position (..., 3) and orientation (..., 4) (the freejoint's qpos)."""
    r = quat_to_mat(root_quat, xp)
    pos = root_pos + xp.einsum("...ij,j->...i", r, xp.asarray(mount.pos, r.dtype))
    return pos, xp.einsum("...ij,jk->...ik", r, xp.asarray(mount.rot, r.dtype))


def measure(root_pos, root_quat, ball_pos, mount: CameraMount, xp=np,
            radius: float = BALL_RADIUS, fov_h_deg: float = FOV_H_DEG,
            fov_v_deg: float = FOV_V_DEG):
    """The noiseless sensor reading (..., 4) in :data:`INPUT_NAMES` order (module
    docstring) of a ball centred at ``ball_pos`` (..., 3), for trunk poses ``root_pos``
    (..., 3), ``root_quat`` (..., 4). Also returns the image angles (..., 2), rad
    (horizontal > 0 left, vertical > 0 up; meaningful where seen), for :func:`add_noise`."""
    c, rc = camera_pose(root_pos, root_quat, mount, xp)
    v = xp.einsum("...ji,...j->...i", rc, ball_pos - c)   # camera frame: R^T (b - c)
    depth = -v[..., 2]
    safe = xp.where(depth > 0, depth, 1.0)
    h = xp.arctan(-v[..., 0] / safe)      # camera x is right: left is -x
    e = xp.arctan(v[..., 1] / safe)
    half_h, half_v = math.radians(fov_h_deg) / 2, math.radians(fov_v_deg) / 2
    seen = (depth > 0) & (xp.abs(h) <= half_h) & (xp.abs(e) <= half_v)
    dist = xp.sqrt(xp.sum(v * v, axis=-1))
    size = 2 * xp.arcsin(xp.clip(radius / xp.maximum(dist, radius), 0.0, 1.0)) \
        / math.radians(fov_v_deg)
    zero = xp.zeros_like(h)
    out = xp.stack([xp.where(seen, h / half_h, zero), xp.where(seen, e / half_v, zero),
                    xp.where(seen, xp.minimum(size, 1.0), zero),
                    seen.astype(h.dtype)], axis=-1)
    return out, xp.stack([h, e], axis=-1)


def add_noise(reading, noise_rad, xp=np, fov_h_deg: float = FOV_H_DEG,
              fov_v_deg: float = FOV_V_DEG):
    """``reading`` (..., 4) with Gaussian image-angle noise ``noise_rad`` (..., 2) (the
    caller's draws times the noise width, rad) added to bearing and elevation where the
    ball is seen, clipped to [-1, 1]."""
    seen = reading[..., 3] > 0
    scale = xp.asarray([math.radians(fov_h_deg) / 2, math.radians(fov_v_deg) / 2],
                       reading.dtype)
    be = xp.clip(reading[..., :2] + noise_rad / scale, -1.0, 1.0)
    be = xp.where(seen[..., None], be, reading[..., :2])
    return xp.concatenate([be, reading[..., 2:]], axis=-1)


class CameraOptions(NamedTuple):
    """Camera timing and noise; each a scalar or (P,) per world (module docstring)."""

    fps: Any = 30.0            # frames/s
    delay_frames: Any = 1      # frames between capture and use, 0 .. MAX_DELAY_FRAMES
    noise_deg: Any = 0.0       # Gaussian noise (std) of both image angles, deg

    def checked(self) -> "CameraOptions":
        """Raise ValueError naming the option and its allowed range when out of it."""
        fps, d, n = (np.asarray(x) for x in self)
        if not (np.all(fps > 0) and np.all(fps <= 125)):
            raise ValueError(f"camera fps = {fps}: allowed (0, 125] frames/s")
        if not (np.all(d == np.round(d)) and np.all(d >= 0) and np.all(d <= MAX_DELAY_FRAMES)):
            raise ValueError(f"camera delay_frames = {d}: allowed whole numbers "
                             f"0 .. {MAX_DELAY_FRAMES}")
        if not (np.all(n >= 0) and np.all(np.isfinite(n))):
            raise ValueError(f"camera noise_deg = {n}: allowed >= 0 deg")
        return self


class CameraRanges(NamedTuple):
    """Per-world camera draws for domain randomisation (:func:`draw_options`):
    fps ``U(fps_min, fps_max)``, delay ``U{delay_min .. delay_max}`` frames, noise
    ``U(0, noise_deg_max)`` deg."""

    fps_min: float = 25.0
    fps_max: float = 30.0
    delay_min: int = 0
    delay_max: int = 2
    noise_deg_max: float = 2.0


def draw_options(rng: np.random.Generator, ranges: CameraRanges, p: int) -> CameraOptions:
    """(P,) per-world :class:`CameraOptions` drawn from ``ranges`` with numpy ``rng``."""
    opts = CameraOptions(fps=rng.uniform(ranges.fps_min, ranges.fps_max, p),
                         delay_frames=rng.integers(ranges.delay_min, ranges.delay_max + 1, p),
                         noise_deg=rng.uniform(0.0, ranges.noise_deg_max, p))
    return opts.checked()


def frame_captured(t, fps, control_hz: float = 125.0, xp=np):
    """Whether control tick ``t`` (an int) starts a new camera frame: tick 0 always,
    else when ``floor(t fps / hz)`` passes ``floor((t - 1) fps / hz)``; (P,) bool for
    per-world ``fps`` (P,)."""
    fps = xp.asarray(fps, xp.float64 if xp is np else None)
    k = xp.floor(t * fps / control_hz)
    k_prev = xp.floor((t - 1) * fps / control_hz)
    return (t == 0) | (k > k_prev)


def fifo_init(reading, max_delay: int = MAX_DELAY_FRAMES, xp=np):
    """The frame queue (P, max_delay + 1, 4) filled with the reset frame (P, 4)."""
    return xp.repeat(reading[:, None, :], max_delay + 1, axis=1)


def fifo_push(fifo, captured, reading, xp=np):
    """Append frame ``reading`` (P, 4) where ``captured`` (P,) (the oldest drops)."""
    shifted = xp.concatenate([fifo[:, 1:], reading[:, None, :]], axis=1)
    return xp.where(xp.asarray(captured)[:, None, None], shifted, fifo)


def fifo_read(fifo, delay_frames, xp=np):
    """The frame ``delay_frames`` (scalar or (P,)) older than the newest, (P, 4)."""
    p, n = fifo.shape[0], fifo.shape[1]
    idx = n - 1 - xp.broadcast_to(xp.asarray(delay_frames).astype(xp.int32), (p,))
    return xp.take_along_axis(fifo, idx[:, None, None], axis=1)[:, 0]
