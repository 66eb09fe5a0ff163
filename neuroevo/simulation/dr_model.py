"""The model entries domain randomisation changes, and THE formulas of their new values.

:func:`indices` finds the entries by name (an ``mujoco.MjModel`` or an ``mjx.Model``),
:data:`WRITES` lists them (one row per model field and column), :func:`derive` computes
their values from one or P robots' :class:`neuroevo.simulation.randomization.Params` over an array
namespace (``jax.numpy`` for MJX, ``numpy`` float64 for C MuJoCo), so both backends and
the speed protocol write the same numbers through the same table
(:func:`neuroevo.simulation.randomization.apply_mjx`,
:func:`~neuroevo.simulation.randomization.write_fields`).
What each Params field means physically: :mod:`neuroevo.simulation.randomization`.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Indices", "indices", "WRITES", "FACTORS", "derive"]


class Indices(NamedTuple):
    """Host ids of the model entries randomisation touches (numpy)."""

    act: np.ndarray        # (12,) actuators of the 12 joints
    dof: np.ndarray        # (12,) their dofs
    friction_geoms: np.ndarray   # the 4 foot balls and the world body's geoms (ground)
    trunk: int             # trunk body
    obstacles: np.ndarray  # the world body's geoms named ers7.OBSTACLE_PREFIX* (may be empty)


def _names(m, adr) -> list[str]:
    raw = m.names
    return [raw[a:raw.index(b"\0", a)].decode() for a in np.asarray(adr)]


def indices(model) -> Indices:
    """:class:`Indices` of an ``mujoco.MjModel`` or an ``mjx.Model`` (by name)."""
    from neuroevo.simulation.envs import ers7

    def ids(adr, names, what, all_names=None):
        all_names = _names(model, adr) if all_names is None else all_names
        table = {n: i for i, n in enumerate(all_names)}
        missing = [n for n in names if n not in table]
        if missing:
            raise ValueError(f"model lacks {what}: {missing}")
        return np.array([table[n] for n in names], np.int32)

    jnt = ids(model.name_jntadr, ers7.JOINT_NAMES, "joints")
    act = ids(model.name_actuatoradr, ers7.JOINT_NAMES, "actuators")
    geom_names = _names(model, model.name_geomadr)
    feet = ids(model.name_geomadr, ers7.FOOT_GEOMS, "foot geoms", geom_names)
    (trunk,) = ids(model.name_bodyadr, (ers7.TRUNK_BODY,), "the trunk body")
    ground = np.flatnonzero(np.asarray(model.geom_bodyid) == 0).astype(np.int32)
    obstacles = np.array([g for g in ground
                          if geom_names[g].startswith(ers7.OBSTACLE_PREFIX)], np.int32)
    return Indices(act=act, dof=np.asarray(model.jnt_dofadr)[jnt].astype(np.int32),
                   friction_geoms=np.concatenate([feet, ground]).astype(np.int32),
                   trunk=int(trunk), obstacles=obstacles)


#: The touched model entries: (model field, ``Indices`` field or None, column or None,
#: :func:`derive` key, the Params fields that change it). Shapes of the entries: forcerange
#: (12, 2); damping, gain0, bias1, armature (12,); friction0 (G,); trunk_mass ();
#: trunk_inertia (3,); gravity (3,); trunk_ipos (3,); obstacle_r (radius), obstacle_z (centre height) (O,).
WRITES = (
    ("actuator_forcerange", "act", None, "forcerange", ("torque",)),
    ("dof_damping", "dof", None, "damping", ("torque", "speed")),
    ("actuator_gainprm", "act", 0, "gain0", ("kp",)),
    ("actuator_biasprm", "act", 1, "bias1", ("kp",)),
    ("dof_armature", "dof", None, "armature", ("armature",)),
    ("geom_friction", "friction_geoms", 0, "friction0", ("friction",)),
    ("body_mass", "trunk", None, "trunk_mass", ("payload",)),
    ("body_inertia", "trunk", None, "trunk_inertia", ("payload",)),
    ("opt.gravity", None, None, "gravity", ("slope",)),
    ("geom_size", "obstacles", 0, "obstacle_r", ("obstacle",)),
    ("geom_pos", "obstacles", 2, "obstacle_z", ("obstacle",)),
    ("body_ipos", "trunk", None, "trunk_ipos", ("com",)),
)

#: The entries that are their nominal value times one Params factor (forcerange: both
#: limits; gain0, bias1: kp; obstacle_r, obstacle_z: radius and centre height both x f).
FACTORS = {"forcerange": "torque", "gain0": "kp", "bias1": "kp", "armature": "armature",
           "friction0": "friction", "obstacle_r": "obstacle", "obstacle_z": "obstacle"}


def derive(xp, nom: dict, p) -> dict:
    """New values of the touched entries: ``{name: array}`` with the shapes of ``nom``
    (the nominal values by :data:`WRITES` key, plus ``total_mass``) plus the leading axes
    of the Params ``p``'s fields. THE formulas (both backends)."""
    def c(v, extra=1):                       # scalar/(B,) -> broadcastable, extra axes
        v = xp.asarray(v)
        return v.reshape(v.shape + (1,) * extra)

    out = {key: nom[key] * c(getattr(p, f), nom[key].ndim) for key, f in FACTORS.items()
           if getattr(p, f) is not None}
    if p.torque is not None or p.speed is not None:
        t = 1.0 if p.torque is None else xp.asarray(p.torque)
        s = 1.0 if p.speed is None else xp.asarray(p.speed)
        out["damping"] = nom["damping"] * c(t / s)
    if p.payload is not None:
        m_new = nom["trunk_mass"] + xp.asarray(p.payload) * nom["total_mass"]
        out["trunk_mass"] = m_new
        out["trunk_inertia"] = nom["trunk_inertia"] * c(m_new / nom["trunk_mass"])
    if p.com is not None:      # trunk centre of mass shifted by (dx, dy), height kept
        d = xp.asarray(p.com)
        out["trunk_ipos"] = nom["trunk_ipos"] + xp.concatenate(
            [d, xp.zeros(d.shape[:-1] + (1,), d.dtype)], axis=-1)
    if p.slope is not None:
        s = xp.asarray(p.slope)
        pitch, roll = s[..., 0], s[..., 1]
        g = xp.sqrt(xp.sum(nom["gravity"] ** 2))
        out["gravity"] = g * xp.stack([-xp.sin(pitch) * xp.cos(roll), xp.sin(roll),
                                       -xp.cos(pitch) * xp.cos(roll)], axis=-1)
    return out
