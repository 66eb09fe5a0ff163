"""Latency and sensor noise of the control loop: the per-tick rules of both backends.

* Sensor noise (the Params field ``sensor_noise``, a std in rad, one per robot): every
  tick each of the 12 joint-angle readings the network gets is the joint angle plus
  ``std * N(0, 1)`` (:func:`sensor_noise`: a stream of the row key, the same in both
  backends), added before the sensor delay. Not a model property: the physics is
  unchanged.
* Delays (``latency_cmd``, ``latency_sensor``: integer delays in 8 ms control ticks, each
  at most ``randomization.MAX_LATENCY_TICKS``). Command delay k: the set point the network
  computes at tick t reaches the servo at tick t + k (before that the servo holds the home
  set point); sensor delay k: the network at tick t reads the joint angles of tick t - k
  (before tick k: those of the reset). Eq. 2 still counts the direction changes of the set
  points the network computes. Same rule as ``neuroevo.simulation.evaluate`` (the speed protocol);
  the host loops run it through :class:`DelayLine`, the MJX rollout through ring buffers
  of the same length.

OPEN-R latency (../shared/ERS7.md: actuator frames of 8 ms, commands sent in blocks of
4 frames = 32 ms). A frame computed while block n plays can only go out with block
n + 1, i.e. about 4 frames later; the joint angles of a sensor frame reach the program
one frame after they were read. ``randomization.LATENCY_PRESETS`` ``"openr"`` = command 4
ticks (32 ms), sensor 1 tick (8 ms): a 40 ms loop delay beyond the simulation's ideal
(where a set point acts during the tick it was computed, on sensors read at its start).
Modelled as constant delays; the within-block jitter of a real block scheduler (frames
computed in bursts) is not modelled.
"""
from __future__ import annotations

import functools
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np

from neuroevo.simulation.randomization import MAX_LATENCY_TICKS, Params

__all__ = ["sensor_noise", "sensor_noise_batch", "latency_ticks", "DelayLine"]

#: the per-tick sensor noise stream (fold_in of the row key; apart from the draws)
_SENSOR_NOISE_TICKS = 0x5E16


def sensor_noise(key: jax.Array, sigma, t) -> jax.Array:
    """Pure JAX: the (12,) float32 joint-angle sensor noise of tick ``t`` of the row with
    reset key ``key``: ``sigma * N(0, 1)``, drawn from ``fold_in(fold_in(key, stream),
    t)`` (the one rule of both backends; the C backend vmaps it over rows and ticks)."""
    k = jax.random.fold_in(jax.random.fold_in(key, _SENSOR_NOISE_TICKS), t)
    return jnp.asarray(sigma, jnp.float32) * jax.random.normal(k, (12,), jnp.float32)


@functools.partial(jax.jit, static_argnums=2)
def sensor_noise_batch(keys: jax.Array, sigma: jax.Array, n_ticks: int) -> jax.Array:
    """:func:`sensor_noise` of (P, 2) row keys and (P,) std for ticks 0 .. n_ticks - 1:
    (n_ticks, P, 12) float32 (jitted)."""
    ts = jnp.arange(n_ticks, dtype=jnp.int32)
    return jax.vmap(lambda t: jax.vmap(sensor_noise, in_axes=(0, 0, None))(keys, sigma, t))(ts)


def latency_ticks(params: Optional[Params], p: int):
    """(cmd, sensor) (P,) int arrays of the delays in ``params`` (zeros where unset)."""
    params = Params() if params is None else params
    return tuple(np.zeros(p, np.intp) if v is None
                 else np.broadcast_to(np.asarray(v, np.intp), (p,)).copy()
                 for v in (params.latency_cmd, params.latency_sensor))


class DelayLine:
    """numpy ring buffer of a per-row delay (host loops: the C backend, the protocol).

    ``DelayLine(init (P, n), delays (P,) ints <= MAX_LATENCY_TICKS)``; at tick t call
    ``push(t, value (P, n))`` then ``read(t)`` -> (P, n) (both: ``through(t, value)``):
    the value pushed at tick ``t - delay`` (the initial value before tick ``delay``).
    Delay 0 returns the value just pushed, bit for bit.
    """

    def __init__(self, init, delays):
        init = np.asarray(init)
        self.delays = np.asarray(delays, np.intp)
        if (self.delays < 0).any() or (self.delays > MAX_LATENCY_TICKS).any():
            raise ValueError(f"delays must be 0 .. {MAX_LATENCY_TICKS} ticks, got {delays}")
        self.n = MAX_LATENCY_TICKS + 1
        self.buf = np.broadcast_to(init, (self.n,) + init.shape).copy()
        self.rows = np.arange(init.shape[0])
        self.zero = not self.delays.any()

    def push(self, t: int, value):
        self.buf[t % self.n] = value

    def read(self, t: int):
        if self.zero:
            return self.buf[t % self.n]
        return self.buf[(t - self.delays) % self.n, self.rows]

    def through(self, t: int, value):
        self.push(t, value)
        return self.read(t)
