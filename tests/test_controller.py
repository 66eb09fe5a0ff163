"""neuroevo.core.controller: the controller record and its one tick (numpy and jax, one network
and a batch)."""
from __future__ import annotations

import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neuroevo.analysis import tune
from neuroevo.core import controller as C
from neuroevo.core import export, network
from neuroevo.simulation.envs import ers7

TUNED = Path(__file__).resolve().parents[1] / "experiments" / "results" / "ers7_tuned.json"


def _three(dead_fourth: bool = False) -> C.Controller:
    """Neuron 0 input, 1 hidden, 2 output (+ optionally a dead neuron 3 wired to all)."""
    n = 4 if dead_fourth else 3
    w = np.zeros((n, n))
    w[1, 0], w[1, 2], w[2, 0], w[2, 1], w[0, 1] = 0.5, -1.0, 1.0, 2.0, 7.0  # w[0, 1]: into an input
    alive = np.ones(n, bool)
    if dead_fourth:
        w[:, 3], w[3, :], alive[3] = 9.0, 9.0, False
    return C.Controller(weights=w, bias=np.array([5.0, 0.1, -0.2, 3.0][:n]),
                    is_input=np.arange(n) == 0, alive=alive,
                    input_index=np.array([0]), input_scale=np.array([2.0]),
                    input_offset=np.array([0.1]), output_index=np.array([2]),
                    output_scale=np.array([0.5]), output_offset=np.array([-0.25]),
                    initial_activation=np.zeros(n))


def test_three_neurons_by_hand():
    p = _three()
    a = np.array([0.1, 0.2, -0.3])
    new, u = C.tick(p, a, np.array([0.4]), xp=np)
    a0 = 2.0 * 0.4 + 0.1                      # the input buffer; its bias and w[0, 1] ignored
    t1, t2 = math.tanh(0.2), math.tanh(-0.3)
    want = [a0, 0.1 + 0.5 * a0 - 1.0 * t2, -0.2 + 1.0 * a0 + 2.0 * t1]
    np.testing.assert_allclose(new, want, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(u, [-0.25 + 0.5 * math.tanh(want[2])], rtol=1e-15)
    assert a.tolist() == [0.1, 0.2, -0.3]      # not modified


def test_dead_neuron_and_absent_synapse_are_ignored():
    """A dead neuron with huge weights in and out changes nothing and stays 0; a synapse
    absent from the genome's mask has no effect whatever its weight (network.to_controller)."""
    a = np.array([0.1, 0.2, -0.3, 4.0])
    new3, u3 = C.tick(_three(), a[:3], np.array([0.4]), xp=np)
    new4, u4 = C.tick(_three(dead_fourth=True), a, np.array([0.4]), xp=np)
    np.testing.assert_array_equal(new4[:3], new3)
    np.testing.assert_array_equal(u4, u3)
    assert new4[3] == 0.0

    p = _three(dead_fourth=True)
    g = network.Genome(weights=p.weights.astype(np.float32), syn_mask=p.weights != 0,
                       syn_mode=np.zeros((4, 4), np.int8), bias=p.bias.astype(np.float32),
                       alive=p.alive, role=np.where(p.is_input, network.INPUT,
                                                    network.HIDDEN).astype(np.int8),
                       neuron_mode=np.zeros(4, np.int8))
    spec = _spec_of(p)
    base = network.to_controller(network.as_jax(g), spec)
    mask = g.syn_mask.copy()
    mask[2, 0] = False                          # synapse 0 -> 2 absent, its weight kept
    stray = network.to_controller(network.as_jax(g._replace(syn_mask=mask)), spec)
    assert float(stray.weights[2, 0]) == 0.0 and float(base.weights[2, 0]) == 1.0
    assert not np.asarray(base.weights[3]).any() and not np.asarray(base.weights[:, 3]).any()
    a32 = jnp.asarray(a, jnp.float32)
    n_base, _ = C.tick(base, a32, jnp.asarray([0.4], jnp.float32), xp=jnp)
    n_cut, _ = C.tick(stray, a32, jnp.asarray([0.4], jnp.float32), xp=jnp)
    t0 = 2.0 * 0.4 + 0.1
    np.testing.assert_allclose(float(n_base[2]) - float(n_cut[2]), t0, rtol=1e-6)
    assert float(n_base[3]) == 0.0 and float(n_cut[3]) == 0.0


def _spec_of(p: C.Controller):
    """The wiring of ``p`` (float32, no network arrays)."""
    return C.cast(p, np.float32)._replace(weights=None, bias=None, is_input=None, alive=None)


def _random_policies(rng, pop=5, n=10, k=3):
    alive = rng.random((pop, n)) < 0.8
    is_input = np.zeros((pop, n), bool)
    is_input[:, :k] = True
    alive[:, :k] = True
    w = rng.normal(0, 1, (pop, n, n)) * (rng.random((pop, n, n)) < 0.5)
    w = w * alive[:, :, None] * alive[:, None, :] * ~is_input[:, :, None]
    return C.cast(C.Controller(
        weights=w, bias=rng.normal(0, 0.5, (pop, n)), is_input=is_input, alive=alive,
        input_index=np.arange(k), input_scale=rng.uniform(0.5, 2, k),
        input_offset=rng.normal(0, 0.1, k), output_index=np.arange(n - k, n),
        output_scale=rng.uniform(0.2, 1, k), output_offset=rng.normal(0, 0.2, k),
        initial_activation=np.zeros(n)), np.float32)


@pytest.mark.parametrize("seed", range(3))
def test_numpy_and_jax_agree_single_and_batch(seed):
    rng = np.random.default_rng(seed)
    p = _random_policies(rng)
    pj = jax.tree.map(jnp.asarray, p)
    a = rng.normal(0, 1, (5, 10)).astype(np.float32)
    q = rng.uniform(-1, 1, (5, 3)).astype(np.float32)
    an, un = C.tick(p, a, q, xp=np)
    aj, uj = jax.jit(lambda p, a, q: C.tick(p, a, q, xp=jnp))(pj, a, q)
    np.testing.assert_allclose(np.asarray(aj), an, rtol=2e-6, atol=2e-6)
    np.testing.assert_allclose(np.asarray(uj), un, rtol=2e-6, atol=2e-6)
    assert an.dtype == np.float32 and un.dtype == np.float32
    for i in range(5):   # one network (N,) = its row of the batch
        row = p._replace(**{f: getattr(p, f)[i] for f in ("weights", "bias", "is_input", "alive")})
        a1, u1 = C.tick(row, a[i], q[i], xp=np)
        a1j, u1j = C.tick(jax.tree.map(jnp.asarray, row), jnp.asarray(a[i]), q[i], xp=jnp)
        np.testing.assert_allclose(a1, an[i], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(u1, un[i], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(np.asarray(a1j), a1, rtol=2e-6, atol=2e-6)
        np.testing.assert_allclose(np.asarray(u1j), u1, rtol=2e-6, atol=2e-6)
    # dead neurons are 0, inputs hold the written sensor values
    assert not an[~p.alive].any()
    np.testing.assert_array_equal(an[:, :3], p.input_scale * q + p.input_offset)


def test_genome_of_a_file_gives_the_same_ticks():
    """The committed tuned controller in joint order and float32 -> its genome
    (network.from_controller) -> back (network.to_controller, export.to_dict): the file
    exactly, the float64 ticks identical, the jax float32 tick within float32 rounding."""
    import json

    c = export.load_controller(TUNED)
    spec = C.cast(C.reorder(c, ers7.SENSOR_NAMES, ers7.JOINT_NAMES), np.float32)
    g = network.from_controller(spec)
    assert export.to_dict(network.to_controller(g, spec)) == json.loads(TUNED.read_text())
    p_gen = network.to_controller(network.as_jax(g), spec)
    p_gen64 = C.cast(p_gen, np.float64)
    joints = list(ers7.JOINT_NAMES)
    ik = [joints.index(s[:-4]) for s in c.sensors]     # file order -> joint order
    ok = [joints.index(a) for a in c.actuators]
    rng = np.random.default_rng(0)
    a_e = a_g = np.asarray(c.initial_activation, np.float64)
    a_j = jnp.asarray(spec.initial_activation)
    tick_j = jax.jit(lambda a, q: C.tick(p_gen, a, q, xp=jnp))
    for _ in range(100):
        q = rng.uniform(-0.5, 0.5, 12)                         # joint order
        a_e, u_e = C.tick(c, a_e, q[ik], xp=np)
        a_g, u_g = C.tick(p_gen64, a_g, q, xp=np)
        a_j, u_j = tick_j(a_j, jnp.asarray(q, jnp.float32))
        np.testing.assert_array_equal(a_g, a_e)
        np.testing.assert_array_equal(u_g[ok], u_e)
        np.testing.assert_allclose(np.asarray(u_j)[ok], u_e, rtol=0, atol=1e-4)


def test_reorder_and_pad():
    """reorder: the maps permuted with their names, the tick in the new order the same;
    a missing sensor is an error naming the file. pad: dead unnamed slots, same tick."""
    c = export.load_controller(TUNED)
    perm = np.random.default_rng(3).permutation(12)
    r = C.reorder(c, [c.sensors[i] for i in perm], [c.actuators[i] for i in perm])
    q = np.random.default_rng(4).uniform(-0.5, 0.5, 12)
    a, u = C.tick(c, c.initial_activation, q)
    a_r, u_r = C.tick(r, c.initial_activation, q[perm])
    np.testing.assert_array_equal(a_r, a)
    np.testing.assert_array_equal(u_r, u[perm])
    with pytest.raises(ValueError, match=r"ers7_tuned.json: .*missing: \[.X_pos.\], extra: \[.LF_j1_pos.\]"):
        C.reorder(c, ("X_pos",) + c.sensors[1:], c.actuators)
    p = C.pad(c, c.n + 5)
    a_p, u_p = C.tick(p, np.pad(c.initial_activation, (0, 5)), q)
    np.testing.assert_array_equal(a_p[:c.n], a)
    np.testing.assert_array_equal(u_p, u)
    assert not a_p[c.n:].any() and p.names[c.n:] == ("",) * 5
    assert export.to_dict(p) == export.to_dict(c)      # dead slots are not written


def test_cast_dtypes():
    p = C.cast(_three(), np.float32)
    assert p.weights.dtype == np.float32 and p.alive.dtype == bool
    assert p.is_input.dtype == bool and p.input_index.dtype == np.intp
    assert C.cast(p, np.float64).bias.dtype == np.float64


# ----------------------------------------------------------------------------- roles

RESULTS = TUNED.parent
#: every leg-module max_hidden the tests use (5: the default layout)
TEST_MAX_HIDDEN = (0, 1, 2, 3, 4, 5, 100)


def _assert_roles_equal(a: C.Roles, b: C.Roles):
    for f, x, y in zip(C.Roles._fields, a, b):
        assert x.dtype == y.dtype and np.array_equal(x, y), f


def _kinds(role):
    return [export.KINDS[int(r)] for r in role]   # network roles 0, 1, 2 = KINDS order


@pytest.mark.parametrize("max_hidden", TEST_MAX_HIDDEN)
def test_layout_roles_are_what_the_names_serialise(max_hidden):
    """RobotLayout.roles() (from the index maps) == roles_from_names of the layout's names
    (every slot) and of the exported seed controller's names (its alive slots)."""
    from neuroevo.simulation import modules
    lay = modules.RobotLayout(modules.LegLayout(max_hidden))
    r = lay.roles()
    nl = lay.leg_capacity
    assert r.leg.tolist() == [b for b in range(4) for _ in range(nl)] + [-1] * 4
    assert np.flatnonzero(r.connector).tolist() == lay.connector_index.tolist()
    assert np.flatnonzero(r.cpg).tolist() == lay.cpg_index.tolist()
    s = modules.seed_genomes(lay.leg)
    net = modules.assemble(s["fore"], s["hind"], s["coord"])
    _assert_roles_equal(C.roles_from_names(lay.names, _kinds(net.role)), r)
    c = export.controller_from_dict(modules.seed_controller(lay))
    slots = [lay.names.index(n) for n in c.names]
    _assert_roles_equal(C.roles_from_names(c.names, c.kinds), C.Roles(*(x[slots] for x in r)))


def test_committed_controllers_roles():
    """Every committed controller file: its names give the roles of the layout slots
    they name (the layout of the largest leg module the tests use)."""
    import json

    from neuroevo.simulation import modules, tropism
    leg = modules.LegLayout(max(TEST_MAX_HIDDEN))
    walk, steer = modules.RobotLayout(leg), modules.RobotLayout(leg, tropism.N_INPUTS)
    paths = [p for p in sorted(RESULTS.glob("*.json"))
             if json.loads(p.read_text()).get("format") == export.FORMAT]
    assert len(paths) >= 5
    for p in paths:
        c = export.load_controller(p)
        # a follow-ball controller names its tropism inputs too
        lay = walk if set(c.names) <= set(walk.names) else steer
        slots = [lay.names.index(n) for n in c.names]
        want = C.Roles(*(x[slots] for x in lay.roles()))
        _assert_roles_equal(C.roles_from_names(c.names, c.kinds), want)
        assert want.cpg.sum() == 4 and want.connector.sum() == 4, p.name


def test_roles_from_names_by_hand():
    r = C.roles_from_names(["LF_C", "XX_C", "CPG5", "CPGx", "RH_M1", "RF_C", "LH_H7"],
                           ["hidden", "hidden", "hidden", "hidden", "output", "output",
                            "hidden"])
    assert r.leg.tolist() == [0, -1, -1, -1, 3, 1, 2]
    assert r.connector.tolist() == [True, False, False, False, False, False, False]
    assert r.cpg.tolist() == [False, False, True, False, False, False, False]


def test_the_policy_carries_the_roles():
    """The controller pytree holds its neurons' roles on every route: a genome's
    (network.to_controller with rollout.make_spec: the layout's roles, through jit as
    well), an exported file's (its names' roles), a padded file (controller.pad: the
    names' roles, padded); the tick ignores them."""
    from neuroevo.simulation import modules, rollout

    lay = modules.RobotLayout(modules.LegLayout(3))
    s = modules.seed_genomes(lay.leg)
    net = modules.assemble(s["fore"], s["hind"], s["coord"])
    spec = rollout.make_spec(lay, ers7.default_io())
    _assert_roles_equal(spec.roles, lay.roles())
    p = network.to_controller(net, spec)
    _assert_roles_equal(p.roles, lay.roles())
    pj = C.cast(jax.jit(network.to_controller)(net, spec))     # (int32 legs under jit)
    for f, x, y in zip(C.Roles._fields, pj.roles, lay.roles()):
        assert isinstance(x, np.ndarray) and np.array_equal(x, y), f
    a = jnp.asarray(spec.initial_activation)
    q = jnp.zeros(12, jnp.float32)
    with_roles = C.tick(p, a, q, xp=jnp)
    without = C.tick(p._replace(roles=None), a, q, xp=jnp)
    for x, y in zip(with_roles, without):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))

    c = export.controller_from_dict(modules.seed_controller(lay))
    _assert_roles_equal(c.roles, C.roles_from_names(c.names, c.kinds))
    spec_c = C.pad(c, 50)
    n, cap = len(c.names), 50
    named = C.roles_from_names(c.names, c.kinds)
    _assert_roles_equal(C.Roles(*(x[:n] for x in spec_c.roles)), named)
    assert (spec_c.roles.leg[n:] == -1).all() and not spec_c.roles.connector[n:].any() \
        and not spec_c.roles.cpg[n:].any() and len(spec_c.roles.leg) == cap
