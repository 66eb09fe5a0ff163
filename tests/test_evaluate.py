"""Tests of neuroevo.simulation.evaluate: C MuJoCo runs of exported controllers, speed protocol."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from pathlib import Path

from neuroevo.core.export import FORMAT, ControllerFormatError, controller_from_dict
from neuroevo.core.files import MODELS_DIR, REPO_ROOT
from neuroevo.simulation.envs import ers7
from neuroevo.simulation.episode import Trials, bind_controller
from neuroevo.simulation.evaluate import format_speed_table, run_controller, speed_protocol

SCENE = "models/ers7_scene.xml"


# ------------------------------------------------------------------ hand-made controllers

def hold_controller():
    """12 inputs (joint angles) + 12 outputs with bias 0 and no synapses: ctrl = HOME."""
    neurons, inputs, outputs = [], [], []
    for i, j in enumerate(ers7.JOINT_NAMES):
        neurons.append({"id": i, "kind": "input", "bias": 0.0, "name": f"{j[:2]}_S{j[-1]}"})
        inputs.append({"neuron": i, "sensor": f"{j}_pos",
                       "scale": float(1 / ers7.OUTPUT_SCALE[i]),
                       "offset": float(-ers7.HOME[i] / ers7.OUTPUT_SCALE[i])})
    for i, j in enumerate(ers7.JOINT_NAMES):
        neurons.append({"id": 12 + i, "kind": "output", "bias": 0.0,
                        "name": f"{j[:2]}_M{j[-1]}"})
        outputs.append({"neuron": 12 + i, "actuator": j,
                        "scale": float(ers7.OUTPUT_SCALE[i]), "offset": float(ers7.HOME[i])})
    return {"format": FORMAT, "model": SCENE, "update_hz": 125, "neurons": neurons,
            "synapses": [], "inputs": inputs, "outputs": outputs,
            "initial_activation": [0.0] * len(neurons)}


def cpg_controller(drive=1.0, lift=0.0, alpha=1.05, phi=0.11):
    """Open loop: a 2-neuron SO(2) oscillator ``a <- alpha R(phi) tanh(a)`` (phi = 0.11 at
    125 Hz: ~2.2 Hz) drives the J1 outputs as a trot (LF+RH vs RF+LH; hind J1 has the
    opposite OPEN-R sign); ``lift`` > 0 adds a knee (J3) lift from the quadrature output."""
    d = hold_controller()
    c, s = alpha * math.cos(phi), alpha * math.sin(phi)
    d["neurons"] += [{"id": 24, "kind": "hidden", "bias": 0.0, "name": "OSC1"},
                     {"id": 25, "kind": "hidden", "bias": 0.0, "name": "OSC2"}]
    syn = [{"from": 24, "to": 24, "weight": c}, {"from": 25, "to": 24, "weight": s},
           {"from": 24, "to": 25, "weight": -s}, {"from": 25, "to": 25, "weight": c}]
    pair = {"LF": 1.0, "RF": -1.0, "LH": -1.0, "RH": 1.0}
    for b, leg in enumerate(ers7.LEGS):
        j1_sign = 1.0 if leg.endswith("F") else -1.0
        syn.append({"from": 24, "to": 12 + 3 * b, "weight": pair[leg] * j1_sign * drive})
        if lift:
            syn.append({"from": 25, "to": 12 + 3 * b + 2, "weight": -pair[leg] * lift})
    d["synapses"] = syn
    d["initial_activation"] = [0.0] * 24 + [0.5, 0.0]
    return d


# ------------------------------------------------------------------------------ tests

def test_hold_home_stands_still():
    r = run_controller(hold_controller(), seconds=3.0, init_qpos_noise=0.05, seed=1,
                       record=True)
    T = 375
    assert r.xy.shape == (T + 1, 2) and r.t.shape == (T + 1,)
    assert r.sensors.shape == (T, 12) and r.ctrl.shape == (T, 12)
    assert r.activation.shape == (T, 24) and r.contact.shape == (T, 4)
    assert not r.fell and r.fall_time_s is None
    assert np.hypot(*(r.xy[-1] - r.xy[0])) < 0.01
    np.testing.assert_allclose(r.ctrl, np.broadcast_to(ers7.HOME, r.ctrl.shape), atol=1e-6)
    assert r.contact[-10:].all()          # standing on four feet
    assert r.height[-1] > 0.12
    # the perturbation: first sensor reading = perturbed home angles, within +-noise
    m = mujoco.MjModel.from_xml_path(str(MODELS_DIR / Path(SCENE).name))
    key_q = m.key_qpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home"), 7:19]
    dev = r.sensors[0] - key_q
    assert np.all(np.abs(dev) <= 0.05 + 1e-9) and np.abs(dev).max() > 0.01


def test_hold_home_speed_protocol_no_success():
    res = speed_protocol(hold_controller(), trials=2, seed=0, runup_s=0.5, timeout_s=1.0)
    assert res["n_success"] == 0 and res["falls"] == 0 and res["timeouts"] == 2
    assert res["mean_speed_cm_s"] == 0.0 and res["speeds"] == [0.0, 0.0]
    assert res["lateral_drift_cm_per_m"] is None
    assert all(t["max_progress_m"] < 0.01 for t in res["trials"])
    json.dumps(res, allow_nan=False)  # JSON-ready
    assert "0/2" in format_speed_table(res)


def test_cpg_open_loop_moves():
    r = run_controller(cpg_controller(drive=1.0), seconds=4.0, record=True)
    assert not r.fell
    assert np.hypot(*(r.xy[-1] - r.xy[0])) > 0.03   # moves (direction not asserted)
    assert np.ptp(r.ctrl[:, 0]) > 0.2               # J1 set point oscillates


def test_speed_protocol_success_path_and_determinism():
    ctrl = cpg_controller(drive=1.0, lift=1.0)      # walks forward, a few cm/s
    kw = dict(trials=2, seed=3, runup_s=1.0, distance_m=0.04, timeout_s=4.0)
    a = speed_protocol(ctrl, workers=1, **kw)
    b = speed_protocol(ctrl, workers=2, **kw)
    assert a == b                                   # threads do not change results
    assert a["n_success"] == 2 and a["falls"] == 0
    for t in a["trials"]:
        assert t["success"] and t["time_s"] > 0
        assert t["speed_cm_s"] == pytest.approx(4.0 / t["time_s"])
        assert t["max_progress_m"] >= 0.04 - 1e-12
    assert a["mean_speed_cm_s"] > 0.5
    assert a["top_speed_cm_s"] == max(a["speeds"])
    assert a["lateral_drift_cm_per_m"] == pytest.approx(
        np.mean([abs(t["lateral_cm"]) for t in a["trials"]]) / 0.04)
    # trial i does not depend on the number of trials; another seed differs
    one = speed_protocol(ctrl, workers=1, **{**kw, "trials": 1})
    assert one["trials"][0] == a["trials"][0]
    other = speed_protocol(ctrl, workers=1, **{**kw, "seed": 4})
    assert other["trials"][0]["time_s"] != a["trials"][0]["time_s"]


def test_foot_contacts_match_contact_list():
    """The foot contacts (the world contract: the {leg}_foot_contact touch sensors) equal
    the contact list of the last physics step: a foot geom touching a non-robot geom."""
    import mujoco

    c = controller_from_dict(cpg_controller(drive=1.0, lift=1.0))
    b = bind_controller(c)
    m = b.model
    feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{leg}_foot") for leg in ers7.LEGS]
    trunk_root = m.body_rootid[b.trunk_body]
    off_robot = m.body_rootid[m.geom_bodyid] != trunk_root
    ep = Trials(b, c, 0.0, [np.random.default_rng(0)], view=True)
    seen = []
    for _ in range(375):
        ep.tick()
        d = ep.d
        g1, g2 = d.contact.geom1[:d.ncon], d.contact.geom2[:d.ncon]
        ref = [bool(np.any(((g1 == f) & off_robot[g2]) | ((g2 == f) & off_robot[g1])))
               for f in feet]
        np.testing.assert_array_equal(ep.foot_contacts(), ref)
        seen.append(ref)
    assert 0 < np.mean(seen) < 1                 # some swing, some stance


def test_seed_robot_network_runs():
    """The real pipeline: seed modules -> assemble -> export -> C MuJoCo."""
    from neuroevo.simulation.modules import seed_controller

    d = seed_controller(metadata={"seed": 0})
    r = run_controller(d, seconds=2.0, record=True)
    assert r.ctrl.shape == (250, 12) and np.isfinite(r.xy).all()
    assert np.ptp(r.ctrl[:, 0]) > 0.1


def test_errors():
    d = hold_controller()
    d["inputs"][0]["sensor"] = "LF_j1_angle"
    with pytest.raises(ValueError, match="sensor 'LF_j1_angle' not found"):
        run_controller(d, seconds=0.1)
    d = hold_controller()
    d["outputs"][0]["actuator"] = "LF_knee"
    with pytest.raises(ValueError, match="actuator 'LF_knee' not found"):
        speed_protocol(d, trials=1)
    d = hold_controller()
    d["update_hz"] = 300
    with pytest.raises(ValueError, match="not an integer multiple"):
        run_controller(d, seconds=0.1)
    d = hold_controller()
    d["model"] = "models/nope.xml"
    with pytest.raises(FileNotFoundError, match="nope.xml"):
        run_controller(d, seconds=0.1)
    with pytest.raises(ValueError, match="trials"):
        speed_protocol(hold_controller(), trials=0)
    with pytest.raises(ControllerFormatError, match="format"):
        speed_protocol({**hold_controller(), "format": "x"}, trials=1)


def test_cli(tmp_path, capsys):
    from neuroevo.core.export import save_controller
    p = save_controller(hold_controller(), tmp_path / "hold.json")
    out = tmp_path / "speed.json"
    r = subprocess.run([sys.executable, str(REPO_ROOT / "experiments/measure_speed.py"),
                        str(p), "--trials", "1", "--runup", "0.2", "--timeout", "0.3",
                        "--json", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "0/1" in r.stdout
    res = json.loads(out.read_text())
    assert res["n_success"] == 0 and res["protocol"]["model"] == SCENE

    # bad file: clear error, exit code 2 (in-process to save an interpreter start)
    import importlib.util
    spec = importlib.util.spec_from_file_location(
        "measure_speed", REPO_ROOT / "experiments/measure_speed.py")
    cli = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cli)
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    assert cli.main([str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.json" in err and "missing key" in err


def test_binding_shared():
    c = controller_from_dict(cpg_controller())
    b = bind_controller(c)
    assert b.n_substeps == 4 and len(b.perturb_qadr) == 12
    r1 = run_controller(c, seconds=0.5, binding=b)
    r2 = run_controller(c, seconds=0.5)
    np.testing.assert_array_equal(r1.xy, r2.xy)


def test_runs_match_a_plain_mujoco_loop():
    """The C backend's worlds (``Trials``, one ``mujoco.batch`` call per tick, the runs in
    lockstep) against a hand-written loop over one ``MjData`` per run (keyframe, joint
    noise, ``mj_forward``; then per tick the sensors, the float64 tick, ``mj_step``):
    the same trunk trajectory and set points bit for bit, whether the runs are ticked
    together or one of them stops early."""
    from neuroevo.core import controller

    c = controller_from_dict(cpg_controller(drive=1.0, lift=1.0))
    b = bind_controller(c)
    m, w = b.model, b.world
    ep = Trials(b, c, 0.05, [np.random.default_rng(s) for s in (4, 5, 6)], nthread=2)
    ref = []
    for s in (4, 5, 6):
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, w.home_key)
        d.qpos[w.qpos_adr] = np.clip(d.qpos[w.qpos_adr] + np.random.default_rng(s).uniform(
            -0.05, 0.05, 12), w.jnt_range[:, 0], w.jnt_range[:, 1])
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        ref.append([d, c.initial_activation.copy()])
    for t in range(150):
        ids = [0, 1, 2] if t < 100 else [0, 2]      # run 1 stops after 100 ticks
        ep.tick(ids)
        for i in ids:
            d, a = ref[i]
            ref[i][1], u = controller.tick(c, a, d.sensordata[b.sensor_adr])
            d.ctrl[b.actuator_id] = u
            mujoco.mj_step(m, d, b.n_substeps)
            np.testing.assert_array_equal(ep.u[i], u)
    for i, (d, _) in enumerate(ref):
        np.testing.assert_array_equal(ep.w.qpos[i], d.qpos)
        assert ep.pose(i)[:2] == (d.qpos[0], d.qpos[1])
    assert ep.k.tolist() == [150, 100, 150] and not ep.diverged.any()
    with pytest.raises(ValueError, match="different ticks"):
        ep.tick()


def test_divergence_is_detected(tmp_path, monkeypatch):
    """A NaN in the physics state (MuJoCo warns and resets the data) is flagged."""
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT into the cwd
    c = controller_from_dict(hold_controller())
    ep = Trials(bind_controller(c), c, 0.0, [np.random.default_rng(0)] * 2)
    ep.tick()
    assert not ep.diverged.any()
    ep.w.qvel[1, 0] = np.nan
    ep.tick()
    assert ep.diverged.tolist() == [False, True]


# ------------------------------------------------------------ latency, modified model

def test_command_delay_shifts_set_points():
    """Command delay k: the set point of tick t reaches the servo at tick t + k (home
    keyframe ctrl before); open loop, so the delayed run's physics is the nominal run's
    shifted by k ticks of held home."""
    ctrl = controller_from_dict(cpg_controller(drive=1.0))
    b = bind_controller(ctrl)
    ep = Trials(b, ctrl, 0.0, [np.random.default_rng(0)], command_delay=3)
    home = ep.w.ctrl[0].copy()
    rec = [{"sensors": [], "ctrl": [], "activation": [], "contact": []}]
    applied = []
    for _ in range(10):
        ep.tick(record=rec)
        applied.append(ep.w.ctrl[0, b.actuator_id].copy())
    for t in range(10):
        want = home[b.actuator_id] if t < 3 else rec[0]["ctrl"][t - 3]
        np.testing.assert_array_equal(applied[t], want)
    with pytest.raises(ValueError, match="whole number of ticks"):
        run_controller(ctrl, seconds=0.1, command_delay_ticks=1.5)


def test_sensor_delay_reads_old_angles():
    """Sensor delay k: the network at tick t reads tick t - k's reading (tick 0's before).
    Open loop (the inputs drive nothing), so the physics is unchanged."""
    ctrl = cpg_controller(drive=1.0)
    a = run_controller(ctrl, seconds=0.5, record=True, seed=2, init_qpos_noise=0.05)
    b = run_controller(ctrl, seconds=0.5, record=True, seed=2, init_qpos_noise=0.05,
                       sensor_delay_ticks=4)
    np.testing.assert_array_equal(a.xy, b.xy)
    np.testing.assert_array_equal(b.sensors[4:], a.sensors[:-4])
    np.testing.assert_array_equal(b.sensors[:4], np.broadcast_to(a.sensors[0], (4, 12)))
    p = speed_protocol(ctrl, trials=1, runup_s=0.2, timeout_s=0.2, sensor_delay_ticks=4,
                       command_delay_ticks=2)["protocol"]
    assert (p["sensor_delay_ticks"], p["command_delay_ticks"]) == (4, 2)


def test_modified_model():
    """mj_model: the protocol runs on the given compiled model (here: weaker motors)."""
    ctrl = cpg_controller(drive=1.0, lift=1.0)
    kw = dict(trials=1, seed=3, runup_s=1.0, distance_m=0.04, timeout_s=4.0, workers=1)
    nominal = speed_protocol(ctrl, **kw)
    m = mujoco.MjModel.from_xml_path(str(MODELS_DIR / Path(SCENE).name))
    assert speed_protocol(ctrl, mj_model=m, **kw)["trials"] == nominal["trials"]
    m.actuator_forcerange[:] *= 0.3
    weak = speed_protocol(ctrl, mj_model=m, **kw)
    assert weak["trials"] != nominal["trials"] and weak["protocol"]["modified_model"]
