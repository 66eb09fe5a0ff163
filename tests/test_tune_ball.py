"""Tuning a follow-ball controller: its parameter space (the tropism weights per leg), the
task objective (common random numbers, the episodes in one rollout) and the CLI."""
from __future__ import annotations

import functools
import json

import jax
import numpy as np
import pytest

from neuroevo.analysis import tune
from neuroevo.core import export
from neuroevo.simulation import ball, tropism
from neuroevo.simulation.backends import cmujoco
from neuroevo.simulation.envs import ers7
from test_ball import _controller, ball_network

GROUPS = tune.DEFAULT_GROUPS + ("tropism",)


@pytest.fixture(scope="module")
def ball_ctrl():
    return export.controller_from_dict(_controller(ball_network(seed=2)))


def test_tropism_weights_are_per_leg_and_round_trip(ball_ctrl):
    sp = tune.ParamSpace(ball_ctrl, groups=GROUPS, tie="pairs")
    trop = [n for n, g in zip(sp.names, sp.group_of) if g == "tropism"]
    # 4 tropism inputs x 4 connectors, none shared between left and right legs
    assert len(trop) == 4 * tropism.N_INPUTS and len(set(trop)) == len(trop)
    assert {n.split("->")[0] for n in trop} == {"w:T1", "w:T2", "w:T3", "w:T4"}
    # the joint sensors' weights are still tied in pairs: fewer components than synapses
    walk = tune.ParamSpace(ball_ctrl, groups=("sensor",), tie="pairs")
    assert len(walk.entries) > walk.dim
    # theta = 0 is the controller itself; one tropism component moves one synapse
    d0 = sp.controller(np.zeros(sp.dim))
    assert d0["synapses"] == _controller(ball_network(seed=2))["synapses"]
    th = np.zeros(sp.dim)
    th[sp.names.index(trop[0])] = 1.0
    changed = [(a, b) for a, b in zip(d0["synapses"], sp.controller(th)["synapses"]) if a != b]
    assert len(changed) == 1
    np.testing.assert_allclose(changed[0][1]["weight"] - changed[0][0]["weight"],
                               tune.DEFAULT_SCALES["tropism"], rtol=1e-5)


def test_ball_objective_runs_the_episodes_in_one_rollout(ball_ctrl):
    """The score is the task's fitness, the mean over the episodes; the episodes of a call
    run in one rollout and give what one rollout per episode key gives."""
    sp = tune.ParamSpace(ball_ctrl, groups=GROUPS, tie="pairs")
    th = np.random.default_rng(0).normal(0, 0.5, (3, sp.dim))
    th[1] = th[0]                                  # two identical candidates
    obj = tune.BallObjective(sp, backend="cmujoco", episode_s=0.6, episodes=2)
    key = jax.random.PRNGKey(5)
    got = obj(th, key)
    assert got["score"][0] == got["score"][1] and got["score"][0] != got["score"][2]
    env = ers7.ERS7Env(scene="ers7_ball.xml", init_noise=0.02)
    ro = cmujoco.make_rollout_cmujoco(env, sp.spec, int(round(0.6 / env.dt)), square="signed",
                                      task=ball.BallTask(env.mj_model))
    g = sp.genomes(th)
    per = [np.asarray(ro(g, np.repeat(np.asarray(k)[None], 3, 0), 0.05).fitness, np.float64)
           for k in jax.random.split(key, 2)]
    np.testing.assert_array_equal(got["score"], np.mean(per, 0))
    assert per[0][0] != per[1][0]                  # the episodes draw different balls
    assert obj.evaluations == 6


def test_tune_a_ball_controller(ball_ctrl):
    tuned, hist = tune.tune(ball_ctrl, iterations=2, pop_size=2, episode_s=0.5, episodes=1,
                            backend="cmujoco", seed=0)
    assert hist["config"]["task"] == "follow-ball" and "tropism" in hist["config"]["groups"]
    assert "tropism" in hist["param_groups"] and len(hist["rows"]) == 2
    assert ball.is_ball_controller(export.controller_from_dict(tuned))
    again, _ = tune.tune(ball_ctrl, iterations=2, pop_size=2, episode_s=0.5, episodes=1,
                         backend="cmujoco", seed=0)
    assert again["synapses"] == tuned["synapses"] and again["neurons"] == tuned["neurons"]
    with pytest.raises(ValueError, match="nominal robot"):
        tune.tune(ball_ctrl, iterations=1, pop_size=2, episode_s=0.5, backend="cmujoco",
                  randomization={"torque": (0.8, 1.2)})


def test_cli_tunes_a_ball_controller(ball_ctrl, tmp_path, monkeypatch, capsys):
    from neuroevo.analysis import ball_protocol
    from neuroevo.run.cli import tune as cli

    src = tmp_path / "ball.json"
    export.save_controller(_controller(ball_network(seed=2)), src)
    short = functools.partial(ball_protocol.ball_protocol, bearings_deg=(0.0,), trials=1,
                              limit_s=1.0, moving_s=1.0)
    monkeypatch.setattr(ball_protocol, "ball_protocol", short)
    out = tmp_path / "t.json"
    assert cli.main([str(src), "--out", str(out), "--tune-iterations", "1", "--tune-pop", "2",
                     "--tune-episode-s", "0.5", "--backend", "cmujoco", "--quiet"]) == 0
    hist = json.loads(out.with_suffix(".history.json").read_text())
    assert set(hist["protocol_after"]) == set(cli.BALL_FIGURES)
    meta = json.loads(out.read_text())["metadata"]["tuned"]
    assert meta["protocol_before"] == hist["protocol_before"] and meta["task"] == "follow-ball"
    assert out.with_suffix(".cpp").is_file()
    assert cli.main([str(src), "--out", str(out), "--dr"]) == 2
    assert "nominal robot" in capsys.readouterr().err


@pytest.mark.slow
def test_ball_objective_on_mjx_matches_c_mujoco():
    """The same candidates and ball draws on MJX (jax physics) and C MuJoCo: the same
    task fitness to float32 precision over a short episode (no contact-rich divergence)."""
    sp = tune.ParamSpace("experiments/results/ers7_ball.json", groups=GROUPS, tie="pairs")
    th = np.random.default_rng(0).normal(0, 0.2, (3, sp.dim))
    key = jax.random.PRNGKey(0)
    got = [tune.BallObjective(sp, backend=b, physics="jax", episode_s=0.4, episodes=2)(th, key)
           for b in ("mjx", "cmujoco")]
    np.testing.assert_allclose(got[0]["progress_m"], got[1]["progress_m"], rtol=1e-3)
    np.testing.assert_allclose(got[0]["score"], got[1]["score"], rtol=1e-3, atol=1e-3)
