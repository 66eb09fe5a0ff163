"""The evolution run: run folder, resume after a kill, corrupt checkpoints, run-time settings."""
import argparse
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from neuroevo.core import export
from neuroevo.run import config, config_flags
from neuroevo.run import engine, report

ROOT = Path(__file__).resolve().parents[1]


def tiny(run_dir, **kw):
    return config.from_preset("tiny", run_dir=str(run_dir), progress=False, backend="cmujoco", **kw)


def read_log(run_dir):
    return [json.loads(x) for x in (Path(run_dir) / "log.jsonl").read_text().splitlines()]


def strip_times(rows):
    return [{k: v for k, v in r.items() if k not in ("wall_seconds", "sim_seconds")} for r in rows]


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("full")
    cfg = tiny(d, generations=4, checkpoint_every=1)
    summary = report.main_job(cfg, log=lambda *a: None)
    return d, cfg, summary


def test_run_folder_contents(full_run):
    d, cfg, summary = full_run
    for name in ("config.yaml", "settings.yaml", "log.jsonl", "best.json", "best.cpp",
                 "summary.json", "speed.json", "tuned.json", "tuned.cpp", "tuned_speed.json",
                 "tune_history.json", "plots/fitness.png", "plots/connectors.png",
                 "plots/rf_m1_s1.png", "plots/gait.png", "plots/tuning.png"):
        assert (d / name).exists(), name
    # every figure says which run, seed and controller it shows (title and PNG metadata)
    from PIL import Image
    for name, what in (("fitness", ""), ("tuning", ""), ("gait", "controller best.json"),
                       ("tuned_gait", "controller tuned.json")):
        title = Image.open(d / "plots" / f"{name}.png").text.get("Title", "")
        assert f"seed {cfg.seed}" in title and Path(cfg.run_dir).name in title, (name, title)
        assert what in title, (name, title)
    assert summary["files"]["tuning_plot"].endswith("plots/tuning.png")
    assert config.load_config(d / "config.yaml") == cfg
    rows = read_log(d)
    assert [r["generation"] for r in rows] == [0, 1, 2, 3]
    assert all(np.isfinite(r["best_fitness"]) for r in rows)
    # the best-so-far column never decreases
    bsf = [r["best_so_far"] for r in rows]
    assert bsf == sorted(bsf)
    ctrl = export.load_controller(d / "best.json")
    assert ctrl.model == "models/ers7_scene.xml"
    assert ctrl.metadata["fitness"] == pytest.approx(summary["best_fitness"], rel=1e-6)
    steps = sorted(int(p.name) for p in (d / "checkpoints").iterdir() if p.name.isdigit())
    assert steps == [2, 3, 4]          # keep_checkpoints = 3
    assert summary["tuned_speed_successes"] >= 0 and "tuned_speed_mean_cm_s" in summary
    # one key per number: no untagged copy of the final controller's speeds, no engine name
    assert not {"speed_mean_cm_s", "speed_top_cm_s", "best_mjx_or_c_distance_m"} & set(summary)
    assert summary["final_controller"].endswith("tuned.json")
    assert "confirm" in summary["best_fitness_note"]
    assert summary["last_logged_best_so_far"] == pytest.approx(rows[-1]["best_so_far"])
    assert summary["best_replaced_at_finish"] == (summary["best_fitness"]
                                                  != summary["last_logged_best_so_far"])


def test_resume_after_stop_matches_uninterrupted(full_run, tmp_path):
    d_full, cfg_full, summary_full = full_run
    d = tmp_path / "resumed"
    cfg = tiny(d, generations=4, checkpoint_every=1)
    part = engine.run(cfg, stop_after=2, log=lambda *a: None)
    assert part["stopped_at"] == 2
    summary = report.main_job(cfg, resume=True, log=lambda *a: None)
    assert strip_times(read_log(d)) == strip_times(read_log(d_full))
    assert summary["best_fitness"] == summary_full["best_fitness"]
    a = json.loads((d / "best.json").read_text())
    b = json.loads((d_full / "best.json").read_text())
    assert a["neurons"] == b["neurons"] and a["synapses"] == b["synapses"]


def test_corrupt_latest_checkpoint_falls_back(full_run, tmp_path):
    d_full, _, _ = full_run
    d = tmp_path / "corrupt"
    cfg = tiny(d, generations=4, checkpoint_every=1)
    engine.run(cfg, stop_after=3, log=lambda *a: None)
    latest = d / "checkpoints" / "3"
    assert latest.exists()
    for p in (latest / "state").rglob("*"):
        if p.is_file():
            p.write_bytes(b"garbage")
    msgs = []
    engine.run(cfg, resume=True, finish=False, log=msgs.append)
    assert any("unreadable" in m and "step 3" in m for m in msgs), msgs
    assert any("continuing at generation 2" in m for m in msgs), msgs
    # generation 2 was recomputed from checkpoint 2: the result is still the uninterrupted one
    assert strip_times(read_log(d)) == strip_times(read_log(d_full))


def test_refuses_to_overwrite_a_run_without_resume(full_run):
    d, cfg, _ = full_run
    with pytest.raises(FileExistsError, match="--resume"):
        engine.run(cfg, finish=False, log=lambda *a: None)


def test_runtime_settings_applied_and_bad_values_rejected(tmp_path):
    d = tmp_path / "settings"
    d.mkdir()
    (d / "settings.yaml").write_text("alpha: 2.5\nfore.sigma_w: 0.3\n")
    msgs = []
    cfg = tiny(d, generations=2)
    engine.run(cfg, finish=False, stop_after=1, log=msgs.append)
    assert read_log(d)[0]["alpha"] == 2.5
    assert any("applied settings" in m for m in msgs)
    (d / "settings.yaml").write_text("alpha: -1\n")
    msgs.clear()
    engine.run(cfg, resume=True, finish=False, log=msgs.append)
    rows = read_log(d)
    assert rows[-1]["alpha"] == 2.5      # old value kept
    assert any("settings not applied" in m and "alpha" in m and "settings.yaml" in m for m in msgs), msgs


def test_settings_unknown_key_names_file_and_key(tmp_path):
    from neuroevo.evolution import settings

    p = tmp_path / "settings.yaml"
    p.write_text("hind.sigma_ww: 1\n")
    with pytest.raises(settings.SettingsError, match=r"settings.yaml.*sigma_ww"):
        settings.parse_settings(p, engine.POPULATIONS)
    p.write_text("fore.p_w: 1.5\n")
    with pytest.raises(settings.SettingsError, match=r"p_w"):
        settings.parse_settings(p, engine.POPULATIONS)


#: the module that defines each config section: the config module of the layer whose
#: modules read its settings
SECTION_OWNERS = {"run": "neuroevo.run.config", "task": "neuroevo.simulation.config",
                  "robustness": "neuroevo.simulation.config", "network": "neuroevo.core.config",
                  "evolution": "neuroevo.evolution.config", "tuning": "neuroevo.analysis.config",
                  "protocol": "neuroevo.run.config", "checkpoints": "neuroevo.run.config"}


def test_config_sections(tmp_path):
    """Each section is defined in its owning module and RunConfig is made of them; every
    field is in exactly one section; config.yaml is grouped; flat (older run folders) and
    grouped files load to the same config; a misplaced field is named."""
    import dataclasses

    import yaml

    assert {s.SECTION: s.__module__ for s in config.SECTIONS} == SECTION_OWNERS
    assert list(config.GROUPS) == list(SECTION_OWNERS)
    assert all(issubclass(config.RunConfig, s) for s in config.SECTIONS)
    for s in config.SECTIONS:
        assert config.GROUPS[s.SECTION] == tuple(f.name for f in dataclasses.fields(s))
        assert s().validate() == s()                     # a section checks its own fields
    names = [n for g in config.GROUPS.values() for n in g]
    assert names == [f.name for f in dataclasses.fields(config.RunConfig)]
    assert len(names) == len(set(names))
    cfg = config.from_preset("gpu", seed=3)
    p = tmp_path / "config.yaml"
    config.save_config(cfg, p)
    data = yaml.safe_load(p.read_text())
    assert list(data) == list(config.GROUPS)
    assert data["evolution"]["islands"] == 24 and data["run"]["seed"] == 3
    assert config.load_config(p) == cfg
    p.write_text(yaml.safe_dump(cfg.to_dict()))                 # flat, as before sections
    assert config.load_config(p) == cfg
    # a run folder from before obstacle_height_min ran with fixed 16 mm obstacles: its
    # config.yaml (resumed) keeps them, whatever today's default
    cpu = config.from_preset("cpu")
    assert cpu.obstacle_height_min == 0.0
    old = cpu.to_dict()
    del old["obstacle_height_min"]
    p.write_text(yaml.safe_dump(old))
    assert config.load_config(p) == config.from_preset("cpu", obstacle_height_min=1.0)
    data["tuning"]["islands"] = 2
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ValueError, match=r"config.yaml.*\['islands'\].*'tuning'"):
        config.load_config(p)
    parser = argparse.ArgumentParser()
    config_flags.add_arguments(parser)
    titles = [g.title for g in parser._action_groups]
    assert all(g in titles for g in config.GROUPS)


def test_timestep_config():
    """``timestep`` sets the evolution's physics step (the env both backends step, so
    8 ms / 4 ms = 2 substeps a tick), unset keeps the model's 2 ms; a step that does not
    divide the 8 ms tick is refused by name; a config.yaml from before the field loads
    unset (the model's step, as those runs had)."""
    exp = engine.Experiment(config.from_preset("tiny", backend="cmujoco", timestep=0.004))
    assert exp.env.mj_model.opt.timestep == 0.004 and exp.env.substeps == 2
    assert exp.rollout.substeps == 2
    exp = engine.Experiment(config.from_preset("tiny", backend="cmujoco"))
    assert exp.env.mj_model.opt.timestep == 0.002 and exp.env.substeps == 4
    with pytest.raises(ValueError, match=r"'timestep' = 0.003.*0.004"):
        config.from_preset("tiny", timestep=0.003)
    old = config.from_preset("tiny").to_dict()
    del old["timestep"]
    assert config.RunConfig(**old).validate() == config.from_preset("tiny")


def test_bad_config_is_reported():
    with pytest.raises(ValueError, match="episode_s"):
        config.from_preset("tiny", episode_s=-1)
    with pytest.raises(ValueError, match="preset"):
        config.from_preset("huge")


@pytest.mark.slow
def test_real_kill_and_resume(full_run, tmp_path, cache_env):
    """SIGKILL the CLI mid-run, resume it, and end with the uninterrupted result. Both
    processes share the session's compilation cache (the programs full_run compiled)."""
    d_full, _, summary_full = full_run
    d = tmp_path / "killed"
    args = [sys.executable, str(ROOT / "experiments" / "aibo_walk.py"), "--preset", "tiny",
            "--run-dir", str(d), "--no-progress", "--backend", "cmujoco", "--generations", "4",
            "--checkpoint-every", "1"]
    p = subprocess.Popen(args, cwd=ROOT, env=cache_env, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    t0 = time.time()
    while not (d / "checkpoints" / "2").exists() and time.time() - t0 < 300 and p.poll() is None:
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait()
    out = subprocess.run(args + ["--resume"], cwd=ROOT, env=cache_env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert strip_times(read_log(d)) == strip_times(read_log(d_full))


@pytest.mark.slow
def test_mjx_backend_through_the_sharded_path(tmp_path, monkeypatch):
    """The engine's MJX path (population sharded over the local devices, padded to a
    multiple of them) runs and gives finite results; the state goes into the generation
    program with the shardings it comes out with (jit specialises on them: otherwise
    generation 1 compiles the whole program a second time, ~70 s on an H100)."""
    import jax

    seen = []
    orig = engine.Experiment.generation

    def spy(self, state, gen):
        out = orig(self, state, gen)
        seen.append((state, out[0]))
        return out

    monkeypatch.setattr(engine.Experiment, "generation", spy)
    cfg = config.from_preset("tiny", run_dir=str(tmp_path / "mjx"), progress=False,
                             backend="mjx", generations=2, episode_s=0.4)
    summary = engine.run(cfg, finish=False, log=lambda *a: None)
    rows = read_log(tmp_path / "mjx")
    assert len(rows) == 2 and all(np.isfinite(r["best_fitness"]) for r in rows)
    assert summary["backend"] == "mjx"
    shardings = [[x.sharding for x in jax.tree.leaves(t)] for t in (*seen[0], seen[1][0])]
    assert shardings[0] == shardings[1] == shardings[2]


def test_fitness_plot_marks_the_exported_record(tmp_path, monkeypatch):
    """The last generation's candidate is confirmed after the last log row, so the
    exported record can be newer than the log's kept best: the fitness plot marks it
    (and only then), at its generation and F."""
    from neuroevo.analysis import plots
    figs = []
    monkeypatch.setattr(plots, "_save", lambda fig, path: figs.append(fig) or path)
    rows = [{"generation": g, "best_fitness": 10.0 * g, "mean_fitness": 5.0 * g,
             "best_spread": 1.0, "mean_spread": 1.0, "best_so_far": 40.0,
             "best_speed_cm_s": 20.0} for g in range(3)]
    plots.fitness_curve(rows, tmp_path / "a.png", final=(2, 55.5))
    plots.fitness_curve(rows, tmp_path / "b.png", final=(1, 40.0))

    def stars(fig):
        return [ln for ln in fig.axes[0].get_lines() if ln.get_marker() == "*"]
    (star,) = stars(figs[0])
    assert list(star.get_xdata()) == [2] and list(star.get_ydata()) == [55.5]
    assert "F 55.5, g 2" in star.get_label()
    assert stars(figs[1]) == []
    for fig in figs:
        plots.plt.close(fig)


def test_main_job_robustness_reports_plumbing(tmp_path, monkeypatch):
    """report.robustness_reports: one report per controller (trials and random models
    from the config, no frequency sweep), saved as robustness.json, worst cases in the
    summary entries (the final controller unprefixed; without tuning the evolved one is
    also the final one); robustness_trials = 0: no report."""
    import json
    from neuroevo import analysis
    from neuroevo.run import report
    calls = []

    def fake(path, trials, n_random, seed, freqs, log):
        calls.append((str(path), trials, n_random, freqs))
        nom = {"name": "nominal", "mean_speed_all_cm_s": 50.0, "falls": 0, "n_success": 1,
               "n_trials": 1}
        grid = [dict(nom, name="kp x0.5", mean_speed_all_cm_s=42.0 if "tuned" in str(path)
                     else 20.0)]
        return {"controller": {"source": str(path)}, "nominal": nom, "grid": grid,
                "random": [], "random_summary": {"n": 0, "mean_speed_cm_s": None,
                                                 "min_speed_cm_s": None, "falls": 0},
                "summary": analysis.worst_case(nom, grid, []), "trials": trials}

    monkeypatch.setattr(analysis, "robustness", fake)
    cfg = config.from_preset("tiny", robustness_trials=3, robustness_random=2)
    out = report.robustness_reports(cfg, {"evolved": tmp_path / "best.json",
                                          "final": tmp_path / "tuned.json"}, tmp_path, log=None)
    assert [c[1:] for c in calls] == [(3, 2, [])] * 2
    assert out["evolved_worst_case_cm_s"] == 20.0 and out["worst_case_cm_s"] == 42.0
    assert out["worst_case_row"] == "kp x0.5" and out["evolved_min_kept"] == 0.4
    assert out["robustness_all_ok"] and not out["evolved_robustness_all_ok"]
    saved = json.loads((tmp_path / "robustness.json").read_text())
    assert set(saved) == {"evolved", "final"} and saved["final"]["trials"] == 3
    out = report.robustness_reports(cfg, {"evolved": tmp_path / "best.json"}, tmp_path,
                                    log=None)
    assert out["worst_case_cm_s"] == out["evolved_worst_case_cm_s"] == 20.0
    assert report.robustness_reports(config.from_preset("tiny"), {}, tmp_path) == {}


@pytest.mark.slow
def test_mjx_rollout_capacity_keeps_the_run(tmp_path):
    """The tiny preset on MJX with the live rows in a batch of 60 % of the static rows
    (a second batch when more are live): the same log, generation for generation, as
    with every row simulated, up to float rounding (XLA's CPU math rounds a row's
    transcendental functions by its place in the vectorised batch: measured <= 1e-6
    relative in 3 generations); integers and the selection's counts equal."""
    logs = []
    for share in (1.0, 0.6):
        d = tmp_path / f"c{share}"
        cfg = config.from_preset("tiny", run_dir=str(d), progress=False, backend="mjx",
                                 generations=3, episode_s=0.4, rollout_capacity=share)
        engine.run(cfg, finish=False, log=lambda *a: None)
        logs.append(strip_times(read_log(d)))
    assert [sorted(r) for r in logs[0]] == [sorted(r) for r in logs[1]]
    for a, b in zip(*logs):
        for k, v in a.items():
            if isinstance(v, float) or (isinstance(v, list) and isinstance(v[0], float)):
                np.testing.assert_allclose(b[k], v, rtol=1e-5, atol=1e-7, err_msg=k)
            else:
                assert b[k] == v, k
    assert min(r["rollout_rows"] for r in logs[0]) < 0.6 * 2 * 3 * 6 * 2 + 2 \
        < max(r["rollout_rows"] for r in logs[0])


def test_evolution_starts_from_a_controller(tmp_path):
    """``init_controller``: every population starts from the file's modules (slot 0 the
    exact genome, its assembly the file's network), so the first generation of a run
    seeded with the committed gpu walker walks farther than one from the seed modules; a
    missing file is refused by name."""
    from neuroevo.simulation import decompose, modules

    walker = ROOT / "experiments/results/ers7_gpu.json"
    kw = dict(max_hidden=3, episode_s=2.0, timestep=0.004, **config.NOMINAL)  # the walker's
    base = engine.Experiment(tiny(tmp_path / "a", **kw))
    seeded = engine.Experiment(tiny(tmp_path / "b", init_controller=str(walker), **kw))
    s0, s1 = base.initial_state(), seeded.initial_state()
    split = decompose.module_genomes(walker, seeded.layout)
    for name in ("fore", "hind", "coord"):
        got = getattr(s1.evo.populations[name].genomes, "bias")[0, 0]   # island 0, slot 0
        np.testing.assert_array_equal(np.asarray(got), split[name].bias)
    _, m0 = base.generation(s0, 0)
    _, m1 = seeded.generation(s1, 0)
    assert m1["best_distance_m"] > max(0.5, 1.5 * m0["best_distance_m"])   # >= 25 cm/s
    with pytest.raises(ValueError, match="init_controller"):
        tiny(tmp_path / "c", init_controller=str(tmp_path / "missing.json"))
