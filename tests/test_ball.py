"""The follow-ball task: tropism inputs in the network, export / C ABI, the C MuJoCo task."""
import shutil
import subprocess

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neuroevo.core import controller, cpp, export, network
from neuroevo.simulation import ball, modules, rollout, tropism
from neuroevo.simulation.backends import cmujoco
from neuroevo.simulation.envs import ers7

LEG = modules.LegLayout(max_hidden=2)
LAY = modules.RobotLayout(LEG, tropism.N_INPUTS)
LEG_WALK = modules.RobotLayout(LEG)


def ball_network(seed=0, steer=0.08):
    """The seed network with tropism inputs and random (bounded) tropism weights."""
    s = modules.seed_genomes(LEG, 3.0, 125.0, 1.05, tropism=tropism.N_INPUTS)
    c = s["coord"]
    rng = np.random.default_rng(seed)
    c.weights[:4, 8:] = rng.uniform(-steer, steer, (4, tropism.N_INPUTS))
    return jax.tree.map(np.asarray, modules.assemble(s["fore"], s["hind"], c))


def test_walk_layout_and_coordination_unchanged():
    lay = modules.RobotLayout(LEG)
    assert lay.tropism == 0 and lay.capacity == 4 * LEG.capacity + 4
    assert lay.names[-1] == "CPG8" and len(lay.input_index) == 12
    assert modules.coordination_genome().bias.shape == (8,)
    with pytest.raises(ValueError, match="capacity 8"):   # a leg genome is no coordination
        f = modules.seed_leg_genome("fore", modules.LegLayout(5))
        modules.assemble(f, f, f)


def test_tropism_inputs_feed_the_connectors():
    net = ball_network()
    n = LAY.capacity
    assert net.bias.shape == (n,) and n == 4 * LEG.capacity + 8
    t = LAY.tropism_index
    np.testing.assert_array_equal(LAY.input_index[12:], t)
    assert LAY.names[-4:] == ("T1", "T2", "T3", "T4")
    assert (net.role[t] == network.INPUT).all() and net.alive[t].all()
    conn = LAY.coord_index[:4]           # C1-C4: connectors of RH, RF, LH, LF
    assert net.syn_mask[np.ix_(conn, t)].all()
    assert net.syn_mask[:, t].sum() == 16          # nothing else reads them
    # a ball on the left changes the tick only through the connectors
    spec = rollout.make_spec(LAY, ball.io_map())
    p = network.to_controller(net, spec)
    a0 = jnp.asarray(spec.initial_activation)
    q = jnp.concatenate([jnp.asarray(ers7.HOME), jnp.zeros(4)])
    q_ball = q.at[12:].set(jnp.array([0.5, -0.2, 0.1, 1.0]))
    a1, _ = controller.tick(p, a0, q, jnp)
    a2, _ = controller.tick(p, a0, q_ball, jnp)
    diff = np.flatnonzero(np.abs(np.asarray(a2 - a1)) > 0)
    assert set(diff) == set(conn) | set(t)
    w = np.asarray(net.weights)[np.ix_(conn, t)]
    np.testing.assert_allclose(np.asarray(a2 - a1)[conn],
                               w @ (ball.TROPISM_INPUT_SCALE * np.array([0.5, -0.2, 0.1, 1.0])),
                               rtol=1e-5)


def _controller(net):
    return export.to_dict(network.to_controller(net, rollout.make_spec(LAY, ball.io_map())))


def test_export_order_and_reference_tick(tmp_path):
    net = ball_network(1)
    path = export.save_controller(_controller(net), tmp_path / "b.json")
    c = export.load_controller(path)
    assert c.sensors == ball.SENSOR_NAMES and ball.is_ball_controller(c)
    spec = rollout.make_spec(LAY, ball.io_map())
    p = controller.cast(network.to_controller(net, spec), np.float64)
    rng = np.random.default_rng(0)
    a_ref, a = c.initial_activation, np.asarray(spec.initial_activation, np.float64)
    for _ in range(50):
        s = np.concatenate([ers7.HOME + rng.normal(0, 0.2, 12), rng.uniform(-1, 1, 4)])
        a_ref, u_ref = controller.tick(c, a_ref, s)
        a, u = controller.tick(p, a, s, np)
        np.testing.assert_allclose(u_ref, u, atol=1e-12)
    # back to a genome + spec for the C backend (file numbering): the same ticks
    g, spec2 = ball.controller_to_genome(c)
    p2 = controller.cast(network.to_controller(jax.tree.map(jnp.asarray, g), spec2), np.float64)
    np.testing.assert_array_equal(np.asarray(spec2.input_scale)[12:], ball.TROPISM_INPUT_SCALE)
    a_ref, a = c.initial_activation, np.asarray(spec2.initial_activation, np.float64)
    for _ in range(50):
        s = np.concatenate([ers7.HOME + rng.normal(0, 0.2, 12), rng.uniform(-1, 1, 4)])
        a_ref, u_ref = controller.tick(c, a_ref, s)
        a, u = controller.tick(p2, a, s, np)
        np.testing.assert_allclose(u_ref, u, atol=1e-6)   # float32 weights in the genome
    with pytest.raises(ValueError, match="not a follow-ball controller"):
        ball.controller_to_genome(modules.seed_controller(modules.RobotLayout(LEG)))


C_MAIN = r"""
#include <stdio.h>
void neuroevo_reset(void);
void neuroevo_step(const double* inputs, double* outputs);
int main(void) {
  int T, t, k; double s[16], u[12];
  if (scanf("%d", &T) != 1) return 2;
  neuroevo_reset();
  for (t = 0; t < T; ++t) {
    for (k = 0; k < 16; ++k) if (scanf("%lf", &s[k]) != 1) return 3;
    neuroevo_step(s, u);
    for (k = 0; k < 12; ++k) printf("%.17g ", u[k]);
    printf("\n");
  }
  return 0;
}
"""


@pytest.mark.skipif(shutil.which("gcc") is None or shutil.which("g++") is None,
                    reason="gcc/g++ not installed")
def test_c_abi_takes_tropism_after_joints(tmp_path):
    c = export.controller_from_dict(_controller(ball_network(2)))
    src = cpp.save_cpp(c, tmp_path / "ctrl.cpp")
    assert "then the ball in the nose camera" in " ".join(src.read_text().replace("//", " ").split())
    (tmp_path / "main.c").write_text(C_MAIN)
    for cmd in (["gcc", "-std=c99", "-O2", "-c", "main.c", "-o", "main.o"],
                ["g++", "-std=c++11", "-O2", "-c", "ctrl.cpp", "-o", "ctrl.o"],
                ["g++", "main.o", "ctrl.o", "-o", "caller"]):
        r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    rng = np.random.default_rng(3)
    S = np.concatenate([ers7.HOME + rng.normal(0, 0.3, (200, 12)),
                        rng.uniform(-1, 1, (200, 4))], axis=1)
    r = subprocess.run([str(tmp_path / "caller")], capture_output=True, text=True,
                       input=f"{len(S)}\n" + "\n".join(" ".join(map(repr, map(float, row)))
                                                       for row in S))
    out = np.array([[float(x) for x in ln.split()] for ln in r.stdout.strip().splitlines()])
    a, ref = c.initial_activation, []
    for s in S:
        a, u = controller.tick(c, a, s)
        ref.append(u)
    assert np.abs(out - np.array(ref)).max() < 1e-12
    # the tropism inputs matter: zeroing them changes the set points
    a, ref0 = c.initial_activation, []
    for s in S:
        a, u = controller.tick(c, a, np.concatenate([s[:12], np.zeros(4)]))
        ref0.append(u)
    assert np.abs(np.array(ref0) - np.array(ref)).max() > 1e-3


@pytest.fixture(scope="module")
def env():
    return ers7.ERS7Env("ers7_ball.xml", init_noise=0.02)


def test_task_progress_is_eq2_x(env):
    """Fixed balls ahead: the result's distance is d0 - d at the end, sum_x2 the signed
    squares of the recorded progress."""
    net = ball_network(0, steer=0.0)
    spec = rollout.make_spec(LAY, ball.io_map())
    balls = np.array([[[1.0, 0.3]], [[1.2, -0.1]]])
    task = ball.BallTask(env.mj_model, balls=balls, record=True)
    fn = cmujoco.CMujocoRollout(env, spec, 150, task=task, common_random_numbers=False)
    res = fn(network.stack([net, net]), jax.random.PRNGKey(1), 0.05)
    tr = task.trace
    assert tr.dist.shape == (150, 2) and (tr.reached == 0).all()
    np.testing.assert_allclose(tr.ball[-1], balls[:, 0], atol=0)
    nose0 = tropism.camera_pose(np.array(ers7.ERS7Env("ers7_ball.xml").home_qpos[:3],
                                         np.float64), np.array([1.0, 0, 0, 0]),
                                task.mount)[0][:2]
    d0 = np.linalg.norm(balls[:, 0] - nose0, axis=1)   # the start is near home
    prog = task.d0 - tr.dist                    # (T, P)
    np.testing.assert_allclose(task.d0, d0, atol=0.02)
    np.testing.assert_allclose(np.asarray(res.distance), prog[-1], rtol=1e-5, atol=1e-6)
    p32 = prog.astype(np.float32)
    np.testing.assert_allclose(np.asarray(res.sum_x2), (p32 * np.abs(p32)).sum(0), rtol=1e-4)
    assert tr.seen[5:, 1].min() == 1.0 and tr.seen[5, 0] == 1.0   # in view (21 deg, 6 deg)


def test_task_new_ball_when_reached(env):
    net = ball_network(0, steer=0.0)
    spec = rollout.make_spec(LAY, ball.io_map())
    # balls put down 0.1 m from the trunk centre: inside the reach of the nose (0.23 m
    # ahead) when straight ahead, so each tick reaches a ball and draws the next one
    task = ball.BallTask(env.mj_model, distance=(0.2, 0.2), bearing_deg=0.0, record=True,
                         reach=0.15)
    fn = cmujoco.CMujocoRollout(env, spec, 5, task=task)
    fn(network.stack([net]), jax.random.PRNGKey(0), 0.05)
    tr = task.trace
    np.testing.assert_array_equal(tr.reached[:, 0], np.arange(1, 6))
    np.testing.assert_allclose(np.linalg.norm(tr.ball[:, 0] - tr.pose[:, 0, :2], axis=1),
                               0.2, atol=1e-9)
    # random bearings: within +-100 deg of the heading, distances in range, repeatable
    t1 = ball.BallTask(env.mj_model)
    root = np.tile(np.r_[0.0, 0.0, 0.14, 1.0, 0.0, 0.0, 0.0], (64, 1))
    t1.reset(np.asarray(jax.random.split(jax.random.PRNGKey(5), 64)), root)
    ang = np.degrees(np.arctan2(t1.ball[:, 1], t1.ball[:, 0]))
    r = np.linalg.norm(t1.ball, axis=1)
    assert np.abs(ang).max() <= 100 and np.abs(ang).max() > 60
    assert 0.5 <= r.min() and r.max() <= 1.5
    t2 = ball.BallTask(env.mj_model)
    t2.reset(np.asarray(jax.random.split(jax.random.PRNGKey(5), 64)), root)
    np.testing.assert_array_equal(t1.ball, t2.ball)


def test_replay_episode_moves_the_ball(env):
    c = export.controller_from_dict(_controller(ball_network(0)))
    ep = ball.BallEpisode(c, ers7.MODELS_DIR / "ers7_ball.xml", seed=3, noise=0.02)
    first = ep.task.ball[0].copy()
    np.testing.assert_allclose(ep.d.mocap_pos[0, :2], first)
    for _ in range(20):
        ep.tick()
    assert ep.k == 20 and not ep.diverged
    np.testing.assert_allclose(ep.d.mocap_pos[0], [*ep.task.ball[0], tropism.BALL_RADIUS])
    assert 0.5 <= np.linalg.norm(first - ep.d.qpos[:2]) <= 1.6


def test_task_config():
    from neuroevo.run import config

    assert config.RunConfig().task == "walk"
    with pytest.raises(ValueError, match="'task'"):
        config.from_preset("tiny", task="chase")
    config.from_preset("tiny", task="follow-ball", backend="mjx").validate()   # both backends
    assert "--task follow-ball" in config.run_command(config.from_preset("cpu", task="follow-ball"))


def test_protocol_reach_rule_and_turn_radius():
    from neuroevo.analysis import ball_protocol as bp

    c = _controller(ball_network(0, steer=0.0))
    # 0.3 m ahead of the trunk centre = 0.07 m from the nose: reached at the first tick;
    # behind the robot: never in 0.4 s
    r = bp.ball_protocol(c, bearings_deg=(0.0, 180.0), trials=2, distance=0.3, limit_s=0.4,
                         moving_s=0.2)
    assert [b["share_reached"] for b in r["bearings"]] == [1.0, 0.0]
    assert r["bearings"][0]["mean_time_s"] == pytest.approx(1 / 125)
    assert r["targets"]["min_share_reached"]["met"] is False
    assert set(r["targets"]) == set(bp.TARGETS)
    # a circle of radius 0.4 m walked at 0.2 m/s: windows of 2 s give radius 0.4
    t = np.arange(0, 10, 1 / 125)
    psi = 0.5 * t
    pose = np.stack([0.4 * np.sin(psi), 0.4 * (1 - np.cos(psi)), psi], 1)
    radii = bp._turn_radii(pose, 250, 25)
    np.testing.assert_allclose(radii, 0.4, rtol=1e-4)


def test_protocol_on_randomised_robots():
    """--dr: each trial runs the robot its key draws; zero-width ranges give the nominal
    figures bit for bit, weaker motors other ones."""
    from neuroevo.analysis import ball_protocol as bp
    from neuroevo.simulation import randomization as rnd

    c = _controller(ball_network(0, steer=0.0))
    kw = dict(bearings_deg=(0.0,), trials=2, distance=1.0, limit_s=0.8, moving_s=0.2)
    nominal = bp.ball_protocol(c, **kw)
    same = bp.ball_protocol(c, randomization=rnd.as_arrays(rnd.Ranges(torque=(1.0, 1.0))), **kw)
    weak = bp.ball_protocol(c, randomization=rnd.as_arrays(rnd.Ranges(torque=(0.3, 0.4))), **kw)
    assert (nominal["randomized"], same["randomized"]) == (False, True)
    assert same["straight_speed_cm_s"] == nominal["straight_speed_cm_s"]
    assert same["moving_mean_distance_m"] == nominal["moving_mean_distance_m"]
    assert weak["straight_speed_cm_s"] != nominal["straight_speed_cm_s"]


# ------------------------------------------------------------------ the MJX rollout's task
#: MJX (float32) vs C MuJoCo (float64), the same jitted network tick, 150 ticks, 4 walking
#: networks with random tropism weights, balls reached 0 / 4 / 6 / 1 times. MEASURED:
#: |dF| <= 2e-6, |d sum_x2| <= 2e-6 m^2, |d progress| <= 1e-6 m, direction changes equal.
#: Tolerances: test_backends.py's (>= 20x what its walking population measured).
BALL_FITNESS_ATOL = 5e-4
BALL_DISTANCE_ATOL = 5e-5


def test_mjx_task_matches_c(env):
    """The MJX rollout's follow-ball task (ball_jax) runs the C backend's episode: the same
    balls for the same row keys, reached by the same rule, the same camera frames (no
    noise, 1 frame late), the same progress as eq. 2's x."""
    from neuroevo.simulation import backends

    spec = rollout.make_spec(LAY, ball.io_map())
    nets = network.stack([ball_network(i, steer=0.08) for i in range(4)])
    kw = dict(distance=(0.45, 0.6), bearing_deg=40.0, reach=0.3, n_balls=8)
    host = ball.BallTask(env.mj_model, record=True, **kw)
    c = backends.make_population_rollout("cmujoco", env, spec, 150, task=host,
                                         common_random_numbers=False, controller="jax")
    m = backends.make_population_rollout("mjx", env, spec, 150, task=ball.BallTask(
        env.mj_model, **kw), common_random_numbers=False)
    key = jax.random.PRNGKey(3)
    rc, rm = c(nets, key, 0.05), m(nets, key, 0.05)
    assert sorted(host.k) == [0, 1, 4, 6] and host.trace.seen.sum() > 100
    np.testing.assert_array_equal(np.asarray(rc.direction_changes), np.asarray(rm.direction_changes))
    np.testing.assert_array_equal(np.asarray(rc.fallen), np.asarray(rm.fallen))
    np.testing.assert_allclose(np.asarray(rm.fitness), np.asarray(rc.fitness), rtol=0,
                               atol=BALL_FITNESS_ATOL)
    np.testing.assert_allclose(np.asarray(rm.sum_x2), np.asarray(rc.sum_x2), rtol=0,
                               atol=BALL_FITNESS_ATOL)
    np.testing.assert_allclose(np.asarray(rm.distance), np.asarray(rc.distance), rtol=0,
                               atol=BALL_DISTANCE_ATOL)
    # the progress is the task's, not the trunk's forward displacement
    assert np.abs(np.asarray(rm.distance) - (np.asarray(rm.end_pose[:, 0])
                                             - np.asarray(rm.mark_pose[:, 0]))).max() > 0.05


def test_mjx_task_camera_draws_and_checks(env):
    from neuroevo.simulation import ball_jax

    keys = jax.random.split(jax.random.PRNGKey(0), 256)
    root = jnp.asarray(env.home_qpos[:7], jnp.float32)
    rng = tropism.CameraRanges()
    t = ball_jax.JaxBallTask(ball.BallTask(env.mj_model, camera_ranges=rng))
    s = jax.vmap(t.init, in_axes=(0, None))(keys, root)
    fps, delay, noise = (np.asarray(x) for x in (s.fps, s.delay, np.degrees(s.noise)))
    assert rng.fps_min <= fps.min() and fps.max() <= rng.fps_max and fps.std() > 1
    assert set(delay.tolist()) == set(range(rng.delay_min, rng.delay_max + 1))
    assert 0 <= noise.min() and noise.max() <= rng.noise_deg_max and noise.std() > 0.3
    again = jax.vmap(t.init, in_axes=(0, None))(keys, root)
    for a, b in zip(jax.tree.leaves(s), jax.tree.leaves(again)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # the same balls as the host task's for the same keys and pose
    host = ball.BallTask(env.mj_model)
    host.reset(np.asarray(keys), np.tile(np.asarray(root, np.float64), (256, 1)))
    np.testing.assert_allclose(np.asarray(s.ball), host.ball, atol=1e-5)
    fixed = ball_jax.JaxBallTask(ball.BallTask(env.mj_model, camera=tropism.CameraOptions(
        fps=25.0, delay_frames=2, noise_deg=1.0)))
    s1 = fixed.init(keys[0], root)
    assert (float(s1.fps), int(s1.delay)) == (25.0, 2)
    assert float(s1.noise) == pytest.approx(np.radians(1.0))
    with pytest.raises(ValueError, match="cmujoco"):
        ball_jax.JaxBallTask(ball.BallTask(env.mj_model, balls=np.zeros((1, 2))))
    with pytest.raises(ValueError, match="inputs"):
        rollout.make_rollout(env, rollout.make_spec(LEG_WALK), 10,
                             task=ball.BallTask(env.mj_model))


@pytest.mark.slow
def test_tiny_preset_evolves_follow_ball_on_mjx(tmp_path):
    from neuroevo.run import config, engine

    cfg = config.from_preset("tiny", run_dir=str(tmp_path / "b"), progress=False,
                             backend="mjx", generations=2, episode_s=0.4, task="follow-ball",
                             scene="ers7_ball.xml", eval_scene="ers7_ball.xml", dr=True)
    summary = engine.run(cfg, log=lambda *a: None)
    assert summary["backend"] == "mjx" and np.isfinite(summary["best_fitness"])
    assert ball.is_ball_controller(tmp_path / "b" / "best.json")
