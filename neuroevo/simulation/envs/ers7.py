"""MJX environment of the Sony Aibo ERS-7 (models/ers7.xml), MuJoCo Playground style.

Host work (XML loading, name checks, ids, ``mjx.put_model``) happens once in
:class:`ERS7Env.__init__`; :meth:`ERS7Env.reset` and :meth:`ERS7Env.step` are pure,
jittable and vmappable functions of their arguments (the env object only holds
constants).

Conventions (docs/ARCHITECTURE.md): leg order ``LEGS``; 12 joints / actuators / sensors
in the order LF_j1, LF_j2, LF_j3, RF_j1, ... RH_j3; SI units (m, s, rad, N*m); control
rate 125 Hz (8 ms), ``substeps`` physics steps per control tick. The motor model (servo
gains, torque limit 0.43 N*m, speed limit 4.99 rad/s through joint damping) lives in
the MJCF, so C MuJoCo and MJX simulate the same robot.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple, Optional, Union

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from neuroevo.core import files
from neuroevo.simulation.envs.mjx_env import (MjxEnv, apply_overrides, hold_last_finite,
                                               substeps_per_tick)

__all__ = [
    "LEGS", "JOINT_NAMES", "SENSOR_NAMES", "FOOT_GEOMS", "OBSTACLE_PREFIX", "HOME",
    "OUTPUT_SCALE", "CONTROL_HZ", "MODELS_DIR", "MIN_HEIGHT", "MAX_TILT_DEG", "default_io",
    "EnvState", "ERS7Env", "foot_contacts", "fall_check", "resolve_model_path",
    "MAX_QVEL", "World", "bind", "Observation", "observe", "valid_state", "perturbed_joints",
    "joint_noise", "heading", "up_z",
]

LEGS = ("LF", "RF", "LH", "RH")
"""Leg order everywhere: left fore, right fore, left hind, right hind."""

JOINT_NAMES = tuple(f"{leg}_j{k}" for leg in LEGS for k in (1, 2, 3))
"""The 12 joint (= actuator) names: J1 fore/aft, J2 abduction, J3 knee per leg."""

SENSOR_NAMES = tuple(f"{n}_pos" for n in JOINT_NAMES)
"""The 12 joint angle sensors (S1-S3 per leg), same order as ``JOINT_NAMES``."""

FOOT_GEOMS = tuple(f"{leg}_foot" for leg in LEGS)
FOOT_CONTACT_SENSORS = tuple(f"{leg}_foot_contact" for leg in LEGS)
TRUNK_CONTACT_SENSOR = "trunk_contact"
ROOT_JOINT = "root"
TRUNK_BODY = "trunk"
FLOOR_GEOM = "floor"
#: name prefix of a scene's obstacles (world-body geoms; randomization's ``obstacle``)
OBSTACLE_PREFIX = "obstacle_"
HOME_KEY = "home"

HOME = np.array([0.0, 0.0, math.radians(30.0)] * 4, dtype=np.float32)
"""(12,) rad. Set points of the ``home`` keyframe: Sony stance J1 = J2 = 0, J3 = 30 deg."""

OUTPUT_SCALE = np.array([0.8, 0.4, 0.8] * 4, dtype=np.float32)
"""(12,) rad per unit of tanh: ctrl = HOME + OUTPUT_SCALE * tanh(a). J1 and J3 stay inside
the software limits; J2 below -10 deg (adduction) is clamped by the actuator's ctrlrange."""

CONTROL_HZ = 125
"""Actuator frame rate of the ERS-7 (8 ms)."""

MODELS_DIR = files.MODELS_DIR
"""The package's ``models/`` directory (ers7.xml and scenes), installed with it."""

MIN_HEIGHT = 0.07
"""m. Trunk origin below this height counts as fallen (standing: 0.142 m; lying on the
belly: ~0.053 m)."""

MAX_TILT_DEG = 60.0
"""deg. Trunk up-vector tilted from world z by more than this counts as fallen."""


def default_io() -> dict:
    """The ERS-7's sensor and servo maps (each (12,) float32, ``JOINT_NAMES`` order):
    ``a_in = input_scale * q + input_offset``, ``ctrl = output_offset + output_scale *
    tanh(a_out)``, with input 0 and output 0 both meaning "home": output_offset = HOME,
    output_scale = OUTPUT_SCALE (rad), input_scale = 1/OUTPUT_SCALE (1/rad),
    input_offset = -HOME/OUTPUT_SCALE. The keyword arguments of a
    ``controller.Controller``'s maps (``rollout.make_spec``)."""
    home = jnp.asarray(HOME, jnp.float32)
    scale = jnp.asarray(OUTPUT_SCALE, jnp.float32)
    return {"input_scale": 1.0 / scale, "input_offset": -home / scale,
            "output_scale": scale, "output_offset": home}


class EnvState(NamedTuple):
    """State of one ERS-7 world after a control tick (a pytree; add a leading axis to batch).

    data: the MJX physics state (``mjx.Data``).
    obs: (12,) joint angles in rad, from the 12 ``jointpos`` sensors (JOINT_NAMES order).
    x: () forward (world x) position of the trunk origin, m.
    height: () world z of the trunk origin, m.
    quat: (4,) trunk orientation (w, x, y, z) in the world frame.
    fallen: () bool, sticky: trunk below ``MIN_HEIGHT``, tilted beyond ``MAX_TILT_DEG`` or
        trunk capsule touching the floor.
    t: () int32, control ticks since reset.
    valid: () bool, sticky: False once the physics state went non-finite; obs, x, height,
        quat and contacts then stay at the last finite state (``data`` keeps its
        integration state and sensors there, :func:`hold_last_finite`).
    contacts: (4,) bool, foot touching anything (floor or obstacle), LEGS order.
    """

    data: mjx.Data
    obs: jax.Array
    x: jax.Array
    height: jax.Array
    quat: jax.Array
    fallen: jax.Array
    t: jax.Array
    valid: jax.Array
    contacts: jax.Array


def foot_contacts(state: EnvState) -> jax.Array:
    """(4,) bool (or (..., 4) for a batched state): foot in contact, LEGS order.

    From the ``{leg}_foot_contact`` sensors (any contact of the foot ball: floor or
    obstacle) at the last physics substep of the tick.
    """
    return state.contacts


def up_z(quat):
    """z component of the trunk's up vector, the cosine of its tilt: R[2, 2] =
    1 - 2 (qx^2 + qy^2) for unit quaternions (..., 4) (w, x, y, z); numpy or jax."""
    return 1.0 - 2.0 * (quat[..., 1] ** 2 + quat[..., 2] ** 2)


def fall_check(height, quat, trunk_contact, xp=None):
    """The fall criterion shared by the MJX env and host code (works on jax or numpy).

    ``xp`` (the array module) is accepted for call sites that name it; the expression
    below is the same for numpy and jax arrays.

    height: (...) m; quat: (..., 4) (w, x, y, z); trunk_contact: (...) number of trunk
    contacts (the ``trunk_contact`` sensor).
    Returns (...) bool: height < MIN_HEIGHT, or tilt > MAX_TILT_DEG, or trunk touching.
    """
    return (
        (height < MIN_HEIGHT)
        | (up_z(quat) < math.cos(math.radians(MAX_TILT_DEG)))
        | (trunk_contact > 0)
    )


MAX_QVEL = 1.0e4
"""|qvel| at or above this (or any non-finite qpos / qvel / sensor value) makes a world
invalid: the physics diverged."""


def valid_state(qpos, qvel, sensordata):
    """The validity rule of every backend (numpy or jax arrays, (..., n) -> (...) bool):
    all of qpos and sensordata finite, every |qvel| < MAX_QVEL (False for NaN too)."""
    xp = np if isinstance(qpos, np.ndarray) else jnp
    return (xp.all(xp.isfinite(qpos), axis=-1) & xp.all(xp.abs(qvel) < MAX_QVEL, axis=-1)
            & xp.all(xp.isfinite(sensordata), axis=-1))


def perturbed_joints(home_joints, noise, jnt_range):
    """The reset rule: joint angles ``home + noise`` clipped to the joint ranges
    ((..., 12) rad; numpy or jax). The noise is ``U(-init_noise, init_noise)``: drawn
    with JAX keys in training (:func:`joint_noise`), with the protocol's seeded numpy
    generators in :mod:`neuroevo.simulation.evaluate`."""
    xp = np if isinstance(home_joints, np.ndarray) and isinstance(noise, np.ndarray) else jnp
    return xp.clip(home_joints + noise, jnt_range[:, 0], jnt_range[:, 1])


def joint_noise(key, init_noise: float):
    """(12,) float32 ``U(-init_noise, init_noise)`` from a PRNG key (training's reset)."""
    return jax.random.uniform(key, (12,), jnp.float32, -init_noise, init_noise)


def heading(quat):
    """Yaw (rad) of the trunk x axis from (..., 4) quaternions (w, x, y, z); numpy or jax."""
    xp = np if isinstance(quat, np.ndarray) else jnp
    w, x, y, z = (quat[..., i] for i in range(4))
    return xp.arctan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))


class World(NamedTuple):
    """The ERS-7 in one compiled model: every id and address the backends, the speed
    protocol and the renderer use, resolved and checked once by :func:`bind`."""

    path: Path
    qpos_adr: np.ndarray          # (12,) qpos address of each joint, JOINT_NAMES order
    dof_adr: np.ndarray           # (12,) dof address of each joint
    jnt_range: np.ndarray         # (12, 2) joint ranges, rad (the model's float64)
    actuator_ids: np.ndarray      # (12,) = 0..11
    sensor_adr: np.ndarray        # (12,) sensordata address of each joint angle sensor
    foot_contact_adr: np.ndarray  # (4,) sensordata address of each foot's touch sensor
    trunk_contact_adr: int        # sensordata address of the trunk's touch sensor
    root_qpos_adr: int            # qpos address of the trunk freejoint (pos 3, quat 4)
    trunk_body_id: int
    foot_geom_ids: np.ndarray     # (4,) LEGS order
    floor_geom_id: int
    home_key: int
    home_qpos: np.ndarray         # (nq,) f32, the ``home`` keyframe
    home_ctrl: np.ndarray         # (12,) f32


def bind(m: mujoco.MjModel, path) -> World:
    """Resolve and check the ERS-7's names in model ``m`` (``path``: for messages).

    Raises ValueError naming the file and what is missing or wrong."""
    J = mujoco.mjtObj
    jids = _ids(m, J.mjOBJ_JOINT, JOINT_NAMES, "joints", path)
    aids = _ids(m, J.mjOBJ_ACTUATOR, JOINT_NAMES, "actuators", path)
    sids = _ids(m, J.mjOBJ_SENSOR, SENSOR_NAMES, "joint sensors", path)
    fsids = _ids(m, J.mjOBJ_SENSOR, FOOT_CONTACT_SENSORS + (TRUNK_CONTACT_SENSOR,),
                 "contact sensors", path)
    (root,) = _ids(m, J.mjOBJ_JOINT, (ROOT_JOINT,), "the trunk freejoint", path)
    (trunk,) = _ids(m, J.mjOBJ_BODY, (TRUNK_BODY,), "body", path)
    feet = _ids(m, J.mjOBJ_GEOM, FOOT_GEOMS, "foot geoms", path)
    (floor,) = _ids(m, J.mjOBJ_GEOM, (FLOOR_GEOM,), "a floor geom (use a scene file)", path)
    (key,) = _ids(m, J.mjOBJ_KEY, (HOME_KEY,), "keyframe", path)
    if not np.array_equal(aids, np.arange(12)):
        raise ValueError(f"model {path}: actuators must be the first 12, in JOINT_NAMES order")
    if m.jnt_type[root] != mujoco.mjtJoint.mjJNT_FREE:
        raise ValueError(f"model {path}: joint '{ROOT_JOINT}' must be a freejoint")
    if not np.array_equal(m.actuator_trnid[aids, 0], jids):
        raise ValueError(f"model {path}: actuator i must drive joint JOINT_NAMES[i]")
    return World(
        path=Path(path), qpos_adr=m.jnt_qposadr[jids].astype(np.int32),
        dof_adr=m.jnt_dofadr[jids].astype(np.int32),
        jnt_range=m.jnt_range[jids].copy(), actuator_ids=aids,
        sensor_adr=m.sensor_adr[sids].astype(np.int32),
        foot_contact_adr=m.sensor_adr[fsids[:4]].astype(np.int32),
        trunk_contact_adr=int(m.sensor_adr[fsids[4]]), root_qpos_adr=int(m.jnt_qposadr[root]),
        trunk_body_id=int(trunk), foot_geom_ids=feet, floor_geom_id=int(floor),
        home_key=int(key), home_qpos=m.key_qpos[key].astype(np.float32),
        home_ctrl=m.key_ctrl[key].astype(np.float32))


class Observation(NamedTuple):
    """What a world shows after a tick (numpy or jax arrays; leading axes batch)."""

    joints: object      # (..., 12) joint angle sensors, rad
    pos: object         # (..., 3) trunk origin, m
    quat: object        # (..., 4) trunk orientation (w, x, y, z)
    contacts: object    # (..., 4) bool, foot touch sensors (floor or obstacle), LEGS order
    trunk_contact: object   # (...) the trunk touch sensor
    fallen: object      # (...) bool, :func:`fall_check`


def observe(world: World, qpos, sensordata) -> Observation:
    """The observation rule of every backend: joint sensors, trunk pose from the
    freejoint qpos, foot and trunk touch sensors, the fall criterion."""
    r = world.root_qpos_adr
    pos, quat = qpos[..., r:r + 3], qpos[..., r + 3:r + 7]
    tc = sensordata[..., world.trunk_contact_adr]
    return Observation(joints=sensordata[..., world.sensor_adr], pos=pos, quat=quat,
                       contacts=sensordata[..., world.foot_contact_adr] > 0,
                       trunk_contact=tc, fallen=fall_check(pos[..., 2], quat, tc))


def resolve_model_path(scene: Union[str, Path]) -> Path:
    """A scene name in ``models/`` (e.g. ``"ers7_scene.xml"``) or a path -> existing Path
    (:func:`neuroevo.core.files.model_file`: a path relative to the current directory wins).

    Raises FileNotFoundError naming the file and the places tried when it does not exist.
    """
    try:
        return files.model_file(scene)
    except FileNotFoundError as e:
        raise FileNotFoundError(f"ERS-7 model file not found: {e}") from None


def _load_model(path: Path) -> mujoco.MjModel:
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except Exception as e:  # mujoco raises ValueError with the parser's message
        raise ValueError(f"cannot load MJCF model {path}: {e}") from e


def _ids(m: mujoco.MjModel, objtype, names, what: str, path: Path) -> np.ndarray:
    ids = np.array([mujoco.mj_name2id(m, objtype, n) for n in names], dtype=np.int32)
    missing = [n for n, i in zip(names, ids) if i < 0]
    if missing:
        raise ValueError(f"model {path} lacks {what}: {', '.join(missing)}")
    return ids


class ERS7Env(MjxEnv):
    """The ERS-7 on a scene; host setup in ``__init__``, pure ``reset`` / ``step``.

    Args:
      scene: a file name in ``models/`` or a path (default ``"ers7_obstacles.xml"``).
      control_hz: control rate, Hz (125: the ERS-7 actuator frame).
      substeps: physics steps per control tick; default ``round(1 / (control_hz *
        timestep))`` (8 ms / 2 ms = 4), which must divide exactly.
      init_noise: rad; at reset every joint angle gets ``U(-init_noise, init_noise)``
        (clipped to the joint range); set points stay at HOME.
      iterations, ls_iterations, timestep: optional solver / integrator overrides applied
        to the MjModel before ``mjx.put_model`` (so C MuJoCo users of ``env.mj_model``
        see the same values).
      physics: MJX implementation, ``"jax"`` (default), ``"warp"`` (MuJoCo Warp) or
        ``"auto"`` (:func:`neuroevo.core.physics.resolve`); ``env.physics`` is the resolved one.
      contacts_per_world, constraints_per_world: Warp's contact and constraint buffers
        per world (default: MJX's fixed layout of the scene, :func:`physics.buffer_sizes`);
        a batch of B worlds gets ``naconmax = B * contacts_per_world`` (see
        :meth:`for_batch`). A step whose contacts or constraint rows overflow them marks
        the world(s) invalid (``valid`` False: fitness ``WORST_FITNESS``, counted in the
        log's ``diverged``), so no contact is dropped silently.

    Attributes (host constants): ``mj_model``, ``mjx_model``, ``scene_path``, ``dt``
    (control period, s), ``substeps``, ``qpos_adr`` (12,), ``dof_adr`` (12,),
    ``actuator_ids`` (12,), ``sensor_adr`` (12,), ``root_qpos_adr``, ``trunk_body_id``,
    ``foot_geom_ids`` (4,), ``floor_geom_id``, ``foot_contact_adr`` (4,),
    ``trunk_contact_adr``, ``home_qpos`` (nq,), ``home_ctrl`` (12,).
    """

    def __init__(
        self,
        scene: Union[str, Path] = "ers7_obstacles.xml",
        control_hz: float = CONTROL_HZ,
        substeps: Optional[int] = None,
        init_noise: float = 0.0,
        iterations: Optional[int] = None,
        ls_iterations: Optional[int] = None,
        timestep: Optional[float] = None,
        physics: str = "jax",
        contacts_per_world: Optional[int] = None,
        constraints_per_world: Optional[int] = None,
    ):
        path = resolve_model_path(scene)
        m = _load_model(path)
        apply_overrides(m, timestep, iterations, ls_iterations)
        ctrl_dt = 1.0 / float(control_hz)
        substeps = substeps_per_tick(ctrl_dt, m.opt.timestep, substeps, path)

        self.world = w = bind(m, path)
        self.scene_path = path
        self.mj_model = m
        self.control_hz = float(control_hz)
        self.dt = ctrl_dt
        self.substeps = substeps
        self.init_noise = float(init_noise)

        # the contract's ids as attributes (the env's public API)
        self.jnt_range = w.jnt_range.astype(np.float32)     # as MJX holds it
        for name in ("qpos_adr", "dof_adr", "actuator_ids", "sensor_adr",
                     "foot_contact_adr", "trunk_contact_adr", "root_qpos_adr",
                     "trunk_body_id", "foot_geom_ids", "floor_geom_id", "home_qpos",
                     "home_ctrl"):
            setattr(self, name, getattr(w, name))
        # physics, mjx_model, Warp's buffers and the template state (MjxEnv)
        self._setup_physics(m, physics, contacts_per_world, constraints_per_world)

    # ------------------------------------------------------------------ pure functions
    def _state(self, data: mjx.Data, t, valid, fallen=False) -> EnvState:
        """The EnvState of ``data`` (:func:`observe`); ``fallen`` (the previous state's)
        or the fall criterion where ``valid``."""
        o = observe(self.world, data.qpos, data.sensordata)
        return EnvState(data=data, obs=o.joints, x=o.pos[0], height=o.pos[2], quat=o.quat,
                        fallen=fallen | (o.fallen & valid), t=t, valid=valid,
                        contacts=o.contacts)

    def pose(self, state: EnvState) -> jax.Array:
        """Pure. (3,) trunk x, y (m) and heading (rad, :func:`heading`) of a state."""
        q = state.data.qpos
        r = self.root_qpos_adr
        return jnp.stack([q[r], q[r + 1], heading(q[r + 3:r + 7])])

    def reset(self, key: jax.Array, model: Optional[mjx.Model] = None) -> EnvState:
        """Pure. key: PRNG key -> EnvState at the ``home`` keyframe (t = 0).

        The joint angles get U(-init_noise, init_noise) rad (clipped to the joint ranges);
        qvel = 0; ctrl = the home set points. Sensors are computed by ``mjx.forward``.
        model: optional ``mjx.Model`` to use instead of ``self.mjx_model`` (same
        structure, other parameter values: e.g. ``randomization.apply_mjx``'s, one per
        world under vmap); pass the same model to :meth:`step`.
        """
        m = self.mjx_model if model is None else model
        qpos = jnp.asarray(self.home_qpos)
        if self.init_noise > 0.0:
            q = perturbed_joints(qpos[self.qpos_adr], joint_noise(key, self.init_noise),
                                 self.jnt_range)
            qpos = qpos.at[self.qpos_adr].set(q)
        data = self._data0.replace(
            qpos=qpos,
            qvel=jnp.zeros_like(self._data0.qvel),
            ctrl=jnp.asarray(self.home_ctrl),
        )
        return self._state(mjx.forward(m, data), jnp.zeros((), jnp.int32), jnp.ones((), bool))

    def step(self, state: EnvState, action: jax.Array,
             model: Optional[mjx.Model] = None) -> EnvState:
        """Pure. One control tick: ``substeps`` physics steps with ``ctrl = action``.

        state: EnvState; action: (12,) servo set points, rad (JOINT_NAMES order; clamped to
        the joint software limits by the actuators' ctrlrange). Vmap for populations.
        model: optional ``mjx.Model`` replacing ``self.mjx_model`` (see :meth:`reset`).
        Raises ValueError at trace time for another action shape.
        Returns the new EnvState; ``fallen`` and ``~valid`` are sticky. If the physics goes
        non-finite (or |qvel| > 1e4), its integration state and sensors stay at the last
        finite ones (:func:`hold_last_finite`), valid=False.
        """
        action = jnp.asarray(action)
        if action.shape != (12,):
            raise ValueError(
                f"ERS7Env.step: action must have shape (12,) (one set point per joint, "
                f"JOINT_NAMES order; vmap for batches), got {action.shape}")
        data = state.data.replace(ctrl=action.astype(state.data.ctrl.dtype))

        m = self.mjx_model if model is None else model
        data, over = self._substeps(m, data)
        valid = state.valid & valid_state(data.qpos, data.qvel, data.sensordata)
        if self.physics == "warp":
            # Warp clamps a NaN set point into ctrlrange (jax's physics goes NaN): a
            # non-finite action makes the world invalid here as it does with jax
            valid = valid & ~over & jnp.all(jnp.isfinite(action))
        # once invalid, the world restarts each step from its last finite state
        data = hold_last_finite(valid, data, state.data)
        return self._state(data, state.t + 1, valid, state.fallen)
