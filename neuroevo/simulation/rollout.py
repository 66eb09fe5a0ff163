"""Population rollouts and the fitness of eq. 2 (the public JAX API).

A whole population of assembled robot networks is evaluated in one jitted call:
``vmap`` over individuals, ``lax.scan`` over 125 Hz control ticks (physics substeps run
inside ``env.step``), the carry holding physics state, network activations and the
fitness accumulators. Rollouts have a fixed length with a done mask (a fallen or
diverged robot stops accumulating); a diverging simulation yields ``WORST_FITNESS``
and never a NaN.

Eq. 2 of the paper::

    F = sum_t x(t)^2 - alpha * c

x(t) is the forward (world x) displacement of the trunk at control tick t, c the number
of direction changes of the leg movements: of the 12 servo set points the network
commands (with a small dead band), counted over the whole episode. Once a robot falls
its x(t) stops adding to the sum, while its network keeps running on its last sensor
values and its direction changes keep counting, so falling never pays: with the count
stopped at the fall, evolution learnt to fall at once (seen in a first run), and with
the fallen robot's x still summed, it learnt to fall forwards. Squared as written, eq. 2 rewards
walking *backwards* as much as forwards; by default we use the signed square
``sign(x) * x^2`` (``square="signed"``); ``square="plain"`` is eq. 2 verbatim.

Each tick runs :func:`neuroevo.core.controller.tick` (inputs ``input_scale * q + input_offset``,
eq. 1, set points ``output_offset + output_scale * tanh(a_out)``), then 1/125 s of physics.
With latency (:mod:`neuroevo.simulation.randomization`: OPEN-R's delays, or drawn per evaluation)
the physics gets the set point of tick t - d_cmd (home before) and step (1) reads the
joint angles of tick t - d_sensor (the reset reading before); eq. 2 still counts the
set points the network computes. With sensor noise (``dr_latency.sensor_noise``) the
joint angles read at tick t carry that tick's noise (before the sensor delay).
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from neuroevo.core import controller, network
from neuroevo.simulation import ball_jax, dr_latency, dr_model
from neuroevo.simulation import randomization as _rnd

#: Fitness given to an individual whose simulation diverged, and selection's "not viable"
#: value (``neuroevo.evolution.selection`` takes it from here): finite in float32, far below
#: any real fitness, so such runs never enter ranking or sigma.
WORST_FITNESS = -1e30
#: Joint movements smaller than this per tick (rad) do not count as a direction (eq. 2's c).
DIRECTION_DEADBAND = 1.0e-3


def make_spec(layout, io=None, initial_activation=None) -> controller.Controller:
    """The wiring of a population of robot networks of ``layout``, the ``spec`` of
    :func:`make_rollout`: :func:`neuroevo.simulation.modules.wiring` (a Controller without network
    arrays; io default ``ers7.default_io()``)."""
    from neuroevo.simulation import modules

    return modules.wiring(layout, io, initial_activation)


class FitnessAcc(NamedTuple):
    """Running terms of eq. 2 for one individual."""

    sum_x2: jax.Array       # () sum over ticks of (signed) x(t)^2, m^2
    changes: jax.Array      # () int32, direction changes c
    last_dir: jax.Array     # (12,) int8, last nonzero movement direction per set point
    prev_u: jax.Array       # (12,) servo set points at the previous tick, rad
    x0: jax.Array           # () trunk x at t = 0
    x_last: jax.Array       # () trunk x at the last tick before done (fall / divergence)
    ticks: jax.Array        # () int32, ticks before done


def fitness_init(u0: jax.Array, x0: jax.Array) -> FitnessAcc:
    """Accumulators at t = 0; ``u0`` (12,) the set points before the first tick (home)."""
    x0 = jnp.asarray(x0, jnp.float32)
    return FitnessAcc(sum_x2=jnp.zeros((), jnp.float32), changes=jnp.zeros((), jnp.int32),
                      last_dir=jnp.zeros(u0.shape, jnp.int8), prev_u=jnp.asarray(u0, jnp.float32),
                      x0=x0, x_last=x0, ticks=jnp.zeros((), jnp.int32))


def fitness_update(acc: FitnessAcc, u: jax.Array, x: jax.Array, active: jax.Array,
                   signed: bool = True) -> FitnessAcc:
    """Add one tick to the eq. 2 accumulators.

    u: (12,) the set points the network commanded this tick (rad); x: trunk x after the
    tick's physics; active: the world has not fallen or diverged. Once done, x(t) no
    longer adds to the sum (fixed-length rollout with a done mask; ``x_last`` keeps the
    position of the fall), while the direction changes of the set points keep being
    counted: the network keeps running (its sensor inputs hold their last values), so
    falling early never saves the alpha * c penalty.
    """
    x_cur = jnp.where(active, x, acc.x_last)
    dx = x_cur - acc.x0
    x2 = dx * jnp.abs(dx) if signed else dx * dx
    du = u - acc.prev_u
    d = jnp.where(du > DIRECTION_DEADBAND, 1, jnp.where(du < -DIRECTION_DEADBAND, -1, 0)).astype(jnp.int8)
    change = (d != 0) & (acc.last_dir != 0) & (d != acc.last_dir)
    return FitnessAcc(
        sum_x2=acc.sum_x2 + jnp.where(active, x2, 0.0),
        changes=acc.changes + jnp.sum(change).astype(jnp.int32),
        last_dir=jnp.where(d != 0, d, acc.last_dir),
        prev_u=u,
        x0=acc.x0,
        x_last=x_cur,
        ticks=acc.ticks + active.astype(jnp.int32),
    )


class RolloutResult(NamedTuple):
    """Per-individual results, each (P,) unless noted: what every caller needs, so that
    none reaches into a backend (both backends return it)."""

    fitness: jax.Array              # eq. 2 (WORST_FITNESS where the simulation diverged)
    sum_x2: jax.Array               # first term of eq. 2, m^2
    direction_changes: jax.Array    # c of eq. 2
    distance: jax.Array             # trunk x at the end (or at the fall) minus x at t = 0, m
    fallen: jax.Array               # bool
    valid: jax.Array                # bool, False where the simulation went non-finite
    ticks: jax.Array                # ticks before done
    end_pose: jax.Array = None      # (P, 3) trunk x, y (m) and heading (rad) at the last
    #                                 active tick (the end, or the fall)
    mark_pose: jax.Array = None     # (P, 3) the same after tick ``mark_tick`` of the
    #                                 rollout (or at an earlier fall); mark 0: the reset pose
    mark_distance: jax.Array = None  # (P,) x at the mark minus x at t = 0, m (0 where
    #                                  diverged): the run-up distance of a flying start


class PoseAcc(NamedTuple):
    """Trunk pose (x, y, heading) at the last active tick and at the mark tick."""

    end: jax.Array          # (3,)
    mark: jax.Array         # (3,)


def pose_update(acc: PoseAcc, pose, active, before_mark) -> PoseAcc:
    """Keep the pose (..., 3) of the last active tick; the mark's while ``before_mark``.
    jax (the MJX scan, one world) or numpy (the C backend's loop, (P, 3) float64)."""
    xp = np if isinstance(pose, np.ndarray) else jnp
    on = xp.asarray(active)[..., None]
    return PoseAcc(end=xp.where(on, pose, acc.end),
                   mark=xp.where(on & before_mark, pose, acc.mark))


def with_pose(res: RolloutResult, x0, pose: PoseAcc) -> RolloutResult:
    """``res`` with the pose fields of ``pose``; ``mark_distance`` = the mark's x minus
    ``x0`` (float32, as ``distance``), 0 where ``res`` is not a valid run."""
    ok = res.valid & (res.fitness > WORST_FITNESS)
    mark_x = jnp.asarray(pose.mark[..., 0], jnp.float32)
    return res._replace(end_pose=pose.end, mark_pose=pose.mark,
                        mark_distance=jnp.where(ok, mark_x - x0, 0.0))


def finish_fitness(acc: FitnessAcc, fallen, valid, alpha) -> RolloutResult:
    """Eq. 2 from the accumulators; non-finite or invalid runs get ``WORST_FITNESS``."""
    f = acc.sum_x2 - alpha * acc.changes.astype(jnp.float32)
    ok = valid & jnp.isfinite(f)
    dist = jnp.where(ok, acc.x_last - acc.x0, 0.0)
    return RolloutResult(fitness=jnp.where(ok, f, WORST_FITNESS),
                         sum_x2=jnp.where(ok, acc.sum_x2, 0.0),
                         direction_changes=acc.changes, distance=dist,
                         fallen=fallen, valid=valid, ticks=acc.ticks)


def mask_slots(res: RolloutResult, slot_mask) -> RolloutResult:
    """Rows with ``slot_mask`` False as the C backend reports a skipped slot: not valid,
    ``WORST_FITNESS``, zero distances, sum and ticks (traceable; the MJX rollout still
    computes them, so masking saves no time there)."""
    m = jnp.asarray(slot_mask, bool)
    zero = lambda x: jnp.where(m, x, jnp.zeros_like(x))   # noqa: E731
    return res._replace(fitness=jnp.where(m, res.fitness, WORST_FITNESS),
                        sum_x2=zero(res.sum_x2), distance=zero(res.distance),
                        valid=res.valid & m, ticks=zero(res.ticks),
                        mark_distance=zero(res.mark_distance))


def population_sharding(mesh=None):
    """NamedSharding that splits a leading population axis over all local devices."""
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    if mesh is None:
        mesh = Mesh(np.asarray(jax.devices()), ("pop",))
    return NamedSharding(mesh, PartitionSpec("pop"))


def shard_population(tree, sharding=None):
    """``device_put`` every leaf with a leading population axis onto ``sharding``.

    The population size must be a multiple of the number of devices in the mesh.
    """
    sharding = population_sharding() if sharding is None else sharding
    n_dev = sharding.mesh.size
    lead = jax.tree.leaves(tree)[0].shape[0]
    if lead % n_dev:
        raise ValueError(f"population size {lead} is not a multiple of the {n_dev} devices "
                         f"of the mesh; pad it (neuroevo.simulation.rollout.pad_population)")
    return put_global(tree, sharding)


def put_global(tree, sharding):
    """``tree`` (the same host values in every process) as global arrays on ``sharding``.

    One process: ``jax.device_put``. Several (jax.distributed): each process puts its
    own devices' shards (``jax.make_array_from_callback``), without device_put's check
    that every process passed the same values (a collective, and false for NaN leaves).
    """
    if jax.process_count() == 1:
        return jax.device_put(tree, sharding)

    def put(x):
        x = np.asarray(x)
        return jax.make_array_from_callback(x.shape, sharding, lambda idx: x[idx])
    return jax.tree.map(put, tree)


def gather_population(tree):
    """Host numpy copy of (possibly multi-process sharded) population results."""
    if jax.process_count() == 1:
        return jax.tree.map(np.asarray, tree)
    from jax.experimental import multihost_utils

    return jax.tree.map(np.asarray, multihost_utils.process_allgather(tree, tiled=True))


def pad_population(tree, multiple: int):
    """Pad the leading axis of every leaf (by repeating the last entry) to a multiple."""
    lead = jax.tree.leaves(tree)[0].shape[0]
    pad = (-lead) % multiple
    if pad == 0:
        return tree, lead
    return jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], pad, axis=0)]), tree), lead


def _is_typed_key(key) -> bool:
    return jax.dtypes.issubdtype(getattr(key, "dtype", None), jax.dtypes.prng_key)


def population_keys(key, p: int, common_random_numbers: bool = True):
    """The (P, ...) per-row reset keys of a population rollout.

    key: either ONE PRNG key (raw uint32 ``(2,)`` or a typed key ``()``): with
    ``common_random_numbers`` it is broadcast to all P rows (every row the same draws,
    EvoJAX style), else ``jax.random.split(key, p)``; or an array of per-row keys
    (``(P, 2)`` uint32 as from ``jax.random.split``, or ``(P,)`` typed keys): row i uses
    ``key[i]`` whatever ``common_random_numbers`` says. Works on jax values and inside jit
    (the distinction is by shape, static). Raises ValueError for another shape.
    """
    tail = () if _is_typed_key(key) else (2,)
    key = jnp.asarray(key) if tail else key
    if key.shape == tail:
        if common_random_numbers:
            return jnp.broadcast_to(key, (p,) + key.shape)
        return jax.random.split(key, p)
    if key.shape[1:] == tail:
        if key.shape[0] != p:
            raise ValueError(f"per-row keys: got {key.shape[0]} keys for a population of {p}")
        return key
    raise ValueError(f"key must be one PRNG key (shape (2,) uint32 or a typed key) or "
                     f"(P, 2) per-row keys, got shape {key.shape}")


def _pose_of(env, state):
    """(3,) f32 trunk x, y, heading: ``env.pose(state)``; an env without ``pose``
    (x only, e.g. a test env) reports y = heading = 0."""
    if hasattr(env, "pose"):
        return jnp.asarray(env.pose(state), jnp.float32)
    return jnp.stack([state.x, jnp.zeros_like(state.x), jnp.zeros_like(state.x)])


def _constrain(tree, sharding):
    """``tree`` with every leaf constrained to ``sharding`` (None: unchanged)."""
    if sharding is None:
        return tree
    return jax.tree.map(lambda x: jax.lax.with_sharding_constraint(x, sharding), tree)


def _task_hooks(env, task):
    """``(init(key, state), inputs(ts, t, q), update(ts, t, state, active), x0(state))``
    of a world's task: without one (walk straight) no state, no inputs beyond the joint
    angles ``q`` and eq. 2's x the trunk's forward position; with a
    ``ball_jax.JaxBallTask`` its state, the tropism inputs after ``q`` and x its progress
    toward the balls (0 at reset)."""
    if task is None:
        return (lambda key, st: (), lambda ts, t, q: (q, ts),
                lambda ts, t, st, on: (ts, st.x), lambda st: st.x)
    r = env.root_qpos_adr
    return (lambda key, st: task.init(key, st.data.qpos[r:r + 7]), task.inputs,
            lambda ts, t, st, on: task.update(ts, t, st.data.qpos[r:r + 7], on),
            lambda st: 0.0)


def _latency(params, u_home, obs, n_buf):
    """(set-point delay, sensor delay, ring buffers of ``n_buf`` set points and readings
    filled with ``u_home`` and ``obs``) of a world's draw; (0, 0, ()) when ``params`` sets
    no delay (static)."""
    if not _rnd.has_latency(params):
        return 0, 0, ()
    d_cmd = 0 if params.latency_cmd is None else params.latency_cmd
    d_sen = 0 if params.latency_sensor is None else params.latency_sensor
    return d_cmd, d_sen, (jnp.broadcast_to(u_home, (n_buf,) + u_home.shape),
                          jnp.broadcast_to(obs, (n_buf,) + obs.shape))


def _rollout_one(env, spec: controller.Controller, n_ticks: int, signed: bool, mark_tick: int,
                 u_home, model_indices, task, genome, key, alpha, params) -> RolloutResult:
    """One world's episode (vmapped by :func:`make_rollout`): reset, ``lax.scan`` of
    network tick + physics over ``n_ticks``, eq. 2 and the poses.

    Latency: ring buffers of the last n_buf sensor readings / set points (in the carry
    only when ``params`` sets a delay, static). Slot t % n holds tick t's; a read of tick
    t - d < 0 finds the initial fill (the reset reading, the home set point ``u_home``)
    because d < n_buf. Delay 0 reads back the value just written: bit-identical to the
    program without latency."""
    mkw = {}
    if _rnd.physical(params):      # static: which Ranges fields are set
        mkw = {"model": _rnd.apply_mjx(env.mjx_model, params, model_indices())}
    state = env.reset(key, **mkw)
    task_init, task_inputs, task_update, task_x0 = _task_hooks(env, task)
    tstate = task_init(key, state)
    acc = fitness_init(spec.output_offset, task_x0(state))
    p0 = _pose_of(env, state)
    policy = network.to_controller(genome, spec)    # masks applied once per rollout
    ticks = jnp.arange(n_ticks, dtype=jnp.int32)
    noisy = _rnd.has_sensor_noise(params)     # static: joint-angle sensor noise drawn
    n_buf = _rnd.MAX_LATENCY_TICKS + 1
    d_cmd, d_sen, bufs = _latency(params, u_home, state.obs, n_buf)
    lat = bool(bufs)

    def body(carry, t):
        state, act, acc, q_obs, tstate, *bufs, pacc = carry
        done = state.fallen | ~state.valid
        if noisy:      # the reading is noisy, then delayed (dr_latency.sensor_noise)
            q_obs_read = q_obs + dr_latency.sensor_noise(key, params.sensor_noise, t)
        else:
            q_obs_read = q_obs
        q_in = q_obs_read
        if lat:
            cmd_buf, obs_buf = bufs
            obs_buf = obs_buf.at[t % n_buf].set(q_obs_read)
            q_in = obs_buf[(t - d_sen) % n_buf]
        q_in, tstate = task_inputs(tstate, t, q_in)
        act, ctrl = controller.tick(policy, act, q_in, xp=jnp)
        u = ctrl
        if lat:
            cmd_buf = cmd_buf.at[t % n_buf].set(ctrl)
            u = cmd_buf[(t - d_cmd) % n_buf]
            bufs = (cmd_buf, obs_buf)
        state = env.step(state, u, **mkw)
        active = ~done & state.valid
        tstate, x = task_update(tstate, t, state, active)
        acc = fitness_update(acc, ctrl, x, active, signed)   # the network's u
        pacc = pose_update(pacc, _pose_of(env, state), active, t < mark_tick)
        # the network's sensor inputs freeze once the world is done (fallen/diverged)
        q_obs = jnp.where(done | ~state.valid, q_obs, state.obs)
        return (state, act, acc, q_obs, tstate, *bufs, pacc), None

    carry = (state, spec.initial_activation, acc, state.obs, tstate, *bufs, PoseAcc(p0, p0))
    (state, _, acc, *_, pacc), _ = jax.lax.scan(body, carry, ticks,
                                                unroll=getattr(env, "tick_unroll", 1))
    return with_pose(finish_fitness(acc, state.fallen, state.valid, alpha), acc.x0, pacc)


def make_rollout(env, spec: controller.Controller, n_ticks: int, *, square: str = "signed",
                 common_random_numbers: bool = True, sharding=None, mark_tick: int = 0, task=None):
    """Build the jitted population rollout for an MJX environment; ``spec``: the wiring
    (:func:`make_spec`, or a controller in joint order, whose maps are used).

    Returns ``fn(genomes, key, alpha, randomization=None, *, slot_mask=None) ->
    RolloutResult`` (the C backend's callable; ``slot_mask`` (P,) False rows are reported
    as skipped, :func:`mask_slots`) with
    genomes (P, ...) assembled robot networks, ``key`` a PRNG key (with ``common_random_numbers`` one reset key for
    the whole population, EvoJAX style, else split into P keys) or an array of per-row
    keys (P, 2) (row i uses ``key[i]``; see :func:`population_keys`), ``alpha`` the traced
    eq. 2 weight, ``randomization`` None (off: the rollout of eq. 2 as always) or a
    :class:`neuroevo.simulation.randomization.Ranges` (traced: other values never recompile, another
    set of non-None fields does): row i draws its robot and latencies with
    ``randomization.sample(keys[i], ranges)`` (``sample_batch``; common random numbers: the same draw for
    the whole population), runs on ``randomization.apply_mjx(env.mjx_model, draw)`` and
    delays set points / sensor readings by the drawn ticks. ``n_ticks``
    control ticks of 1/125 s. With ``sharding`` (see :func:`population_sharding`) the
    population axis is split over devices; P must then be a multiple of the device count.
    ``mark_tick``: the result's ``mark_pose`` / ``mark_distance`` are taken after that
    many ticks (e.g. the run-up of a flying start; 0: the reset pose).
    ``task``: None (walk straight, eq. 2) or a ``ball.BallTask``: the follow-ball task, in
    the program as :func:`neuroevo.simulation.ball_jax.for_rollout` makes it.
    """
    if square not in ("signed", "plain"):
        raise ValueError(f"square must be 'signed' or 'plain', got {square!r}")
    if int(n_ticks) <= 0:
        raise ValueError(f"n_ticks must be a positive integer, got {n_ticks!r}")
    model_indices = functools.cache(lambda: dr_model.indices(env.mj_model))   # on first use
    u_home = jnp.asarray(getattr(env, "home_ctrl", spec.output_offset), jnp.float32)
    task = None if task is None else ball_jax.for_rollout(task, spec)
    single = functools.partial(_rollout_one, env, spec, int(n_ticks), square == "signed",
                               int(mark_tick), u_home, model_indices, task)

    @jax.jit
    def run(genomes, keys, alpha, params):
        genomes, keys, params = _constrain((genomes, keys, params), sharding)
        one = single
        if hasattr(env, "for_batch"):   # Warp: contact buffers for the whole batch
            one = functools.partial(_rollout_one, env.for_batch(keys.shape[0]),
                                    *single.args[1:])
        out = jax.vmap(one, in_axes=(0, 0, None, 0))(
            genomes, keys, jnp.asarray(alpha, jnp.float32), params)
        return _constrain(out, sharding)

    def fn(genomes, key, alpha, randomization=None, *, slot_mask=None):
        # The keys are expanded to (P, 2) outside the jitted function, so one key and
        # per-row keys share one compiled program (and give the same bits). The draws
        # are made by their own jitted call (randomization.sample_batch, as the C
        # backend does): drawing inside the rollout's program made XLA:CPU's rollout
        # ~9 % slower (measured, 16 worlds x 150 ticks), drawing outside costs ~1 %.
        keys = population_keys(key, genomes.bias.shape[0], common_random_numbers)
        params = None
        if randomization is not None:
            params = _rnd.sample_batch(keys, _rnd.as_arrays(randomization))
        res = run(genomes, keys, alpha, params)
        return res if slot_mask is None else mask_slots(res, slot_mask)

    fn.jitted = run   # the compiled part, for inspection (e.g. ``fn.jitted._cache_size()``)
    return fn
