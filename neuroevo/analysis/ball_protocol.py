"""The follow-ball protocol of a controller with tropism inputs (C MuJoCo, host).

:func:`ball_protocol` runs, on the flat ball scene (``models/ers7_ball.xml``), in one C
MuJoCo batch each (``backends.cmujoco.CMujocoRollout`` with a recording
:class:`neuroevo.simulation.ball.BallTask`, the training task's sensor and reach rule):

* **Bearings**: one ball at ``distance`` (1.5 m) from the trunk centre at each bearing
  of ``bearings_deg`` (default -90 .. 90 deg in 22.5 deg steps: 9) from the start
  heading, ``trials`` (5) perturbed starts each (joint angles ``U(-init_noise,
  init_noise)``, one PRNG key per trial from ``seed``), ``limit_s`` (10 s) each. Per
  bearing: the share reached (the nose within ``ball.REACH_RADIUS`` of the ball, before
  any fall) within the limit, the mean time to reach (of the reached), and the path
  ratio: the trunk's path length until reached over the straight distance from its
  start to where it was then (1: a straight line; the gait's sway adds a little).
* **Turning radius**: over the bearing trials' trunk paths (until reached or fallen),
  windows of ``turn_window_s`` (2 s, several strides, so the gait's sway averages out)
  every 0.2 s whose heading turns by at least 20 deg: radius = path length / |heading
  change|. Reported: the smallest and the median.
* **Straight-ahead speed**: the bearing-0 trials' progress toward the ball (initial
  minus final nose-ball distance) over the time until reached (or the limit), cm/s.
* **Moving ball**: the ball starts ``moving_radius`` (1 m) ahead and runs
  counter-clockwise at ``moving_speed`` (0.15 m/s) on the circle of that radius around
  the start, for ``moving_s`` (30 s), ``trials`` starts: the mean nose-ball distance
  over the run (and at its end).

:func:`top_view` draws the trajectories. :mod:`neuroevo.run.cli.ball_protocol` is the CLI.
"""
from __future__ import annotations

import math
from pathlib import Path

import jax
import numpy as np

from neuroevo.simulation import ball, tropism
from neuroevo.simulation.envs import ers7

__all__ = ["ball_protocol", "top_view", "TARGETS"]

#: The targets the protocol's figures are compared with (each: key, test, text).
TARGETS = {
    "min_share_reached": (lambda v: v >= 0.9, ">= 90 % of balls reached within 10 s at every bearing"),
    "straight_speed_cm_s": (lambda v: v >= 40.0, ">= 40 cm/s toward a ball straight ahead"),
    "min_turn_radius_m": (lambda v: v is not None and v <= 0.5, "turning radius <= 0.5 m"),
    "moving_mean_distance_m": (lambda v: v <= 0.5, "moving ball: mean distance <= 0.5 m over 30 s"),
}


def _run(genome, spec, env, task, n_ticks, keys, ranges=None):
    from neuroevo.core import network
    from neuroevo.simulation.backends.cmujoco import CMujocoRollout

    p = keys.shape[0]
    fn = CMujocoRollout(env, spec, n_ticks, task=task, common_random_numbers=False)
    res = fn(network.stack([genome] * p), keys, 0.0, ranges)
    return res, task.trace


def _first(mask):
    """Index of the first True along axis 0 of (T, P), -1 where none."""
    hit = mask.any(axis=0)
    return np.where(hit, mask.argmax(axis=0), -1)


def _path_len(xy):
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()) if len(xy) > 1 else 0.0


def _turn_radii(pose, window: int, step: int, min_turn=math.radians(20.0)):
    """Windowed radii (path length / |heading change|) of one trunk path (T, 3)."""
    out = []
    psi = np.unwrap(pose[:, 2])
    seg = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pose[:, :2], axis=0), axis=1))]
    for s in range(0, len(pose) - window, step):
        turn = abs(psi[s + window] - psi[s])
        if turn >= min_turn:
            out.append((seg[s + window] - seg[s]) / turn)
    return out


def ball_protocol(ctrl, *, bearings_deg=tuple(np.linspace(-90.0, 90.0, 9)), trials: int = 5,
                  distance: float = 1.5, limit_s: float = 10.0, moving_s: float = 30.0,
                  moving_speed: float = 0.15, moving_radius: float = 1.0, seed: int = 0,
                  scene: str = "ers7_ball.xml", init_noise: float = 0.02,
                  camera: tropism.CameraOptions = tropism.CameraOptions(),
                  turn_window_s: float = 2.0, keep_traces: bool = False,
                  randomization=None) -> dict:
    """The protocol's figures (module docstring) of a follow-ball controller (Controller,
    dict or path). ``keep_traces``: also return the recorded paths under ``"traces"``
    (numpy; for :func:`top_view`). ``randomization``: None (the nominal robot) or
    :class:`neuroevo.simulation.randomization.Ranges`: each trial runs its own robot and
    delays, drawn from its key (:func:`randomization.sample`)."""
    from neuroevo.core import export

    c = export.as_controller(ctrl)
    genome, spec = ball.controller_to_genome(c)
    env = ers7.ERS7Env(scene=scene, init_noise=init_noise)
    hz = ers7.CONTROL_HZ
    bearings = np.asarray(bearings_deg, np.float64)
    nb = len(bearings)
    start = np.asarray(env.home_qpos[:2], np.float64)
    keys = jax.random.split(jax.random.PRNGKey(seed), nb * trials + trials)
    r = _bearing_trials(genome, spec, env, bearings, trials, distance, start,
                        int(round(limit_s * hz)), np.asarray(keys[:nb * trials]), camera,
                        turn_window_s, randomization)
    per, reached, hit, radii = r["per"], r["reached"], r["hit"], r["radii"]
    mres, mtr = _moving_ball(genome, spec, env, start, moving_speed, moving_radius,
                             moving_s, camera, np.asarray(keys[nb * trials:]), randomization)
    reached_shares = [p["share_reached"] for p in per]
    out = {
        "controller": str(c.source), "scene": scene, "seed": seed, "trials": trials,
        "randomized": randomization is not None,
        "distance_m": distance, "limit_s": limit_s, "reach_m": ball.REACH_RADIUS,
        "camera": {k: float(v) for k, v in camera._asdict().items()},
        "bearings": per,
        "share_reached": float(np.mean(reached)),
        "min_share_reached": float(min(reached_shares)),
        "mean_time_s": float(np.mean((hit[reached] + 1) / hz)) if reached.any() else None,
        "path_ratio": (float(np.mean([p["path_ratio"] for p in per if p["path_ratio"]]))
                       if any(p["path_ratio"] for p in per) else None),
        "min_turn_radius_m": float(min(radii)) if radii else None,
        "median_turn_radius_m": float(np.median(radii)) if radii else None,
        "straight_speed_cm_s": float(np.mean(r["speeds"])) if r["speeds"] else None,
        "moving": {"speed_m_s": moving_speed, "radius_m": moving_radius, "seconds": moving_s,
                   "mean_distance_m": float(mtr.dist.mean()),
                   "final_distance_m": float(mtr.dist[-1].mean()),
                   "falls": int(np.asarray(mres.fallen).sum())},
        "moving_mean_distance_m": float(mtr.dist.mean()),
        "falls": int(r["fallen"].sum()),
    }
    out["targets"] = {k: {"target": text, "value": out[k],
                          "met": bool(out[k] is not None and test(out[k]))}
                      for k, (test, text) in TARGETS.items()}
    if keep_traces:
        out["traces"] = {"paths": r["paths"], "bearing_deg": np.repeat(bearings, trials),
                         "balls": r["balls"][:, 0], "moving_paths": mtr.pose[:, :, :2],
                         "moving_ball": mtr.ball[:, 0], "reached": reached}
    return out


def _bearing_trials(genome, spec, env, bearings, trials, distance, start, n, keys, camera,
                    turn_window_s, ranges=None) -> dict:
    """The bearing trials (module docstring; ``n`` ticks, one of ``keys`` each) and their
    figures: ``per`` (one row per bearing), ``radii`` (the turning radii), ``paths`` (the
    trunk paths until reached or fallen), ``speeds`` (straight ahead, cm/s), ``balls``
    (P, 1, 2) and, per trial, ``fallen``, ``hit`` (the tick that reached the ball, -1:
    none) and ``reached`` (before any fall)."""
    hz = ers7.CONTROL_HZ
    nb = len(bearings)
    b = np.radians(np.repeat(bearings, trials))
    balls = (start + distance * np.stack([np.cos(b), np.sin(b)], 1))[:, None, :]
    task = ball.BallTask(env.mj_model, balls=balls, record=True, camera=camera)
    res, tr = _run(genome, spec, env, task, n, keys, ranges)
    fallen = np.asarray(res.fallen)
    fell_at = np.where(fallen, np.asarray(res.ticks), n)
    hit = _first(tr.reached >= 1)
    reached = (hit >= 0) & (hit < fell_at)
    d_start = np.linalg.norm(balls[:, 0] - tr.nose[0], axis=1)  # after tick 1: ~ the start

    per, radii, paths = [], [], []
    for i in range(nb):
        rows = range(i * trials, (i + 1) * trials)
        times, ratios = [], []
        for r in rows:
            end = hit[r] + 1 if reached[r] else fell_at[r]
            paths.append(tr.pose[:end, r, :2])
            radii += _turn_radii(tr.pose[:end, r], int(turn_window_s * hz), int(0.2 * hz))
            if reached[r]:
                times.append((hit[r] + 1) / hz)
                xy = tr.pose[:end, r, :2]
                ratios.append(_path_len(xy) / np.linalg.norm(xy[-1] - start))
        per.append({"bearing_deg": float(bearings[i]),
                    "share_reached": float(np.mean(reached[list(rows)])),
                    "mean_time_s": float(np.mean(times)) if times else None,
                    "path_ratio": float(np.mean(ratios)) if ratios else None,
                    "falls": int(fallen[list(rows)].sum())})
    zero = [r for r in range(nb * trials) if abs(b[r]) < 1e-9]
    speeds = []
    for r in zero:
        end = hit[r] if reached[r] else fell_at[r] - 1
        speeds.append(100.0 * (d_start[r] - tr.dist[end, r]) / ((end + 1) / hz))
    return {"per": per, "radii": radii, "paths": paths, "speeds": speeds, "balls": balls,
            "fallen": fallen, "hit": hit, "reached": reached}


def _moving_ball(genome, spec, env, start, moving_speed, moving_radius, moving_s, camera,
                 keys, ranges=None):
    """The moving-ball runs (module docstring): their rollout result and trace."""
    hz = ers7.CONTROL_HZ
    w = moving_speed / moving_radius

    def path(t_s):
        return start + moving_radius * np.array([math.cos(w * t_s), math.sin(w * t_s)])

    mtask = ball.BallTask(env.mj_model, path=path, record=True, camera=camera)
    return _run(genome, spec, env, mtask, int(round(moving_s * hz)), keys, ranges)


def top_view(result: dict, path) -> Path:
    """Top view of ``ball_protocol(..., keep_traces=True)``'s trajectories: the trunk
    paths to the balls (one colour per bearing; a dot where reached), and the moving-ball
    runs with the ball's circle. Writes a PNG, returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = result["traces"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 6))
    cmap = plt.get_cmap("coolwarm")
    bmin, bmax = t["bearing_deg"].min(), t["bearing_deg"].max()
    for xy, bd, ball_xy, ok in zip(t["paths"], t["bearing_deg"], t["balls"], t["reached"]):
        col = cmap((bd - bmin) / max(bmax - bmin, 1e-9))
        a1.plot(xy[:, 0], xy[:, 1], color=col, lw=1)
        if ok and len(xy):
            a1.plot(*xy[-1], "o", color=col, ms=3)
    for ball_xy in np.unique(t["balls"], axis=0):
        a1.add_patch(plt.Circle(ball_xy, 0.04, color="orange"))
        a1.add_patch(plt.Circle(ball_xy, ball.REACH_RADIUS, fill=False, ls=":", color="orange"))
    a1.plot(0, 0, "k^")
    a1.set_title(f"balls at {result['distance_m']} m: {100 * result['share_reached']:.0f} % "
                 f"reached in {result['limit_s']:g} s")
    mv = result["moving"]
    for k in range(t["moving_paths"].shape[1]):
        a2.plot(t["moving_paths"][:, k, 0], t["moving_paths"][:, k, 1], lw=1)
    a2.plot(t["moving_ball"][:, 0], t["moving_ball"][:, 1], color="orange", lw=2, ls="--")
    a2.set_title(f"moving ball ({100 * mv['speed_m_s']:g} cm/s, {mv['seconds']:g} s): "
                 f"mean distance {mv['mean_distance_m']:.2f} m")
    for a in (a1, a2):
        a.set_aspect("equal")
        a.set_xlabel("x (m)")
        a.set_ylabel("y (m)")
        a.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def finish_ball_run(cfg, run_dir, log=print) -> dict:
    """The end of a ``--task follow-ball`` run (after ``engine.run`` wrote ``best.json``):
    the fitness curve, :func:`ball_protocol` of ``best.json`` (``best.protocol.json``)
    and its top view (``plots/top_view.png``); the walk's speed protocol and tuning stage
    do not apply. Returns the summary's entries."""
    import json

    from neuroevo.analysis import plots
    from neuroevo.core.files import atomic_write_text, jsonable, repo_relative

    run_dir = Path(run_dir)
    path = run_dir / "best.json"
    rows = [json.loads(x) for x in (run_dir / "log.jsonl").read_text().splitlines() if x.strip()]
    fit = plots.fitness_curve(rows, run_dir / "plots" / "fitness.png")
    log("follow-ball protocol of best.json (C MuJoCo)")
    res = ball_protocol(path, seed=cfg.seed, scene=cfg.eval_scene,
                        init_noise=cfg.init_noise, keep_traces=True)
    top = top_view(res, run_dir / "plots" / "top_view.png")
    res.pop("traces")
    res["controller"] = repo_relative(path)
    atomic_write_text(run_dir / "best.protocol.json", json.dumps(jsonable(res), indent=2))
    for t in res["targets"].values():
        log(f"  {t['target']}: {t['value']} ({'met' if t['met'] else 'NOT met'})")
    return {"run_dir": repo_relative(run_dir), "final_controller": "best.json",
            "ball_protocol": {k: res[k] for k in TARGETS},
            "files": {"controller": "best.json", "cpp": "best.cpp",
                      "protocol": "best.protocol.json", "fitness_plot": "plots/fitness.png",
                      "top_view": "plots/top_view.png"} if fit and top else {}}
