"""Latency and domain randomisation of the ERS-7: ONE definition of the draws.

Every evaluation (one row of a population rollout) draws its physical parameters and
its latencies from its own reset key, :func:`sample` (pure JAX), so that

* with common random numbers (one key broadcast to the population) every individual of
  a generation meets the same robot, and a new generation key gives a new robot;
* the MJX and the C MuJoCo backends use the same draws for the same key (the C backend
  calls the same jitted :func:`sample` and applies its numbers in numpy, the MJX
  backend applies them with :func:`apply_mjx` inside its vmap).

What is randomised (all draws uniform, one value per robot, i.e. the same factor for
all 12 servos; ranges are :class:`Ranges`, (lo, hi) pairs of traced arrays, so changing
them never recompiles; a field left ``None`` is not randomised and costs nothing):

* ``torque``: factor on the servo torque limit (actuator ``forcerange``, 0.43 N*m).
* ``speed``: factor on the no-load speed (4.99 rad/s). The MJCF models the servo's
  torque-speed line by the joint damping d = TMAX / VMAX (back-EMF), so the damping is
  set to ``d0 * torque / speed``: a weaker motor at the same no-load speed has less
  damping; battery sag (torque and speed both ~ supply voltage) is torque = speed =
  the same factor, damping unchanged. This is how "joint damping" is randomised: it is
  the back-EMF term of the motor model, there is no other joint friction in the MJCF.
* ``kp``: factor on the position-loop gain (``gainprm[0]`` and ``biasprm[1]``; kv kept).
* ``armature``: factor on the reflected rotor inertia (``dof_armature`` of the 12 joints).
* ``friction``: factor on the sliding friction of the foot balls AND of the ground geoms
  (geoms of the world body: floor, obstacles). MuJoCo uses the larger of the two
  geoms' coefficients, so scaling the feet alone would do nothing below 1.
* ``payload``: mass added to the trunk, as a fraction of the robot's total mass
  (1.618 kg); the trunk inertia scales with its mass (a payload spread like the trunk).
* ``slope``: floor tilt (rad), pitch and roll drawn independently from (lo, hi): the
  gravity vector is tilted (g = |g| (-sin p cos r, sin r, -cos p cos r)); positive pitch
  means walking uphill in +x.
* ``obstacle``: factor on the height of the scene's obstacles (the world body's geoms
  named ``obstacle_*``, ``ers7.OBSTACLE_PREFIX``: capsules lying on the floor), one
  factor for all of them: radius and centre height both x f, so each still lies on the
  floor, f x 16 mm high. 0 <= lo <= hi <= 1: the bounding volumes MuJoCo and MJX
  precomputed for the nominal size stay valid (larger than the shrunk capsule, so
  culling stays conservative). A scene without obstacles ignores it. Set by the config's
  ``obstacle_height_min`` (< 1: on; the cpu and gpu presets draw x U(0, 1), the paper
  preset keeps 16 mm), with ``dr`` on or off: it is a task setting rather than a property
  of the robot, so it is not part of ``dr``.
* ``com``: shift (dx, dy) of the trunk's centre of mass (``body_ipos``; m, x and y
  drawn independently from (lo, hi)): where battery, head and attachments put the mass
  (the trunk is 0.61 kg of the 1.62 kg; its COM is a guess, ../shared/ERS7.md). Its
  inertia about the COM is kept.
* ``sensor_noise``: std (rad) of the joint-angle sensor noise, one per robot, added to
  the 12 readings the network gets every tick (:mod:`neuroevo.simulation.dr_latency`). Not a model
  property: the physics is unchanged.
* ``latency_cmd``, ``latency_sensor``: integer delays in 8 ms control ticks, inclusive
  ranges, each at most :data:`MAX_LATENCY_TICKS` (the rule, and OPEN-R's delays:
  :mod:`neuroevo.simulation.dr_latency`).

Derived model constants (``body_subtreemass``, ``*_invweight0``) are NOT recomputed,
in either backend (MJX has no ``mj_setConst``), so both simulate the same model; the
stale inverse weights only change the constraint regularisation by a few per cent.

The model entries each field changes and the formulas: :mod:`neuroevo.simulation.dr_model`.

Default ranges (:data:`DEFAULT_RANGES`, the config's ``dr_*`` defaults), and why:

* torque +-20 %: servo torque depends on battery charge (7.4 V Li-ion pack, ~8.4 V full
  to ~7 V empty: about -15 %), temperature and gear wear; the nominal 0.43 N*m is itself a
  reading of the paper's "0.43 Ncm". Contains "motor 20 % weaker" (0.8).
* speed +-10 %: battery (as above) and Sony's per-joint recommended maxima (4.87 rad/s J1,
  5.28 rad/s J2/J3, i.e. -2.5 % .. +6 % around the 4.99 rad/s used).
* kp +-35 %: Sony's P/I/D registers have no SI meaning; kp = 6 N*m/rad is a calibration
  to the paper's Fig. 3 lag, uncertain by tens of per cent. Contains "softer position
  loop" (0.7).
* armature +-40 %: the reflected rotor inertia is a guess (no datasheet).
* friction +-50 % (0.5 .. 1.5): rubber paw pads on carpet (~1) to smooth laminate or a
  RoboCup field (~0.5). Contains "slippery floor" (0.5).
* payload 0 .. 12 % of the robot mass: battery variants, head/back attachments,
  the WB mass guesses. Contains "10 % payload".
* slope +-2 deg (3.5 %): lab floors are not level.
* latency: command 0 .. 5 ticks and sensor 0 .. 5 ticks, i.e. 0 .. 40 ms (OPEN-R sends
  8 ms frames in blocks of 4: a frame waits 8 .. 40 ms for its block depending on its
  phase; a constant delay per evaluation drawn over that range stands for the phases;
  the lower end keeps the ideal case). Contains "32 ms latency" (command or sensor 4).
* com: trunk centre of mass +- 10 mm in x and y (the trunk's COM is a Webots guess).
* sensor_noise: std U(0, 1 deg) per robot (no figure for the ERS-7: a guess).
"""
from __future__ import annotations

import collections
import copy
import math
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np

from neuroevo.simulation.dr_model import WRITES, Indices, derive, indices

__all__ = [
    "MAX_LATENCY_TICKS", "LATENCY_PRESETS", "DEFAULT_RANGES", "Ranges", "Params",
    "as_arrays", "fixed", "sample", "sample_batch", "apply_mjx", "apply_mjmodel",
    "write_fields", "model_fields", "from_config", "physical", "has_latency",
    "has_sensor_noise", "MAX_COM_SHIFT",
]

#: Longest command or sensor delay, ticks (static: the rollouts' ring buffers hold
#: MAX_LATENCY_TICKS + 1 entries).
MAX_LATENCY_TICKS = 8
#: Largest trunk centre-of-mass shift a ``com`` range may ask for, m.
MAX_COM_SHIFT = 0.05

#: Named (command, sensor) delays in ticks; see :mod:`neuroevo.simulation.dr_latency`.
LATENCY_PRESETS = {"none": (0, 0), "openr": (4, 1)}

#: fold_in constant that separates the randomisation stream from the reset noise, which
#: uses the row key itself (so the reset noise is unchanged by randomisation).
_STREAM = 0x0D12
#: the obstacle height's own stream (drawn apart from the split of the other fields, so
#: that adding it left every earlier draw as it was)
_STREAM_OBSTACLE = 0x0B57

_FLOAT_FIELDS = ("torque", "speed", "kp", "armature", "friction", "payload", "slope",
                 "obstacle", "com")
#: the fields drawn from their own streams (added after the split fields, so that
#: adding them left every earlier draw as it was)
_OWN_STREAMS = {"obstacle": 0x0B57, "com": 0x0C0A, "sensor_noise": 0x5E15}
_INT_FIELDS = ("latency_cmd", "latency_sensor")


#: The randomised quantities, in draw order: the fields of :class:`Ranges` and
#: :class:`Params` (each None = not randomised / nominal).
_FIELDS = ("torque", "speed", "kp", "armature", "friction", "payload", "slope",
           "latency_cmd", "latency_sensor", "obstacle", "com", "sensor_noise")
_Fields = collections.namedtuple("_Fields", _FIELDS, defaults=(None,) * len(_FIELDS))


class Ranges(_Fields):
    """(lo, hi) of every randomised quantity, or None = not randomised (static skip).

    Factors (x nominal): torque, speed, kp, armature, friction, obstacle (height, 0 .. 1).
    payload: fraction of the robot mass added to the trunk. slope: rad, for pitch and roll
    each. com: m, the trunk's centre-of-mass shift in x and y each. sensor_noise: rad, the
    std of the joint-angle sensor noise. latency_cmd, latency_sensor: int ticks, inclusive. Use :func:`as_arrays` (or
    :func:`from_config`) to get traced arrays; which fields are None is part of the compiled program, the
    values are not.
    """

    __slots__ = ()


class Params(_Fields):
    """One robot's draw (or, with a leading axis, a population's). None = nominal.

    torque, speed, kp, armature, friction, obstacle: () factors; payload: () fraction of
    the robot mass; slope: (2,) pitch, roll in rad; com: (2,) trunk centre-of-mass shift
    (x, y) in m; sensor_noise: () std of the joint-angle noise, rad; latency_cmd,
    latency_sensor: () int32 ticks.
    Build single changes by hand, e.g. ``Params(torque=0.8)`` (motor 20 % weaker),
    ``Params(latency_cmd=4)``, for :func:`apply_mjmodel` / the speed protocol.
    """

    __slots__ = ()


#: the fields drawn from the split of ``fold_in(key, _STREAM)`` (in this order): all but
#: "obstacle", which has its own stream (_STREAM_OBSTACLE)
_SPLIT_FIELDS = tuple(f for f in Ranges._fields if f not in _OWN_STREAMS)

DEFAULT_RANGES = dict(
    torque=(0.8, 1.2), speed=(0.9, 1.1), kp=(0.65, 1.35), armature=(0.6, 1.4),
    friction=(0.5, 1.5), payload=(0.0, 0.12),
    slope=(-math.radians(2.0), math.radians(2.0)),
    latency_cmd=(0, 5), latency_sensor=(0, 5), com=(-0.010, 0.010),
    sensor_noise=(0.0, math.radians(1.0)))
"""The default ranges (module docstring: why), plain numbers; ``as_arrays(Ranges(**d))``."""


def as_arrays(ranges: Ranges) -> Ranges:
    """Ranges with every set field a (2,) array (float32; int32 for the latencies).

    Raises ValueError for a field that is not a (lo, hi) pair with lo <= hi, a negative
    factor, or a latency outside 0 .. MAX_LATENCY_TICKS (checked on concrete values)."""
    out = {}
    for name in Ranges._fields:
        v = getattr(ranges, name)
        if v is None:
            out[name] = None
            continue
        dtype = jnp.int32 if name in _INT_FIELDS else jnp.float32
        try:
            a = np.asarray(v, np.float64)
        except (TypeError, jax.errors.TracerArrayConversionError):
            out[name] = jnp.asarray(v, dtype)         # traced: trust the caller
            continue
        if a.shape != (2,) or not np.isfinite(a).all() or a[0] > a[1]:
            raise ValueError(f"randomization range {name!r} must be (lo, hi) with lo <= hi, "
                             f"got {v!r}")
        if name in _INT_FIELDS and (a[0] < 0 or a[1] > MAX_LATENCY_TICKS
                                    or (a != np.round(a)).any()):
            raise ValueError(f"randomization range {name!r}: whole ticks in 0 .. "
                             f"{MAX_LATENCY_TICKS}, got {v!r}")
        if name in ("torque", "speed", "kp", "armature", "friction") and a[0] <= 0:
            raise ValueError(f"randomization range {name!r}: factors must be > 0, got {v!r}")
        if name == "obstacle" and (a[0] < 0 or a[1] > 1):
            raise ValueError(f"randomization range 'obstacle': height factors in 0 .. 1, "
                             f"got {v!r}")
        if name == "com" and (a[0] < -MAX_COM_SHIFT or a[1] > MAX_COM_SHIFT):
            raise ValueError(f"randomization range 'com': shifts in -{MAX_COM_SHIFT} .. "
                             f"{MAX_COM_SHIFT} m, got {v!r}")
        if name == "sensor_noise" and (a[0] < 0 or a[1] > 0.2):
            raise ValueError(f"randomization range 'sensor_noise': std 0 .. 0.2 rad, "
                             f"got {v!r}")
        if name == "payload" and a[0] <= -1:
            raise ValueError(f"randomization range 'payload' must be > -1, got {v!r}")
        out[name] = jnp.asarray(a, dtype)
    return Ranges(**out)


def fixed(**values) -> Ranges:
    """Ranges with lo = hi = the given values (a deterministic "draw"), e.g.
    ``fixed(latency_cmd=4, latency_sensor=1)`` or ``fixed(torque=0.8)``; slope takes
    one angle (rad) for both pitch and roll range, i.e. pitch = roll = that angle."""
    return as_arrays(Ranges(**{k: (v, v) for k, v in values.items()}))


def physical(x) -> bool:
    """Whether Ranges / Params ``x`` touches the physics model (static: which fields are set)."""
    return x is not None and any(getattr(x, n) is not None for n in _FLOAT_FIELDS)


def has_sensor_noise(x) -> bool:
    """Whether Ranges / Params ``x`` sets joint-angle sensor noise (static)."""
    return x is not None and getattr(x, "sensor_noise", None) is not None


def has_latency(x) -> bool:
    """Whether Ranges / Params ``x`` sets a command or sensor delay (static)."""
    return x is not None and any(getattr(x, n) is not None for n in _INT_FIELDS)


def sample(key: jax.Array, ranges: Ranges) -> Params:
    """Pure JAX: one robot's :class:`Params` from a row key (the single source of draws).

    The stream is ``fold_in(key, _STREAM)`` split into one subkey per Ranges field (in
    field order, whatever is None), so switching one field on does not change another's
    draw, and the reset noise (drawn from ``key`` itself) is unaffected; ``obstacle``
    draws from ``fold_in(key, _STREAM_OBSTACLE)``.
    """
    ks = dict(zip(_SPLIT_FIELDS,
                  jax.random.split(jax.random.fold_in(key, _STREAM), len(_SPLIT_FIELDS))))
    ks.update({n: jax.random.fold_in(key, c) for n, c in _OWN_STREAMS.items()})
    out = {}
    for name in Ranges._fields:
        r, k = getattr(ranges, name), ks[name]
        if r is None:
            out[name] = None
        elif name in _INT_FIELDS:
            r = jnp.asarray(r, jnp.int32)
            v = jax.random.randint(k, (), r[0], r[1] + 1, jnp.int32)
            out[name] = jnp.clip(v, 0, MAX_LATENCY_TICKS)
        else:
            r = jnp.asarray(r, jnp.float32)
            shape = (2,) if name in ("slope", "com") else ()
            out[name] = jax.random.uniform(k, shape, jnp.float32, r[0], r[1])
    return Params(**out)


#: the nominal robot's value of each quantity that :func:`widened` narrows toward (factors
#: 1, shifts and noise 0; the delays their range's lower end, the fixed delay)
_NOMINAL_POINT = dict(torque=1.0, speed=1.0, kp=1.0, armature=1.0, friction=1.0, payload=0.0,
                      slope=0.0, com=0.0, sensor_noise=0.0)


def widened(ranges: Optional[Ranges], s) -> Optional[Ranges]:
    """Ranges narrowed toward the nominal robot by the factor ``s`` in 0 .. 1 (traced or
    not): each end moves to ``p + s (end - p)``, p the nominal value clipped into the
    range, so s = 1 gives ``ranges``, s = 0 the nominal robot; delays rounded to whole
    ticks; the obstacle heights (a task setting) unchanged."""
    if ranges is None:
        return None
    s = jnp.clip(jnp.asarray(s, jnp.float32), 0.0, 1.0)
    out = {}
    for name in Ranges._fields:
        r = getattr(ranges, name)
        if r is None or name == "obstacle":
            out[name] = r
            continue
        r = jnp.asarray(r)
        lo, hi = r[0].astype(jnp.float32), r[1].astype(jnp.float32)
        p = jnp.clip(_NOMINAL_POINT.get(name, lo), lo, hi)
        w = jnp.stack([p + s * (lo - p), p + s * (hi - p)])
        out[name] = jnp.round(w).astype(jnp.int32) if name in _INT_FIELDS else w
    return Ranges(**out)


def scheduled(ranges: Optional[Ranges], gen, generations: int) -> Optional[Ranges]:
    """The ranges of generation ``gen`` (traced or not) under a linear widening over the
    first ``generations``: :func:`widened` by ``min(gen / generations, 1)``; 0 = no
    schedule (``ranges`` itself)."""
    if generations <= 0 or ranges is None:
        return ranges
    return widened(ranges, jnp.minimum(jnp.asarray(gen, jnp.float32) / generations, 1.0))


@jax.jit
def sample_batch(keys: jax.Array, ranges: Ranges) -> Params:
    """:func:`sample` for (P, 2) row keys -> Params with a leading axis P (jitted)."""
    return jax.vmap(sample, in_axes=(0, None))(keys, ranges)


# ------------------------------------------------------------------ the model entries
def _model_array(model, field):
    return model.opt.gravity if field == "opt.gravity" else getattr(model, field)


def _sel(idx: Indices, where, col) -> tuple:
    """The index of a write's entries in its model field."""
    return (() if where is None else (getattr(idx, where),)) + (() if col is None else (col,))


def _nominal(model, idx: Indices, xp) -> dict:
    """The nominal values of the touched entries (xp arrays), plus ``total_mass``."""
    nom = {key: xp.asarray(_model_array(model, field))[_sel(idx, where, col)]
           for field, where, col, key, _ in WRITES}
    nom["total_mass"] = xp.asarray(model.body_mass).sum()
    return nom


def apply_mjx(mjx_model, params: Params, idx: Optional[Indices] = None):
    """Pure JAX: the ``mjx.Model`` with one robot's parameters (vmap over params to get a
    per-world model; only the touched fields get a batch axis). Latency fields are
    ignored (they are not model properties). ``idx``: :func:`neuroevo.simulation.dr_model.indices`
    (computed from the model's names when None; pass it to avoid the host work inside a
    trace)."""
    if not physical(params):
        return mjx_model
    idx = indices(mjx_model) if idx is None else idx
    m = mjx_model
    v = derive(jnp, _nominal(m, idx, jnp), params)
    rep = {}
    for field, where, col, key, _ in WRITES:
        if key not in v:
            continue
        if field == "opt.gravity":
            rep["opt"] = m.opt.replace(gravity=v[key].astype(m.opt.gravity.dtype))
        else:
            rep[field] = getattr(m, field).at[_sel(idx, where, col)].set(v[key])
    return m.replace(**rep)


def model_fields(params: Params) -> list[str]:
    """Names (``mujoco.batch`` spelling: ``opt.gravity``) of the MjModel fields that
    ``params`` (Params or Ranges: which fields are set) changes."""
    return [f for f, _, _, _, src in WRITES
            if params is not None and any(getattr(params, n) is not None for n in src)]


def write_fields(arrays: dict, mj_model, params: Optional[Params],
                 idx: Optional[Indices] = None, batched: bool = True) -> dict:
    """numpy: write one or P robots' parameters into model arrays.

    arrays: ``{field: array}`` (names as in :func:`model_fields`), each the MjModel's own
    array (``batched=False``) or a (P, ...) per-world copy like
    ``mujoco.batch.Batch.expand``'s (``batched=True``, params fields with a leading
    axis P). Entries ``params`` leaves nominal are reset to ``mj_model``'s values (so a
    batch can switch randomisation off again), computed in float64 from ``mj_model``.
    """
    idx = indices(mj_model) if idx is None else idx
    if physical(params):
        p = Params(*[None if x is None else np.asarray(x, np.float64) for x in params])
        v = derive(np, _nominal(mj_model, idx, np), p)
    else:
        v = {}
    lead = (slice(None),) if batched else ()
    for field, where, col, key, _ in WRITES:
        if field not in arrays:
            continue
        dst = arrays[field]
        if key not in v:                # nominal (the whole field: also other entries)
            dst[...] = _model_array(mj_model, field)
            continue
        dst[lead + _sel(idx, where, col)] = v[key]
    return arrays


def apply_mjmodel(mj_model, params: Params, idx: Optional[Indices] = None):
    """numpy: a COPY of the ``mujoco.MjModel`` with one robot's parameters (for C MuJoCo
    and the speed protocol's single changes, e.g. ``apply_mjmodel(m, Params(kp=0.7))``);
    the argument is not modified. Latency fields are ignored (see
    :class:`neuroevo.simulation.dr_latency.DelayLine`).
    Derived constants are not recomputed (module docstring), as in the MJX path."""
    out = copy.copy(mj_model)
    fields = model_fields(params)
    write_fields({f: _model_array(out, f) for f in fields}, mj_model, params, idx,
                 batched=False)
    return out


# ------------------------------------------------------------------ configuration
def from_config(cfg) -> Optional[Ranges]:
    """Ranges of the run config's robustness section (a
    :class:`~neuroevo.simulation.config.RobustnessSection`, e.g. a ``RunConfig``; traced
    arrays), or None = today's program.

    Latency: ``LATENCY_PRESETS[cfg.latency]`` plus ``cfg.latency_cmd_ticks`` /
    ``cfg.latency_sensor_ticks`` (fixed delays). ``cfg.obstacle_height_min`` < 1 gives
    ``obstacle`` = (min, 1), with ``dr`` on or off. With ``cfg.dr`` off only a nonzero
    fixed latency (lo = hi) or the obstacle range gives Ranges; with ``cfg.dr`` on every
    ``dr_*`` field > 0 gives a range (0 = that quantity not randomised): factors
    ``1 +- dr_x``, payload ``(0, dr_payload)``, slope ``+- dr_slope_deg``, centre-of-mass
    shift ``+- dr_com_mm``, sensor noise std ``(0, dr_sensor_noise_deg)``, delays from the
    fixed ones up to ``max(fixed, dr_latency_cmd_max / dr_latency_sensor_max)``.
    """
    c0, s0 = LATENCY_PRESETS[cfg.latency]
    c = c0 + int(cfg.latency_cmd_ticks)
    s = s0 + int(cfg.latency_sensor_ticks)
    r = {}
    if cfg.obstacle_height_min < 1:
        r["obstacle"] = (float(cfg.obstacle_height_min), 1.0)
    if not cfg.dr:
        if c or s:
            r["latency_cmd"], r["latency_sensor"] = (c, c), (s, s)
        return as_arrays(Ranges(**r)) if r else None
    for name in ("torque", "speed", "kp", "armature", "friction"):
        w = float(getattr(cfg, f"dr_{name}"))
        if w > 0:
            r[name] = (1.0 - w, 1.0 + w)
    if cfg.dr_payload > 0:
        r["payload"] = (0.0, float(cfg.dr_payload))
    if cfg.dr_slope_deg > 0:
        a = math.radians(float(cfg.dr_slope_deg))
        r["slope"] = (-a, a)
    if getattr(cfg, "dr_com_mm", 0) > 0:
        r["com"] = (-1e-3 * float(cfg.dr_com_mm), 1e-3 * float(cfg.dr_com_mm))
    if getattr(cfg, "dr_sensor_noise_deg", 0) > 0:
        r["sensor_noise"] = (0.0, math.radians(float(cfg.dr_sensor_noise_deg)))
    r["latency_cmd"] = (c, max(c, int(cfg.dr_latency_cmd_max)))
    r["latency_sensor"] = (s, max(s, int(cfg.dr_latency_sensor_max)))
    if r["latency_cmd"] == (0, 0) and r["latency_sensor"] == (0, 0):
        del r["latency_cmd"], r["latency_sensor"]
    return as_arrays(Ranges(**r))
