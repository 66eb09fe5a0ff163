"""Tests of neuroevo.analysis (controller transforms exactly, studies at 1-2 trials) and
the experiments/analyze.py command line."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from neuroevo import analysis as A
from neuroevo.analysis.gait import _close_gaps
from neuroevo.analysis.transforms import cpg_ring, input_neurons
from neuroevo.core import controller, cpg, export
from neuroevo.core.files import REPO_ROOT
from neuroevo.simulation import modules
from neuroevo.simulation.envs import ers7

# Short protocol for tests: the seed controller walks slowly, so cap the timeout.
FAST = {"timeout_s": 2.0, "runup_s": 1.0}


@pytest.fixture(scope="module")
def seed_ctrl():
    return modules.seed_controller()


def _ticks(d, n=30, seed=0):
    """n reference ticks with random sensor values; returns (n, n_out) set points."""
    c = export.as_controller(d)
    rng = np.random.default_rng(seed)
    a, out = c.initial_activation.copy(), []
    for _ in range(n):
        a, u = controller.tick(c, a, rng.uniform(-0.5, 0.5, len(c.input_index)))
        out.append(u)
    return c, np.array(out)


def test_resolve_outputs(seed_ctrl):
    assert A.resolve_outputs(seed_ctrl, "hind_M2") == ["LH_M2", "RH_M2"]
    assert A.resolve_outputs(seed_ctrl, ["hind_J2"]) == ["LH_M2", "RH_M2"]
    assert A.resolve_outputs(seed_ctrl, ["LF_j1", "LF_M1", "RF_M3"]) == ["LF_M1", "RF_M3"]
    with pytest.raises(ValueError, match="unknown output"):
        A.resolve_outputs(seed_ctrl, "LF_M9")


@pytest.mark.parametrize("mode", ["neuron", "actuator"])
def test_with_lesion_holds_home(seed_ctrl, mode):
    d = A.with_lesion(seed_ctrl, "hind_M2", mode=mode)
    c, u = _ticks(d)
    _, u0 = _ticks(seed_ctrl)
    k = [c.actuators.index(a) for a in ("LH_j2", "RH_j2")]
    np.testing.assert_array_equal(u[:, k], np.broadcast_to(c.output_offset[k], u[:, k].shape))
    other = [i for i in range(12) if i not in k]
    np.testing.assert_allclose(u[:, other], u0[:, other])  # M2 feeds nothing in the seed
    assert d["metadata"]["analysis"][-1]["outputs"] == ["LH_M2", "RH_M2"]
    assert seed_ctrl.get("metadata") is None  # input untouched


def test_lesion_m1_modes_differ(seed_ctrl):
    """Neuron lesion of M1 also silences the seed's M1 -> M3 reflex; actuator lesion not."""
    _, un = _ticks(A.with_lesion(seed_ctrl, "LF_M1", "neuron"))
    _, ua = _ticks(A.with_lesion(seed_ctrl, "LF_M1", "actuator"))
    _, u0 = _ticks(seed_ctrl)
    np.testing.assert_allclose(un[:, 0], ua[:, 0])  # J1 held at home in both
    np.testing.assert_allclose(ua[:, 2], u0[:, 2])  # knee as before
    assert np.abs(un[:, 2] - u0[:, 2]).max() > 1e-3


def test_with_input_lesion(seed_ctrl):
    info = input_neurons(seed_ctrl)
    assert info["LH_j1_pos"][2] == ["LH_M3"] and info["LH_j2_pos"][2] == []
    d = A.with_input_lesion(seed_ctrl, ["LH_j1_pos", "RF_S1"])
    info2 = input_neurons(d)
    assert info2["LH_j1_pos"][2] == [] and info2["RF_j1_pos"][2] == []
    assert info2["LF_j1_pos"][2] == ["LF_M3"]
    assert len(d["synapses"]) == len(seed_ctrl["synapses"]) - 2


def test_with_cpg_frequency(seed_ctrl):
    d = A.with_cpg_frequency(seed_ctrl, 1.8)
    idx, alpha, phi, f = cpg_ring(d)
    assert f == pytest.approx(1.8, abs=1e-3) and alpha == pytest.approx(1.05, abs=1e-6)
    c = export.as_controller(d)
    np.testing.assert_allclose(c.weights[np.ix_(idx, idx)], cpg.ring_weights(1.8, 125, 1.05),
                               atol=1e-7)
    c0 = export.as_controller(seed_ctrl)
    mask = np.ones_like(c.weights, bool)
    mask[np.ix_(idx, idx)] = False
    np.testing.assert_array_equal(c.weights[mask], c0.weights[mask])
    back = export.as_controller(A.with_cpg_frequency(d, 2.2))
    np.testing.assert_allclose(back.weights, c0.weights, atol=1e-6)


def test_with_posture(seed_ctrl):
    d = A.with_posture(seed_ctrl, {"fore_J1": 0.1, "RH_M3": -0.2})
    c = export.as_controller(d)
    for nm, v in (("LF_M1", 0.1), ("RF_M1", 0.1), ("RH_M3", -0.2), ("LH_M3", 0.0)):
        assert c.bias[c.names.index(nm)] == pytest.approx(v)


def test_close_gaps():
    x = np.array([0, 1, 1, 0, 1, 0, 0, 0, 1, 0, 0], bool)
    np.testing.assert_array_equal(_close_gaps(x, 2).astype(int),
                                  [0, 1, 1, 1, 1, 0, 0, 0, 1, 0, 0])


def test_duty_factor(seed_ctrl, tmp_path):
    r = A.duty_factor(seed_ctrl, seconds=3.0, skip_s=1.0, trials=1,
                      plot_path=tmp_path / "gait.png")
    assert 0.0 <= r["duty_factor"] <= 1.0 and r["n_strides"] >= 3
    assert r["stride_s"] == pytest.approx(1 / 2.2, rel=0.1)
    assert set(r["per_leg"]) == set(ers7.LEGS) and (tmp_path / "gait.png").is_file()
    json.dumps(r)


def test_studies_tiny(seed_ctrl, tmp_path):
    les = A.lesion_study(seed_ctrl, ["hind_M2"], trials=1, protocol=FAST)
    assert "hind_M2_gain_pct" in les and les["lesions"]["hind_M2"]["n_trials"] == 1
    inp = A.input_lesions(seed_ctrl, trials=1, baseline=les["baseline"], protocol=FAST)
    assert len(inp["connected"]) == 4 and "all_inputs_lesioned" in inp
    assert not inp["per_sensor"]["LF_j2_pos"]["connected"]
    fs = A.frequency_sweep(seed_ctrl, [1.8, 2.2], trials=1, plot_path=tmp_path / "f.png",
                           protocol=FAST)
    assert fs["freq_hz"] == [1.8, 2.2] and "speed_1.8_cm_s" in fs and \
        (tmp_path / "f.png").is_file()
    ps = A.posture_sweep(seed_ctrl, ["fore_J1"], [-0.1, 0.0], trials=1,
                         plot_path=tmp_path / "p.png", protocol=FAST)
    assert len(ps["sweeps"]["fore_J1"]["mean_speed_cm_s"]) == 2
    hd = A.heading_drift(seed_ctrl, trials=1, runup_s=1.0, walk_s=2.0,
                         protocol=les["baseline"])
    assert hd["heading_drift_deg_per_m"] is None or np.isfinite(hd["heading_drift_deg_per_m"])
    json.dumps([les, inp, fs, ps, hd])


def test_analyze_cli(seed_ctrl, tmp_path):
    p = export.save_controller(seed_ctrl, tmp_path / "seed.json")
    out = tmp_path / "an"
    r = subprocess.run(
        [sys.executable, str(REPO_ROOT / "experiments" / "analyze.py"), str(p), "--out",
         str(out), "--trials", "1", "--sweep-trials", "1", "--posture-trials", "1",
         "--freqs", "2.2", "--posture-deltas", "0", "--lesions", "hind_M2",
         "--timeout", "1.0", "--skip", "inputs", "heading", "duty_factor"],
        capture_output=True, text=True, cwd=REPO_ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    res = json.loads((out / "analysis.json").read_text())
    assert {"speed", "lesions", "frequency", "posture", "figures"} <= set(res)
    assert (out / "frequency.png").is_file() and (out / "connectors.png").is_file()


# ------------------------------------------------------------------ robustness
TUNED = REPO_ROOT / "experiments" / "results" / "ers7_tuned.json"
QUICK = {"runup_s": 1.0, "distance_m": 0.3, "timeout_s": 2.0}


def test_robustness_grid_and_variant_model():
    import mujoco
    from neuroevo.simulation import randomization as R
    grid = {v["name"]: v for v in A.robustness_grid()}
    assert set(A.PLAUSIBLE) <= set(grid)
    assert all(grid[n]["plausible"] for n in A.PLAUSIBLE)
    assert grid["command latency 32 ms"]["command_delay_ticks"] == 4
    assert sum(v["plausible"] for v in grid.values()) == len(A.PLAUSIBLE)
    m0 = mujoco.MjModel.from_xml_path(str(REPO_ROOT / "neuroevo" / "models" / "ers7_scene.xml"))
    m = A.variant_model(grid["motor torque -20 %"]["params"])
    np.testing.assert_allclose(m.actuator_forcerange, 0.8 * m0.actuator_forcerange)
    ref = R.apply_mjmodel(m0, R.Params(kp=0.5))
    m = A.variant_model(grid["kp x0.5"]["params"])
    np.testing.assert_array_equal(m.actuator_gainprm, ref.actuator_gainprm)
    np.testing.assert_array_equal(m.actuator_biasprm, ref.actuator_biasprm)
    np.testing.assert_array_equal(A.variant_model({}).actuator_forcerange,
                                  m0.actuator_forcerange)


def test_robustness_tiny(tmp_path):
    """Two single changes, one random model, a 2-point frequency sweep; each row is the
    speed protocol on the changed model (checked against a direct call)."""
    from neuroevo.simulation import evaluate
    grid = [v for v in A.robustness_grid()
            if v["name"] in ("motor torque -20 %", "command latency 32 ms",
                             "sensor latency 32 ms")]
    res = A.robustness(TUNED, trials=1, n_random=1, grid=grid, freqs=[2.2, 3.3],
                       freq_trials=1, freq_random=1, plot_path=tmp_path / "r.png",
                       protocol=QUICK, log=None)
    assert [r["name"] for r in res["grid"]] == ["motor torque -20 %",
                                                "command latency 32 ms", "sensor latency 32 ms"]
    direct = evaluate.speed_protocol(TUNED, trials=1, mj_model=A.variant_model(
        grid[0]["params"]), **QUICK)
    assert res["grid"][0]["speeds"] == direct["speeds"]
    lat = evaluate.speed_protocol(TUNED, trials=1, command_delay_ticks=4, **QUICK)
    assert res["grid"][1]["speeds"] == lat["speeds"]
    sen = evaluate.speed_protocol(TUNED, trials=1, sensor_delay_ticks=4, **QUICK)
    assert res["grid"][2]["speeds"] == sen["speeds"]
    # the random model's row is the protocol on the model and delays it names
    rv = res["random"][0]
    direct = evaluate.speed_protocol(
        TUNED, trials=1, mj_model=A.variant_model(rv["params"]),
        command_delay_ticks=rv["command_delay_ticks"],
        sensor_delay_ticks=rv["sensor_delay_ticks"], **QUICK)
    assert rv["speeds"] == direct["speeds"]
    # the verdict is over every row named, the random minimum included
    assert res["summary"] == A.worst_case(res["nominal"], res["grid"], res["random"])
    assert res["nominal"]["mean_speed_cm_s"] > 30 and len(res["random"]) == 1
    fr = res["frequency"]
    assert fr["freq_hz"] == [2.2, 3.3] and len(fr["randomized"]["stride_cm"]) == 2
    np.testing.assert_allclose(fr["nominal"]["stride_cm"],
                               np.array(fr["nominal"]["mean_speed_cm_s"]) / [2.2, 3.3])
    assert res["plausible"]["names"] == ["motor torque -20 %", "command latency 32 ms"]
    assert (tmp_path / "r.png").is_file()
    table = A.format_robustness(res)
    assert "| motor torque -20 % |" in table and " * |" not in table
    assert "| nominal (no delay) |" in table and "| min of 1 random models" in table
    json.dumps(res, allow_nan=False)


def test_worst_case_counts_every_row():
    """Hand case: every change at its floor of 40 cm/s without falls, the random minimum
    at 30; the worst row, the smallest share kept and the rows that miss."""
    row = lambda n, v, f=0: {"name": n, "mean_speed_all_cm_s": v, "falls": f}  # noqa: E731
    nominal = row("nominal", 50.0)
    grid = [row("a", 41.0), row("b", 39.0), row("c", 45.0, 1)]
    rand = [row("random 0", 35.0), row("random 1", 31.0, 0)]
    sm = A.worst_case(nominal, grid, rand)
    assert sm["worst_row"] == "min of 2 random models (random 1)"
    assert sm["worst_speed_cm_s"] == 31.0 and sm["n_rows"] == 5 and sm["falls"] == 1
    assert sm["min_kept"] == pytest.approx(31.0 / 50.0) and sm["min_kept_row"] == sm["worst_row"]
    assert sm["below_floor"] == ["b", "c"] and not sm["all_ok"]     # 31 >= the random floor
    sm = A.worst_case(nominal, [row("a", 41.0)], [row("random 0", 29.9)])
    assert sm["below_floor"] == ["min of 1 random models (random 0)"]
    assert A.worst_case(nominal, [row("a", 40.0)], [])["all_ok"]
    assert A.worst_case(row("nominal", 39.0), [], [])["below_floor"] == ["nominal"]


def test_analyze_cli_robustness(tmp_path):
    r = subprocess.run(
        [sys.executable, str(REPO_ROOT / "experiments" / "analyze.py"), str(TUNED),
         "--robustness", "--out", str(tmp_path), "--name", "t", "--robustness-trials", "1",
         "--random-models", "0", "--freq-random", "0", "--freq-trials", "1",
         "--freqs", "3.3", "--only", "kp x0.5", "--timeout", "2"],
        capture_output=True, text=True, cwd=REPO_ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "t.json").read_text())
    assert [g["name"] for g in res["grid"]] == ["kp x0.5"]
    assert "--robustness" in res["command"] and (tmp_path / "t.png").is_file()
    assert "| kp x0.5 | " in r.stdout and "Worst row: " in r.stdout   # every row counts
    assert "plausible changes" not in r.stdout


def test_random_models_are_drawn_on_the_cpu(monkeypatch):
    """The report's random models are drawn on the CPU device whatever the default device
    (a GPU's float32 draws can differ in the last bit), and are the plain draws of
    ``randomization.sample`` from keys ``fold_in(PRNGKey(seed), i)``."""
    import jax
    from neuroevo.simulation import randomization as R
    import importlib
    rob = importlib.import_module("neuroevo.analysis.model_changes")

    devices, real = [], R.sample

    def recording(key, ranges):
        devices.append({d.platform for d in key.devices()})
        return real(key, ranges)

    monkeypatch.setattr(R, "sample", recording)
    vs = rob._random_variants(3, 5, None)
    assert devices == [{"cpu"}] * 3
    r = R.as_arrays(R.Ranges(**R.DEFAULT_RANGES))
    p = real(jax.random.fold_in(jax.random.PRNGKey(5), 2), r)
    assert vs[2]["name"] == "random 2"
    assert vs[2]["params"]["torque"] == pytest.approx(float(p.torque), abs=0)
