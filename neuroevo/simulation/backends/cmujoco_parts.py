"""The building blocks of the C MuJoCo population rollout
(:mod:`neuroevo.simulation.backends.cmujoco`).

The check of its env argument (:func:`as_env`), the P C-MuJoCo worlds of one
``mujoco.batch.Batch`` with their per-world model fields (:class:`Worlds`), and the two
jitted JAX functions it calls around the C calls: the reset's joint angles
(:func:`initial_joints_fn`, the env's reset rule) and eq. 2 over the recorded ticks
(:func:`fitness_fn`, the MJX rollout's functions).
"""
from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import mujoco.batch
import numpy as np

from neuroevo.core import controller as _ctl
from neuroevo.simulation import randomization as _rnd
from neuroevo.simulation import rollout
from neuroevo.simulation.envs import ers7

__all__ = ["as_env", "Worlds", "INSTABILITY_WARNINGS", "initial_joints_fn", "fitness_fn"]

#: C MuJoCo warnings that mean "this world diverged" (C MuJoCo then silently resets it).
INSTABILITY_WARNINGS = (
    int(mujoco.mjtWarning.mjWARN_BADQPOS),
    int(mujoco.mjtWarning.mjWARN_BADQVEL),
    int(mujoco.mjtWarning.mjWARN_BADQACC),
    int(mujoco.mjtWarning.mjWARN_BADCTRL),
)


def as_env(env_or_scene):
    """An ``envs.ers7.ERS7Env`` as it is, or ``ERS7Env(scene=...)`` of a scene name / path;
    raises TypeError for an object without the attributes the C backend reads."""
    if isinstance(env_or_scene, (str, Path)):
        return ers7.ERS7Env(scene=env_or_scene)
    for attr in ("mj_model", "substeps", "sensor_adr", "qpos_adr", "jnt_range",
                 "root_qpos_adr", "trunk_contact_adr", "home_qpos", "home_ctrl",
                 "init_noise"):
        if not hasattr(env_or_scene, attr):
            raise TypeError(f"expected an envs.ers7.ERS7Env or a scene name/path, got "
                            f"{type(env_or_scene).__name__} (no attribute {attr!r})")
    return env_or_scene


class Worlds:
    """P C-MuJoCo worlds in one ``mujoco.batch.Batch`` plus the views the loops read
    (the population rollout's and :class:`neuroevo.simulation.episode.Trials`').
    ``persistent``: keep one ``MjData`` per world, so that ``batch.get_data`` also gives
    the derived fields (contacts, body poses for rendering) of its last call."""

    def __init__(self, model: mujoco.MjModel, n: int, nthread: int, persistent: bool = False):
        self.n = n
        self.batch = b = mujoco.batch.Batch(model, n, nthread=nthread, persistent=persistent)
        self.qpos = b.bind("qpos")          # (P, nq) live views of the state rows
        self.qvel = b.bind("qvel")
        self.ctrl = b.bind("ctrl")
        self.sensordata = b.bind("sensordata")   # (P, nsensordata), refreshed per call
        self.warning = b.warning            # (P, mjNWARNING, 2) int32, [..., 1] = count
        self.expanded: dict = {}            # model field -> live (P, ...) per-world values

    def valid(self) -> np.ndarray:
        """(P,) bool: the world contract's validity rule (``ers7.valid_state``) and no C
        MuJoCo instability warning."""
        return (ers7.valid_state(self.qpos, self.qvel, self.sensordata)
                & ~self.warning[:, INSTABILITY_WARNINGS, 1].any(axis=1))

    def step(self, ids, nstep: int) -> np.ndarray:
        """``nstep`` physics steps of worlds ``ids`` (None: all) in one C call; returns
        the ids of worlds that raised a MuJoCo error (the others ran to completion)."""
        try:
            self.batch.step(ids, nstep=nstep)
        except mujoco.batch.SimulationError as e:
            return np.asarray(e.ids)
        return np.zeros(0, np.intp)

    def set_params(self, model: mujoco.MjModel, params, idx):
        """Per-world physical parameters (randomization.Params with a leading axis P, or
        None = nominal). Fields are expanded on first use; expanded fields that
        ``params`` leaves nominal get the model's values back."""
        for f in _rnd.model_fields(params):
            if f not in self.expanded:
                self.expanded[f] = self.batch.expand(f)
        if self.expanded:
            _rnd.write_fields(self.expanded, model, params, idx, batched=True)


def initial_joints_fn(env):
    """Jitted ``keys (P, 2) -> (P, 12)`` float32 joint angles at reset: ERS7Env.reset's
    rule, same keys."""
    init_noise = float(env.init_noise)
    qadr = jnp.asarray(env.qpos_adr)
    jr = np.asarray(env.jnt_range, np.float32)
    home32 = jnp.asarray(env.home_qpos, jnp.float32)

    def one(k):
        q = home32[qadr]
        if init_noise > 0.0:   # the world contract's reset rule (simulation/envs/ers7.py)
            q = ers7.perturbed_joints(q, ers7.joint_noise(k, init_noise), jr)
        return q

    return jax.jit(jax.vmap(one))


def fitness_fn(spec: _ctl.Controller, signed: bool):
    """Jitted ``fitness(x0, us, xs, active, fallen, valid, alpha) -> RolloutResult``: eq. 2
    with the MJX rollout's functions, scanned over the recorded ticks.

    us (T, P, 12) commanded set points, xs (T, P) trunk x, active (T, P)."""
    u_home = jnp.asarray(spec.output_offset, jnp.float32)
    update = jax.vmap(lambda a, u, x, on: rollout.fitness_update(a, u, x, on, signed))

    @jax.jit
    def fitness(x0, us, xs, active, fallen, valid, alpha):
        acc = jax.vmap(rollout.fitness_init, in_axes=(None, 0))(u_home, x0)
        acc, _ = jax.lax.scan(lambda acc, inp: (update(acc, *inp), None), acc,
                              (us, xs, active))
        return jax.vmap(rollout.finish_fitness, in_axes=(0, 0, 0, None))(
            acc, fallen, valid, alpha)

    return fitness
