"""One controller, one tick (issue 11): the network tick of every backend, written once.

:class:`Policy`: a controller's arrays (effective weights, masks applied once per
rollout; the sensor / servo maps). :func:`tick`: inputs, eq. 1 of ``network.py``, set
points, over an array namespace ``xp`` (``jax.numpy`` or ``numpy``), for one network (N,)
or a batch (P, N). A genome's Policy is ``network.policy``. Used by the MJX rollout (jax
float32), the C backend (numpy float32 or jitted jax), ``network.step`` (:func:`update`)
and ``export.controller_tick`` (numpy float64, the reference the generated C++ is tested
against). Imports numpy only, and nothing of neuroevo.

:class:`Roles`: what each neuron is in the robot network (its leg, connector, CPG ring;
input / output / hidden are ``Genome.role``), the structure the tuning stage works on.
An assembled network's roles come from its layout (``modules.RobotLayout.roles``); a
``neuroevo-controller/1`` file serialises them as its neuron names
(:func:`roles_from_names`): leg neurons ``{leg}_{slot}`` (``LF_M1``, ``RH_H7``; leg in
:data:`LEGS`), a leg's connector ``{leg}_C`` (hidden), the CPG ring ``CPG5``..``CPG8``.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

#: Robot leg order (``Roles.leg`` indexes it; ``modules.LEGS``).
LEGS = ("LF", "RF", "LH", "RH")


class Policy(NamedTuple):
    """A controller's tick arrays and its neurons' :class:`Roles`; a population adds
    ``(P,)`` in front of the network fields (weights .. alive; the sensor / servo maps
    and the roles may stay unbatched). The tick reads every field but ``roles``."""

    weights: Any             # (..., N, N) effective weights [to, from], masks applied
    bias: Any                # (..., N)
    is_input: Any            # (..., N) bool
    alive: Any               # (..., N) bool
    input_index: Any         # (k_in,) int, neuron fed by each sensor
    input_scale: Any         # (k_in,)
    input_offset: Any        # (k_in,)
    output_index: Any        # (k_out,) int, neuron driving each actuator
    output_scale: Any        # (k_out,)
    output_offset: Any       # (k_out,)
    initial_activation: Any  # (N,) activation at reset
    roles: Any = None        # Roles (leg, connector, CPG per neuron), or None if unknown


class Roles(NamedTuple):
    """Per-neuron roles of a robot network, (N,) numpy arrays (a pytree)."""

    leg: Any        # int, leg of a leg-module neuron (0..3, LEGS order), -1 for none
    connector: Any  # bool, a leg's connector neuron
    cpg: Any        # bool, a neuron of the CPG ring (in ring order)


def roles_from_names(names, kinds) -> Roles:
    """The :class:`Roles` a controller file's neuron ``names`` and ``kinds`` ("input" /
    "output" / "hidden") serialise (module docstring)."""
    leg = np.array([LEGS.index(n[:2]) if n[:2] in LEGS and n[2:3] == "_" else -1
                    for n in names], np.int64)
    conn = [g >= 0 and n[3:] == "C" and k == "hidden" for n, k, g in zip(names, kinds, leg)]
    cpg = [n[:3] == "CPG" and n[3:].isdigit() for n in names]
    return Roles(leg, np.array(conn, bool), np.array(cpg, bool))


def from_export(c) -> Policy:
    """numpy float64 :class:`Policy` of an ``export.Controller`` (every neuron alive)."""
    return Policy(c.W, c.bias, c.is_input, np.ones(c.bias.shape, bool), c.input_neuron,
                  c.input_scale, c.input_offset, c.output_neuron, c.output_scale,
                  c.output_offset, c.a0, roles_from_names(c.names, c.kinds))


def as_numpy(p: Policy, dtype=np.float32) -> Policy:
    """``p`` in numpy: floats as ``dtype``, flags bool, indices ``np.intp``."""
    def cast(name, x):
        if name == "roles":
            return None if x is None else Roles(*(np.asarray(r) for r in x))
        x = np.asarray(x)
        return x.astype(np.intp if name.endswith("_index") else
                        bool if x.dtype == bool else dtype)

    return Policy(*(cast(k, v) for k, v in zip(Policy._fields, p)))


def update(w, bias, is_input, alive, a, xp=np):
    """Eq. 1 on ``a`` (..., N), input buffers set: ``o = a`` (inputs) or ``tanh(a)``, 0 if
    dead; ``a' = bias + W o``, inputs keep ``a``, dead neurons 0."""
    zero = xp.zeros((), a.dtype)
    o = xp.where(alive, xp.where(is_input, a, xp.tanh(a)), zero)
    new = bias + (w @ o if o.ndim == 1 else xp.matmul(w, o[..., None])[..., 0])
    return xp.where(alive, xp.where(is_input, a, new), zero)


def tick(p: Policy, a, q, xp=np):
    """One control tick in namespace ``xp``; a (N,) or (P, N) activations, q (k_in,) or
    (P, k_in) sensor readings (rad) -> ``(a_new, u)``, u the set points (rad). In order:
    (1) ``a[input_index] = input_scale * q + input_offset``; (2)-(3) :func:`update`;
    (4) ``u = output_offset + output_scale * tanh(a_new[output_index])``. ``a`` is kept."""
    v = p.input_scale * q + p.input_offset
    if xp is np:
        a = a.copy()
        a[..., p.input_index] = v
    else:
        a = a.at[..., p.input_index].set(v)
    new = update(p.weights, p.bias, p.is_input, p.alive, a, xp)
    return new, p.output_offset + p.output_scale * xp.tanh(new[..., p.output_index])
