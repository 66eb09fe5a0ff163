"""The follow-ball task: walk to balls that the nose camera sees (``--task follow-ball``).

The network (``modules.RobotLayout(leg, tropism=4)``) gets, after the 12 joint angles,
the four tropism inputs of :mod:`neuroevo.simulation.tropism` (:data:`SENSOR_NAMES` order), each
scaled by :data:`TROPISM_INPUT_SCALE` (:func:`io_map`): the coordination module's
weights are bounded by ``coord_weight_limit`` (0.08), so the scale makes a tropism
synapse's full range worth up to 0.8 of connector activation.

An episode (:class:`BallTask`, driven by the C MuJoCo backend,
``backends.cmujoco.CMujocoRollout(task=...)``): world i draws ``n_balls`` balls from its
row key, each at a bearing ``U(-bearing_deg, bearing_deg)`` from the trunk heading and a
distance ``U(*distance)`` from the trunk centre, the first relative to the start pose,
each next one relative to the pose at which the previous was reached: within
``reach`` (0.15 m, horizontal) of the nose camera. The fitness keeps eq. 2's structure
with the forward displacement x(t) replaced by the progress toward the balls::

    F = sum_t sign(p(t)) p(t)^2 - alpha * c,
    p(t) = sum over reached balls of (d0_k - d_k(reached)) + d0_cur - d_cur(t)

d the horizontal nose-ball distance, d0 its value when the ball was put down (so p is
continuous, and grows by the straight distance walked toward each ball); c, the
direction changes, and the done mask are eq. 2's (:mod:`neuroevo.simulation.rollout`).

For protocols the balls can be fixed (``balls``: world xy per world, no new ball after
the last) or move (``path(t_s) -> (P, 2)``), and every tick can be recorded
(``record=True``: :attr:`BallTask.trace`).
"""
from __future__ import annotations

import math
from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from neuroevo.simulation import ball_jax, episode, tropism
from neuroevo.simulation.config import TASKS
from neuroevo.simulation.envs import ers7

__all__ = ["TASKS", "TROPISM_INPUT_SCALE", "REACH_RADIUS", "SENSOR_NAMES", "io_map",
           "BallTask", "Trace", "controller_to_genome", "is_ball_controller"]

#: a_in = TROPISM_INPUT_SCALE * sensor value for the tropism inputs.
TROPISM_INPUT_SCALE = 10.0
#: m, horizontal nose-ball distance at which a ball counts as reached.
REACH_RADIUS = 0.15
#: The network's sensor names: the 12 joint angles, then the tropism sensor's values.
SENSOR_NAMES = tuple(ers7.SENSOR_NAMES) + tropism.INPUT_NAMES


def io_map(io=None) -> dict:
    """The sensor / servo maps of a tropism network (the keyword arguments of a
    ``controller.Controller``'s maps, ``rollout.make_spec``): ``io`` (default
    ``ers7.default_io()``) with the four tropism inputs (scale :data:`TROPISM_INPUT_SCALE`,
    offset 0) after the 12 joint angles."""
    io = ers7.default_io() if io is None else io
    get = io.__getitem__ if hasattr(io, "keys") else lambda k: getattr(io, k)
    k = tropism.N_INPUTS
    return {"input_scale": np.concatenate([np.asarray(get("input_scale"), np.float32),
                                           np.full(k, TROPISM_INPUT_SCALE, np.float32)]),
            "input_offset": np.concatenate([np.asarray(get("input_offset"), np.float32),
                                            np.zeros(k, np.float32)]),
            "output_scale": np.asarray(get("output_scale"), np.float32),
            "output_offset": np.asarray(get("output_offset"), np.float32)}


class Trace(NamedTuple):
    """One recorded episode, every tick t = 1 .. T (after its physics): arrays (T, P, ...)."""

    pose: np.ndarray       # (T, P, 3) trunk x, y, heading
    nose: np.ndarray       # (T, P, 2) nose camera x, y
    ball: np.ndarray       # (T, P, 2) current ball x, y
    dist: np.ndarray       # (T, P) nose-ball horizontal distance
    reached: np.ndarray    # (T, P) balls reached so far
    seen: np.ndarray       # (T, P) the network's ball_seen input at the tick


#: (P, 2) keys -> (P, MAX_BALLS, 2) uniforms in [0, 1): bearing and distance of each ball
_draws = jax.jit(jax.vmap(ball_jax.ball_uniforms))


class BallTask:
    """Host state of one episode of P worlds (numpy; module docstring).

    mj_model: the ERS-7 model (its nose camera, :func:`tropism.camera_mount`).
    camera: :class:`tropism.CameraOptions` (scalars or (P,)); camera_ranges: a
      :class:`tropism.CameraRanges` to draw the options per world at every reset instead.
    reach, n_balls (<= ``ball_jax.MAX_BALLS``), distance (m, min, max), bearing_deg: the ball draws.
    balls: optional fixed balls, world xy (P, n, 2) (or (n, 2) for every world); path:
      optional ``f(t_seconds) -> (P, 2)`` world xy of a moving ball (no reaching).
    record: keep a :class:`Trace` of every episode (``trace``).
    The backend calls :meth:`reset`, then per tick :meth:`inputs` and :meth:`update`.
    """

    def __init__(self, mj_model, *, camera: tropism.CameraOptions = tropism.CameraOptions(),
                 camera_ranges: Optional[tropism.CameraRanges] = None,
                 reach: float = REACH_RADIUS, n_balls: int = 16,
                 distance: tuple = (0.5, 1.5), bearing_deg: float = 100.0,
                 balls=None, path: Optional[Callable] = None, record: bool = False,
                 control_hz: float = ers7.CONTROL_HZ):
        if not 1 <= int(n_balls) <= ball_jax.MAX_BALLS:
            raise ValueError(f"n_balls = {n_balls}: allowed 1 .. {ball_jax.MAX_BALLS}")
        if not (0 < distance[0] <= distance[1]):
            raise ValueError(f"distance = {distance}: allowed 0 < min <= max (m)")
        if not 0 <= bearing_deg <= 180:
            raise ValueError(f"bearing_deg = {bearing_deg}: allowed 0 .. 180")
        if reach <= 0:
            raise ValueError(f"reach = {reach}: allowed > 0 m")
        self.mount = tropism.camera_mount(mj_model)
        self.camera = camera.checked()
        self.camera_ranges = camera_ranges
        self.reach, self.n_balls = float(reach), int(n_balls)
        self.distance, self.bearing = tuple(map(float, distance)), math.radians(bearing_deg)
        self.balls = None if balls is None else np.asarray(balls, np.float64)
        self.path, self.record, self.hz = path, bool(record), float(control_hz)

    # --------------------------------------------------------------- geometry
    def _nose(self, root):
        pos, _ = tropism.camera_pose(root[:, :3], root[:, 3:7], self.mount)
        return pos[:, :2]

    def _measure(self, root):
        ball = np.concatenate([self.ball, np.full((len(self.ball), 1), tropism.BALL_RADIUS)],
                              axis=1)
        r, _ = tropism.measure(root[:, :3], root[:, 3:7], ball, self.mount)
        return r

    def _place(self, root, which):
        """Put ball ``self.k[which]`` of the worlds ``which`` relative to their pose."""
        i = np.flatnonzero(which)
        if self.balls is not None:
            b = np.broadcast_to(self.balls, (self.p,) + self.balls.shape[-2:])
            k = np.minimum(self.k[i], b.shape[1] - 1)
            self.ball[i] = b[i, k]
        else:
            u = self.u[i, np.minimum(self.k[i], self.n_balls - 1)]
            head = ers7.heading(root[i, 3:7])
            ang = head + self.bearing * (2 * u[:, 0] - 1)
            d = self.distance[0] + (self.distance[1] - self.distance[0]) * u[:, 1]
            self.ball[i] = root[i, :2] + d[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1)
        self.d0[i] = np.linalg.norm(self.ball[i] - self._nose(root[i]), axis=1)

    # --------------------------------------------------------------- episode
    def reset(self, rows, root):
        """New episode: rows (P, 2) the worlds' PRNG keys, root (P, 7) trunk qpos."""
        rows = np.asarray(rows)
        self.p = p = rows.shape[0]
        self.rng = np.random.default_rng(rows.astype(np.uint64).ravel().tolist())
        cam = (self.camera if self.camera_ranges is None
               else tropism.draw_options(self.rng, self.camera_ranges, p))
        self.fps = np.broadcast_to(np.asarray(cam.fps, np.float64), (p,))
        self.delay = np.broadcast_to(np.asarray(cam.delay_frames), (p,))
        self.noise = np.radians(np.broadcast_to(np.asarray(cam.noise_deg, np.float64), (p,)))
        self.u = np.asarray(_draws(jnp.asarray(rows)), np.float64)
        self.k = np.zeros(p, np.int64)
        self.base = np.zeros(p)
        self.ball = np.zeros((p, 2))
        self.d0 = np.zeros(p)
        if self.path is not None:
            self.ball[:] = self.path(0.0)
            self.d0[:] = np.linalg.norm(self.ball - self._nose(root), axis=1)
        else:
            self._place(root, np.ones(p, bool))
        self.meas = self._measure(root)
        self.fifo = tropism.fifo_init(self.meas)
        self.now = tropism.fifo_read(self.fifo, self.delay)
        self._rec = [] if self.record else None
        self.x0 = np.zeros(p, np.float32)

    def inputs(self, t: int, q):
        """The network inputs of tick t: joint angles q (P, 12), then the frame it sees."""
        cap = np.asarray(tropism.frame_captured(t, self.fps, self.hz))
        if cap.any():
            frame = tropism.add_noise(self.meas, self.rng.standard_normal((self.p, 2))
                                      * self.noise[:, None])
            self.fifo = tropism.fifo_push(self.fifo, cap, frame)
            self.now = tropism.fifo_read(self.fifo, self.delay)
        return np.concatenate([q, self.now.astype(q.dtype)], axis=1)

    def update(self, t: int, root, on):
        """After tick t's physics: trunk qpos root (P, 7), on (P,) worlds still counting.
        Advances reached balls and returns the progress p (P,) float32 (eq. 2's x)."""
        root = np.asarray(root, np.float64)
        on = np.asarray(on, bool)
        nose = self._nose(root)
        if self.path is not None:
            self.ball[:] = self.path((t + 1) / self.hz)
        d = np.linalg.norm(self.ball - nose, axis=1)
        if self.path is None:
            hit = on & (d < self.reach)
            if self.balls is not None:
                hit &= self.k < self.balls.shape[-2]
            if hit.any():
                self.base[hit] += self.d0[hit] - d[hit]
                self.k[hit] += 1
                more = hit & ((self.k < self.balls.shape[-2]) if self.balls is not None
                              else np.ones(self.p, bool))
                self._place(root, more)
                stay = hit & ~more     # the last fixed ball: progress stops counting it
                self.d0[stay] = d[stay]
                d = np.where(more, np.linalg.norm(self.ball - nose, axis=1), d)
        progress = self.base + self.d0 - d
        self.meas = self._measure(root)
        if self._rec is not None:
            self._rec.append((np.stack([root[:, 0], root[:, 1], ers7.heading(root[:, 3:7])], 1),
                              nose, self.ball.copy(), d, self.k.copy(), self.now[:, 3].copy()))
        return progress.astype(np.float32)

    @property
    def trace(self) -> Optional[Trace]:
        """The last episode's :class:`Trace` (``record=True``), None before one ran."""
        rec = getattr(self, "_rec", None)
        return Trace(*(np.stack(x) for x in zip(*rec))) if rec else None


def is_ball_controller(ctrl) -> bool:
    """Whether a controller (Controller, dict or path) reads the tropism sensor."""
    from neuroevo.core import export

    return set(tropism.INPUT_NAMES) <= set(export.as_controller(ctrl).sensors)


def _in_task_order(ctrl):
    """A follow-ball controller (Controller, dict or path) with its inputs in
    :data:`SENSOR_NAMES` order (the 12 joints, then the tropism values) and its outputs
    in joint order; ValueError naming the file when it lacks a tropism input."""
    from neuroevo.core import controller, export

    c = export.as_controller(ctrl)
    missing = [n for n in tropism.INPUT_NAMES if n not in c.sensors]
    if missing:
        raise ValueError(f"{c.source}: not a follow-ball controller, no inputs {missing}")
    return controller.reorder(c, SENSOR_NAMES, ers7.JOINT_NAMES)


def controller_to_genome(ctrl, capacity: int | None = None):
    """A follow-ball controller -> ``(Genome, wiring)`` for the C backend with a
    :class:`BallTask`: its inputs in :data:`SENSOR_NAMES` order, outputs in joint order,
    float32 (``controller.reorder``, ``controller.cast``), padded to ``capacity`` neuron
    slots if given (``controller.pad``), the genome ``network.from_controller`` of that.
    Raises ValueError naming the file when it lacks a tropism input."""
    from neuroevo.core import controller, network

    c = controller.cast(_in_task_order(ctrl), np.float32)
    if capacity is not None:
        c = controller.pad(c, capacity)
    return network.from_controller(c), c


class BallEpisode(episode.Trials):
    """One C MuJoCo run of a follow-ball controller with balls to follow (the viewer and
    videos of ``experiments/replay.py``): a one-run :class:`episode.Trials` (``view``
    on) whose task is a one-world :class:`BallTask` (the tropism inputs; random balls
    from ``seed``, a new one when reached), the scene's ``ball`` mocap body moved to the
    current ball after every tick. ``b`` the binding of the joint inputs; ``reached``
    the balls reached so far."""

    def __init__(self, ctrl, scene=None, seed: int = 0, noise: float = 0.0, **task_kw):
        import mujoco

        c = _in_task_order(ctrl)
        n = len(ers7.SENSOR_NAMES)
        joints = c._replace(input_index=np.asarray(c.input_index)[:n],
                            input_scale=np.asarray(c.input_scale)[:n],
                            input_offset=np.asarray(c.input_offset)[:n],
                            info=c.info.replace(sensors=tuple(c.sensors[:n])))
        b = episode.bind_controller(joints, scene)
        super().__init__(b, c, float(noise), [np.random.default_rng(seed)],
                         task=BallTask(b.model, **task_kw), view=True)
        bid = mujoco.mj_name2id(b.model, mujoco.mjtObj.mjOBJ_BODY, "ball")
        self._mocap = int(b.model.body_mocapid[bid]) if bid >= 0 else -1
        r = b.world.root_qpos_adr
        self.task.reset(np.asarray(jax.random.PRNGKey(seed))[None], self.w.qpos[:, r:r + 7])
        self.reached = 0
        self._show()

    def _show(self):
        if self._mocap >= 0:
            self.w.batch.bind("mocap_pos")[0, self._mocap] = [*self.task.ball[0],
                                                              tropism.BALL_RADIUS]
            self._sync()

    def tick(self, ids=None, record=None):
        super().tick(ids, record)
        self.reached = int(self.task.k[0])
        self._show()
