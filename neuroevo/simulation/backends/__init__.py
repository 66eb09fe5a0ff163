"""Population-rollout backends: MJX (accelerators) and C MuJoCo (CPUs).

Both backends build the same callable
``fn(genomes, key, alpha, randomization=None, *, slot_mask=None) -> rollout.RolloutResult``
(see :func:`neuroevo.simulation.rollout.make_rollout` for the semantics: ``key`` one PRNG key or
(P, 2) per-row keys, ``randomization`` None or ``neuroevo.simulation.randomization.Ranges``, the
same draws per key in both; ``slot_mask`` rows reported as skipped; the result carries
fitness, distances, falls and trunk poses, so no caller reads a backend's internals);
they differ only in who steps the physics:

* ``"mjx"``: :func:`neuroevo.simulation.rollout.make_rollout`, one jitted ``vmap`` x ``scan`` over
  the whole rollout. Fast on a GPU/TPU, slow on a CPU (~15k physics steps/s on 2 cores).
* ``"cmujoco"``: :func:`neuroevo.simulation.backends.cmujoco.make_rollout_cmujoco`, the network tick
  and eq. 2 in jitted JAX (the same functions), the worlds stepped by C MuJoCo on a
  thread pool (~10x faster than MJX on a CPU).
* ``"auto"``: MJX when JAX has an accelerator (``jax.default_backend() != "cpu"``), else
  C MuJoCo.
"""
from __future__ import annotations

import jax

from neuroevo.simulation.config import BACKENDS

__all__ = ["BACKENDS", "resolve_backend", "make_population_rollout"]


def resolve_backend(backend: str = "auto") -> str:
    """``"auto"`` -> ``"mjx"`` if an accelerator is present else ``"cmujoco"``; checks names."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "auto":
        return "mjx" if jax.default_backend() != "cpu" else "cmujoco"
    return backend


def device_description(backend: str) -> str:
    """The machine a result was made on: backend, JAX devices, CPU model and count (the
    ``device`` field of every result file)."""
    import os
    import platform

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next((ln.split(":", 1)[1].strip() for ln in fh
                        if ln.startswith("model name")), cpu)
    except OSError:
        pass
    devs = ", ".join(sorted({d.device_kind for d in jax.devices()}))
    return (f"backend {backend}; jax {jax.__version__} on {jax.default_backend()} ({devs}); "
            f"CPU {cpu} x{os.cpu_count()}")


def make_population_rollout(backend: str, env, spec, n_ticks: int, **kw):
    """The population rollout ``fn(genomes, key, alpha, randomization=None, *,
    slot_mask=None) -> RolloutResult``
    of a backend.

    backend: ``"auto"``, ``"mjx"`` or ``"cmujoco"`` (see :func:`resolve_backend`).
    env: an ``envs.ers7.ERS7Env`` (the C backend also accepts a scene name or path).
    kw: ``square``, ``common_random_numbers``, ``mark_tick`` (the tick of the result's
    ``mark_pose`` / ``mark_distance``) and ``task`` (a ``ball.BallTask``: the follow-ball
    task) for both; ``sharding`` only for MJX;
    ``nthread``, ``mask_done`` only for C MuJoCo (options of the other backend are
    rejected, not silently dropped).
    """
    name = resolve_backend(backend)
    if name == "mjx":
        from neuroevo.simulation import rollout

        bad = set(kw) - {"square", "common_random_numbers", "sharding", "mark_tick", "task"}
        if bad:
            raise TypeError(f"options {sorted(bad)} are not options of the mjx backend")
        return rollout.make_rollout(env, spec, n_ticks, **kw)
    from neuroevo.simulation.backends.cmujoco import make_rollout_cmujoco

    if kw.pop("sharding", None) is not None:
        raise TypeError("sharding is an option of the mjx backend only")
    return make_rollout_cmujoco(env, spec, n_ticks, **kw)
