"""Robustness of the analysis (gaits that survive a real ERS-7): the speed
protocol under single-parameter model changes and latency (:func:`robustness_grid`,
:func:`variant_model`), on random models of the domain-randomisation distribution, and
speed / stride against the CPG frequency on the nominal and the random models
(:func:`robustness`, ``experiments/analyze.py --robustness``; :func:`format_robustness`
its table)."""
from __future__ import annotations

import math
import time
from typing import Iterable, Mapping, Sequence

import numpy as np

from neuroevo.analysis.speed import _pct, speed_summary
from neuroevo.analysis.sweeps import frequency_sweep
from neuroevo.analysis.transforms import cpg_ring, with_cpg_frequency
from neuroevo.core import export
from neuroevo.core.files import jsonable, repo_relative
from neuroevo.simulation.envs import ers7


#: Single changes that experiments/tune.py measures after a randomised tuning (a quick
#: check); the report's verdict counts every row (:data:`ROW_FLOOR`, :data:`RANDOM_FLOOR`).
PLAUSIBLE = ("motor torque -20 %", "kp x0.5", "foot friction x0.5", "payload +10 %",
             "command latency 32 ms")
#: Speed every row of the report (nominal and each single change) must reach, cm/s,
#: without falls.
ROW_FLOOR = 40.0
#: Speed the worst of the random models (all changes drawn at once) must reach, cm/s,
#: without falls.
RANDOM_FLOOR = 30.0


def _variant(name, params=None, command_delay_ticks=0, sensor_delay_ticks=0) -> dict:
    return {"name": name, "params": dict(params or {}),
            "command_delay_ticks": int(command_delay_ticks),
            "sensor_delay_ticks": int(sensor_delay_ticks), "plausible": name in PLAUSIBLE}


def robustness_grid() -> list[dict]:
    """The single-parameter changes of :func:`robustness`, each a dict: ``name``,
    ``params`` (:class:`neuroevo.simulation.randomization.Params` fields, for ``apply_mjmodel``),
    ``command_delay_ticks``, ``sensor_delay_ticks``, ``plausible``. Factors x nominal;
    "motor torque" scales the torque limit at the same no-load speed, "no-load speed"
    the speed at the same torque (both through the back-EMF damping d = TMAX / VMAX, so
    "no-load speed -20 %" is also "joint damping x1.25"); "battery sag" both."""
    from neuroevo.simulation import randomization as R
    cmd, sens = R.LATENCY_PRESETS["openr"]
    two = math.radians(2.0)
    g = [("motor torque -20 %", {"torque": 0.8}), ("motor torque -10 %", {"torque": 0.9}),
         ("motor torque +10 %", {"torque": 1.1}),
         ("no-load speed -20 % (damping x1.25)", {"speed": 0.8}),
         ("no-load speed +20 % (damping x0.83)", {"speed": 1.2}),
         ("battery sag -20 % (torque, speed)", {"torque": 0.8, "speed": 0.8}),
         ("kp x0.5", {"kp": 0.5}), ("kp x0.75", {"kp": 0.75}), ("kp x1.5", {"kp": 1.5}),
         ("armature x0.6", {"armature": 0.6}), ("armature x1.4", {"armature": 1.4}),
         *[(f"foot friction x{f}", {"friction": f}) for f in (0.5, 0.7, 1.2, 1.5)],
         ("payload +5 %", {"payload": 0.05}), ("payload +10 %", {"payload": 0.10}),
         ("floor slope +2 deg (uphill)", {"slope": [two, 0.0]}),
         ("floor slope -2 deg (downhill)", {"slope": [-two, 0.0]})]
    out = [_variant(n, p) for n, p in g]
    out.append(_variant("command latency 32 ms", None, 4, 0))
    out.append(_variant("sensor latency 32 ms", None, 0, 4))
    out.append(_variant(f"OPEN-R latency (cmd {cmd}, sensor {sens} ticks)", None, cmd, sens))
    out.append(_variant("latency 40 ms (cmd 5, sensor 5 ticks)", None, 5, 5))
    return out


def variant_model(params: Mapping, scene="ers7_scene.xml"):
    """A freshly compiled scene with ``params`` (:class:`randomization.Params` fields)
    applied by :func:`neuroevo.simulation.randomization.apply_mjmodel` (empty: the nominal
    model)."""
    import mujoco
    m = mujoco.MjModel.from_xml_path(str(ers7.resolve_model_path(scene)))
    phys = {k: v for k, v in dict(params or {}).items() if not k.startswith("latency")}
    if phys:
        from neuroevo.simulation import randomization as R
        m = R.apply_mjmodel(m, R.Params(**{k: np.asarray(v, np.float64)
                                           for k, v in phys.items()}))
    return m


def _variant_speed(c, v: Mapping, trials, seed, protocol, scene) -> dict:
    kw = dict(protocol)
    if v.get("params"):
        kw["mj_model"] = variant_model(v["params"], scene)
    s = speed_summary(c, trials, seed, command_delay_ticks=v.get("command_delay_ticks", 0),
                      sensor_delay_ticks=v.get("sensor_delay_ticks", 0), **kw)
    return {**{k: v[k] for k in v if k != "params"}, "params": jsonable(
        v.get("params", {})), **s}


def _random_variants(n, seed, ranges) -> list[dict]:
    """``n`` draws of the domain-randomisation distribution (``randomization.sample``,
    keys ``fold_in(PRNGKey(seed), i)``), as variants (latency included where drawn; the
    joint-angle sensor noise left out: the speed protocol has none). Drawn on the CPU
    device, so that a report is the same on every machine (a GPU's float32 draws can differ
    in the last bit, and a gait can be sensitive to that)."""
    import jax
    from neuroevo.simulation import randomization as R
    with jax.default_device(jax.devices("cpu")[0]):
        r = R.as_arrays(R.Ranges(**dict(R.DEFAULT_RANGES if ranges is None else ranges)))
        keys = [jax.random.fold_in(jax.random.PRNGKey(int(seed)), i) for i in range(int(n))]
        draws = [R.sample(k, r) for k in keys]
    out = []
    for i, p in enumerate(draws):
        # (the speed protocol reads noise-free sensors: a sensor_noise draw is dropped, so
        # every row's variant is exactly what it simulated)
        d = {k: np.asarray(x).tolist() for k, x in p._asdict().items()
             if x is not None and k != "sensor_noise"}
        out.append(_variant(f"random {i}", d, d.pop("latency_cmd", 0),
                            d.pop("latency_sensor", 0)))
    return out


def robustness(ctrl, trials: int = 10, n_random: int = 8, seed: int = 0, ranges=None,
               grid: Sequence[Mapping] | None = None, freqs: Iterable[float] | None = None,
               freq_trials: int = 4, freq_random: int = 4, scene="ers7_scene.xml",
               plot_path=None, protocol: Mapping | None = None, log=print) -> dict:
    """Speed-protocol speed of ``ctrl`` under single-parameter changes and random models.

    * ``grid``: the nominal model plus :func:`robustness_grid` (default), ``trials``
      speed-protocol trials each (seed ``seed``), on the model changed by
      :func:`variant_model` and with the variant's latency.
    * ``random``: ``n_random`` models drawn from the domain-randomisation distribution
      (``randomization.sample`` with ``ranges``, a dict like
      ``randomization.DEFAULT_RANGES``, the default), ``trials`` each.
    * ``frequency``: speed and stride (speed / CPG frequency, cm per cycle) against the CPG
      frequency (:func:`with_cpg_frequency`), on the nominal model (``freq_trials``
      trials per point) and on ``freq_random`` random models (one trial each per point;
      failed trials count as 0 in ``mean_speed_all_cm_s``).
    * ``summary``: the verdict over EVERY row (:func:`worst_case`): the nominal row (the
      no-delay row), each single change (>= :data:`ROW_FLOOR` cm/s, no falls) and the
      minimum over the random models (>= :data:`RANDOM_FLOOR`, no falls); the worst row,
      the smallest share of the nominal speed kept, and whether all hold.
    * ``plausible``: the :data:`PLAUSIBLE` changes alone (experiments/tune.py's check);
      plot_path: a figure of all of it.
    Returns a JSON-ready dict; ``wall_s`` its cost. (Split: :func:`_grid_rows`,
    :func:`_random_summary`, :func:`_frequency_robustness`, :func:`_plausible_summary`.)
    """
    t0 = time.perf_counter()
    c = export.as_controller(ctrl)
    protocol = dict(protocol or {})
    log = log or (lambda *a, **k: None)
    variants = [_variant("nominal")] + list(robustness_grid() if grid is None else grid)
    rows = _grid_rows(c, variants, trials, seed, protocol, scene, log)
    rand = [_variant_speed(c, v, trials, seed, protocol, scene)
            for v in _random_variants(n_random, seed, ranges)] if n_random else []
    rv = np.array([r["mean_speed_all_cm_s"] for r in rand]) if rand else np.zeros(0)
    if rand:
        log(f"  {n_random} random models: mean {rv.mean():.2f}, min {rv.min():.2f} cm/s, "
            f"falls {sum(r['falls'] for r in rand)}")
    ring = cpg_ring(c)
    freq = None
    freqs = None if freqs is None else list(freqs)
    if ring is not None and freqs != []:       # freqs=[]: no frequency sweeps
        freq = _frequency_robustness(c, ring[3], freqs, freq_trials, freq_random, seed,
                                     ranges, protocol, scene, log)
    res = {"controller": {"source": repo_relative(c.source),
                          "cpg_freq_hz": None if ring is None else ring[3]},
           "nominal": rows[0], "grid": rows[1:], "random": rand,
           "random_summary": _random_summary(rand, rv, ranges),
           "plausible": _plausible_summary(rows),
           "summary": worst_case(rows[0], rows[1:], rand),
           "frequency": freq, "trials": int(trials), "seed": int(seed),
           "protocol": protocol}
    if plot_path is not None:
        from neuroevo.analysis import plots
        res["plot"] = str(plots.robustness_figure(res, plot_path))
    res["wall_s"] = time.perf_counter() - t0
    return jsonable(res)


def _grid_rows(c, variants, trials, seed, protocol, scene, log) -> list[dict]:
    """The speed-protocol row of each of ``variants`` (:func:`_variant_speed`), each
    logged."""
    rows = []
    for v in variants:
        rows.append(_variant_speed(c, v, trials, seed, protocol, scene))
        r = rows[-1]
        log(f"  {r['name']:28s} {r['mean_speed_cm_s']:6.2f} cm/s  {r['n_success']}/"
            f"{trials} ok  falls {r['falls']}")
    return rows


def _random_summary(rand, rv, ranges) -> dict:
    """The ``random_summary`` of :func:`robustness`: the random models' rows ``rand``,
    their speeds ``rv`` (``mean_speed_all_cm_s``) and the ``ranges`` they were drawn
    from."""
    from neuroevo.simulation import randomization as R
    return {"n": len(rand),
            "mean_speed_cm_s": float(rv.mean()) if rand else None,
            "min_speed_cm_s": float(rv.min()) if rand else None,
            "falls": int(sum(r["falls"] for r in rand)),
            "ranges": jsonable(dict(ranges or R.DEFAULT_RANGES))}


def worst_case(nominal: Mapping, grid: Sequence[Mapping], random: Sequence[Mapping],
               row_floor: float = ROW_FLOOR, random_floor: float = RANDOM_FLOOR) -> dict:
    """The verdict over every row: speeds are ``mean_speed_all_cm_s`` (failed trials 0).

    Rows: the nominal one, each of ``grid`` and, if ``random`` is not empty, one row
    ``"min of N random models"`` (the worst random model, floor ``random_floor``; its
    falls are those of all random models). Returns ``worst_row`` / ``worst_speed_cm_s``
    (the lowest speed of any row), ``min_kept`` / ``min_kept_row`` (the smallest
    speed / nominal speed of a change), ``falls`` (all rows), ``below_floor`` (names of
    the rows under their floor or with falls) and ``all_ok`` (none)."""
    v0 = float(nominal["mean_speed_all_cm_s"])
    rows = [(nominal["name"], v0, int(nominal["falls"]), row_floor)]
    rows += [(r["name"], float(r["mean_speed_all_cm_s"]), int(r["falls"]), row_floor)
             for r in grid]
    if random:
        i = int(np.argmin([r["mean_speed_all_cm_s"] for r in random]))
        rows.append((f"min of {len(random)} random models ({random[i]['name']})",
                     float(random[i]["mean_speed_all_cm_s"]),
                     int(sum(r["falls"] for r in random)), random_floor))
    w = min(rows, key=lambda r: r[1])
    changes = rows[1:]
    kept = [(n, v / v0 if v0 > 0 else 0.0) for n, v, _, _ in changes]
    k = min(kept, key=lambda r: r[1]) if kept else (None, None)
    below = [n for n, v, f, floor in rows if v < floor or f > 0]
    return {"worst_row": w[0], "worst_speed_cm_s": w[1], "min_kept": k[1],
            "min_kept_row": k[0], "falls": int(sum(r[2] for r in rows)),
            "n_rows": len(rows), "row_floor_cm_s": row_floor,
            "random_floor_cm_s": random_floor, "below_floor": below,
            "all_ok": not below}


def _plausible_summary(rows) -> dict:
    """The :data:`PLAUSIBLE` rows: names, worst speed, falls, all >= 40 cm/s unfallen."""
    pl = [r for r in rows if r["plausible"]]
    return {"names": [r["name"] for r in pl],
            "min_speed_cm_s": min((r["mean_speed_all_cm_s"] for r in pl), default=None),
            "falls": int(sum(r["falls"] for r in pl)),
            "all_ok": bool(pl) and all(r["falls"] == 0 and r["mean_speed_all_cm_s"] >= 40.0
                                       for r in pl)}


def _frequency_robustness(c, own, freqs, freq_trials, freq_random, seed, ranges,
                          protocol, scene, log) -> dict:
    """Speed and stride against the CPG frequency (own: the controller's) on the nominal
    model (:func:`frequency_sweep`, ``freq_trials`` trials) and on ``freq_random`` random
    models (one trial each per point), the ``frequency`` part of :func:`robustness`."""
    if freqs is None:
        freqs = np.round(np.arange(1.4, max(3.4, (own or 0) + 0.2) + 1e-6, 0.4), 2)
    freqs = [float(f) for f in freqs]
    nom = frequency_sweep(c, freqs, freq_trials, seed, protocol=protocol)
    models = _random_variants(freq_random, seed + 1, ranges) if freq_random else []
    rnd = []
    for f in freqs:
        cf = export.as_controller(with_cpg_frequency(c, f))
        pts = [_variant_speed(cf, v, 1, seed + i, protocol, scene)
               for i, v in enumerate(models)]
        vals = [p["mean_speed_all_cm_s"] for p in pts]
        rnd.append({"freq_hz": f, "mean_speed_all_cm_s": float(np.mean(vals)) if vals
                    else None, "falls": int(sum(p["falls"] for p in pts)),
                    "speeds": vals})
    freq = {"freq_hz": freqs, "controller_freq_hz": own,
            "nominal": {"mean_speed_cm_s": nom["mean_speed_cm_s"],
                        "stride_cm": nom["stride_cm"], "falls": [
                            p["falls"] for p in nom["points"]], "trials": freq_trials},
            "randomized": {"mean_speed_all_cm_s": [r["mean_speed_all_cm_s"] for r in rnd],
                           "stride_cm": [None if r["mean_speed_all_cm_s"] is None else
                                         r["mean_speed_all_cm_s"] / r["freq_hz"]
                                         for r in rnd],
                           "falls": [r["falls"] for r in rnd], "models": freq_random,
                           "points": rnd}}
    for key in ("nominal", "randomized"):
        sp = freq[key].get("mean_speed_cm_s") or freq[key]["mean_speed_all_cm_s"]
        if sp and sp[0] is not None:
            freq[key]["best_freq_hz"] = freqs[int(np.argmax(sp))]
    log(f"  frequency: best {freq['nominal'].get('best_freq_hz')} Hz nominal, "
        f"{freq['randomized'].get('best_freq_hz')} Hz randomised")
    return freq


def format_robustness(res: Mapping) -> str:
    """A markdown table of a :func:`robustness` result."""
    L = ["| change | speed (cm/s) | ok | falls | vs nominal |", "|---|---|---|---|---|"]
    v0 = res["nominal"]["mean_speed_all_cm_s"]
    for r in [res["nominal"]] + list(res["grid"]):
        name = "nominal (no delay)" if r is res["nominal"] else r["name"]
        L.append(f"| {name} | {r['mean_speed_all_cm_s']:.2f} | {r['n_success']}/"
                 f"{r['n_trials']} | {r['falls']} | "
                 f"{_pct(r['mean_speed_all_cm_s'], v0) or 0.0:+.1f} % |")
    rs = res["random_summary"]
    if rs["n"]:
        ok = sum(r["n_success"] for r in res["random"])
        n = sum(r["n_trials"] for r in res["random"])
        L.append(f"| min of {rs['n']} random models (mean {rs['mean_speed_cm_s']:.2f}) | "
                 f"{rs['min_speed_cm_s']:.2f} | {ok}/{n} | {rs['falls']} | "
                 f"{_pct(rs['min_speed_cm_s'], v0) or 0.0:+.1f} % |")
    sm = res.get("summary")
    if sm:
        L.append("")
        kept = "n/a" if sm["min_kept"] is None else f"{100 * sm['min_kept']:.0f} %"
        L.append(f"Worst row: {sm['worst_row']}, {sm['worst_speed_cm_s']:.2f} cm/s; "
                 f"smallest share of nominal kept: {kept}"
                 f" ({sm['min_kept_row']}); falls {sm['falls']}; every row >= "
                 f"{sm['row_floor_cm_s']:g} cm/s (random minimum >= "
                 f"{sm['random_floor_cm_s']:g}) without falls: {sm['all_ok']}")
    return "\n".join(L)

