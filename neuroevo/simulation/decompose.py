"""The module genomes of an assembled robot network: the inverse of :func:`modules.assemble`.

Evolution can start from a controller it evolved before (incremental evolution, for
example a walking gait that learns to follow a ball): :func:`module_genomes` reads a
``neuroevo-controller/1`` controller by its neuron names (``{leg}_{slot}``, ``CPG5``..,
``T1``..; :class:`modules.RobotLayout`) and returns the fore, hind and coordination
genomes whose assembly is the same network:

* fore = the LF block, hind = the LH block; RF must equal LF and RH equal LH (biases,
  alive neurons, synapses within the leg), as assembly makes them;
* coordination slots 0-3 take the connectors' biases, slots 4-7 the CPG neurons with
  their ring (its frequency is the file's), slots 8.. the tropism inputs; the synapses
  among these neurons, connector self-loops included, go to the coordination genome;
* every other synapse must lie within one leg block.

Protection modes follow the modules' construction: the slots and synapses of
:func:`modules.seed_leg_genome`'s base and drive and of :func:`modules.coordination_genome`
keep theirs; every other neuron and synapse (what evolution inserted) is DYNAMIC, the
mode the templates already give their empty slots and absent synapses. The
sensor and servo maps must be the ERS-7 defaults, else ValueError naming the file and
the field. Controllers tuned with the left and right legs tied (``tune.tune``'s default
``tie="pairs"``: the per-leg feedback weights are coordination synapses) split too.
"""
from __future__ import annotations

import numpy as np

from neuroevo.core.controller import LEGS
from neuroevo.core.network import CONSISTENT, Genome
from neuroevo.simulation import modules

__all__ = ["module_genomes"]


def _index(names, source) -> dict:
    out = {}
    for i, name in enumerate(names):
        if name in out:
            raise ValueError(f"{source}: neuron name {name!r} appears twice")
        out[name] = i
    return out


def _check_io(c, source) -> None:
    from neuroevo.simulation.envs import ers7

    io = ers7.default_io()
    k = len(io["input_scale"])
    for field in ("input_scale", "input_offset", "output_scale", "output_offset"):
        got = np.asarray(getattr(c, field), np.float64)[:k]
        if not np.allclose(got, np.asarray(io[field], np.float64), rtol=0, atol=1e-6):
            raise ValueError(f"{source}: field {field} differs from the ERS-7 defaults "
                             f"(ers7.default_io()): the module genomes have no maps of "
                             f"their own")


def _slots(index, names_of_block):
    """Network index per slot of a block (-1 where the file has no such neuron)."""
    return np.asarray([index.get(n, -1) for n in names_of_block], np.int64)


def _block(c, idx):
    """(bias (n,), alive (n,), weights (n, n) [to, from], mask (n, n)) of neurons idx."""
    have = idx >= 0
    safe = np.where(have, idx, 0)
    bias = np.where(have, np.asarray(c.bias, np.float64)[safe], 0.0)
    alive = have & np.asarray(c.alive, bool)[safe]
    both = have[:, None] & have[None, :]
    w = np.where(both, np.asarray(c.weights, np.float64)[np.ix_(safe, safe)], 0.0)
    m = both & np.asarray(c.syn_mask, bool)[np.ix_(safe, safe)]
    return bias, alive, w, m


def _leg_genome(kind, bias, alive, w, m, layout) -> Genome:
    g = modules.seed_leg_genome(kind, layout)
    g.alive[:] = alive | g.alive
    g.bias[:] = bias
    g.bias[modules.CONNECTOR_SLOT] = 0.0        # assembly takes it from the coordination
    c = modules.CONNECTOR_SLOT
    m = m.copy()
    m[c, c] = False                             # connector self-loops: coordination's
    keep = g.syn_mask & (g.syn_mode == CONSISTENT)   # never deleted by evolution
    g.syn_mask[:] = m | keep
    g.weights[:] = np.where(m, w, 0.0)
    return g


def _coord_genome(bias, w, m, tropism) -> Genome:
    g = modules.coordination_genome(tropism=tropism)
    g.bias[:] = bias
    g.bias[modules.COORD_CAPACITY:] = 0.0
    keep = g.syn_mask.copy()                    # the template's links are never deleted
    g.syn_mask[:] = m | keep
    g.weights[:] = np.where(m, w, 0.0)
    return g


def module_genomes(ctrl, layout: "modules.RobotLayout") -> dict:
    """``{"fore", "hind", "coord"}`` numpy genomes of ``layout`` (the run's leg capacity
    and tropism inputs) whose :func:`modules.assemble` is controller ``ctrl``'s network
    (a path, dict or Controller; module docstring). A controller without tropism inputs
    gets the layout's with weight-0 links. ValueError naming the file when it does not
    split: other sensor maps, unequal left and right legs, synapses between legs, more
    hidden neurons than the layout holds, tropism inputs the layout lacks."""
    from neuroevo.core import export

    c = export.as_controller(ctrl)
    src = c.source
    _check_io(c, src)
    index = _index(c.names, src)
    leg_names = layout.leg.names
    known = {f"{leg}_{n}" for leg in LEGS for n in leg_names}
    coord_names = ([f"{leg}_C" for leg in modules.CPG_LEG_ORDER]
                   + [f"CPG{k}" for k in range(5, 9)]
                   + [f"T{k}" for k in range(1, layout.tropism + 1)])
    extra = sorted(set(c.names) - known - set(coord_names))
    if extra:
        raise ValueError(f"{src}: neurons {extra} have no place in a network of "
                         f"max_hidden = {layout.leg.max_hidden} and {layout.tropism} "
                         f"tropism inputs")
    blocks = {leg: _slots(index, [f"{leg}_{n}" for n in leg_names]) for leg in LEGS}
    coord_idx = _slots(index, coord_names)
    _check_wiring(c, blocks, coord_idx, src)
    legs = {leg: _block(c, blocks[leg]) for leg in LEGS}
    for a, b in (("LF", "RF"), ("LH", "RH")):
        _check_mirror(legs[a], legs[b], a, b, src)
    cb, _, cw, cm = _block(c, coord_idx)
    return {"fore": _leg_genome("fore", *legs["LF"], layout.leg),
            "hind": _leg_genome("hind", *legs["LH"], layout.leg),
            "coord": _coord_genome(cb, cw, cm, layout.tropism)}


def _check_wiring(c, blocks, coord_idx, src) -> None:
    """ValueError for a synapse that is neither within a leg block nor among the
    coordination neurons."""
    n = len(c.names)
    group = np.full(n, -1)
    for b, idx in enumerate(blocks.values()):
        group[idx[idx >= 0]] = b
    coord = np.zeros(n, bool)
    coord[coord_idx[coord_idx >= 0]] = True
    to, frm = np.nonzero(np.asarray(c.syn_mask, bool))
    bad = ~((group[to] == group[frm]) & (group[to] >= 0) | coord[to] & coord[frm])
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{src}: synapse {c.names[frm[i]]} -> {c.names[to[i]]} joins "
                         f"two modules outside the connector-CPG links")


def _check_mirror(a, b, name_a, name_b, src) -> None:
    c = modules.CONNECTOR_SLOT
    for what, x, y in zip(("bias", "alive neurons", "weights", "synapses"), a, b):
        x, y = np.array(x), np.array(y)
        if what == "bias":
            x[c] = y[c] = 0.0                       # connector biases: coordination's
        if x.ndim == 2:
            x[c, c] = y[c, c] = 0                   # connector self-loops: coordination's
        if not np.array_equal(x, y):
            raise ValueError(f"{src}: legs {name_a} and {name_b} differ in their {what}: "
                             f"the modules run one genome on both legs of a pair")
