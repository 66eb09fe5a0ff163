"""decompose.module_genomes: the module genomes of an assembled network, checked by
assembling them again (modules.assemble) and against the genomes that made the file."""
import jax
import numpy as np
import pytest

from neuroevo.core import export, network
from neuroevo.evolution import variation
from neuroevo.simulation import decompose, modules

LAYOUT = modules.RobotLayout(modules.LegLayout(3))


def _evolved_like(seed: int, layout=LAYOUT):
    """Seed modules through 6 rounds of every ENS3 operator (insertions and deletions
    in the legs and between the coordination neurons)."""
    s = modules.seed_genomes(layout.leg, 3.0, tropism=layout.tropism)
    params = variation.default_variation_params(
        p_insert_synapse=0.05, p_insert_neuron=0.2, p_delete_synapse=0.1,
        p_delete_neuron=0.2, max_hidden=layout.leg.max_hidden + 1)
    out = {}
    mutate = jax.jit(variation.mutate)
    for j, (name, g) in enumerate(s.items()):
        g = network.as_jax(g)
        for k in jax.random.split(jax.random.PRNGKey(100 * seed + j), 6):
            g = mutate(k, g, params)
        out[name] = jax.tree.map(np.asarray, g)
    return out


def _file(genomes, layout=LAYOUT):
    net = jax.tree.map(np.asarray, modules.assemble(genomes["fore"], genomes["hind"],
                                                    genomes["coord"]))
    return net, export.to_dict(network.to_controller(net, modules.wiring(layout)), {})


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_assembly_of_the_split_is_the_file(seed):
    g = _evolved_like(seed)
    net, d = _file(g)
    split = decompose.module_genomes(d, LAYOUT)
    again, d2 = _file(split)
    for f in ("weights", "syn_mask", "bias", "alive", "role", "neuron_mode"):
        np.testing.assert_array_equal(getattr(again, f), getattr(net, f), err_msg=f)
    loops = np.zeros_like(net.syn_mask)
    loops[LAYOUT.connector_index, LAYOUT.connector_index] = True
    np.testing.assert_array_equal(np.where(loops, 0, again.syn_mode),
                                  np.where(loops, 0, net.syn_mode))
    assert d2["synapses"] == d["synapses"] and d2["neurons"] == d["neurons"]
    # the leg modules themselves, but for the inert connector bias and self-loop
    c = modules.CONNECTOR_SLOT
    for name in ("fore", "hind"):
        a, b = split[name], g[name]
        for f in ("alive", "role", "neuron_mode"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
        keep = np.ones_like(a.syn_mask)
        keep[c, c] = False
        for f in ("syn_mask", "syn_mode", "weights"):
            x, y = getattr(a, f), getattr(b, f)
            if f != "syn_mask":
                x, y = np.where(b.syn_mask, x, 0), np.where(b.syn_mask, y, 0)
            np.testing.assert_array_equal(x[keep], y[keep], err_msg=f)


def test_walk_controller_gets_tropism_inputs():
    g = _evolved_like(3)
    net, d = _file(g)
    ball = modules.RobotLayout(LAYOUT.leg, tropism=4)
    split = decompose.module_genomes(d, ball)
    coord = split["coord"]
    assert coord.bias.shape == (modules.COORD_CAPACITY + 4,)
    assert np.all(coord.syn_mask[:4, 8:]) and np.all(coord.weights[:, 8:] == 0)
    again = jax.tree.map(np.asarray, modules.assemble(split["fore"], split["hind"], coord))
    n = LAYOUT.capacity
    np.testing.assert_array_equal(again.weights[:n, :n], net.weights)
    np.testing.assert_array_equal(again.bias[:n], net.bias)
    assert not np.any(again.weights[:, n:])


@pytest.mark.parametrize("path", ["experiments/results/ers7_gpu.json",
                                  "experiments/results/ers7_tuned.json"])
def test_committed_controllers_split_and_reassemble(path):
    """An evolved controller and the showcase (tuned with left and right legs tied, so
    still one module per pair) split, and their parts assemble to the same file."""
    c = export.load_controller(path)
    hidden = max(int(n.split("_H")[1]) for n in c.names if "_H" in n) - 6
    layout = modules.RobotLayout(modules.LegLayout(hidden))
    split = decompose.module_genomes(path, layout)
    net = jax.tree.map(np.asarray, modules.assemble(split["fore"], split["hind"],
                                                    split["coord"]))
    d = export.to_dict(network.to_controller(net, modules.wiring(layout)), {})
    file = export.to_dict(c, {})
    assert d["neurons"] == file["neurons"]
    assert d["synapses"] == file["synapses"]


def test_what_does_not_split_is_named():
    _, d = _file(_evolved_like(7))
    d["inputs"][1]["scale"] *= 1.1
    with pytest.raises(ValueError, match="field input_scale differs"):
        decompose.module_genomes(d, LAYOUT)
    _, d = _file(_evolved_like(4))
    d["neurons"].append({"id": len(d["neurons"]), "kind": "hidden", "bias": 0.0,
                         "name": "LF_H10"})
    d["initial_activation"].append(0.0)
    with pytest.raises(ValueError, match=r"\['LF_H10'\] have no place.*max_hidden = 3"):
        decompose.module_genomes(d, LAYOUT)
    _, d = _file(_evolved_like(5))
    lf = {n["name"]: n["id"] for n in d["neurons"]}
    d["synapses"].append({"from": lf["LF_M1"], "to": lf["RF_M2"], "weight": 0.1})
    with pytest.raises(ValueError, match="LF_M1 -> RF_M2 joins two modules"):
        decompose.module_genomes(d, LAYOUT)
    _, d = _file(_evolved_like(6))
    d["neurons"][lf["RF_M1"]]["bias"] += 0.01
    with pytest.raises(ValueError, match="legs LF and RF differ in their bias"):
        decompose.module_genomes(d, LAYOUT)
