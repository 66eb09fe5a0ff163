"""Host-side evaluation of exported controllers in C MuJoCo (not MJX).

Sections
--------
1. One run: :func:`run_controller` -> :class:`RunResult` (trunk trajectory, heading,
   fall flag; optionally sensor / ctrl / activation / foot-contact time series).
2. The SPEED PROTOCOL (the speed the project reports everywhere): :func:`speed_protocol`.
   It mirrors the paper's hardware test: flying start, time to cover one metre, 10 trials.

Both run the binding and runs of :mod:`neuroevo.simulation.episode` (:func:`bind_controller`
compiles the MJCF once and resolves all names -> :class:`SimBinding`; :class:`Trials`: P
runs in the C backend's worlds, the reset and one control tick, the latency, the world
contract's pose, fall and validity rules; see there).
``mj_model``: run on a modified compiled model (e.g. ``randomization.apply_mjmodel``)
instead of compiling the MJCF.

Everything is deterministic: no global state, randomness only from seeded numpy
Generators (trial ``i`` of a protocol with seed ``s`` uses ``SeedSequence(s).spawn``'s
child ``i``, independent of the number of trials and of threading).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from neuroevo.core.controller import Controller
from neuroevo.core.export import as_controller
from neuroevo.core.files import repo_relative
from neuroevo.simulation.envs import ers7
from neuroevo.simulation.episode import SimBinding, Trials, bind_controller, check_delay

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
    ep = Trials(b, ctrl, float(init_qpos_noise),
                [rng if rng is not None else np.random.default_rng(seed)],
                command_delay_ticks, sensor_delay_ticks)
    rec = [{"sensors": [], "contact": [], "ctrl": [], "activation": []}] if record else None
    poses = [ep.pose()]
    while ep.k[0] < n_ticks and not (stop_on_fall and poses[-1][5]):
        ep.tick(record=rec)
        if ep.diverged[0]:  # MuJoCo reset the state: drop this tick and stop
            if record:
                for v in rec[0].values():
                    v.pop()
            break
        poses.append(ep.pose())
    P = np.array(poses, np.float64)
    T = len(P) - 1
    fallen = P[:, 5].astype(bool)
    k_fall = int(np.argmax(fallen)) if fallen.any() else None
    res = RunResult(t=np.arange(T + 1) * b.control_dt, xy=P[:, :2].copy(),
                    height=P[:, 2].copy(), yaw=P[:, 3].copy(), up_z=P[:, 4].copy(),
                    fallen=fallen, fell=k_fall is not None, diverged=bool(ep.diverged[0]),
                    fall_time_s=None if k_fall is None else k_fall * b.control_dt,
                    control_dt=b.control_dt, n_substeps=b.n_substeps,
                    model_path=str(b.model_path))
    if record:
        rec = rec[0]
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


class _SpeedTrial:
    """The measurement of one trial of :func:`speed_protocol` (see there), fed its run's
    pose after every tick (:meth:`after_tick`) while :meth:`running`."""

    def __init__(self, index: int, pose0, hz, runup_s, distance_m, timeout_s,
                 heading_window_s):
        self.index, self.hz, self.distance_m = index, hz, distance_m
        self.n_runup = int(round(runup_s * hz))
        self.n_window = max(1, int(round(heading_window_s * hz)))
        self.n_max = self.n_runup + int(math.ceil(timeout_s * hz - 1e-9))
        x, y, _, yaw, _, self.fell = pose0
        self.xy = (x, y)
        self.yaws = [yaw]          # yaw samples of the heading window
        self.fall_time = 0.0 if self.fell else None
        self.p0 = self.h = None
        self.start_xy = (x, y)
        self.prev = None           # (progress, lateral) at the previous sample
        self.cross = None          # (time_s from end of run-up, lateral_m)
        self.max_prog = self.max_dist = 0.0
        self.heading = math.nan
        if self.n_runup == 0:
            self._start(x, y, yaw)

    def _start(self, x, y, heading):
        """The end of the run-up: position p0, heading h."""
        self.p0, self.heading = np.array([x, y]), heading
        self.h = np.array([math.cos(heading), math.sin(heading)])
        self.prev = (0.0, 0.0)

    def running(self, k: int) -> bool:
        return not self.fell and self.cross is None and k < self.n_max

    def after_tick(self, k: int, pose, diverged: bool):
        """Tick k's end: run-up heading samples, then progress and the crossing."""
        x, y, _, yaw, _, fallen = pose
        self.xy = (x, y)
        if fallen or diverged:
            self.fell, self.fall_time = True, k / self.hz
            return
        if k <= self.n_runup:
            if k > self.n_runup - self.n_window:
                self.yaws.append(yaw)
            if k == self.n_runup:
                self._start(x, y, _circular_mean(self.yaws[-self.n_window:]))
            return
        dp = np.array([x, y]) - self.p0
        prog = float(dp @ self.h)
        lat = float(self.h[0] * dp[1] - self.h[1] * dp[0])  # left of the heading: positive
        self.max_prog = max(self.max_prog, prog)
        self.max_dist = max(self.max_dist, float(np.hypot(dp[0], dp[1])))
        if prog >= self.distance_m:
            prev = self.prev
            f = (self.distance_m - prev[0]) / (prog - prev[0])  # linear in-tick interpolation
            t_cross = (k - self.n_runup - 1 + f) / self.hz
            self.cross = (t_cross, prev[1] + f * (lat - prev[1]))
        self.prev = (prog, lat)

    def result(self, k: int, diverged: bool) -> dict:
        """One row of :func:`speed_protocol`'s ``trials`` after ``k`` ticks."""
        x, y = self.xy
        start = np.array(self.start_xy)
        runup_disp = (float(np.hypot(*(self.p0 - start))) if self.p0 is not None
                      else float(np.hypot(x - start[0], y - start[1])))
        return _trial_record(self.index, k, diverged, self.hz, self.distance_m, self.fell,
                             self.fall_time, self.cross, self.max_prog, self.max_dist,
                             runup_disp, self.heading)


def _trial_record(index, k, diverged, hz, distance_m, fell, fall_time, cross, max_prog,
                  max_dist, runup_disp, heading) -> dict:
    """The result of one :class:`_SpeedTrial` (``cross``: (time_s, lateral_m) of the
    crossing, None if none), one row of :func:`speed_protocol`'s ``trials``."""
    success = cross is not None
    return {
        "index": index, "success": success, "fell": fell, "fall_time_s": fall_time,
        "diverged": bool(diverged),
        "timed_out": not success and not fell,
        "time_s": cross[0] if success else None,
        "speed_cm_s": 100.0 * distance_m / cross[0] if success else 0.0,
        "lateral_cm": 100.0 * cross[1] if success else None,
        "max_progress_m": max_prog,          # along the heading, after the run-up
        "max_distance_m": max_dist,          # Euclidean from p0 (diagnostic)
        "runup_displacement_m": runup_disp,
        "heading_rad": None if math.isnan(heading) else heading,
        "sim_time_s": int(k) / hz,
    }


def _speed_trials(b: SimBinding, ctrl: Controller, seqs, noise_rad, runup_s, distance_m,
                  timeout_s, heading_window_s, command_delay, sensor_delay,
                  workers: int) -> list:
    """Every trial of :func:`speed_protocol`, one run each of one :class:`Trials` (trial
    i's reset noise from ``default_rng(seqs[i])``), ticked together until each has
    crossed, fallen or timed out."""
    ep = Trials(b, ctrl, noise_rad, [np.random.default_rng(q) for q in seqs],
                command_delay, sensor_delay, nthread=workers)
    trials = [_SpeedTrial(i, ep.pose(i), ctrl.update_hz, runup_s, distance_m, timeout_s,
                          heading_window_s) for i in range(len(seqs))]
    run = [i for i, t in enumerate(trials) if t.running(0)]
    while run:
        ep.tick(run)
        for i in run:
            trials[i].after_tick(int(ep.k[i]), ep.pose(i), bool(ep.diverged[i]))
        run = [i for i in run if trials[i].running(int(ep.k[i]))]
    return [t.result(ep.k[i], ep.diverged[i]) for i, t in enumerate(trials)]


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

    The trials run together, one world each of one :class:`Trials` (one C call steps
    every running trial of a tick, on ``workers`` C threads); results do not depend on
    ``workers``.
    """
    ctrl = as_controller(ctrl_or_path)
    _check_settings(trials, runup_s, noise_rad, heading_window_s, distance_m, timeout_s)
    b = bind_controller(ctrl, model_path, mj_model)
    seqs = np.random.SeedSequence(int(seed)).spawn(int(trials))
    detail = _speed_trials(b, ctrl, seqs, noise_rad, runup_s, distance_m, timeout_s,
                           heading_window_s, check_delay(command_delay_ticks),
                           check_delay(sensor_delay_ticks), workers)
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
