"""The follow-ball task inside the MJX rollout: one world's :class:`ball.BallTask` episode
as pure jax functions, vmapped and scanned with the rollout (``make_rollout(task=...)``).

:class:`JaxBallTask` takes its settings from a host :class:`ball.BallTask` (reach, ball
draws, camera options or ranges, the nose camera's mount), so both backends run the same
task from one object. Per world (row key ``key``):

* the balls: the same :data:`MAX_BALLS` uniform pairs as the C backend
  (:func:`ball_uniforms`: bearing and distance of each ball), so both put down the same
  balls for the same poses;
* with ``camera_ranges`` the camera's rate, frame delay and noise width are drawn from
  ``key`` (jax draws; the C backend draws them with numpy from the row keys: same ranges,
  other values); without, the scalars of ``camera``;
* the image-angle noise of frame t: ``normal(fold_in(key', t))`` (likewise other values
  than the C backend's numpy stream, the same distribution).

The tick order is the C backend's: :meth:`inputs` before the network (a frame captured at
tick t holds the reading after tick t - 1's physics, seen ``delay`` frames later), then
the physics, then :meth:`update` (reached balls, the next ball, eq. 2's progress).
Fixed or moving balls (``balls``, ``path``: the protocol's) and ``record`` are the C
backend's alone.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from neuroevo.simulation import tropism

__all__ = ["MAX_BALLS", "BallState", "JaxBallTask", "ball_uniforms", "for_rollout"]

#: balls an episode can draw (a task's ``n_balls`` is at most this)
MAX_BALLS = 64
_BALL_SALT = 0xBA11
_CAMERA_SALT = 0xCA3E
_NOISE_SALT = 0x0015E


def ball_uniforms(key) -> jax.Array:
    """(MAX_BALLS, 2) uniforms in [0, 1) of a world's row ``key``: bearing and distance of
    each ball it puts down (both backends)."""
    return jax.random.uniform(jax.random.fold_in(key, _BALL_SALT), (MAX_BALLS, 2))


class BallState(NamedTuple):
    """One world's task state (a pytree; the rollout's scan carries it)."""

    u: jax.Array        # (MAX_BALLS, 2) uniforms: bearing and distance of each ball
    k: jax.Array        # () int32, balls reached
    base: jax.Array     # () progress of the reached balls, m
    ball: jax.Array     # (2,) current ball, world x, y
    d0: jax.Array       # () nose-ball distance when the current ball was put down
    meas: jax.Array     # (4,) the reading of the last pose (the next frame's content)
    fifo: jax.Array     # (MAX_DELAY_FRAMES + 1, 4) captured frames, newest last
    now: jax.Array      # (4,) the frame the network sees
    fps: jax.Array      # () frames/s
    delay: jax.Array    # () int32, frames
    noise: jax.Array    # () image-angle noise, rad
    key: jax.Array      # the noise stream's key


class JaxBallTask:
    """The jax form of a host ``ball.BallTask`` (module docstring). Raises ValueError for
    the host task's fixed or moving balls, recording or per-world camera arrays."""

    def __init__(self, task):
        if task.balls is not None or task.path is not None or task.record:
            raise ValueError("the MJX rollout's ball task draws its balls: fixed balls, "
                             "a ball path and recording are options of the cmujoco backend")
        cam = task.camera
        if task.camera_ranges is None and any(np.ndim(x) for x in cam):
            raise ValueError(f"camera options {cam}: the MJX rollout takes scalars (or "
                             f"camera_ranges to draw them per world)")
        self.mount = tropism.CameraMount(pos=np.asarray(task.mount.pos, np.float32),
                                         rot=np.asarray(task.mount.rot, np.float32))
        self.reach, self.n_balls = float(task.reach), int(task.n_balls)
        self.distance, self.bearing = task.distance, float(task.bearing)
        self.camera, self.ranges, self.hz = cam, task.camera_ranges, float(task.hz)

    # ------------------------------------------------------------- geometry
    def _nose(self, root):
        pos, _ = tropism.camera_pose(root[:3], root[3:7], self.mount, xp=jnp)
        return pos[:2]

    def _measure(self, root, ball):
        b = jnp.concatenate([ball, jnp.full((1,), tropism.BALL_RADIUS, ball.dtype)])
        return tropism.measure(root[:3], root[3:7], b, self.mount, xp=jnp)[0]

    def _place(self, s: BallState, root, which) -> BallState:
        """``s`` with ball ``k`` put down relative to pose ``root`` where ``which``."""
        from neuroevo.simulation.envs import ers7   # (mujoco.mjx: not at import)

        u = s.u[jnp.minimum(s.k, self.n_balls - 1)]
        ang = ers7.heading(root[3:7]) + self.bearing * (2 * u[0] - 1)
        lo, hi = self.distance
        d = lo + (hi - lo) * u[1]
        ball = jnp.where(which, root[:2] + d * jnp.stack([jnp.cos(ang), jnp.sin(ang)]), s.ball)
        d0 = jnp.where(which, jnp.linalg.norm(ball - self._nose(root)), s.d0)
        return s._replace(ball=ball, d0=d0)

    def _camera(self, key):
        if self.ranges is None:
            c = self.camera
            return (jnp.float32(c.fps), jnp.int32(c.delay_frames),
                    jnp.float32(math.radians(float(c.noise_deg))))
        r = self.ranges
        k1, k2, k3 = jax.random.split(jax.random.fold_in(key, _CAMERA_SALT), 3)
        fps = jax.random.uniform(k1, (), jnp.float32, r.fps_min, r.fps_max)
        delay = jax.random.randint(k2, (), r.delay_min, r.delay_max + 1, jnp.int32)
        noise = jax.random.uniform(k3, (), jnp.float32, 0.0, r.noise_deg_max)
        return fps, delay, jnp.radians(noise)

    # -------------------------------------------------------------- episode
    def init(self, key, root) -> BallState:
        """Pure. The task at reset: ``key`` the world's row key, ``root`` (7,) trunk qpos."""
        root = jnp.asarray(root, jnp.float32)
        u = ball_uniforms(key)
        fps, delay, noise = self._camera(key)
        zero = jnp.zeros((), jnp.float32)
        s = BallState(u=u, k=jnp.zeros((), jnp.int32), base=zero, ball=jnp.zeros(2, jnp.float32),
                      d0=zero, meas=jnp.zeros(4, jnp.float32),
                      fifo=jnp.zeros((tropism.MAX_DELAY_FRAMES + 1, 4), jnp.float32),
                      now=jnp.zeros(4, jnp.float32), fps=fps, delay=delay, noise=noise,
                      key=jax.random.fold_in(key, _NOISE_SALT))
        s = self._place(s, root, jnp.ones((), bool))
        meas = self._measure(root, s.ball)
        fifo = tropism.fifo_init(meas[None], xp=jnp)
        return s._replace(meas=meas, fifo=fifo[0],
                          now=tropism.fifo_read(fifo, delay, xp=jnp)[0])

    def inputs(self, s: BallState, t, q):
        """Pure. The network inputs of tick ``t``: joint angles ``q`` (12,), then the
        frame the camera shows (a new one captured when the frame clock ticks) ->
        ((16,), state)."""
        cap = tropism.frame_captured(t, s.fps, self.hz, xp=jnp)
        noise = jax.random.normal(jax.random.fold_in(s.key, t), (2,), jnp.float32) * s.noise
        frame = tropism.add_noise(s.meas, noise, xp=jnp)
        fifo = tropism.fifo_push(s.fifo[None], cap[None], frame[None], xp=jnp)
        now = jnp.where(cap, tropism.fifo_read(fifo, s.delay, xp=jnp)[0], s.now)
        s = s._replace(fifo=fifo[0], now=now)
        return jnp.concatenate([q, now.astype(q.dtype)]), s

    def update(self, s: BallState, t, root, on):
        """Pure. After tick ``t``'s physics: trunk qpos ``root`` (7,), ``on`` the world
        still counts. Reached balls advance (the next is put down) -> (state, progress:
        eq. 2's x, float32)."""
        root = jnp.asarray(root, jnp.float32)
        nose = self._nose(root)
        d = jnp.linalg.norm(s.ball - nose)
        hit = on & (d < self.reach)
        s = s._replace(base=s.base + jnp.where(hit, s.d0 - d, 0.0),
                       k=s.k + hit.astype(jnp.int32))
        s = self._place(s, root, hit)
        d = jnp.where(hit, jnp.linalg.norm(s.ball - nose), d)
        return s._replace(meas=self._measure(root, s.ball)), s.base + s.d0 - d


def for_rollout(task, spec) -> JaxBallTask:
    """The :class:`JaxBallTask` of host task ``task`` for a rollout of wiring ``spec``,
    which must take the 12 joint angles and the tropism inputs (``ball.io_map``);
    ValueError otherwise."""
    from neuroevo.simulation.envs import ers7

    n_in = int(np.shape(spec.input_index)[-1])
    if n_in != len(ers7.SENSOR_NAMES) + tropism.N_INPUTS:
        raise ValueError(f"a follow-ball rollout needs a wiring of "
                         f"{len(ers7.SENSOR_NAMES) + tropism.N_INPUTS} inputs (the joint "
                         f"angles, then the tropism's: ball.io_map), got {n_in}")
    return JaxBallTask(task)
