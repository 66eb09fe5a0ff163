"""The population rollout of :mod:`neuroevo.simulation.rollout` with the physics in C MuJoCo (host).

For CPU users: MJX on a CPU manages ~15k physics steps/s on 2 cores, C MuJoCo ~170k/s.
:func:`make_rollout_cmujoco` returns ``fn(genomes, key, alpha) -> rollout.RolloutResult``
with the semantics of :func:`neuroevo.simulation.rollout.make_rollout` (same arguments, same result
dtypes); a drop-in replacement, also reachable through
:func:`neuroevo.simulation.backends.make_population_rollout`.

How one call runs
-----------------
* The P worlds live in one :class:`mujoco.batch.Batch` (C threads, persistent pool,
  ``nthread`` including the caller's). Each control tick steps the worlds that still
  count ``env.substeps`` physics steps with constant ctrl in ONE C call
  (``Batch.step(ids, nstep=substeps)``). Measured on this project's 2-core CPU at low
  load (physics only, one call per tick, P = 16 / 64): 156k / 165k steps/s, against
  100k / 133k for ``mujoco.rollout.Rollout`` called once per tick (it must record and
  hand back full state rows) and 107k / 132k for one ``MjData`` per world in a
  ``ThreadPoolExecutor`` (a Python call per world); under heavy load from other
  processes the three come out alike (``benchmarks/bench_backends.py`` times all three).
  Results are bit-identical for any thread count (warm start is in the state rows).
* Between control steps the population's network tick is the MJX rollout's own
  :func:`neuroevo.core.controller.tick` on a ``Controller`` built once per call, either jitted
  (``controller="jax"``) or, by default, in numpy float32 (``controller="numpy"``). Measured
  inside the loop (2-core Xeon): the jitted tick costs 118 us per control tick at P = 16
  and 234 us at P = 64, almost all JAX dispatch, against 32 and 73 us in numpy, i.e. up
  to ~25 % of the physics at small P; the two differ by float32 rounding
  (libm vs XLA tanh, summation order), which only chaotic networks amplify (see
  tests/test_backends.py for the measured differences).
* Eq. 2 is computed by the SAME JAX functions as the MJX rollout
  (:func:`rollout.fitness_init`, :func:`rollout.fitness_update`,
  :func:`rollout.finish_fitness`), in one jitted ``lax.scan`` over the ticks after the
  physics is done: the loop only records what ``make_rollout``'s scan body feeds
  ``fitness_update`` -- the commanded set points (T x P x 12 float32), the trunk x and
  the ``active`` mask of every tick -- so there is no per-tick dispatch for the fitness,
  and the accumulation is bit-for-bit the MJX code's given the same inputs. As in the
  MJX rollout, the network keeps running after its world is done, on frozen sensor
  inputs (eq. 2 counts the direction changes of its set points over the whole episode).
* Reset = the env's rule (:meth:`envs.ers7.ERS7Env.reset`): keyframe ``home`` (its
  float32 values, as MJX holds them), the 12 joint angles plus
  ``jax.random.uniform(key, (12,), float32, -init_noise, init_noise)`` clipped to the
  joint ranges, qvel = 0, ctrl = home; with ``common_random_numbers`` one key for the
  population, else ``jax.random.split(key, P)``, or per-row keys (P, 2) passed by the
  caller (:func:`rollout.population_keys`) -- the same keys, hence the same initial
  perturbation, as the MJX rollout.
* Observation, fall flag and validity as ``ERS7Env.step`` computes them: ``obs`` = the 12
  ``jointpos`` sensors and the trunk-contact sensor after ``mj_step`` (i.e. computed at
  the start of the last substep, as ``mjx.step`` leaves them), trunk x / height / quat
  from the freejoint ``qpos``; ``fallen`` sticky via the env's own
  :func:`envs.ers7.fall_check` (numpy, in float32 like MJX); ``valid`` sticky: qpos,
  qvel, sensordata finite and ``|qvel| < 1e4`` (the env's rule), plus C MuJoCo's own
  instability detection (``mjWARN_BADQPOS/BADQVEL/BADQACC/BADCTRL``: C MuJoCo resets a
  diverged world to ``qpos0`` instead of producing NaN, so the warning counters are what
  betrays it), non-finite set points, or a MuJoCo error in that world. Non-finite values
  never reach the result (``WORST_FITNESS``, distance 0, as the MJX rollout).

* Latency and domain randomisation (``fn(genomes, key, alpha, ranges)``, see
  :mod:`neuroevo.simulation.randomization`): the draws are ``randomization.sample_batch(row keys,
  ranges)`` -- the function the MJX rollout vmaps -- so the same key gives the same robot
  in both backends. The physical ones are written (float64) into per-world model fields
  of the batch (``mujoco.batch.Batch.expand``: forcerange, damping, gain/bias, armature,
  friction, trunk mass/inertia, gravity; expanded on first use, reset to the model's
  values when a later call leaves them nominal); the delays run through
  :class:`neuroevo.simulation.dr_latency.DelayLine` ring buffers (set points to the servos, joint
  angles to the networks), the rule of the MJX rollout. ``fn.last_params``: the last
  call's draws (numpy, leading axis P) or None. Cost: see
  benchmarks/bench_randomization.py.

Masking (``mask_done=True``, default). Once a world has fallen or diverged its physics
no longer matters to eq. 2 (x and the network's inputs are frozen; the MJX rollout keeps
simulating it under a done mask); here it is no longer stepped, and when no world is
left only the networks run. The one observable difference: MJX reports ``valid=False``
(-> ``WORST_FITNESS``) for a robot whose simulation diverges *after* it fell (a NaN set
point after the fall is caught here too, as MJX would); with masking that robot keeps
its fitness. Pass ``mask_done=False`` to keep stepping fallen worlds (exact MJX
semantics, slower).
``fn(..., slot_mask=m)`` (C backend only) skips slots with ``m == False`` (padding, dead
focus slots: ``coevolution.Pairing.valid``): never stepped, reported ``valid=False``,
``WORST_FITNESS``, 0 ticks.

MJX vs C MuJoCo. Same model, solver and integrator, but float32 (MJX) vs float64 (C) and
different collision code, so trajectories drift apart slowly; tests/test_backends.py
measures the difference (see the tolerances stated there).

The returned callable is not thread-safe (one call at a time); it owns a C thread pool
per population size it has seen.
"""
from __future__ import annotations

import functools
import os
import time
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from neuroevo.core import controller as _ctl  # (`controller` is an argument below)
from neuroevo.core import network
from neuroevo.core.network import Genome
from neuroevo.simulation import dr_latency, dr_model, rollout
from neuroevo.simulation import randomization as _rnd
from neuroevo.simulation.backends.cmujoco_parts import (INSTABILITY_WARNINGS, Worlds, as_env,
                                                       fitness_fn, initial_joints_fn)
from neuroevo.simulation.envs import ers7

__all__ = ["make_rollout_cmujoco", "CMujocoRollout", "CONTROLLERS", "INSTABILITY_WARNINGS",
           "MAX_QVEL"]

#: Implementations of the network tick between control steps (see make_rollout_cmujoco).
CONTROLLERS = ("jax", "numpy")

#: |qvel| bound of the world contract's validity rule (``ers7.valid_state``).
MAX_QVEL = ers7.MAX_QVEL


class _Run(NamedTuple):
    """What the control ticks of a call leave (:meth:`CMujocoRollout._loop`)."""

    us: np.ndarray          # (T, P, 12) float32 commanded set points
    xs: np.ndarray          # (T, P) float32 eq. 2's x of every tick
    active: np.ndarray      # (T, P) bool
    fallen: np.ndarray      # (P,) bool, sticky
    valid: np.ndarray       # (P,) bool, sticky
    pose: rollout.PoseAcc   # the trunk poses (end, and at mark_tick)
    ticks_run: int          # ticks with physics
    steps_run: int          # physics steps taken, all worlds


class CMujocoRollout:
    """The C MuJoCo population rollout (:func:`make_rollout_cmujoco` is this class):
    ``fn(genomes, key, alpha, randomization=None, *, slot_mask=None) -> RolloutResult``.

    Same arguments and semantics as :func:`neuroevo.simulation.rollout.make_rollout` (see the module
    docstring for the two documented differences: masking of done worlds, ``slot_mask``).

    env_or_scene: an ``envs.ers7.ERS7Env`` (its ``mj_model``, ``substeps``,
      ``init_noise`` are used) or a scene name / path (``ERS7Env(scene=...)``).
    spec: the wiring (:func:`rollout.make_spec`). n_ticks: control ticks of ``env.dt``.
    square: ``"signed"`` or ``"plain"`` (eq. 2). common_random_numbers: one reset key for
    the population (else ``jax.random.split(key, P)``), as the MJX rollout.
    nthread: C threads (including the caller's), default ``os.cpu_count()``.
    mask_done: stop stepping fallen / diverged worlds (default True).
    task: None (walk straight, eq. 2) or a task object such as ``ball.BallTask``:
      ``task.reset(row_keys, trunk_qpos)`` after the reset, ``task.inputs(t, q)`` the
      network's inputs of tick t (the joint angles q, then the task's), and
      ``task.update(t, trunk_qpos, active)`` after the physics, eq. 2's x(t).
    controller: the network tick between control steps. ``"numpy"`` (default): the
      tick :func:`neuroevo.core.controller.tick` in numpy float32, no JAX dispatch per
      tick; ``"jax"``: the same function jitted, as the MJX rollout runs it. Measured
      per tick on the 2-core CPU: 32 vs 118 us at P = 16, 73 vs 234 us at P = 64 (JAX
      dispatch dominates), which is 4-20 % of the physics; see the module docstring.
    """

    def __init__(self, env_or_scene, spec: _ctl.Controller, n_ticks: int, *,
                 square: str = "signed", common_random_numbers: bool = True,
                 nthread: Optional[int] = None, mask_done: bool = True,
                 controller: str = "numpy", mark_tick: int = 0, task=None):
        if controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
        if square not in ("signed", "plain"):
            raise ValueError(f"square must be 'signed' or 'plain', got {square!r}")
        if isinstance(n_ticks, bool) or int(n_ticks) != n_ticks or int(n_ticks) <= 0:
            raise ValueError(f"n_ticks must be a positive integer, got {n_ticks!r}")
        nthread = (os.cpu_count() or 1) if nthread is None else int(nthread)
        if nthread < 1:
            raise ValueError(f"nthread must be >= 1, got {nthread}")
        env = as_env(env_or_scene)
        self.env, self.spec, self.controller = env, spec, controller
        self.n_ticks = int(n_ticks)
        self.signed = square == "signed"
        self.square = square
        self.common_random_numbers = bool(common_random_numbers)
        self.nthread = nthread
        self.mask_done = bool(mask_done)
        self.mark_tick = int(mark_tick)
        self.task = task
        self.model = m = env.mj_model
        self.substeps = int(env.substeps)
        if m.nu != 12:
            raise ValueError(f"expected 12 actuators, the model has {m.nu}")
        self._world = env.world
        self._key_id = self._world.home_key
        self._qpos_adr = np.asarray(env.qpos_adr, np.intp)
        self._root = int(env.root_qpos_adr)
        # Reset state exactly as the MJX env holds it (float32 values of the keyframe).
        self._home_qpos = np.asarray(env.home_qpos, np.float32).astype(np.float64)
        self._home_ctrl = np.asarray(env.home_ctrl, np.float32).astype(np.float64)
        self._home_ctrl32 = np.asarray(env.home_ctrl, np.float32)
        limited = np.asarray(m.actuator_ctrllimited, bool)
        self._ctrl_lo = np.where(limited, m.actuator_ctrlrange[:, 0], -np.inf)
        self._ctrl_hi = np.where(limited, m.actuator_ctrlrange[:, 1], np.inf)
        self._worlds: dict[int, Worlds] = {}
        self.timings: dict = {}

        self._row_keys = jax.jit(functools.partial(
            rollout.population_keys, common_random_numbers=self.common_random_numbers),
            static_argnums=1)
        self._initial_joints_rows = initial_joints_fn(env)
        self._initial_joints = lambda key, p: self._initial_joints_rows(self._row_keys(key, p))
        self._rnd_idx = dr_model.indices(m)
        self.last_params = None     # numpy Params of the last call's draws (or None)

        # the controller pytree, masks applied once per call; the jitted JAX tick
        self._policy = jax.jit(lambda genomes: network.to_controller(genomes, spec))
        self._tick = jax.jit(lambda policy, act, q: _ctl.tick(policy, act, q, xp=jnp))
        self._fitness = fitness_fn(spec, self.signed)

    # ------------------------------------------------------------------ helpers
    def worlds(self, p: int) -> Worlds:
        """The (cached) batch of ``p`` worlds."""
        w = self._worlds.get(p)
        if w is None:
            w = self._worlds[p] = Worlds(self.model, p, self.nthread)
        return w

    def close(self):
        """Drop the C thread pools (a later call creates them again)."""
        self._worlds.clear()

    def _observe(self, w: Worlds) -> ers7.Observation:
        """The world contract's observation (``ers7.observe``): joint sensors in float64,
        the trunk pose and the fall rule in float32, as MJX evaluates them."""
        return ers7.observe(self._world, w.qpos.astype(np.float32), w.sensordata)

    def _finite(self, w: Worlds) -> np.ndarray:
        """(P,) bool: the contract's validity rule plus C MuJoCo's instability warnings."""
        return w.valid()

    def _pose(self, w: Worlds) -> np.ndarray:
        """(P, 3) float64 trunk x, y and heading (C MuJoCo's precision)."""
        q = w.qpos[:, self._root:self._root + 7]
        return np.stack([q[:, 0], q[:, 1], ers7.heading(q[:, 3:7])], axis=1)

    def _step(self, w: Worlds, ids: Optional[np.ndarray]) -> np.ndarray:
        """One control tick of physics for ``ids`` (None: all); returns ids that raised."""
        return w.step(ids, self.substeps)

    # ------------------------------------------------------------ steps of a call
    def _reset(self, w: Worlds, key, ranges, slot_mask):
        """Per-row keys, draws and reset (ERS7Env.reset): keyframe, joint noise, forward.

        The draws (``randomization.sample_batch`` of the row keys, numpy) become
        ``self.last_params`` and are written into the worlds. Returns (params, the reset
        observation, (P,) valid: a finite state and not skipped by ``slot_mask``)."""
        rows = self._row_keys(key, w.n)
        params = None
        if ranges is not None:
            params = jax.tree.map(np.asarray, _rnd.sample_batch(rows, _rnd.as_arrays(ranges)))
        self.last_params = params
        w.set_params(self.model, params, self._rnd_idx)
        q_init = np.asarray(self._initial_joints_rows(rows), np.float64)
        w.batch.reset(keyframe=self._key_id, stage=mujoco.mjtStage.mjSTAGE_NONE)
        w.qpos[:] = self._home_qpos
        w.qpos[:, self._qpos_adr] = q_init
        w.qvel[:] = 0.0
        w.ctrl[:] = self._home_ctrl
        w.batch.forward()
        if self.task is not None:
            self.task.reset(np.asarray(rows), w.qpos[:, self._root:self._root + 7].copy())
        o = self._observe(w)
        valid = self._finite(w)
        if slot_mask is not None:
            valid &= np.asarray(slot_mask, bool).reshape(w.n)
        return params, o, valid

    def _network(self, genomes: Genome, p: int):
        """This call's network tick ``tick(act, q) -> (act, set points)`` on the population's
        ``Controller`` (``controller``: the jitted JAX tick or numpy float32) and the (P, N)
        initial activations."""
        policy = self._policy(jax.tree.map(jnp.asarray, genomes))
        if self.controller == "jax":
            tick, xp = functools.partial(self._tick, policy), jnp
        else:
            tick, xp = functools.partial(_ctl.tick, _ctl.cast(policy, np.float32)), np
        a0 = self.spec.initial_activation
        return tick, xp.broadcast_to(xp.asarray(a0, xp.float32), (p, a0.shape[-1]))

    def _delays(self, params, q0: np.ndarray):
        """``(sense, command)``, each ``f(t, value) -> value``: the joint angles the networks
        read at tick t and the set points the servos get. Without latency the values
        themselves; with it command / sensor delays through dr_latency.DelayLine (MJX's
        ring buffers: the home set point / the reset reading before the delay)."""
        if not _rnd.has_latency(params):
            return (lambda t, q: q), (lambda t, u: u)
        p = q0.shape[0]
        d_cmd, d_sen = dr_latency.latency_ticks(params, p)
        return (dr_latency.DelayLine(q0, d_sen).through,
                dr_latency.DelayLine(np.broadcast_to(self._home_ctrl32, (p, 12)), d_cmd).through)

    def _set_points(self, applied, out: np.ndarray, valid, step_mask):
        """Write the servo set points ``applied`` (P, 12) into ``out`` (float64), clamped
        to ctrlrange as MJX does (C MuJoCo would also clamp a finite value, but zero all
        controls on an infinite one); NaN stays NaN, and such a world (MJX: NaN set point
        -> NaN physics) becomes invalid, is not stepped and gets ctrl 0.
        Returns (valid, step_mask)."""
        np.clip(applied, self._ctrl_lo, self._ctrl_hi, out=out)
        if not np.isfinite(out).all():
            bad_ctrl = ~np.isfinite(out).all(axis=1)
            valid = valid & ~bad_ctrl
            step_mask &= ~bad_ctrl
            out[bad_ctrl] = 0.0
        return valid, step_mask

    def _physics(self, w: Worlds, t: int, ctrl: np.ndarray, step_mask, n_step: int, hook):
        """One control tick of physics with ``ctrl`` for the ``n_step`` worlds of
        ``step_mask``; returns the observation and (P,) ok: a finite state, no instability
        warning and no MuJoCo error."""
        w.ctrl[:] = ctrl
        if hook is not None:
            hook(t, w)
        ids = None if n_step == w.n else np.flatnonzero(step_mask).astype(np.int32)
        failed = self._step(w, ids)
        o = self._observe(w)
        ok = self._finite(w)
        if failed.size:
            ok[failed] = False
        return o, ok

    def _with_noise(self, sense, params, key, p: int):
        """``sense`` with the joint-angle sensor noise of the row keys added to its input
        (before the delay; ``dr_latency.sensor_noise``, as the MJX rollout)."""
        if not _rnd.has_sensor_noise(params):
            return sense
        noise = np.asarray(dr_latency.sensor_noise_batch(
            self._row_keys(key, p), jnp.asarray(params.sensor_noise), self.n_ticks))
        return functools.partial(lambda f, t, q: f(t, q + noise[t]), sense)

    def _loop(self, w: Worlds, tick, act, sense, command, q0, fallen, valid, pose, hook):
        """The control ticks of a call: network tick, delays, set points, physics of the
        worlds still stepped, and the records for eq. 2 (the MJX rollout's scan carries
        the same quantities). Returns a :class:`_Run`."""
        T, p = self.n_ticks, w.n
        us = np.zeros((T, p, 12), np.float32)
        xs = np.zeros((T, p), np.float32)
        active = np.zeros((T, p), bool)
        q_cur = q0
        ticks_run = 0
        steps_run = 0
        ctrl64 = np.empty((p, 12))
        task = self.task
        for t in range(T):
            done = fallen | ~valid
            step_mask = ~done if self.mask_done else valid.copy()
            # the network keeps running after a world is done (eq. 2 counts the direction
            # changes of its set points over the whole episode), on frozen inputs
            q_in = sense(t, q_cur) if task is None else task.inputs(t, sense(t, q_cur))
            act, us[t] = tick(act, q_in)   # eq. 2 counts the commanded set points
            valid, step_mask = self._set_points(command(t, us[t]), ctrl64, valid, step_mask)
            n_step = int(np.count_nonzero(step_mask))
            if n_step == 0:      # every world is done: only the networks keep running
                continue
            o, ok = self._physics(w, t, ctrl64, step_mask, n_step, hook)
            ticks_run += 1
            steps_run += n_step * self.substeps
            new_valid = valid & (ok | ~step_mask)
            fell = o.fallen & new_valid & step_mask
            on = ~done & new_valid
            active[t] = on
            xs[t] = (o.pos[:, 0] if task is None
                     else task.update(t, w.qpos[:, self._root:self._root + 7], on))
            pose = rollout.pose_update(pose, self._pose(w), on, t < self.mark_tick)
            # sensor inputs freeze once a world is done (as in the MJX rollout)
            joints = o.joints.astype(np.float32)      # float64 -> float32 (MJX's dtype)
            q_cur = joints if on.all() else np.where(on[:, None], joints, q_cur)
            valid = new_valid
            fallen |= fell
        return _Run(us, xs, active, fallen, valid, pose, ticks_run, steps_run)

    # ------------------------------------------------------------------ the rollout
    def __call__(self, genomes: Genome, key, alpha, randomization=None, *,
                 slot_mask=None, _hook=None):
        """Evaluate a population (P, ...) of assembled robot networks.

        genomes: Genome with a leading axis P. key: PRNG key (reset noise), or per-row
        keys (P, 2) (row i uses ``key[i]``, :func:`rollout.population_keys`). alpha: eq. 2
        weight. randomization: None or
        :class:`neuroevo.simulation.randomization.Ranges`, as the MJX rollout: row i's draw is
        ``randomization.sample(keys[i], ranges)`` (the same jitted function), applied to
        world i (``mujoco.batch`` per-world model fields) and its delays.
        slot_mask: optional (P,) bool, False = skip the slot (never stepped,
        ``valid=False``, ``WORST_FITNESS``). ``_hook(t, worlds)``, for tests: called
        before the physics of tick t (e.g. to corrupt a world's state).
        Returns rollout.RolloutResult of (P,) jax arrays.
        """
        t_start = time.perf_counter()
        p = int(genomes.bias.shape[0])
        w = self.worlds(p)
        params, o, valid = self._reset(w, key, randomization, slot_mask)
        fallen = o.fallen & valid
        q0 = o.joints.astype(np.float32)
        x0 = o.pos[:, 0].copy()
        p0 = self._pose(w)                         # float64; pose_update never writes in place
        tick, act = self._network(genomes, p)
        sense, command = self._delays(params, q0)
        sense = self._with_noise(sense, params, key, p)
        t_reset = time.perf_counter()
        run = self._loop(w, tick, act, sense, command, q0, fallen, valid,
                         rollout.PoseAcc(end=p0, mark=p0), _hook)
        t_loop = time.perf_counter()
        res = self._fitness(x0 if self.task is None else self.task.x0, run.us, run.xs,
                            run.active, run.fallen, run.valid, jnp.asarray(alpha, jnp.float32))
        res = jax.block_until_ready(res)
        res = rollout.with_pose(res, x0, run.pose)     # the poses stay numpy float64
        t_end = time.perf_counter()
        self.timings = {"reset_s": t_reset - t_start, "loop_s": t_loop - t_reset,
                        "fitness_s": t_end - t_loop, "ticks_run": run.ticks_run,
                        "physics_steps": run.steps_run}
        return res


#: The C MuJoCo population rollout: ``make_rollout_cmujoco(env_or_scene, spec, n_ticks,
#: **options)`` builds a :class:`CMujocoRollout` (its docstring: the options).
make_rollout_cmujoco = CMujocoRollout
