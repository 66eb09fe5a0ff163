"""Tests of neuroevo.analysis.tune: controller <-> genome, parameter space, OpenAI-ES + Adam
(on a synthetic objective, no physics), and a tiny physics tuning run."""
from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from neuroevo.analysis import tune
from neuroevo.core import controller as C
from neuroevo.core import cpg, cpp, export, network
from neuroevo.simulation import modules, rollout
from neuroevo.simulation.envs import ers7


@pytest.fixture(scope="module")
def seed_ctrl():
    return modules.seed_controller(metadata={"origin": "seed"})


def test_round_trip_exact(seed_ctrl):
    sp = tune.ParamSpace(seed_ctrl)
    g = sp.genome
    assert g.weights.dtype == np.float32 and g.bias.shape == (len(seed_ctrl["neurons"]),)
    assert int(g.syn_mask.sum()) == len(seed_ctrl["synapses"])  # zero weights kept
    assert sp.controller(np.zeros(sp.dim)) == seed_ctrl
    assert export.to_dict(network.to_controller(g, sp.spec)) == seed_ctrl


def test_round_trip_reordered_io_and_padding(seed_ctrl):
    d = copy.deepcopy(seed_ctrl)
    d["inputs"] = d["inputs"][::-1]
    d["outputs"] = d["outputs"][5:] + d["outputs"][:5]
    sp = tune.ParamSpace(d)
    # the spec is in JOINT_NAMES order whatever the file order, and so is what it writes
    c = export.as_controller(d)
    names = [c.names[i] for i in np.asarray(sp.spec.output_index)]
    assert names[:3] == ["LF_M1", "LF_M2", "LF_M3"] and names[-1] == "RH_M3"
    assert sp.controller(np.zeros(sp.dim)) == seed_ctrl
    padded = C.pad(sp.spec, 40)
    g = network.from_controller(padded)
    assert g.bias.shape == (40,) and not g.alive[32:].any()
    assert export.to_dict(network.to_controller(g, padded)) == seed_ctrl


def test_rollout_tick_matches_reference_tick(seed_ctrl):
    """The tuning space's genome + spec through the jax tick == the file's float64 tick."""
    import jax.numpy as jnp

    c = export.as_controller(seed_ctrl)
    sp = tune.ParamSpace(c)
    rng = np.random.default_rng(0)
    a_ref, a_jax = c.initial_activation.copy(), jnp.asarray(sp.spec.initial_activation)
    sens_idx = [c.sensors.index(f"{j}_pos") for j in ers7.JOINT_NAMES]
    act_idx = [c.actuators.index(j) for j in ers7.JOINT_NAMES]
    ctl = network.to_controller(network.as_jax(sp.genome), sp.spec)
    for _ in range(20):
        q = ers7.HOME + rng.uniform(-0.3, 0.3, 12)
        s = np.empty(12)
        s[sens_idx] = q
        a_ref, u_ref = C.tick(c, a_ref, s)
        a_jax, u = C.tick(ctl, a_jax, jnp.asarray(q, jnp.float32), xp=jnp)
        np.testing.assert_allclose(np.asarray(u), u_ref[act_idx], atol=2e-5)


def test_param_space(seed_ctrl):
    sp = tune.ParamSpace(seed_ctrl)
    groups = set(sp.group_of)
    assert groups == {"freq", "posture", "drive", "sensor", "conn_bias", "feedback"}
    assert sp.dim == 1 + 12 + 12 + 4 + 4 + 4
    z = np.zeros(sp.dim)
    assert sp.controller(z) == {**seed_ctrl}  # theta = 0 is the controller itself
    g0 = sp.genomes(z[None])
    np.testing.assert_allclose(g0.weights[0], sp.genome.weights, atol=1e-6)
    # frequency: theta_f = (1.8 - 2.2) / 0.2 = -2 -> ring at 1.8 Hz
    th = z.copy()
    th[sp.names.index("freq_hz")] = -2.0
    th[sp.names.index("bias:LH_M2")] = 1.0
    assert sp.frequency(th) == pytest.approx(1.8)
    d = sp.controller(th)
    info = tune.ring_info(d)
    assert info["freq_hz"] == pytest.approx(1.8, abs=1e-3)
    ring = np.asarray(sp.genomes(th[None]).weights[0])[np.ix_(info["index"], info["index"])]
    np.testing.assert_allclose(ring, cpg.ring_weights(1.8, 125.0, 1.05), atol=1e-5)
    c = export.as_controller(d)
    assert c.bias[c.names.index("LH_M2")] == pytest.approx(sp.scales["posture"])
    # tied parameters
    spt = tune.ParamSpace(seed_ctrl, tie="pairs")
    assert spt.dim < sp.dim and "bias:F_M1" in spt.names
    with pytest.raises(ValueError, match="unknown parameter group"):
        tune.ParamSpace(seed_ctrl, groups=("nope",))


def test_centered_ranks():
    r = tune.centered_ranks([3.0, -1.0, 10.0, 0.0])
    np.testing.assert_allclose(r, [1 / 6, -0.5, 0.5, -1 / 6])


def test_es_adam_converges_on_quadratic():
    target = np.array([0.8, -0.5, 0.3, 0.0, -1.0, 0.6])
    calls = []

    def objective(thetas, key):
        calls.append(thetas.shape)
        return -np.sum((thetas - target) ** 2, axis=1)

    theta, rows = tune.es_optimize(objective, np.zeros(6), iterations=150, pop_size=20,
                                   sigma=0.1, lr=0.05, seed=3)
    assert calls[0] == (21, 6)  # pop + centre
    assert np.linalg.norm(theta - target) < 0.1
    assert rows[-1]["center_score"] > -0.01 and rows[0]["center_score"] < -2
    theta2, _ = tune.es_optimize(objective, np.zeros(6), iterations=150, pop_size=20,
                                 sigma=0.1, lr=0.05, seed=3)
    np.testing.assert_array_equal(theta, theta2)
    with pytest.raises(ValueError, match="even"):
        tune.es_optimize(objective, np.zeros(6), 1, pop_size=5)


def test_tune_with_injected_objective(seed_ctrl):
    """tune() end to end without physics: drive the CPG to 1.8 Hz and LF_M1 bias to 0.3."""
    sp = tune.ParamSpace(seed_ctrl, groups=("freq", "posture"), tie="none")
    kf, kb = sp.names.index("freq_hz"), sp.names.index("bias:LF_M1")

    def objective(thetas, key):
        v = sp.values(thetas)
        return -((v[:, kf] - 1.8) ** 2 + (v[:, kb] - 0.3) ** 2)

    d, hist = tune.tune(seed_ctrl, iterations=120, pop_size=16, sigma=0.2, lr=0.1,
                        seed=1, groups=("freq", "posture"), tie="none", lr_final=None,
                        objective=objective)
    assert hist["freq_hz_after"] == pytest.approx(1.8, abs=0.03)
    assert hist["params"]["bias:LF_M1"] == pytest.approx(0.3, abs=0.03)
    c = export.controller_from_dict(d)
    assert tune.ring_info(c)["freq_hz"] == pytest.approx(1.8, abs=0.03)
    assert d["metadata"]["origin"] == "seed" and "tuned" in d["metadata"]


def test_tune_physics_tiny_deterministic(seed_ctrl, tmp_path):
    kw = dict(iterations=2, pop_size=4, sigma=0.2, lr=0.1, seed=7, episode_s=0.32,
              runup_s=0.16, backend="cmujoco", drift_weight=0.5)
    d1, h1 = tune.tune(seed_ctrl, **kw)
    d2, h2 = tune.tune(seed_ctrl, **kw)
    assert h1["theta"] == h2["theta"]
    assert d1 == {**d2, "metadata": {**d2["metadata"],
                                     "tuned": {**d2["metadata"]["tuned"],
                                               "wall_s": d1["metadata"]["tuned"]["wall_s"]}}}
    assert np.any(np.asarray(h1["theta"]) != 0)
    assert len(h1["rows"]) == 2 and "center_speed_cm_s" in h1["rows"][0]
    p = export.save_controller(d1, tmp_path / "t.json")
    c = export.load_controller(p)
    assert c.n == len(seed_ctrl["neurons"])
    json.dumps(h1)  # JSON-ready
    cpp.save_cpp(c, tmp_path / "t.cpp")
    assert "class Ers7Controller" in (tmp_path / "t.cpp").read_text()
    assert (tmp_path / cpp.HEADER_NAME).read_text() == cpp.runtime_header()


def test_tune_simulates_the_controllers_own_scene(seed_ctrl, monkeypatch):
    """The objective runs on the controller's ``model``, the scene its speed protocol
    measures on (it used to be the flat scene whatever the controller named)."""
    built = []
    real = tune.make_speed_objective

    def spy(space, **kw):
        built.append(real(space, **kw))
        return built[-1]

    monkeypatch.setattr(tune, "make_speed_objective", spy)
    kw = dict(iterations=1, pop_size=2, episode_s=0.16, runup_s=0.08, backend="cmujoco")
    on_obstacles = {**seed_ctrl, "model": "models/ers7_obstacles.xml"}
    _, h_flat = tune.tune(seed_ctrl, **kw)
    _, h_obst = tune.tune(on_obstacles, **kw)
    _, h_given = tune.tune(on_obstacles, scene="ers7_scene.xml", **kw)
    assert [o.env.scene_path.name for o in built] == ["ers7_scene.xml", "ers7_obstacles.xml",
                                                      "ers7_scene.xml"]
    assert built[1].env.mj_model.ngeom == built[0].env.mj_model.ngeom + 20   # 20 obstacles
    assert h_flat["config"]["scene"] == "models/ers7_scene.xml"
    assert h_obst["config"]["scene"] == "models/ers7_obstacles.xml"
    assert h_given["config"]["scene"] == "models/ers7_scene.xml"
    with pytest.raises(FileNotFoundError, match="model"):   # names the controller's field
        tune.tune({**seed_ctrl, "model": "models/no_such_scene.xml"}, **kw)


def test_objective_randomization(seed_ctrl):
    """Domain randomisation reaches the backend: a fixed weak-motor 'draw' changes the
    speeds, random ranges give every candidate of a call the same robot (common random
    numbers), and tune() records the ranges."""
    from neuroevo.simulation import randomization as R
    sp = tune.ParamSpace(seed_ctrl, groups=("posture",), tie="pairs")
    th = np.random.default_rng(0).normal(0, 0.5, (3, sp.dim))
    kw = dict(backend="cmujoco", episode_s=0.4, runup_s=0.16)
    import jax
    key = jax.random.PRNGKey(3)
    nominal = tune.SpeedObjective(sp, **kw)(th, key)
    weak = tune.SpeedObjective(sp, randomization=R.fixed(torque=0.3), **kw)
    assert not np.allclose(weak(th, key)["score"], nominal["score"])
    rnd = tune.SpeedObjective(sp, randomization=R.DEFAULT_RANGES, **kw)
    rnd(th, key)
    tp = rnd.full.last_params.torque
    assert np.all(tp == tp[0]) and 0.8 <= tp[0] <= 1.2
    # dr_nominal: the first of the episodes' robots is the nominal one
    mix = tune.SpeedObjective(sp, randomization=R.fixed(torque=0.3), episodes=2,
                              dr_nominal=True, **kw)
    k0, k1 = jax.random.split(key, 2)
    g = sp.genomes(th)
    want = (tune.SpeedObjective(sp, **kw).episode(g, k0)["score"] +
            weak.episode(g, k1)["score"]) / 2
    np.testing.assert_allclose(mix(th, key)["score"], want)
    # score_k: the mean over the episodes less k x their (population) standard deviation
    a = tune.SpeedObjective(sp, **kw).episode(g, k0)["score"]
    b = weak.episode(g, k1)["score"]
    spread = tune.SpeedObjective(sp, randomization=R.fixed(torque=0.3), episodes=2,
                                 dr_nominal=True, score_k=1.5, **kw)
    np.testing.assert_allclose(spread(th, key)["score"], (a + b) / 2 - 1.5 * np.abs(a - b) / 2)
    _, hist = tune.tune(seed_ctrl, iterations=1, pop_size=2, groups=("posture",),
                        randomization={"torque": (0.9, 1.0)}, dr_nominal=True, **kw)
    assert hist["config"]["randomization"] == {"torque": [pytest.approx(0.9), 1.0]}
    assert hist["config"]["dr_nominal"]


def test_objective_runs_the_episodes_in_one_rollout(seed_ctrl):
    """The randomised episodes of a call run in ONE population rollout (the candidates
    repeated once per episode) and give exactly what one call per episode gives: each
    episode's robot is drawn from its own key, the same for every candidate."""
    import jax

    from neuroevo.simulation import randomization as R
    sp = tune.ParamSpace(seed_ctrl, groups=("posture",), tie="pairs")
    th = np.random.default_rng(1).normal(0, 0.5, (4, sp.dim))
    kw = dict(backend="cmujoco", episode_s=0.4, runup_s=0.16, randomization=R.DEFAULT_RANGES)
    key = jax.random.PRNGKey(7)
    obj = tune.SpeedObjective(sp, episodes=3, **kw)
    calls = []
    real = obj.full
    obj.full = lambda g, k, a, **rkw: calls.append(np.shape(g.bias)[0]) or real(g, k, a, **rkw)
    got = obj(th, key)
    assert calls == [12]
    one = tune.SpeedObjective(sp, **kw)
    g = sp.genomes(th)
    outs = [one.episode(g, k) for k in jax.random.split(key, 3)]
    np.testing.assert_array_equal(got["score"], np.mean([o["score"] for o in outs], 0))
    np.testing.assert_array_equal(got["speed_cm_s"],
                                  np.nanmean([o["speed_cm_s"] for o in outs], 0))
    torque = real.last_params.torque.reshape(3, 4)
    assert (torque == torque[:, :1]).all() and len(set(torque[:, 0])) == 3


@pytest.mark.parametrize("tie", ["none", "pairs"])
def test_param_space_from_assembled_genome(tie):
    """ParamSpace.from_genome on an assembled network (padded, dead slots, a grown hidden
    neuron; roles from the layout) is the space of its exported controller file."""
    import jax

    lay = modules.RobotLayout(modules.LegLayout(max_hidden=3))
    s = modules.seed_genomes(lay.leg, freq_hz=1.9)
    for k, w in (("fore", 0.7), ("hind", -0.4)):     # H8 alive (H7, H9 dead): S2 -> H8 -> M2
        g = s[k]
        g.alive[8], g.bias[8] = True, 0.05
        g.weights[8, 1], g.weights[4, 8], g.syn_mask[8, 1], g.syn_mask[4, 8] = w, -w, 1, 1
    net = jax.tree.map(np.asarray, modules.assemble(s["fore"], s["hind"], s["coord"]))
    spec = rollout.make_spec(lay, ers7.default_io())
    d = export.to_dict(network.to_controller(net, spec))
    kw = dict(groups=tune.GROUPS, tie=tie)
    sp = tune.ParamSpace.from_genome(net, spec, lay.roles(), 125.0, names=lay.names, **kw)
    ref = tune.ParamSpace(d, **kw)
    assert (sp.dim, sp.names, sp.group_of) == (ref.dim, ref.names, ref.group_of)
    assert "hidden" in sp.group_of and sp.ring["freq_hz"] == ref.ring["freq_hz"]
    th = np.random.default_rng(0).normal(0, 1, (5, sp.dim))
    np.testing.assert_array_equal(sp.values(th), ref.values(th))
    alive = np.flatnonzero(net.alive)
    g, gr = sp.genomes(th), ref.genomes(th)
    np.testing.assert_array_equal(g.weights[:, alive][:, :, alive], gr.weights)
    np.testing.assert_array_equal(g.bias[:, alive], gr.bias)
    assert sp.describe(th[0]) == ref.describe(th[0])
    assert tune.ParamSpace.from_genome(net, spec, lay.roles(), 125.0, **kw).dim == sp.dim
    assert tune.ParamSpace.from_genome(net, spec, None, 125.0, **kw).dim == sp.dim  # spec's
    with pytest.raises(ValueError, match="needs the neurons' roles"):
        tune.ParamSpace.from_genome(net, spec._replace(roles=None), None, 125.0, **kw)
    with pytest.raises(ValueError, match="no controller file"):
        sp.controller(th[0])


def test_no_ring_error_names_the_file(seed_ctrl, tmp_path):
    """A controller whose ring does not oscillate cannot have its frequency tuned; the
    error names the file (bad input names file and field)."""
    d = copy.deepcopy(seed_ctrl)
    cpg_ids = {i for i, n in enumerate(d["neurons"]) if n["name"].startswith("CPG")}
    for s in d["synapses"]:
        if s["from"] in cpg_ids and s["to"] in cpg_ids:
            s["weight"] = 0.0
    path = tmp_path / "flat.json"
    path.write_text(json.dumps(d))
    with pytest.raises(ValueError, match=r"flat\.json: no oscillating CPG ring"):
        tune.ParamSpace(path)
    assert tune.ParamSpace(path, groups=("posture",)).dim == 12


def test_es_validated_keeps_the_centre_best_on_validation():
    """select="validated": validate() sees theta0, every k-th centre and the final one,
    and the returned theta is the one it scored best (first best on a tie); history rows
    carry the scores and the selected step."""
    target = np.array([0.5, -0.3, 0.2])

    def objective(thetas, key):
        return -np.sum((thetas - target) ** 2, axis=1)

    seen = []

    def validate(theta):   # prefers small steps from theta0 in the first coordinate
        seen.append(theta.copy())
        return -abs(float(theta[0]) - 0.1)

    kw = dict(iterations=12, pop_size=8, sigma=0.1, lr=0.05, seed=2)
    final, rows = tune.es_optimize(objective, np.zeros(3), **kw)
    theta, vrows = tune.es_optimize(objective, np.zeros(3), select="validated",
                                    validate=validate, validate_every=4, **kw)
    assert len(seen) == 4                    # steps 0, 4, 8 and the final (12)
    np.testing.assert_array_equal(seen[0], np.zeros(3))
    np.testing.assert_array_equal(seen[-1], final)          # same ES path as "final"
    scores = [-abs(float(t[0]) - 0.1) for t in seen]
    best = int(np.argmax(scores))
    np.testing.assert_array_equal(theta, seen[best])
    assert [r.get("validation_score") for r in vrows if "validation_score" in r] == scores[:3]
    assert vrows[-1]["final_validation_score"] == scores[3]
    assert vrows[-1]["selected_iteration"] == [0, 4, 8, 12][best]
    assert [r["center_score"] for r in vrows] == [r["center_score"] for r in rows]
    with pytest.raises(ValueError, match="validate"):
        tune.es_optimize(objective, np.zeros(3), 2, pop_size=4, select="validated")
    # a validation that prefers theta0 returns it unchanged
    keep, _ = tune.es_optimize(objective, np.zeros(3), select="validated",
                               validate=lambda t: -float(np.abs(t).sum()), **kw)
    np.testing.assert_array_equal(keep, np.zeros(3))


def test_objective_validation_scores_fixed_robots(seed_ctrl):
    """SpeedObjective.validation: the nominal robot and random ones of fixed keys, the
    same at every call, scored by the mean of the worst quarter of the per-robot scores
    (checked against one episode per robot)."""
    import jax

    from neuroevo.simulation import randomization as R
    sp = tune.ParamSpace(seed_ctrl, groups=("posture",), tie="pairs")
    kw = dict(backend="cmujoco", episode_s=0.4, runup_s=0.16, randomization=R.DEFAULT_RANGES)
    obj = tune.SpeedObjective(sp, episodes=2, **kw)
    f = obj.validation(8, seed=3)
    th = np.random.default_rng(2).normal(0, 0.3, sp.dim)
    got = f(th)
    assert f(th) == got
    keys = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(3),
                                               tune.VALIDATION_STREAM), 8)
    one = tune.SpeedObjective(sp, **kw)
    g = sp.genomes(th[None])
    per = [float(one.episode(g, keys[0], randomize=False)["score"][0])]
    per += [float(one.episode(g, k)["score"][0]) for k in keys[1:]]
    assert len(set(per)) > 1
    assert got == pytest.approx(np.mean(sorted(per)[:2]), rel=1e-12)
    assert obj.validation(1, seed=3)(th) == pytest.approx(per[0], rel=1e-12)
    with pytest.raises(ValueError, match="validation robots"):
        obj.validation(0)
    with pytest.raises(ValueError, match="physics objective"):
        tune.tune(seed_ctrl, iterations=1, pop_size=2, select="validated",
                  objective=lambda th, key: np.zeros(len(th)))
