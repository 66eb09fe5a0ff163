"""Host-side evaluation of exported controllers in C MuJoCo (not MJX).

Sections
--------
1. One run: :func:`run_controller` -> :class:`RunResult` (trunk trajectory, heading,
   fall flag; optionally sensor / ctrl / activation / foot-contact time series).
2. The SPEED PROTOCOL (the speed the project reports everywhere): :func:`speed_protocol`.
   It mirrors the paper's hardware test: flying start, time to cover one metre, 10 trials.

Both run the binding and episode of :mod:`neuroevo.simulation.episode` (:func:`bind_controller`
compiles the MJCF once and resolves all names -> :class:`SimBinding`; ``Episode``: the
reset and one control tick, the latency, the fall criterion of training; see there).
``mj_model``: run on a modified compiled model (e.g. ``randomization.apply_mjmodel``)
instead of compiling the MJCF.

Everything is deterministic: no global state, randomness only from seeded numpy
Generators (trial ``i`` of a protocol with seed ``s`` uses ``SeedSequence(s).spawn``'s
child ``i``, independent of the number of trials and of threading).
"""
from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from neuroevo.core.controller import Controller
from neuroevo.core.export import as_controller
from neuroevo.core.files import repo_relative
from neuroevo.simulation.envs import ers7
from neuroevo.simulation.episode import Episode, SimBinding, bind_controller, check_delay

# ======================================================================================
# 1. One run
# ======================================================================================

@dataclass
class RunResult:
    """Trajectory of one run of ``T`` ticks.

    State arrays have ``T + 1`` samples at ``t = 0, dt, ..., T dt`` (sample 0: after
    reset and perturbation; sample k + 1: at the end of tick k). Recorded series
    (``record=True``) have ``T`` samples, one per tick k.
    """

    t: np.ndarray               # (T+1,) s
    xy: np.ndarray              # (T+1, 2) m, trunk origin in the world
    height: np.ndarray          # (T+1,) m, trunk origin z
    yaw: np.ndarray             # (T+1,) rad, heading of the trunk x axis, (-pi, pi]
    up_z: np.ndarray            # (T+1,) cos of the trunk tilt from vertical
    fallen: np.ndarray          # (T+1,) bool, ers7.fall_check at each sample
    fell: bool                  # any sample fallen
    diverged: bool              # the physics went unstable; the run stopped there
    fall_time_s: float | None   # time of the first fallen sample
    control_dt: float           # s
    n_substeps: int
    model_path: str
    sensors: np.ndarray | None = None     # (T, n_in) sensor values read by tick k
    ctrl: np.ndarray | None = None        # (T, n_out) set points written by tick k (rad)
    activation: np.ndarray | None = None  # (T, n) activations after tick k
    contact: np.ndarray | None = None     # (T, 4) bool, foot (LEGS order) touching the
    #                                       floor/obstacles at the last step of tick k


def run_controller(ctrl, model_path=None, seconds: float = 10.0,
                   init_qpos_noise: float = 0.0, seed: int = 0, record: bool = False,
                   stop_on_fall: bool = False, rng: np.random.Generator | None = None,
                   binding: SimBinding | None = None, command_delay_ticks: int = 0,
                   sensor_delay_ticks: int = 0, mj_model=None) -> RunResult:
    """Run a controller (Controller, dict or JSON path) in C MuJoCo for ``seconds``.

    Reset to keyframe ``home``; the actuated hinge joints get ``U(-init_qpos_noise,
    +init_qpos_noise)`` rad (clipped to their ranges; ``np.random.default_rng(seed)``
    unless ``rng`` is given); then ``round(seconds * update_hz)`` control ticks.
    ``stop_on_fall`` ends the run at the first fallen sample. ``binding``: a
    :func:`bind_controller` result to reuse (skips compiling the MJCF; ``model_path`` is
    then ignored). ``command_delay_ticks``, ``sensor_delay_ticks``, ``mj_model``: latency
    and a modified model (module docstring). See :class:`RunResult` for the outputs;
    ``ctrl`` records the network's set points (before the command delay).
    """
    ctrl = as_controller(ctrl)
    if not (seconds >= 0 and math.isfinite(seconds)):
        raise ValueError(f"seconds must be a finite number >= 0, got {seconds!r}")
    b = binding if binding is not None else bind_controller(ctrl, model_path, mj_model)
    n_ticks = int(round(seconds * ctrl.update_hz))
    ep = Episode(b, ctrl, float(init_qpos_noise),
                  rng if rng is not None else np.random.default_rng(seed),
                  command_delay_ticks, sensor_delay_ticks)
    rec = {"sensors": [], "contact": [], "ctrl": [], "activation": []} if record else None
    poses = [ep.pose()]
    while ep.k < n_ticks and not (stop_on_fall and poses[-1][5]):
        ep.tick(rec)
        if ep.diverged:  # MuJoCo reset the state: drop this tick and stop
            if record:
                for v in rec.values():
                    v.pop()
            break
        poses.append(ep.pose())
    P = np.array(poses, np.float64)
    T = len(P) - 1
    fallen = P[:, 5].astype(bool)
    k_fall = int(np.argmax(fallen)) if fallen.any() else None
    res = RunResult(t=np.arange(T + 1) * b.control_dt, xy=P[:, :2].copy(),
                    height=P[:, 2].copy(), yaw=P[:, 3].copy(), up_z=P[:, 4].copy(),
                    fallen=fallen, fell=k_fall is not None, diverged=ep.diverged,
                    fall_time_s=None if k_fall is None else k_fall * b.control_dt,
                    control_dt=b.control_dt, n_substeps=b.n_substeps,
                    model_path=str(b.model_path))
    if record:
        res.sensors = np.array(rec["sensors"], np.float64).reshape(T, len(b.sensor_adr))
        res.ctrl = np.array(rec["ctrl"], np.float64).reshape(T, len(b.actuator_id))
        res.activation = np.array(rec["activation"], np.float64).reshape(T, ctrl.n)
        res.contact = np.array(rec["contact"], bool).reshape(T, 4)
    return res


# ======================================================================================
# 2. Speed protocol
# ======================================================================================

def _circular_mean(angles) -> float:
    a = np.asarray(angles, np.float64)
    return float(math.atan2(np.sin(a).mean(), np.cos(a).mean()))


def _speed_trial(b: SimBinding, ctrl: Controller, index: int, seq: np.random.SeedSequence,
                 runup_s, distance_m, noise_rad, timeout_s, heading_window_s,
                 command_delay=0, sensor_delay=0) -> dict:
    """One trial of :func:`speed_protocol` (see there)."""
    rng = np.random.default_rng(seq)
    ep = Episode(b, ctrl, noise_rad, rng, command_delay, sensor_delay)
    hz = ctrl.update_hz
    n_runup = int(round(runup_s * hz))
    n_window = max(1, int(round(heading_window_s * hz)))
    n_max = n_runup + int(math.ceil(timeout_s * hz - 1e-9))
    x, y, _, yaw, _, fell = ep.pose()
    yaws = [yaw]          # yaw samples of the heading window
    fall_time = 0.0 if fell else None
    p0 = h = None
    start_xy = (x, y)
    prev = None           # (progress, lateral) at the previous sample
    cross = None          # (time_s from end of run-up, lateral_m)
    max_prog = max_dist = 0.0
    heading = math.nan
    if n_runup == 0:
        p0, heading = np.array([x, y]), yaw
        h = np.array([math.cos(yaw), math.sin(yaw)])
        prev = (0.0, 0.0)
    while not fell and cross is None and ep.k < n_max:
        ep.tick()
        x, y, _, yaw, _, fallen = ep.pose()
        if fallen or ep.diverged:
            fell, fall_time = True, ep.k / hz
            break
        if ep.k <= n_runup:
            if ep.k > n_runup - n_window:
                yaws.append(yaw)
            if ep.k == n_runup:
                p0 = np.array([x, y])
                heading = _circular_mean(yaws[-n_window:])
                h = np.array([math.cos(heading), math.sin(heading)])
                prev = (0.0, 0.0)
            continue
        dp = np.array([x, y]) - p0
        prog = float(dp @ h)
        lat = float(h[0] * dp[1] - h[1] * dp[0])  # left of the heading: positive
        max_prog = max(max_prog, prog)
        max_dist = max(max_dist, float(np.hypot(dp[0], dp[1])))
        if prog >= distance_m:
            f = (distance_m - prev[0]) / (prog - prev[0])  # linear in-tick interpolation
            t_cross = (ep.k - n_runup - 1 + f) / hz
            cross = (t_cross, prev[1] + f * (lat - prev[1]))
        prev = (prog, lat)
    runup_disp = (float(np.hypot(*(p0 - np.array(start_xy)))) if p0 is not None
                  else float(np.hypot(x - start_xy[0], y - start_xy[1])))
    return _trial_record(index, ep, hz, distance_m, fell, fall_time, cross, max_prog,
                         max_dist, runup_disp, heading)


def _trial_record(index, ep, hz, distance_m, fell, fall_time, cross, max_prog, max_dist,
                  runup_disp, heading) -> dict:
    """The result of one :func:`_speed_trial` (``cross``: (time_s, lateral_m) of the
    crossing, None if none), one row of :func:`speed_protocol`'s ``trials``."""
    success = cross is not None
    return {
        "index": index, "success": success, "fell": fell, "fall_time_s": fall_time,
        "diverged": ep.diverged,
        "timed_out": not success and not fell,
        "time_s": cross[0] if success else None,
        "speed_cm_s": 100.0 * distance_m / cross[0] if success else 0.0,
        "lateral_cm": 100.0 * cross[1] if success else None,
        "max_progress_m": max_prog,          # along the heading, after the run-up
        "max_distance_m": max_dist,          # Euclidean from p0 (diagnostic)
        "runup_displacement_m": runup_disp,
        "heading_rad": None if math.isnan(heading) else heading,
        "sim_time_s": ep.k / hz,
    }


def speed_protocol(ctrl_or_path, trials: int = 10, seed: int = 0, runup_s: float = 3.0,
                   distance_m: float = 1.0, noise_rad: float = 0.05,
                   timeout_s: float = 20.0, model_path=None, workers: int = 2,
                   heading_window_s: float = 1.0, command_delay_ticks: int = 0,
                   sensor_delay_ticks: int = 0, mj_model=None) -> dict:
    """The project's walking-speed measurement (paper: one metre from a flying start,
    10 runs, speed = mean of the runs), in C MuJoCo on the flat scene.

    Each trial: reset to ``home``; the 12 actuated joint angles get ``U(-noise_rad,
    noise_rad)`` (trial ``i``: ``default_rng(SeedSequence(seed).spawn(trials)[i])``);
    run-up of ``runup_s`` s; at its end take the position ``p0`` and the heading ``h``
    (circular mean of the trunk yaw over the last ``heading_window_s`` s of the run-up,
    which averages out the gait's rocking). Progress = ``(p - p0) . h`` (projection on
    the robot's own heading: walking backwards or sideways does not count); the trial
    succeeds when progress reaches ``distance_m`` within ``timeout_s`` s after the run-up
    (crossing time linearly interpolated inside the tick); a fall at any time
    (``ers7.fall_check``: trunk below ``ers7.MIN_HEIGHT``, tilted beyond
    ``ers7.MAX_TILT_DEG`` or trunk capsule on the ground; a physics divergence counts as
    a fall, flagged ``diverged``) or the timeout fails it.
    Lateral deviation = signed distance from the line ``p0 + s h`` at the crossing (left
    positive). With ``runup_s = 0`` the heading is the initial trunk yaw.

    Returns a JSON-ready dict:
      ``mean_speed_cm_s`` mean over successful trials (0.0 if none), ``std_speed_cm_s``,
      ``mean_speed_all_cm_s`` (failed trials count as 0), ``top_speed_cm_s``,
      ``speeds`` (per trial, cm/s, 0.0 for failed trials), ``n_success``, ``falls``,
      ``timeouts``, ``lateral_drift_cm_per_m`` (mean |lateral deviation| / distance over
      successful trials, None if none), ``trials`` (per-trial detail), ``protocol``
      (the settings used) and ``controller`` (source, model, metadata).

    ``command_delay_ticks``, ``sensor_delay_ticks`` (latency, 8 ms ticks) and ``mj_model``
    (a modified compiled model, e.g. ``randomization.apply_mjmodel``'s): see the module
    docstring of :mod:`neuroevo.simulation.episode`; the defaults are the nominal protocol.

    ``workers`` threads run trials in parallel (MuJoCo releases the GIL in ``mj_step``);
    results do not depend on it.
    """
    ctrl = as_controller(ctrl_or_path)
    _check_settings(trials, runup_s, noise_rad, heading_window_s, distance_m, timeout_s)
    b = bind_controller(ctrl, model_path, mj_model)
    seqs = np.random.SeedSequence(int(seed)).spawn(int(trials))
    args = (runup_s, distance_m, noise_rad, timeout_s, heading_window_s,
            check_delay(command_delay_ticks), check_delay(sensor_delay_ticks))

    def one(i):
        return _speed_trial(b, ctrl, i, seqs[i], *args)

    detail = _run_trials(one, trials, workers)
    settings = {"trials": int(trials), "seed": int(seed), "runup_s": runup_s,
                "distance_m": distance_m, "noise_rad": noise_rad,
                "timeout_s": timeout_s, "heading_window_s": heading_window_s}
    return {
        **_trial_stats(detail, distance_m),
        "trials": detail,
        **_settings_record(ctrl, b, settings, command_delay_ticks, sensor_delay_ticks,
                           mj_model),
    }


def _check_settings(trials, runup_s, noise_rad, heading_window_s, distance_m, timeout_s):
    """ValueError unless :func:`speed_protocol`'s settings are in range."""
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials!r}")
    for name, v in (("runup_s", runup_s), ("noise_rad", noise_rad),
                    ("heading_window_s", heading_window_s)):
        if not (v >= 0 and math.isfinite(v)):
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    for name, v in (("distance_m", distance_m), ("timeout_s", timeout_s)):
        if not (v > 0 and math.isfinite(v)):
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")


def _run_trials(one, trials: int, workers: int) -> list:
    """``one(i)`` of every trial ``i``, in trial order, on up to ``workers`` threads."""
    n_workers = max(1, min(int(workers), int(trials), os.cpu_count() or 1))
    if n_workers == 1:
        return [one(i) for i in range(trials)]
    with ThreadPoolExecutor(n_workers) as ex:
        return list(ex.map(one, range(trials)))


def _settings_record(ctrl, b, settings: dict, command_delay_ticks, sensor_delay_ticks,
                     mj_model) -> dict:
    """The ``protocol`` (``settings`` first, then the model, the fall criterion and the
    latency) and ``controller`` entries of :func:`speed_protocol`'s result."""
    return {
        "protocol": {**settings,
                     "progress": "projection on the run-up heading",
                     "model": repo_relative(b.model_path), "update_hz": ctrl.update_hz,
                     "n_substeps": b.n_substeps, "timestep_s": float(b.model.opt.timestep),
                     "fall_height_m": ers7.MIN_HEIGHT,
                     "fall_tilt_deg": ers7.MAX_TILT_DEG,
                     "command_delay_ticks": int(command_delay_ticks),
                     "sensor_delay_ticks": int(sensor_delay_ticks),
                     "modified_model": mj_model is not None},
        "controller": {"source": repo_relative(ctrl.source), "model": ctrl.model,
                       "n_neurons": ctrl.n, "n_synapses": ctrl.n_synapses,
                       "metadata": ctrl.metadata},
    }


def _trial_stats(detail: list, distance_m: float) -> dict:
    """The summary figures of :func:`speed_protocol`'s per-trial ``detail`` (see there)."""
    ok = [t for t in detail if t["success"]]
    v_ok = np.array([t["speed_cm_s"] for t in ok])
    speeds = [t["speed_cm_s"] for t in detail]
    return {
        "mean_speed_cm_s": float(v_ok.mean()) if len(ok) else 0.0,
        "std_speed_cm_s": float(v_ok.std()) if len(ok) else 0.0,
        "mean_speed_all_cm_s": float(np.mean(speeds)),
        "top_speed_cm_s": float(v_ok.max()) if len(ok) else 0.0,
        "speeds": speeds,
        "n_success": len(ok),
        "n_trials": len(detail),
        "falls": int(sum(t["fell"] for t in detail)),
        "timeouts": int(sum(t["timed_out"] for t in detail)),
        "lateral_drift_cm_per_m": (float(np.mean([abs(t["lateral_cm"]) for t in ok])
                                         / distance_m) if ok else None),
    }


def format_speed_table(result: dict) -> str:
    """A small human-readable table of a :func:`speed_protocol` result."""
    lines = [f"{'trial':>5} {'ok':>3} {'fell':>4} {'time s':>7} {'speed cm/s':>10} "
             f"{'lateral cm':>10} {'max prog m':>10}"]
    for t in result["trials"]:
        lines.append(
            f"{t['index']:5d} {'y' if t['success'] else 'n':>3} "
            f"{'y' if t['fell'] else 'n':>4} "
            f"{t['time_s'] if t['time_s'] is not None else float('nan'):7.2f} "
            f"{t['speed_cm_s']:10.2f} "
            f"{t['lateral_cm'] if t['lateral_cm'] is not None else float('nan'):10.2f} "
            f"{t['max_progress_m']:10.3f}")
    drift = result["lateral_drift_cm_per_m"]
    lines.append(
        f"mean {result['mean_speed_cm_s']:.2f} cm/s over {result['n_success']}/"
        f"{result['n_trials']} successful trials (all trials: "
        f"{result['mean_speed_all_cm_s']:.2f}), top {result['top_speed_cm_s']:.2f} cm/s, "
        f"falls {result['falls']}, timeouts {result['timeouts']}, lateral drift "
        f"{'n/a' if drift is None else f'{drift:.2f}'} cm/m")
    return "\n".join(lines)
