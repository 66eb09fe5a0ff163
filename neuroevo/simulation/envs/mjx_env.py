"""The robot-independent part of an MJX environment (:class:`MjxEnv`).

Which physics runs (``"jax"``: MJX's own, or ``"warp"``: MuJoCo Warp,
:mod:`neuroevo.core.physics`) on this process's device, the ``mjx.Model``, the template
physics state (with Warp: the contact and constraint buffers of a vmapped batch), the
loop of physics substeps of a control tick with Warp's overflow check, and the host
checks of the MjModel's solver overrides and of the substep count. A robot's env
(:class:`neuroevo.simulation.envs.ers7.ERS7Env`) adds its names, reset and observation.
"""
from __future__ import annotations

import copy
from pathlib import Path
from typing import Optional

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx

__all__ = ["MjxEnv", "apply_overrides", "hold_last_finite", "substeps_per_tick",
           "INTEGRATION_STATE"]


def _integration_state() -> tuple:
    """The ``mjx.Data`` fields of MuJoCo's integration state (``mjSTATE_INTEGRATION``:
    everything the next physics step reads)."""
    names = {"WARMSTART": "qacc_warmstart", "PLUGIN": "plugin_state"}
    every = int(mujoco.mjtState.mjSTATE_INTEGRATION)
    out = []
    for name, flag in mujoco.mjtState.__members__.items():
        v = int(flag)
        if v and v & (v - 1) == 0 and v & every:
            part = name[len("mjSTATE_"):]
            out.append(names.get(part, part.lower()))
    return tuple(out)


#: the integration state's fields in ``mjx.Data`` (time, qpos, qvel, act, warm start,
#: ctrl, applied forces, mocap ...)
INTEGRATION_STATE = _integration_state()


def hold_last_finite(valid, new, old, also=("sensordata",)):
    """``new`` where ``valid``, else ``old``'s integration state (and the fields in
    ``also``, the ones an observation reads). Pure; a scalar ``valid`` under ``vmap``.

    A world that went invalid restarts every step from its last finite state, so its
    physics stays finite and its contacts stay those of that state (Warp's contact
    buffer is shared by the batch). Its other fields (poses, contacts, constraint rows)
    are that restarted step's and are not read: a world is frozen by ``valid`` and
    ``fallen`` in the fitness, the poses and the observation."""
    return new.replace(**{f: jnp.where(valid, getattr(new, f), getattr(old, f))
                          for f in INTEGRATION_STATE + tuple(also)})


def apply_overrides(m: mujoco.MjModel, timestep: Optional[float] = None,
                    iterations: Optional[int] = None,
                    ls_iterations: Optional[int] = None) -> None:
    """Set the given solver / integrator options (None: the MJCF's) on ``m.opt``."""
    for name, v, cast in (("timestep", timestep, float), ("iterations", iterations, int),
                          ("ls_iterations", ls_iterations, int)):
        if v is not None:
            setattr(m.opt, name, cast(v))


def substeps_per_tick(ctrl_dt: float, timestep: float, substeps: Optional[int],
                      path: Path) -> int:
    """Physics steps per control period ``ctrl_dt`` (s): ``substeps``, or when None
    ``round(ctrl_dt / timestep)``, which must divide exactly. Raises ValueError (naming
    the model file ``path``) otherwise or for fewer than 1."""
    if substeps is None:
        ratio = ctrl_dt / timestep
        substeps = int(round(ratio))
        if substeps < 1 or abs(ratio - substeps) > 1e-6 * ratio:
            raise ValueError(
                f"control period {ctrl_dt} s is not a multiple of the model timestep "
                f"{timestep} s ({path}); pass substeps explicitly")
    substeps = int(substeps)
    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps}")
    return substeps


class MjxEnv:
    """An MjModel in MJX on this process's device, jax or Warp physics.

    A subclass sets ``mj_model`` and ``substeps`` and calls :meth:`_setup_physics` in its
    ``__init__``. Attributes (host constants): ``physics`` (the resolved one),
    ``mjx_model``, ``contacts_per_world`` / ``constraints_per_world`` (Warp's buffers per
    world; None with jax), ``batch`` (the worlds the template is sized for).
    """

    def _setup_physics(self, m: mujoco.MjModel, physics: str,
                       contacts_per_world: Optional[int],
                       constraints_per_world: Optional[int]) -> None:
        """Resolve ``physics`` (:func:`neuroevo.core.physics.resolve`), put ``m`` on the device
        and build the template physics state of one world."""
        from neuroevo.core import physics as physics_lib

        # this process's own device (jax.devices()[0], MJX's default, belongs to process 0
        # under jax.distributed)
        device = jax.local_devices()[0]
        self.physics = physics_lib.resolve(physics, device)
        if self.physics == "warp":
            nc, nj = physics_lib.buffer_sizes(m)
            self.contacts_per_world = int(contacts_per_world or nc)
            self.constraints_per_world = int(constraints_per_world or nj)
            self.mjx_model = physics_lib.put_model_warp(
                m, device=device, contacts_per_world=self.contacts_per_world)
        else:
            self.mjx_model = mjx.put_model(m, device=device)
            self.contacts_per_world = self.constraints_per_world = None
        self.batch = 1
        # lax.scan's unroll of a tick's substeps: Warp's are unrolled (one H200, gpu
        # preset batch: +3.9 % robot-s/s; jax's physics -1.3 %, so it keeps the loop)
        self.unroll = True if self.physics == "warp" else 1
        self.tick_unroll = 1   # lax.scan's unroll of the rollout's ticks
        self._templates = {}
        # Template physics state (host, once): zeros with MJX's fixed contact layout
        # (Warp: buffers for a batch of ``self.batch`` worlds, :meth:`for_batch`).
        self._device = device
        self._data0 = self._template(1)

    def _template(self, batch: int):
        # Built eagerly even when first asked for inside a traced function (``for_batch``
        # under ``jit``): the cached arrays must be concrete, or a second program reusing
        # them would see the first program's tracers.
        if batch not in self._templates:
            with jax.ensure_compile_time_eval():
                self._templates[batch] = self._make_template(batch)
        return self._templates[batch]

    def _make_template(self, batch: int):
        if self.physics == "warp":
            return mjx.make_data(
                self.mj_model, device=self._device, impl="warp",
                naconmax=int(batch) * self.contacts_per_world,
                njmax=self.constraints_per_world)
        return mjx.make_data(self.mjx_model, device=self._device)

    def for_batch(self, batch: int) -> "MjxEnv":
        """The env for ``vmap`` over ``batch`` worlds: with Warp a shallow copy whose
        template holds the contact buffer of the whole batch (``naconmax`` is the total
        over the vmapped worlds); with jax the env itself."""
        batch = int(batch)
        if self.physics != "warp" or batch == self.batch:
            return self
        env = copy.copy(self)
        env.batch = batch
        env._data0 = self._template(batch)
        return env

    def overflowed(self, data) -> jax.Array:
        """() bool: Warp's contact or constraint buffer overflowed in the last physics step
        (it counts every contact / row it found, also those it had no room for). False for
        jax (its layout is fixed)."""
        if self.physics != "warp":
            return jnp.zeros((), bool)
        from neuroevo.core import physics as physics_lib

        impl = data._impl
        return (jnp.any((impl.overflow & physics_lib.buffer_overflow_bits()) != 0)
                | jnp.any(impl.nacon > impl.naconmax)
                | jnp.any(impl.nefc > self.constraints_per_world))

    def _substeps(self, m, data):
        """Pure. ``substeps`` physics steps of ``data`` on model ``m`` -> (data, over):
        with Warp ``over`` () bool, a buffer overflowed in one of them; None with jax."""
        if self.physics == "warp":
            def sub(carry, _):
                d, over = carry
                d = mjx.step(m, d)
                return (d, over | self.overflowed(d)), None
            (data, over), _ = jax.lax.scan(sub, (data, jnp.zeros((), bool)), None,
                                           length=self.substeps, unroll=self.unroll)
            return data, over
        data, _ = jax.lax.scan(lambda d, _: (mjx.step(m, d), None), data, None,
                               length=self.substeps, unroll=self.unroll)
        return data, None
