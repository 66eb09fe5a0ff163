"""Figures of a run (matplotlib, headless): fitness, connector signals (paper Fig. 2
bottom), M1 set point against S1 (Fig. 3), gait diagram, sweeps, speed curves (posture
sweep), the robustness figure of :mod:`neuroevo.analysis` and the tuning history."""
from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


_labels: list[str] = []


@contextlib.contextmanager
def labelled(text: str):
    """Every figure saved inside says what it shows: ``text`` (e.g. ``"run runs/a, seed 0"``,
    ``"controller best.json"``; nested labels are joined) is added to its title and
    written as the PNG's ``Title`` metadata."""
    _labels.append(str(text))
    try:
        yield
    finally:
        _labels.pop()


def _save(fig, path):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    label = ", ".join(_labels)
    if label:
        old = fig._suptitle.get_text() if fig._suptitle is not None else ""
        fig.suptitle(f"{old}\n{label}" if old else label, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata={"Title": label} if label else None)
    plt.close(fig)
    return path


def _col(rows, key):
    """A log column as floats (None / missing / the -1e30 'no value yet' -> NaN)."""
    out = np.array([np.nan if r.get(key) is None else r[key] for r in rows], float)
    return np.where(out > -1e29, out, np.nan)


def fitness_curve(rows, path, final=None, title=None):
    """Eq. 2 fitness against generation: the generation's best team and the population
    mean (each the mean over the K starts, with the spread across starts shaded), and
    the run's kept best, by its confirmed value on fresh starts; ``final`` = (generation,
    F) of the exported record, marked where it is not the log's last kept best (the last
    generation's candidate is confirmed after the last log row); right: the best team's
    speed."""
    g = np.array([r["generation"] for r in rows])
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    for key, label, c in (("best_fitness", "best of generation", "C0"),
                          ("mean_fitness", "population mean", "C1")):
        y = _col(rows, key)
        ax[0].plot(g, y, color=c, label=label, lw=1)
        sd = _col(rows, key.replace("fitness", "spread"))
        if np.isfinite(sd).any():
            ax[0].fill_between(g, y - sd, y + sd, color=c, alpha=0.2, lw=0)
    if rows and "best_so_far" in rows[0]:
        ax[0].plot(g, _col(rows, "best_so_far"), "k--", lw=1.2,
                   label="kept best (confirmed on fresh starts)")
    if final is not None and (not rows or final[1] != rows[-1].get("best_so_far")):
        ax[0].plot([final[0]], [final[1]], "k*", ms=9,
                   label=f"exported best: F {final[1]:.1f}, g {final[0]} (confirmed at the end)")
    ax[0].set(xlabel="generation", ylabel="fitness F (eq. 2)")
    ax[0].legend(fontsize=8)
    ax[1].plot(g, _col(rows, "best_speed_cm_s"), color="C2")
    ax[1].set(xlabel="generation", ylabel="best team's mean speed (cm/s)",
              title="evolution scene, whole episode")
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def connector_signals(t, signals, names, path, title="connector neurons"):
    """Outputs tanh(a) of the four connector neurons over time (paper Fig. 2, bottom)."""
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for k in range(signals.shape[1]):
        ax.plot(t, signals[:, k], label=names[k])
    ax.set(xlabel="time (s)", ylabel="output", title=title)
    ax.legend(ncol=4, fontsize=8)
    return _save(fig, path)


def setpoint_vs_sensor(t, setpoint, sensor, path, title="right fore leg M1 / S1"):
    """Servo set point against the measured joint angle (paper Fig. 3), degrees."""
    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.plot(t, np.degrees(setpoint), label="M1 set point")
    ax.plot(t, np.degrees(sensor), label="S1 joint angle")
    ax.set(xlabel="time (s)", ylabel="angle (deg)", title=title)
    ax.legend()
    return _save(fig, path)


def gait_diagram(t, contacts, legs, path, title="gait diagram (bars: foot on the ground)"):
    """Foot contact bars per leg (duty factor analysis)."""
    fig, ax = plt.subplots(figsize=(8, 2.6))
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.008
    for k, leg in enumerate(legs):
        on = contacts[:, k].astype(bool)
        edges = np.flatnonzero(np.diff(np.r_[0, on.astype(int), 0]))
        spans = [(t[s], (e - s) * dt) for s, e in zip(edges[::2], edges[1::2])]
        ax.broken_barh(spans, (k - 0.4, 0.8), color=f"C{k}")
    ax.set_yticks(range(len(legs)), legs)
    ax.set(xlabel="time (s)", title=title)
    return _save(fig, path)


def sweep(x, y, path, xlabel, ylabel="speed (cm/s)", title=None, mark=None):
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    ax.plot(x, y, "o-")
    if mark is not None:
        ax.axvline(mark, color="k", ls="--", lw=1)
    ax.set(xlabel=xlabel, ylabel=ylabel)
    if title:
        ax.set_title(title)
    return _save(fig, path)


def speed_curves(x, series: Mapping[str, Sequence[float]], path, xlabel, title):
    """Speed curves ``series`` {label: speeds} against ``x`` (a dashed line at x = 0),
    e.g. the posture sweep of each output group."""
    fig, ax = plt.subplots(figsize=(5.8, 3.6))
    for name, y in series.items():
        ax.plot(x, y, "o-", label=name)
    ax.axvline(0.0, color="k", ls="--", lw=1)
    ax.set(xlabel=xlabel, ylabel="speed (cm/s)", title=title)
    ax.legend(fontsize=8)
    return _save(fig, path)


def robustness_figure(res, path):
    """The figure of a :func:`neuroevo.analysis.robustness` result: speed under each single
    change (and the random models), speed and stride against the CPG frequency."""
    rows = [res["nominal"]] + list(res["grid"])
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.6),
                           gridspec_kw={"width_ratios": [1.5, 1, 1]})
    y = np.arange(len(rows))[::-1]
    v = [r["mean_speed_all_cm_s"] for r in rows]
    col = ["C3" if r["falls"] or (r.get("plausible") and r["mean_speed_all_cm_s"] < 40)
           else ("C1" if r.get("plausible") else "C0") for r in rows]
    ax[0].barh(y, v, color=col)
    zero = np.asarray(v) <= 0
    ax[0].scatter(np.full(int(zero.sum()), 0.6), y[zero], marker="x", color="C3")
    labels = [r["name"] + (" *" if r.get("plausible") else "") for r in rows]
    if res["random"]:
        rv = [r["mean_speed_all_cm_s"] for r in res["random"]]
        ax[0].scatter(rv, np.full(len(rv), -1.0), marker="|", s=150, color="k")
        ax[0].set_ylim(-1.8, len(rows) - 0.4)
        y, labels = np.r_[y, -1.0], labels + [f"{len(rv)} random models (ticks)"]
    ax[0].set_yticks(y, labels, fontsize=7)
    ax[0].axvline(40, color="k", ls=":", lw=1)
    ax[0].set_xlabel("speed protocol, cm/s (failed trials = 0)")
    ax[0].set_title("single changes (* plausible: >= 40, no falls)", fontsize=9)
    fr = res.get("frequency")
    if fr:
        f = fr["freq_hz"]
        for k, (key, lab) in enumerate((("nominal", "nominal model"),
                                        ("randomized", "random models"))):
            sp = fr[key].get("mean_speed_cm_s") or fr[key]["mean_speed_all_cm_s"]
            ax[1].plot(f, sp, "o-", label=lab)
            ax[2].plot(f, fr[key]["stride_cm"], "o-", label=lab)
        for a, lab in ((ax[1], "speed (cm/s)"), (ax[2], "stride = speed / f (cm/cycle)")):
            if fr.get("controller_freq_hz"):
                a.axvline(fr["controller_freq_hz"], color="k", ls="--", lw=1)
            a.axvline(1.8, color="C2", ls=":", lw=1)
            a.set(xlabel="CPG frequency (Hz)", ylabel=lab)
            a.legend(fontsize=8)
        ax[1].set_title("speed vs frequency (dotted: paper's 1.8 Hz)", fontsize=9)
        ax[2].set_title("stride per cycle vs frequency", fontsize=9)
    fig.suptitle(f"robustness: {res['controller']['source']}", fontsize=10)
    return _save(fig, path)


def tuning_history(hist, path, title=None):
    """The ES history (``hist["rows"]``): scores and speed, and the fraction fallen, per
    iteration; ``title`` names the run / controller (default: the history's source)."""
    rows = hist["rows"]
    it = [r["iteration"] for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].plot(it, [r["center_score"] for r in rows], label="centre (score)")
    ax[0].plot(it, [r["max_score"] for r in rows], alpha=0.6, label="best sample")
    ball = hist.get("config", {}).get("task") == "follow-ball"
    if not ball:   # a follow-ball tuning scores the task's fitness, not a speed
        sp = [r.get("center_speed_cm_s") for r in rows]
        ax[0].plot(it, [np.nan if v is None else v for v in sp], "--", label="centre speed")
    hi = max([r["max_score"] for r in rows] + [1.0])
    ax[0].set_ylim(-5.0, 1.1 * hi)
    ax[0].set_xlabel("ES iteration")
    ax[0].set_ylabel("follow-ball fitness (mean over episodes)" if ball
                     else "cm/s (flying start, episode)")
    ax[0].legend(fontsize=8)
    fall = [r.get("mean_fallen") for r in rows]
    ax[1].plot(it, [np.nan if v is None else v for v in fall], color="C3")
    ax[1].set_xlabel("ES iteration")
    ax[1].set_ylabel("fraction of samples fallen")
    cpg = (f", CPG {hist['freq_hz_before']:.2f} -> {hist['freq_hz_after']:.2f} Hz"
           if hist.get("freq_hz_after") else "")
    cfg = hist.get("config", {})
    who = title or hist.get("source", "controller")
    fig.suptitle(f"tuning of {who}: seed {cfg.get('seed', '?')}, "
                 f"{cfg.get('iterations', len(rows))} x {cfg.get('pop_size', '?')} samples{cpg}",
                 fontsize=10)
    return _save(fig, path)
