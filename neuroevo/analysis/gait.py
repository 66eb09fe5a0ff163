"""Gait measures of the analysis, from recorded runs
(:func:`neuroevo.simulation.evaluate.run_controller`):

* :func:`duty_factor` -- per-leg fraction of each stride with ground contact (paper:
  beta = 0.58 +- 0.2 for all legs), touchdown phases and a gait diagram.
* :func:`heading_drift` -- how straight it walks (the paper equalised the legs' signals
  by hand).
"""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from neuroevo.analysis.speed import speed_summary
from neuroevo.analysis.transforms import LEGS
from neuroevo.core import export
from neuroevo.simulation import episode, evaluate


def _close_gaps(on: np.ndarray, max_gap: int) -> np.ndarray:
    """Fill runs of False no longer than ``max_gap`` between True runs (contact chatter)."""
    on = np.asarray(on, bool).copy()
    d = np.diff(np.r_[1, on.astype(np.int8), 1])
    starts, ends = np.flatnonzero(d == -1), np.flatnonzero(d == 1)
    for s, e in zip(starts, ends):
        if s > 0 and e < len(on) and e - s <= max_gap:
            on[s:e] = True
    return on


def _stride_bounds(res, ctrl, contacts: np.ndarray, skip: int):
    """Stride boundaries (tick indices, after ``skip``): upward zero crossings of the
    first CPG neuron's activation; without a CPG the touchdowns of the first leg."""
    ring = np.flatnonzero(ctrl.roles.cpg)
    if len(ring):
        a = res.activation[skip:, ring[0]]
        up = np.flatnonzero((a[:-1] < 0) & (a[1:] >= 0)) + 1
        if len(up) >= 3:
            return up, f"{ctrl.names[ring[0]]} zero crossings"
    td = np.flatnonzero(np.diff(contacts[:, 0].astype(np.int8)) > 0) + 1
    return td, "LF touchdowns"


def duty_factor(ctrl, seconds: float = 8.0, skip_s: float = 3.0, trials: int = 3,
                seed: int = 0, noise_rad: float = 0.05, max_gap_ticks: int = 2,
                plot_path=None, plot_window_s: float = 3.0) -> dict:
    """Duty factor beta per leg: fraction of each stride that the foot touches the ground.

    ``trials`` runs of ``seconds`` s (C MuJoCo, :func:`evaluate.run_controller` with
    ``record=True``, joint noise U(-noise_rad, noise_rad), trial i seeded with
    ``SeedSequence(seed).spawn(trials)[i]``); the first ``skip_s`` s are dropped. Foot
    contact = the foot geom touching the floor at the end of the tick; gaps of at most
    ``max_gap_ticks`` ticks inside a contact (chatter) are filled. Strides are the CPG
    periods (upward zero crossings of CPG5; without a CPG, the LF touchdowns); beta of a
    leg in a stride = contact ticks / stride ticks. The paper defines beta as the ratio
    of the ground-contact time to the stride time ("0.58 +- 0.2 for all legs"); ours is
    the same, mean +- std over all strides.

    Also: ``touchdown_phase`` per leg (circular mean stride phase of the start of the
    longest contact in each stride, relative to LF, in fractions of a stride),
    ``stride_s``. ``plot_path``: a gait diagram (:func:`plots.gait_diagram`) of the first
    trial's first ``plot_window_s`` s.
    Returns a JSON-ready dict. (Split: :func:`_collect_strides` per trial,
    :func:`_summary`, :func:`_touchdown_phase`, :func:`_gait_plot`.)
    """
    c = export.as_controller(ctrl)
    b = episode.bind_controller(c)
    seqs = np.random.SeedSequence(int(seed)).spawn(int(trials))
    per_leg = {leg: [] for leg in LEGS}
    phases = {leg: [] for leg in LEGS}
    strides = []
    method = None
    fell = 0
    first = None
    for i in range(int(trials)):
        res = evaluate.run_controller(c, seconds=seconds, init_qpos_noise=noise_rad,
                                      record=True, rng=np.random.default_rng(seqs[i]),
                                      binding=b)
        if res.fell:
            fell += 1
        skip = int(round(skip_s / res.control_dt))
        if skip >= res.contact.shape[0] - 2:
            continue
        con = np.stack([_close_gaps(res.contact[skip:, k], max_gap_ticks)
                        for k in range(4)], 1)
        if first is None:
            first = (res, con, skip)
        bounds, method = _stride_bounds(res, c, con, skip)
        _collect_strides(con, bounds, res.control_dt, per_leg, phases, strides)
    out = _summary(per_leg, strides)
    out.update({"stride_from": method, "trials": int(trials),
                "falls": fell, "seconds": seconds, "skip_s": skip_s, "noise_rad": noise_rad,
                "max_gap_ticks": max_gap_ticks,
                "definition": "contact ticks / stride ticks per leg and stride; mean +- std "
                              "over all strides of all legs"})
    if phases["LF"]:
        out["touchdown_phase"] = _touchdown_phase(phases)
    if plot_path is not None and first is not None:
        out["plot"] = _gait_plot(first, out, plot_path, plot_window_s)
    return out


def _collect_strides(con, bounds, dt, per_leg, phases, strides) -> None:
    """Append each stride's length (s), each leg's contact fraction and touchdown phase
    (rad) of one trial's contacts ``con`` (ticks, 4) and stride ``bounds`` (ticks)."""
    for s, e in zip(bounds[:-1], bounds[1:]):
        if e - s < 5:
            continue
        strides.append((e - s) * dt)
        for k, leg in enumerate(LEGS):
            per_leg[leg].append(float(con[s:e, k].mean()))
            # touchdown = start of the stride's longest contact (not a brief scuff)
            x = np.r_[0, con[s:e, k].astype(np.int8), 0]
            on, off = np.flatnonzero(np.diff(x) == 1), np.flatnonzero(np.diff(x) == -1)
            if len(on):
                j = int(np.argmax(off - on))
                phases[leg].append(2 * math.pi * on[j] / (e - s))


def _summary(per_leg, strides) -> dict:
    """Duty factor mean +- std over all strides of all legs, per leg, and the stride."""
    allb = np.concatenate([np.asarray(v, np.float64) for v in per_leg.values()])
    return {
        "duty_factor": float(allb.mean()) if allb.size else None,
        "duty_factor_std": float(allb.std()) if allb.size else None,
        "per_leg": {leg: {"mean": float(np.mean(v)) if v else None,
                          "std": float(np.std(v)) if v else None, "n_strides": len(v)}
                    for leg, v in per_leg.items()},
        "stride_s": float(np.mean(strides)) if strides else None,
        "n_strides": len(strides)}


def _touchdown_phase(phases) -> dict:
    """Circular mean touchdown phase per leg relative to LF, in fractions of a stride."""
    ref = np.angle(np.mean(np.exp(1j * np.asarray(phases["LF"]))))
    return {leg: (float(((np.angle(np.mean(np.exp(1j * np.asarray(v)))) - ref)
                         / (2 * math.pi)) % 1.0) if v else None)
            for leg, v in phases.items()}


def _gait_plot(first, out, plot_path, plot_window_s) -> str:
    """The gait diagram of the first trial's first ``plot_window_s`` s."""
    from neuroevo.analysis import plots

    res, con, skip = first
    n = min(len(con), int(round(plot_window_s / res.control_dt)))
    t = res.t[1 + skip:1 + skip + n]
    plots.gait_diagram(t, con[:n], LEGS, plot_path,
                       title=f"gait diagram, beta = {out['duty_factor']:.2f} +- "
                             f"{out['duty_factor_std']:.2f} (bars: foot on the ground)"
                       if out["duty_factor"] is not None else "gait diagram")
    return str(plot_path)


def heading_drift(ctrl, trials: int = 4, seed: int = 0, runup_s: float = 3.0,
                  walk_s: float = 6.0, noise_rad: float = 0.05,
                  heading_window_s: float = 1.0, protocol: dict | None = None,
                  protocol_trials: int = 10, protocol_kw: Mapping | None = None) -> dict:
    """How straight the controller walks.

    * ``heading_drift_deg_per_m``: trunk yaw change per metre walked after the run-up
      (least-squares slope of the unwrapped yaw against the path length; positive =
      turning left), mean over ``trials`` runs of ``runup_s + walk_s`` s
      (:func:`evaluate.run_controller`, joint noise as the speed protocol's).
    * ``lateral_cm_per_m_1m``: sideways deviation from the run-up heading line after
      the first metre (signed, left positive), mean over the same runs.
    * from the speed protocol (``protocol``: a :func:`speed_summary` result, else run
      with ``protocol_trials``): ``lateral_drift_cm_per_m`` (mean |deviation| per metre,
      the project's straightness number, target < 10) and its signed mean.
    """
    c = export.as_controller(ctrl)
    b = episode.bind_controller(c)
    seqs = np.random.SeedSequence(int(seed)).spawn(int(trials))
    slopes, lats, falls = [], [], 0
    for i in range(int(trials)):
        r = evaluate.run_controller(c, seconds=runup_s + walk_s, init_qpos_noise=noise_rad,
                                    rng=np.random.default_rng(seqs[i]), binding=b)
        if r.fell:
            falls += 1
            continue
        k0 = int(round(runup_s / r.control_dt))
        w = max(1, int(round(heading_window_s / r.control_dt)))
        yaw = np.unwrap(r.yaw)
        h = math.atan2(np.sin(r.yaw[k0 - w + 1:k0 + 1]).mean(),
                       np.cos(r.yaw[k0 - w + 1:k0 + 1]).mean())
        hv = np.array([math.cos(h), math.sin(h)])
        dp = r.xy[k0:] - r.xy[k0]
        prog = dp @ hv
        lat = hv[0] * dp[:, 1] - hv[1] * dp[:, 0]
        path = np.r_[0.0, np.cumsum(np.hypot(*np.diff(r.xy[k0:], axis=0).T))]
        if path[-1] > 0.1:
            A = np.c_[path, np.ones_like(path)]
            slopes.append(float(np.degrees(np.linalg.lstsq(A, yaw[k0:], rcond=None)[0][0])))
        if prog.max() >= 1.0:
            j = int(np.argmax(prog >= 1.0))
            lats.append(float(100.0 * lat[j]))
    prot = protocol or speed_summary(c, protocol_trials, seed, **dict(protocol_kw or {}))
    out = {
        "heading_drift_deg_per_m": float(np.mean(slopes)) if slopes else None,
        "heading_drift_std_deg_per_m": float(np.std(slopes)) if slopes else None,
        "lateral_cm_per_m_1m": float(np.mean(lats)) if lats else None,
        "lateral_drift_cm_per_m": prot["lateral_drift_cm_per_m"],
        "lateral_signed_cm_per_m": prot["lateral_signed_cm_per_m"],
        "trials": int(trials), "falls": falls, "walk_s": walk_s, "runup_s": runup_s,
    }
    hd = out["heading_drift_deg_per_m"]
    out["turns"] = None if hd is None else ("left" if hd > 0 else "right")
    return out

