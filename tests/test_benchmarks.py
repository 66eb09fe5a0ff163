"""The benchmark scripts' ``--smoke`` runs: they finish, write JSON with the expected keys
and finite, positive throughputs. Each runs in a subprocess writing into a tmp dir
(``BENCH_OUT``, or ``--out`` for bench_backends), sharing the tests' persistent JAX
compilation cache (conftest.py) through JAX's environment variables, so that repeated
runs do not pay XLA compile time again (tens of seconds on a 2-core CPU otherwise).
"""
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"


def _run(script, tmp_path, cache_env, *extra):
    env = dict(cache_env, BENCH_OUT=str(tmp_path))
    proc = subprocess.run([sys.executable, str(BENCH / script), "--smoke", *extra],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc.stdout


def _positive(x):
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


def test_bench_evolution_smoke(tmp_path, cache_env):
    out = _run("bench_evolution.py", tmp_path, cache_env)
    assert "net_updates_per_s" in out
    d = json.loads((tmp_path / "evolution_cpu_smoke.json").read_text())
    assert d["benchmark"] == "bench_evolution"
    assert len(d["load_average_before_after"]) == 2
    assert d["device"]["cpu_model"] and d["complete"]
    (row,) = d["rows"]
    assert row["pop"] == 8 and row["leg_capacity"] == 10 and row["capacity"] == 44
    assert row["evaluations"] == 3 * 8           # "best" pairing: E = 3 P
    for k in ("net_updates_per_s", "net_macs_per_s", "net_run_s", "evo_run_s", "pair_run_s",
              "assemble_run_s", "tell_run_s", "evo_generations_per_s", "net_compile_s",
              "evo_compile_s", "tell_compile_s"):
        assert _positive(row[k]), (k, row[k])
    assert row["net_finite"]
    assert math.isclose(row["evo_run_s"],
                        row["pair_run_s"] + row["assemble_run_s"] + row["tell_run_s"])
    assert all(a >= 1 for a in row["alive_after_tell"])


@pytest.mark.slow
def test_bench_rollout_smoke_with_randomization(tmp_path, cache_env):
    """bench_rollout with the domain randomisation of --dr (one MJX compile): the row names
    its mode, its throughputs are finite and positive (4 robots, 10 ticks)."""
    out = _run("bench_rollout.py", tmp_path, cache_env, "--randomization", "dr")
    assert "robot_s_per_s" in out
    d = json.loads((tmp_path / "rollout_cpu_smoke.json").read_text())
    assert d["args"]["randomization"] == ["dr"]
    (row,) = d["rows"]
    assert row["randomization"] == "dr" and row["pop"] == 4 and row["ticks"] == 10
    for k in ("physics_steps_per_s", "ticks_per_s", "robot_s_per_s", "run_rollout_s"):
        assert _positive(row[k]), (k, row[k])
    assert math.isclose(row["robot_s_per_s"], 4 * 10 * 0.008 / row["run_rollout_s"])
    assert row["diverged"] == 0


@pytest.mark.slow
def test_bench_cpu_limit_smoke(tmp_path, cache_env):
    out = _run("bench_cpu_limit.py", tmp_path, cache_env)
    assert "MJX-on-CPU vs C MuJoCo limit" in out
    d = json.loads((tmp_path / "cpu_limit_smoke.json").read_text())
    assert d["benchmark"] == "bench_cpu_limit"
    assert d["args"]["scene"] == "ers7_obstacles.xml"
    assert len(d["load_average_before_after"]) == 2
    (row,) = d["rows"]
    assert row["pop"] == 4 and row["ticks"] == 10
    assert row["physics_steps"] == 4 * 10 * d["substeps"]
    for k in ("c_limit_steps_per_s", "c_batch_steps_per_s", "c_backend_steps_per_s",
              "mjx_cpu_steps_per_s", "mjx_robot_s_per_s", "mjx_over_c_limit",
              "c_backend_over_c_limit", "c_backend_over_mjx", "c_backend_loop_s"):
        assert _positive(row[k]), (k, row[k])
    assert row["mjx_compile_s"] >= 0
    assert row["replay_max_abs_qpos_diff"] == 0.0     # same worlds, same steps


def test_bench_backends_smoke(tmp_path, cache_env):
    path = tmp_path / "backends.json"
    _run("bench_backends.py", tmp_path, cache_env, "--out", str(path))
    d = json.loads(path.read_text())
    assert d["benchmark"] == "bench_backends" and d["config"]["smoke"]
    assert len(d["load_average_before_after"]) == 2
    assert [r["population"] for r in d["results"]] == [4, 8]
    for r in d["results"]:
        for name in ("cmujoco", "bare_rollout", "bare_batch", "cmujoco_jax_tick"):
            for v in r["rates"][name].values():
                assert _positive(v), (name, v)
        assert max(r["same_worlds_max_abs_qpos_diff"].values()) == 0.0
        assert _positive(r["ratios"]["cmujoco_over_bare_rollout"])


def test_bench_randomization_smoke(tmp_path, cache_env):
    out = _run("bench_randomization.py", tmp_path, cache_env)
    files = list(tmp_path.glob("randomization_*_smoke.json"))
    assert len(files) == 1, (files, out[-2000:])
    d = json.loads(files[0].read_text())
    (row,) = d["rows"][:1]
    for k in ("off_median_s", "latency_median_s", "dr_median_s"):
        assert _positive(row[k]), (k, row[k])
    for k in ("latency_overhead_median", "dr_overhead_median"):
        assert math.isfinite(row[k])


@pytest.mark.slow
def test_sweep_evolution_smoke(tmp_path, cache_env):
    out = _run("sweep_evolution.py", tmp_path, cache_env, "--variants", "base",
               "--budget-min", "0.05", "--cores", "1", "--runs-dir", str(tmp_path / "runs"),
               "--name", "sweep")
    assert "mean_first_tenth" in out
    d = json.loads((tmp_path / "sweep_smoke.json").read_text())
    (row,) = d["results"]
    assert row["variant"] == "base" and row["generations"] >= 1
    assert row["overrides"]["starts"] == 1 and row["overrides"]["gamma"] == 0.55
    assert math.isfinite(row["kept_best_confirmed"]) or row["kept_best_generation"] == -1
    assert (tmp_path / "runs" / "base" / "best.json").exists()
    assert 0 <= row["obstacle_success"] <= 2 and row["obstacle_speed_cm_s"] >= 0.0


def _sweep_module():
    """benchmarks/sweep_evolution.py as a module (its VARIANTS)."""
    sys.path.insert(0, str(BENCH))
    try:
        import sweep_evolution
    finally:
        sys.path.remove(str(BENCH))
    return sweep_evolution


def test_sweep_preset_is_the_cpu_preset():
    """The sweep's PRESET (the base of its seed studies) is the cpu preset the main job
    runs, with the robustness settings the studies ran with (``PRE_ROBUST``: the nominal
    robot) and their 200 generations (the robust preset runs fewer): its variant "obs0_s0"
    gives the same RunConfig as ``from_preset("cpu")`` with them, and "p200" the preset as
    it was before the obstacle heights were drawn (fixed 16 mm)."""
    sweep_evolution = _sweep_module()
    from neuroevo.run import config
    pre = {**sweep_evolution.PRE_ROBUST, "generations": 200}
    assert sweep_evolution.PRESET["generations"] == 200
    assert (config.from_preset("cpu", **sweep_evolution.VARIANTS["obs0_s0"])
            == config.from_preset("cpu", **pre))
    assert (config.from_preset("cpu", **sweep_evolution.VARIANTS["p200"])
            == config.from_preset("cpu", **pre, obstacle_height_min=1.0))


def test_sweep_gpu_forecast_is_the_gpu_preset():
    """The "gpu2_*" variants start from the gpu preset (not the cpu preset and OLD): two
    islands of 112 slots (the preset's when they ran), 30 generations, obstacle heights x
    U(0, 1), randomisation on (the preset's when they ran) and off for "nodr", the
    model's 2 ms step (the preset's 4 ms since "gpu2dt4"); every other field is the gpu
    preset's."""
    sweep_evolution = _sweep_module()
    from neuroevo.run import config
    v = dict(sweep_evolution.VARIANTS["gpu2_nodr_s3"])
    assert v.pop("preset") == "gpu"
    pre = {**sweep_evolution.PRE_ROBUST, "dr": False}
    assert config.from_preset("gpu", **v) == config.from_preset(
        "gpu", islands=2, slots=112, generations=30, obstacle_height_min=0.0,
        seed=3, timestep=None, **pre)
    v = dict(sweep_evolution.VARIANTS["gpu2_dr_s0"])
    v.pop("preset")
    pre = {**sweep_evolution.PRE_ROBUST, "dr": True}
    assert config.from_preset("gpu", **v) == config.from_preset(
        "gpu", islands=2, slots=112, generations=30, obstacle_height_min=0.0,
        seed=0, timestep=None, **pre)
    # the gpu preset itself since the forecast: theirs with 24 islands, 400 generations,
    # the 4 ms step of "gpu2dt4" and the robust defaults (randomisation, delays, objective)
    robust = {k: getattr(config.RunConfig(), k) for k in sweep_evolution.PRE_ROBUST}
    assert config.from_preset("gpu") == config.from_preset(
        "gpu", **{**v, "islands": 24, "generations": 400, "timestep": 0.004, **robust})
    assert config.from_preset("gpu", **v).timestep is None
    v = dict(sweep_evolution.VARIANTS["gpu2dt4_nodr_s1"])
    v.pop("preset")
    assert config.from_preset("gpu", **v) == config.from_preset(
        "gpu", islands=2, generations=60, obstacle_height_min=0.0, seed=1,
        **{**sweep_evolution.PRE_ROBUST, "dr": False})
    assert config.from_preset("gpu", **v).timestep == 0.004
    g = config.from_preset("gpu")
    assert g.islands * 3 * g.slots * g.starts + g.confirm_starts == 16_136


def test_bench_es_smoke(tmp_path, cache_env):
    pytest.importorskip("evosax")
    out = _run("bench_es.py", tmp_path, cache_env)
    assert "final_loss_median" in out and "final_score_median" in out
    d = json.loads((tmp_path / "bench_es_smoke.json").read_text())
    assert d["benchmark"] == "bench_es" and d["complete"]
    assert d["versions"]["evosax"]
    rows = d["analytic"]["rows"]
    assert {(r["problem"], r["optimizer"]) for r in rows} == {
        (p, o) for p in ("sphere", "ellipsoid", "rosenbrock") for o in ("hand", "evosax")}
    for r in rows:
        # 4 iterations of pop 4 (+ the centre for the hand-written loop), 2 seeds
        assert r["evaluations"] == 4 * (5 if r["optimizer"] == "hand" else 4)
        assert r["seeds"] == 2 and math.isfinite(r["final_loss_median"])
        assert _positive(r["wall_s_median"])
    prow = d["physics"]["rows"]
    assert [r["optimizer"] for r in prow] == ["hand", "evosax"]
    assert all(math.isfinite(r["final_score_median"]) for r in prow)


@pytest.mark.slow
def test_gpu_session_packs_the_run_and_resumes_it(tmp_path, cache_env):
    """benchmarks/gpu_session.sh on a CPU (no bench, a tiny-preset cmujoco run):
    the run folder comes back as one file, OUT/gpu_run.tgz, with the newest checkpoint
    only, and OUT holds no more files than the device returns (8, 2 folders down); the
    packed run, unpacked elsewhere, is resumed by a second call, which skips the bench."""
    import tarfile

    # the tiny preset's programs (the last --preset wins), compiled by the engine tests too
    flags = ("--preset tiny --backend cmujoco --generations 4 --episode-s 0.3 "
             "--checkpoint-every 1 --keep-checkpoints 3 --speed-trials 1")
    path = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])

    def session(out, run):
        env = dict(cache_env, PATH=path, BENCH_POPS="0", PACK_EVERY="1", EVO_FLAGS=flags,
                   GPU_RUN_DIR=str(run), JAX_PLATFORMS="cpu")
        # budget 0.001 min: each call stops after one generation
        proc = subprocess.run(["bash", str(BENCH / "gpu_session.sh"), str(out), "0.001"],
                              cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
        files = [p for p in out.rglob("*") if p.is_file()]
        assert len(files) <= 8 and all(len(p.relative_to(out).parts) <= 3 for p in files)
        assert not list(out.glob("*.part*"))
        with tarfile.open(out / "gpu_run.tgz") as tar:
            names = tar.getnames()
            steps = {n.split("/")[2] for n in names if n.startswith("gpu_run/checkpoints/")
                     and len(n.split("/")) > 3}
            tar.extractall(out.parent / f"{out.name}_unpacked", filter="data")
        return (out / "gpu.csv").read_text(), names, steps

    out1, run1 = tmp_path / "out1", tmp_path / "first" / "gpu_run"
    log1, names1, steps1 = session(out1, run1)
    assert "resuming" not in log1 and "gpu_run/best.json" in names1
    assert "1 generations counted" in log1          # benchmarks/run_throughput.py ran
    assert "gpu_run/log.jsonl" in names1 and steps1 == {"1"}
    assert sorted(os.listdir(run1 / "checkpoints")) == ["1"]
    run2 = tmp_path / "out1_unpacked" / "gpu_run"   # what the next call carries
    log2, _, steps2 = session(tmp_path / "out2", run2)
    assert "resuming" in log2 and steps2 == {"2"}
    rows = [json.loads(x) for x in (run2 / "log.jsonl").read_text().splitlines()]
    assert [r["generation"] for r in rows] == [0, 1]


def test_run_throughput_counts_live_rows_without_compile_generations(tmp_path, capsys):
    """benchmarks/run_throughput.py: live rows x episode over the generations' device
    time, the compiling generations (over 3 x the median time) left out, against the
    bench row of the same batch and physics step; hand-computed, then the CLI on the
    committed 24-island C MuJoCo forecast run (no compilation there, but generations 18-19
    ran 3-4 x slower beside the test suite: the same rule leaves them out)."""
    import shutil
    sys.path.insert(0, str(BENCH))
    try:
        import run_throughput as rt
    finally:
        sys.path.remove(str(BENCH))
    rows = [{"generation": g, "rollout_rows": 1000 + g, "sim_seconds": 2.0} for g in range(6)]
    rows[0]["sim_seconds"] = rows[3]["sim_seconds"] = 90.0   # first call, resumed call
    r = rt.run_throughput(rows, 4.0, 2000)
    assert r["compile_generations"] == [0, 3] and r["counted"] == 4
    assert math.isclose(r["live_robot_s_per_s"], (1001 + 1002 + 1004 + 1005) * 4.0 / 8.0)
    assert math.isclose(r["static_robot_s_per_s"], 4 * 2000 * 4.0 / 8.0)
    assert math.isclose(r["live_share"], 4012 / 8000)

    src = BENCH / "results" / "gpu_forecast"
    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(src / "gpu24_nodr_s0.config.yaml", run / "config.yaml")
    shutil.copy(src / "gpu24_nodr_s0.log.jsonl", run / "log.jsonl")
    log = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()]
    log = log[:18]
    live = sum(x["rollout_rows"] for x in log) * 4.0 / sum(x["sim_seconds"] for x in log)
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps({"device": {"device_kind": "test card"}, "rows": [
        {"pop": 16136, "robot_s_per_s": 2 * live, "randomization": "obstacle",
         "timestep": 0.002},
        {"pop": 16136, "robot_s_per_s": 4 * live, "timestep": 0.004},   # not the run's
        {"pop": 4096, "robot_s_per_s": 1.0}]}))
    assert rt.main([str(run), str(bench)]) == 0
    out = capsys.readouterr().out
    assert "18 of 20 generations counted (compiled: [18, 19])" in out
    assert f"live {live:.0f} robot-s/s" in out
    assert "test card, physics jax, randomization obstacle" in out and "live 0.500" in out
    assert out.count(" vs ") == 1                   # only the same batch and timestep
    assert "row at timestep 0.004 s left out (the run's: 0.002 s)" in out


def test_bench_timestep_is_the_speed_protocol_at_each_step(tmp_path, monkeypatch, capsys):
    """benchmarks/bench_timestep.py: its 2-ms row is the speed protocol as the project
    measures it (same trials, the run's seed as the main job takes it, the model as
    committed), its 4-ms row the same protocol on 2 substeps a tick; saved under
    BENCH_OUT."""
    sys.path.insert(0, str(BENCH))
    try:
        import bench_timestep as bt
    finally:
        sys.path.remove(str(BENCH))
    from neuroevo.simulation import evaluate
    monkeypatch.setenv("BENCH_OUT", str(tmp_path))
    ctrl = BENCH / "results" / "gpu_forecast" / "gpu2dt4_nodr_s5.json"    # run seed 5
    assert bt.main([str(ctrl), "--trials", "1", "--workers", "1",
                    "--timesteps", "0.002", "0.004"]) == 0
    rows = json.loads((tmp_path / "timestep_transfer.json").read_text())["rows"]
    ref = evaluate.speed_protocol(ctrl, trials=1, seed=5, workers=1)
    assert rows[0]["seed"] == 5
    committed = json.loads(ctrl.with_suffix(".speed.json").read_text())["speeds"][0]
    assert math.isclose(ref["mean_speed_cm_s"], committed, rel_tol=1e-12)
    assert [r["substeps"] for r in rows] == [4, 2]
    assert rows[0]["speed_cm_s"] == round(ref["mean_speed_cm_s"], 2)
    assert rows[0]["controller"] == "benchmarks/results/gpu_forecast/gpu2dt4_nodr_s5.json"
    assert rows[1]["speed_cm_s"] != rows[0]["speed_cm_s"] and rows[1]["trials"] == 1


def test_same_results_compares_bit_for_bit():
    """benchmarks/same_results.py's comparison: one ulp, a dtype, a key order or a NaN
    against a number is a difference; NaN against NaN is not."""
    import importlib.util
    import numpy as np
    spec = importlib.util.spec_from_file_location("same_results", BENCH / "same_results.py")
    sr = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sr)
    a = {"x": np.array([1.0, np.nan], np.float32), "n": 3, "s": [0.5, float("nan")]}
    assert sr.same(a, {"x": a["x"].copy(), "n": 3, "s": [0.5, float("nan")]})
    ulp = a["x"].copy()
    ulp[0] = np.nextafter(np.float32(1.0), np.float32(2.0))
    assert not sr.same(a, {**a, "x": ulp})
    assert not sr.same(a, {**a, "x": a["x"].astype(np.float64)})
    assert not sr.same(a, {"n": 3, "x": a["x"], "s": a["s"]})
    assert not sr.same(a, {**a, "s": [0.5, 0.0]})
    assert not sr.same(a, {**a, "n": 4})


@pytest.mark.slow
def test_bench_tuning_smoke(tmp_path, cache_env):
    """Two tuning variants from the committed evolved controller: each row comes from its
    own robustness report (the main job's), and the variants' settings reach the stage."""
    out = _run("bench_tuning.py", tmp_path, cache_env, "--variants", "main-job", "k1",
               "--runs-dir", str(tmp_path / "runs"))
    assert "worst_cm_s" in out
    d = json.loads((tmp_path / "bench_tuning_smoke.json").read_text())
    rows = {r["variant"]: r for r in d["results"]}
    assert set(rows) == {"main-job", "k1"}
    for name, r in rows.items():
        rob = json.loads((tmp_path / "runs" / name / "robustness.json").read_text())["final"]
        assert r["worst_cm_s"] == rob["summary"]["worst_speed_cm_s"]
        assert r["nominal_cm_s"] == rob["nominal"]["mean_speed_all_cm_s"]
        hist = json.loads((tmp_path / "runs" / name / "tune_history.json").read_text())
        assert hist["config"]["score_k"] == (1.0 if name == "k1" else 0.0)
        assert hist["config"]["episodes"] == 2
