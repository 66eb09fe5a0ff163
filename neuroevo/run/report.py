"""End of a run: export the best controller, measure it, draw the run's figures."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from neuroevo.analysis import plots
from neuroevo.core import cpp, export
from neuroevo.run.config import load_config, run_command
from neuroevo.core.files import REPO_ROOT, atomic_write_text, repo_relative
from neuroevo.simulation import backends, evaluate, randomization
from neuroevo.simulation.envs import ers7


def _shown(p, run_dir) -> str:
    """A path as written into the summary: repo-relative inside the repository, else
    relative to the run folder (no machine's absolute paths in results)."""
    r, run_dir = Path(p).resolve(), Path(run_dir).resolve()
    if not r.is_relative_to(REPO_ROOT) and r.is_relative_to(run_dir):
        return r.relative_to(run_dir).as_posix()
    return repo_relative(Path(p))


def controller_figures(ctrl_path, out_dir, seconds=4.0, prefix="") -> dict:
    """Connector signals (Fig. 2 bottom), RF M1 vs S1 (Fig. 3), gait diagram; C MuJoCo."""
    ctrl = export.load_controller(ctrl_path)
    with plots.labelled(f"controller {Path(ctrl_path).name}"):
        return _controller_figures(ctrl, ctrl_path, out_dir, seconds, prefix)


def _controller_figures(ctrl, ctrl_path, out_dir, seconds, prefix) -> dict:
    rec = evaluate.run_controller(ctrl, seconds=seconds, record=True)
    t = rec.t[:-1]
    legs = ("RH", "RF", "LH", "LF")
    conn = [list(ctrl.names).index(f"{leg}_C") for leg in legs]
    out = Path(out_dir)
    j = ers7.JOINT_NAMES.index("RF_j1")
    files = {
        f"{prefix}connectors": plots.connector_signals(
            t, np.tanh(rec.activation[:, conn]),
            [f"C{k + 1} ({leg})" for k, leg in enumerate(legs)], out / f"{prefix}connectors.png"),
        f"{prefix}m1_s1": plots.setpoint_vs_sensor(t, rec.ctrl[:, j], rec.sensors[:, j],
                                                   out / f"{prefix}rf_m1_s1.png"),
        f"{prefix}gait": plots.gait_diagram(t, rec.contact, ers7.LEGS, out / f"{prefix}gait.png")}
    return {k: str(v) for k, v in files.items()}


#: summary entry (after a prefix "evolved_", "tuned_" or none: the final controller) ->
#: the speed protocol's key
_SPEED_FIELDS = {"speed_mean_cm_s": "mean_speed_cm_s", "speed_top_cm_s": "top_speed_cm_s",
                 "speed_successes": "n_success", "speed_falls": "falls",
                 "lateral_drift_cm_per_m": "lateral_drift_cm_per_m"}


def _speed_fields(sp, prefix="") -> dict:
    return {prefix + k: sp[v] for k, v in _SPEED_FIELDS.items()}


def _speed(path, cfg, run_dir, name, log):
    log(f"measuring {_shown(path, run_dir)} by the C MuJoCo speed protocol "
        f"({cfg.speed_trials} trials)...")
    sp = evaluate.speed_protocol(path, trials=cfg.speed_trials, seed=cfg.seed)
    atomic_write_text(Path(run_dir) / f"{name}.json",
                      json.dumps(sp, indent=2, default=float))
    log(evaluate.format_speed_table(sp))
    return sp


def robustness_reports(cfg, paths: dict, run_dir, log=print) -> dict:
    """The robustness report (:func:`neuroevo.analysis.robustness`: every single change,
    the delays, ``cfg.robustness_random`` random models; ``cfg.robustness_trials``
    trials a row, no frequency sweep) of each controller of ``paths``
    (``{"evolved": best.json, "final": tuned.json}``), printed and saved as
    ``robustness.json`` beside the run; returns the summary's entries: per controller
    (prefix ``evolved_`` or none for the final one) the worst row, its speed, the
    smallest share of the nominal speed kept and whether every row holds its floor."""
    from neuroevo import analysis

    if cfg.robustness_trials <= 0:
        return {}
    log = log or (lambda *a, **k: None)
    reports, out = {}, {}
    for name, path in paths.items():
        log(f"robustness report of {_shown(path, run_dir)} ({cfg.robustness_trials} trials a "
            f"row, {cfg.robustness_random} random models)...")
        res = analysis.robustness(path, trials=cfg.robustness_trials,
                                  n_random=cfg.robustness_random, seed=cfg.seed, freqs=[],
                                  log=None)
        res["controller"]["source"] = _shown(path, run_dir)
        log(analysis.format_robustness(res))
        reports[name] = res
        sm = res["summary"]
        pre = "evolved_" if name == "evolved" else ""
        out |= {pre + "worst_case_cm_s": sm["worst_speed_cm_s"],
                pre + "worst_case_row": sm["worst_row"], pre + "min_kept": sm["min_kept"],
                pre + "min_kept_row": sm["min_kept_row"],
                pre + "robustness_all_ok": sm["all_ok"]}
    if "final" not in paths and "evolved" in paths:       # no tuning stage: final = evolved
        out |= {k[len("evolved_"):]: v for k, v in out.items() if k.startswith("evolved_")}
    atomic_write_text(Path(run_dir) / "robustness.json", json.dumps(reports, indent=1))
    return out


def tune_best(cfg, evolved_path, run_dir, log=print) -> Path:
    """The tuning stage: OpenAI-ES + optax.adam over the evolved controller's continuous
    parameters (CPG frequency, posture, drive weights, feedback), on the flat scene."""
    from neuroevo.analysis import tune

    from tqdm.auto import tqdm

    bar = tqdm(total=cfg.tune_iterations, unit="it", desc="tuning", dynamic_ncols=True,
               disable=not cfg.progress)

    def cb(row):
        bar.update(1)
        bar.set_postfix(score=f"{row['center_score']:.1f}")

    tuned, history = tune.tune(evolved_path, iterations=cfg.tune_iterations, pop_size=cfg.tune_pop,
                               sigma=cfg.tune_sigma, lr=cfg.tune_lr, seed=cfg.seed,
                               backend=backends.resolve_backend(cfg.backend),
                               episode_s=cfg.tune_episode_s, callback=cb,
                               episodes=cfg.tune_episodes,
                               dr_nominal=cfg.tune_dr_nominal and cfg.dr,
                               score_k=cfg.tune_score_k, select=cfg.tune_select,
                               validate_robots=cfg.tune_validate_robots,
                               validate_every=cfg.tune_validate_every,
                               # the run's latency / domain randomisation (--dr, --latency)
                               # applies to the tuning stage too; None = the nominal robot
                               randomization=randomization.from_config(cfg),
                               physics=cfg.physics)
    bar.close()
    tuned["metadata"]["tuned"]["command"] = run_command(cfg)  # the stage's own command
    path = export.save_controller(tuned, Path(run_dir) / "tuned.json")
    cpp.save_cpp(export.load_controller(path), Path(run_dir) / "tuned.cpp")
    atomic_write_text(Path(run_dir) / "tune_history.json",
                      json.dumps(history, indent=1, default=float))
    return path


#: Videos of the main job: at most this many seconds (no longer than the episode), 640x480.
VIDEO_SECONDS, VIDEO_SIZE = 6.0, (640, 480)


def render_videos(run_dir, names, seconds=VIDEO_SECONDS, log=print) -> dict:
    """``<name>.mp4`` of each ``<name>.json`` in ``run_dir`` (``neuroevo.analysis.render``, one
    child process; see there). Never raises: when rendering is not available here, one
    line says so. Returns ``{"<name>_video": path}`` of the videos written."""
    from neuroevo.analysis import render

    run_dir = Path(run_dir)
    jobs = [(run_dir / f"{n}.json", run_dir / f"{n}.mp4") for n in names]
    try:
        res = render.render_videos_subprocess(jobs, seconds=seconds, width=VIDEO_SIZE[0],
                                              height=VIDEO_SIZE[1])
    except Exception as e:  # noqa: BLE001 (a video must never fail the run)
        res = [(False, f"{type(e).__name__}: {e}")] * len(jobs)
    files = {f"{n}_video": _shown(mp4, run_dir)
             for n, (_, mp4), (ok, _) in zip(names, jobs, res) if ok}
    if files:
        log(f"videos: {', '.join(Path(p).name for p in files.values())} ({seconds:g} s each, "
            f"longer ones: experiments/replay.py)")
    failed = [(n, msg) for n, (ok, msg) in zip(names, res) if not ok]
    if failed:
        log(f"no video of {', '.join(n + '.json' for n, _ in failed)}: {failed[0][1]}")
    return files


def finish_run(cfg, run_dir, log=print) -> dict:
    """Speed protocol, tuning stage and figures of a finished run (after ``engine.run``
    wrote its ``best.json``); returns the summary's entries.

    ``best.json`` is the evolved controller (the paper's 39.56 cm/s stage); with
    ``tune_iterations > 0`` also ``tuned.json`` (the paper's hand-tuned stage, by machine).
    """
    run_dir = Path(run_dir)
    with plots.labelled(f"run {repo_relative(run_dir)}, seed {cfg.seed}"):
        return _finish_run(cfg, run_dir, log)


def _finish_run(cfg, run_dir: Path, log) -> dict:
    path = run_dir / "best.json"
    rows = [json.loads(x) for x in (run_dir / "log.jsonl").read_text().splitlines() if x.strip()]
    meta = json.loads(path.read_text()).get("metadata", {})
    exported = (meta["generation"], meta["fitness"]) if "fitness" in meta else None
    files = {"controller": str(path), "cpp": str(path.with_suffix(".cpp")),
             "fitness_plot": str(plots.fitness_curve(rows, run_dir / "plots" / "fitness.png",
                                                     exported, title="evolution of best.json"))}
    files |= controller_figures(path, run_dir / "plots")
    videos = ["best"]
    sp = _speed(path, cfg, run_dir, "speed", log)
    out = _speed_fields(sp, "evolved_")
    final = path
    if cfg.tune_iterations > 0:
        log(f"tuning stage: {cfg.tune_iterations} ES iterations x {cfg.tune_pop} samples")
        tpath = tune_best(cfg, path, run_dir, log=log)
        tsp = _speed(tpath, cfg, run_dir, "tuned_speed", log)
        files |= {"tuned_controller": str(tpath), "tuned_cpp": str(tpath.with_suffix(".cpp")),
                  "tuning_plot": str(plots.tuning_history(
                      json.loads((run_dir / "tune_history.json").read_text()),
                      run_dir / "plots" / "tuning.png", title=path.name))}
        files |= controller_figures(tpath, run_dir / "plots", prefix="tuned_")
        videos.append("tuned")
        out |= _speed_fields(tsp, "tuned_")
        final = tpath
    rob = {"evolved": path} | ({"final": final} if final != path else {})
    out |= robustness_reports(cfg, rob, run_dir, log)
    if cfg.robustness_trials > 0:
        files["robustness"] = str(run_dir / "robustness.json")
    # best.mp4 / tuned.mp4: at most VIDEO_SECONDS, no longer than an evolution episode
    files |= render_videos(run_dir, videos, min(VIDEO_SECONDS, max(1.0, cfg.episode_s)), log)
    files = {k: _shown(v, run_dir) for k, v in files.items()}
    # (run_dir also overrides engine.run's summary entry: no absolute paths in results)
    # the final controller's speeds are the tuned_* (or, untuned, evolved_*) entries
    return out | {"run_dir": repo_relative(run_dir), "final_controller": _shown(final, run_dir),
                  "files": files}


def main_job(cfg, resume: bool = False, log=print) -> dict:
    """The main job of ``experiments/aibo_walk.py``: :func:`neuroevo.run.engine.run`
    (evolution, the kept best confirmed and exported), then :func:`finish_run`; the
    merged summary is written to ``summary.json`` and returned."""
    from neuroevo.run import engine

    summary = engine.run(cfg, resume=resume, log=log)
    if "stopped_at" in summary:
        return summary
    run_dir = Path(cfg.run_dir)       # its config.yaml is the resolved one (on resume too)
    finish = finish_run
    if cfg.task == "follow-ball":     # its own protocol (no speed protocol, no tuning)
        from neuroevo.analysis.ball_protocol import finish_ball_run as finish
    summary |= finish(load_config(run_dir / "config.yaml"), run_dir, log=log)
    atomic_write_text(run_dir / "summary.json", json.dumps(summary, indent=2))
    return summary


# ======================================================================================
# README.md's results section, generated from the committed result files
# ======================================================================================

README_BEGIN = "<!-- results:begin -->"
README_END = "<!-- results:end -->"


def _speed_of(ctrl_path: Path, root: Path):
    """(speed protocol summary, the file it came from) of a controller file, or None:
    ``X.speed.json`` (experiments/measure_speed.py), a run folder's ``speed.json`` /
    ``tuned_speed.json``, ``X.history.json``'s ``speed_after`` (experiments/tune.py)."""
    cands = [(ctrl_path.with_suffix(".speed.json"), None)]
    if ctrl_path.name in ("best.json", "tuned.json"):
        stem = "speed" if ctrl_path.name == "best.json" else "tuned_speed"
        cands.append((ctrl_path.with_name(f"{stem}.json"), None))
    cands.append((ctrl_path.with_suffix(".history.json"), "speed_after"))
    for p, key in cands:
        if p.is_file():
            d = json.loads(p.read_text())
            d = d.get(key) if key else d
            if isinstance(d, dict) and "mean_speed_cm_s" in d:
                return d, p.relative_to(root).as_posix()
    return None


def _worst_of(ctrl_path: Path, root: Path) -> str:
    """The "worst case" cell of a controller file: the lowest row of its robustness
    report (:func:`neuroevo.analysis.robustness`), from ``X.robustness.json``, a run
    folder's ``robustness.json`` (``evolved`` for best.json, ``final`` for tuned.json) or
    ``experiments/results/robustness/<X>.json`` or ``<folder>_<X>.json``
    (experiments/analyze.py) of that file;
    "—" if there is none."""
    from neuroevo.analysis.model_changes import worst_case

    rel = ctrl_path.relative_to(root).as_posix()
    cands = [(ctrl_path.with_suffix(".robustness.json"), None)]
    if ctrl_path.name in ("best.json", "tuned.json"):
        cands.append((ctrl_path.with_name("robustness.json"),
                      "evolved" if ctrl_path.name == "best.json" else "final"))
    rob = root / "experiments" / "results" / "robustness"
    cands += [(rob / ctrl_path.name, None),
              (rob / f"{ctrl_path.parent.name}_{ctrl_path.name}", None)]
    for p, key in cands:
        if not p.is_file():
            continue
        d = json.loads(p.read_text())
        d = d.get(key) if key else d
        if not isinstance(d, dict) or "nominal" not in d:
            continue
        src = (d.get("controller") or {}).get("source")
        if p.parent.name == "robustness" and src != rel:
            continue
        sm = d.get("summary") or worst_case(d["nominal"], d["grid"], d.get("random") or [])
        return (f"{sm['worst_speed_cm_s']:.2f} ({_cell(sm['worst_row'])}; "
                f"{d.get('trials', '?')} trials a row)")
    return "—"


def _result_files(root: Path) -> list[Path]:
    """Controller files of experiments/results/: the top-level ``*.json`` first (sorted),
    then each run folder's ``best.json`` and ``tuned.json``; listed if they have a speed
    measurement, or (top-level ``ers7_*.json``, the contract's result names) even without
    one. Stage files (experiments/results/stages/) are not listed."""
    res = root / "experiments" / "results"
    top = sorted(res.glob("*.json"))
    runs = sorted(p for d in sorted(res.iterdir()) if d.is_dir() and d.name != "stages"
                  for p in (d / "best.json", d / "tuned.json") if p.is_file())
    out = []
    for p in top + runs:
        if p.name.endswith((".speed.json", ".history.json")) or "_speed" in p.name:
            continue
        try:
            d = json.loads(p.read_text())
        except (OSError, ValueError):
            continue
        if d.get("format") == export.FORMAT and (
                _speed_of(p, root) is not None or
                (p.parent == res and p.name.startswith("ers7_"))):
            out.append(p)
    return out


def _cell(s) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


SHORT_COMMAND = 70   # characters of a command the results table shows


def _short_command(cmd: str) -> str:
    """``cmd`` cut after whole words at :data:`SHORT_COMMAND` characters, ``…`` marking
    the cut (the whole command stays in the controller file's metadata)."""
    if len(cmd) <= SHORT_COMMAND:
        return cmd
    out = ""
    for word in cmd.split():
        if out and len(out) + 1 + len(word) > SHORT_COMMAND:
            break
        out = f"{out} {word}" if out else word
    return out + " …"


def _machine(device, backend) -> str:
    """The machine of a result, short: its device string without the backend and jax
    parts and without parenthesised remarks, then the simulation backend in brackets; an
    accelerator named in the jax part ("jax 0.11 on gpu (NVIDIA H100)") is the machine."""
    accel = re.search(r"jax \S+ on (?:gpu|tpu|cuda|rocm) \(([^)]*)\)", str(device or ""))
    if accel:
        return f"{accel.group(1)} ({backend})" if backend else accel.group(1)
    text = re.sub(r"\s*\([^)]*\)", "", str(device or ""))
    parts = [s.strip() for s in text.split(";")]
    parts = [s for s in parts if s and not s.startswith(("backend ", "jax "))]
    name = ", ".join(parts) or "not recorded"
    return f"{name} ({backend})" if backend else name


def _network_key(p: Path) -> str:
    """A controller file's content without its metadata: files with equal keys are the
    same result."""
    d = json.loads(p.read_text())
    d.pop("metadata", None)
    return json.dumps(d, sort_keys=True)


def _ball_cells(path: Path, root: Path):
    """(speed cell, worst-case cell or None) of a follow-ball controller ``path``: links
    to its protocol file and the share of balls its protocol on randomised robots
    reached; None without a protocol file."""
    ball_file = path.with_name(path.stem + ".protocol.json")
    dr_file = path.with_name(path.stem + ".protocol_dr.json")
    if not ball_file.is_file():
        return None
    speed = f"follow-ball, see [`{ball_file.name}`]({ball_file.relative_to(root).as_posix()})"
    if not dr_file.is_file():
        return speed, None
    share = json.loads(dr_file.read_text())["share_reached"]
    return speed, (f"randomised robots: {100 * share:.0f} % of the balls reached, see "
                   f"[`{dr_file.name}`]({dr_file.relative_to(root).as_posix()})")


def readme_results(root=None) -> str:
    """The results section of README.md (between :data:`README_BEGIN` and
    :data:`README_END`, markers included), generated from the controller files in
    ``experiments/results/`` and their speed-protocol results; only files that exist are
    listed, so new results appear when ``experiments/make_report.py`` is rerun. One row
    per result: files holding the same network (metadata aside) share a row, which shows
    the first file's metadata and the first speed and robustness measurement among them."""
    root = Path(root) if root is not None else REPO_ROOT
    res_dir = (root / "experiments" / "results").as_posix() + "/"
    groups: dict[str, list[Path]] = {}
    for p in _result_files(root):
        groups.setdefault(_network_key(p), []).append(p)
    rows = []
    for files in groups.values():
        rels = [p.relative_to(root).as_posix() for p in files]
        link = " = ".join(f"[`{p.as_posix().removeprefix(res_dir)}`]({r})"
                          for p, r in zip(files, rels))
        meta = json.loads(files[0].read_text()).get("metadata") or {}
        tuned = meta.get("tuned") or {}
        sp = next((s[0] for s in (_speed_of(p, root) for p in files) if s), None)
        worst = next((w for w in (_worst_of(p, root) for p in files) if w != "—"),
                     "not measured")
        cmd = tuned.get("command") or meta.get("command")
        stages = len(meta.get("tuning_stages", [])) + (1 if tuned else 0)
        made = f"`{_cell(_short_command(cmd))}`" if cmd else "not recorded"
        if stages > 1:
            made += f" (tuning stage {stages} of {stages})"
        ball = _ball_cells(files[0], root) if sp is None else None
        if ball is not None:     # a follow-ball controller: its protocols
            speed, worst = ball[0], ball[1] or worst
        elif sp is None:
            speed = "not measured"
        else:
            speed = f"{sp['mean_speed_cm_s']:.2f} / {sp['top_speed_cm_s']:.2f}"
            if sp["n_success"] != sp["n_trials"]:
                speed += f" ({sp['n_success']}/{sp['n_trials']} trials, {sp['falls']} falls)"
        seed = tuned.get("seed", meta.get("seed"))
        version = next((v for v in ((m.get("tuned") or m).get("code_version") for m in (
            json.loads(p.read_text()).get("metadata") or {} for p in files)) if v), None)
        backend = tuned.get("backend") or meta.get("backend")
        physics = (tuned or meta).get("physics")      # a tuned result's own physics
        machine = _machine(tuned.get("device") or meta.get("device"),
                           f"{backend}, {physics}" if backend and physics else backend)
        rows.append([link, speed, worst, "n/a" if seed is None else str(seed),
                     _cell(machine), f"`{_cell(version)}`" if version else "not recorded", made])
    L = [README_BEGIN,
         "<!-- generated by experiments/make_report.py from the files in experiments/results/;"
         " do not edit by hand (tests/test_readme.py checks it) -->",
         "",
         "| result (in `experiments/results/`) | speed mean / top (cm/s) | worst case (cm/s) | "
         "seed | machine | code version | command |",
         "|---|---|---|---|---|---|---|"]
    L += ["| " + " | ".join(r) + " |" for r in rows] or ["| (no results yet) | | | | | | |"]
    L += ["", README_END]
    return "\n".join(L)


def update_readme(readme_path=None, root=None) -> bool:
    """Replace the results section of README.md by :func:`readme_results`; returns
    whether the file changed. Raises ValueError if the markers are missing."""
    root = Path(root) if root is not None else REPO_ROOT
    path = Path(readme_path) if readme_path is not None else root / "README.md"
    text = path.read_text()
    i, j = text.find(README_BEGIN), text.find(README_END)
    if i < 0 or j < i:
        raise ValueError(f"{path}: no results section ({README_BEGIN} ... {README_END})")
    new = text[:i] + readme_results(root) + text[j + len(README_END):]
    if new != text:
        atomic_write_text(path, new)
    return new != text
