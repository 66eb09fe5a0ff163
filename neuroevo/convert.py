"""Genome <-> controller JSON: a flat ``neuroevo-controller/1`` controller (the format of
:mod:`neuroevo.export`) as the padded :class:`neuroevo.network.Genome` +
:class:`neuroevo.rollout.ControllerSpec` pair of the population rollout, and back.

* :func:`controller_to_genome`: controller (dict / file / Controller) -> (Genome, spec).
* :func:`genome_to_controller_dict`: the inverse, through
  :func:`neuroevo.export.genome_to_controller` (exact round trip for every controller
  the exporter writes).

Used by the tuning stage (:mod:`neuroevo.tuning.space`) and re-exported by
:mod:`neuroevo.tune`.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

from neuroevo import export
from neuroevo.network import CONSISTENT, DYNAMIC, HIDDEN, INPUT, OUTPUT, Genome

__all__ = ["controller_to_genome", "genome_to_controller_dict"]


def controller_to_genome(ctrl, capacity: int | None = None):
    """A flat controller -> ``(Genome, ControllerSpec)`` for the population rollout.

    ctrl: Controller, controller dict or JSON path. Its inputs must be the 12 joint
    sensors ``{joint}_pos`` and its outputs the 12 actuators of the ERS-7 (any order in
    the file; the spec lists them in ``ers7.JOINT_NAMES`` order, as the rollout needs).
    capacity: pad the genome to this many slots (default: the controller's neurons).

    The genome is numpy with canonical dtypes (float32 weights/biases): neuron ``i`` of
    the file is slot ``i``; every listed synapse is present (``syn_mask``), including
    zero-weight ones; roles from the kinds; protection modes (not stored in the file)
    are CONSISTENT for neurons and DYNAMIC for synapses -- they do not affect a rollout.
    The spec's scales / offsets / initial activation are float32.

    Round trip: ``genome_to_controller_dict(genome, spec, ctrl)`` gives back the
    controller's dict exactly when its numbers are float32-representable (true for
    every controller written by :func:`export.genome_to_controller`) and its synapses
    are listed in (to, from) order (the exporter's order).
    """
    from neuroevo import rollout

    c = export.as_controller(ctrl)
    n = c.n
    cap = n if capacity is None else int(capacity)
    if cap < n:
        raise ValueError(f"capacity {cap} is smaller than the controller's {n} neurons")
    from neuroevo.envs.ers7 import JOINT_NAMES as joints
    sens = {s: k for k, s in enumerate(c.input_sensor)}
    acts = {a: k for k, a in enumerate(c.output_actuator)}
    missing = [f"{j}_pos" for j in joints if f"{j}_pos" not in sens] + \
              [j for j in joints if j not in acts]
    if missing or len(sens) != 12 or len(acts) != 12:
        raise ValueError(f"{c.source}: the rollout needs exactly the 12 ERS-7 joint sensors "
                         f"and actuators as inputs/outputs; missing or extra: "
                         f"{missing or 'extra entries'}")
    ik = np.array([sens[f"{j}_pos"] for j in joints])
    ok = np.array([acts[j] for j in joints])

    pad = (0, cap - n)
    w = np.pad(c.W, (pad, pad)).astype(np.float32)
    mask = np.zeros((cap, cap), bool)
    for s in c.raw["synapses"]:
        mask[s["to"], s["from"]] = True
    # (input biases are ignored by eq. 1 but kept for the round trip)
    bias = np.pad(c.bias, pad).astype(np.float32)
    role = np.pad([{"input": INPUT, "output": OUTPUT, "hidden": HIDDEN}[k] for k in c.kinds],
                  pad, constant_values=HIDDEN).astype(np.int8)
    alive = np.arange(cap) < n
    g = Genome(weights=w, syn_mask=mask, syn_mode=np.full((cap, cap), DYNAMIC, np.int8),
               bias=bias, alive=alive, role=role,
               neuron_mode=np.where(alive, CONSISTENT, DYNAMIC).astype(np.int8))
    r = c.roles  # the file's roles (its neuron names), padded to cap neurons
    roles = type(r)(np.pad(r.leg, pad, constant_values=-1), np.pad(r.connector, pad),
                    np.pad(r.cpg, pad))
    import jax.numpy as jnp
    spec = rollout.ControllerSpec(
        input_index=jnp.asarray(c.input_neuron[ik], jnp.int32),
        output_index=jnp.asarray(c.output_neuron[ok], jnp.int32),
        input_scale=jnp.asarray(c.input_scale[ik], jnp.float32),
        input_offset=jnp.asarray(c.input_offset[ik], jnp.float32),
        output_scale=jnp.asarray(c.output_scale[ok], jnp.float32),
        output_offset=jnp.asarray(c.output_offset[ok], jnp.float32),
        initial_activation=jnp.asarray(np.pad(c.a0, pad), jnp.float32), roles=roles)
    return g, spec


def genome_to_controller_dict(genome, spec, like, metadata: Mapping | None = None) -> dict:
    """The inverse of :func:`controller_to_genome`: a controller dict of ``genome``.

    like: the controller it came from (names, model, update_hz, the order of its inputs
    and outputs in the file); metadata: replaces the controller's metadata (default:
    keep it). Slots beyond the controller's neurons must be unused.
    """
    c = export.as_controller(like)
    n = c.n
    g = Genome(*(np.asarray(x) for x in genome))
    if g.alive[n:].any():
        raise ValueError("genome has alive slots beyond the controller's neurons")
    g = Genome(*(x[:n, :n] if x.ndim == 2 else x[:n] for x in g))
    from neuroevo.envs.ers7 import JOINT_NAMES as joints
    # File order of the inputs / outputs: spec lists them in JOINT_NAMES order.
    ik = [joints.index(s[:-4]) for s in c.input_sensor]
    ok = [joints.index(a) for a in c.output_actuator]

    class _IO:
        input_scale = np.asarray(spec.input_scale, np.float64)[ik]
        input_offset = np.asarray(spec.input_offset, np.float64)[ik]
        output_scale = np.asarray(spec.output_scale, np.float64)[ok]
        output_offset = np.asarray(spec.output_offset, np.float64)[ok]

    meta = c.raw.get("metadata") if metadata is None else metadata
    return export.genome_to_controller(
        g, c.names, np.asarray(spec.input_index)[ik], np.asarray(spec.output_index)[ok], _IO,
        np.asarray(spec.initial_activation)[:n], model=c.model, update_hz=c.raw["update_hz"],
        sensor_names=c.input_sensor, actuator_names=c.output_actuator, metadata=meta)
