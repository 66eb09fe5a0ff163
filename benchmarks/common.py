"""Shared helpers of the benchmark scripts: environment facts, tables, JSON output."""
from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
RESULTS = ROOT / "benchmarks" / "results"


def device_info() -> dict:
    import jax
    import mujoco

    d = jax.devices()[0]
    info = {"platform": d.platform, "device_kind": getattr(d, "device_kind", str(d)),
            "n_devices": jax.device_count(), "jax": jax.__version__, "mujoco": mujoco.__version__,
            "python": platform.python_version(), "cpu": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(), "date": time.strftime("%Y-%m-%d %H:%M:%S")}
    try:
        import importlib.metadata as md
        info["mujoco_mjx"] = md.version("mujoco-mjx")
    except Exception:  # noqa: BLE001
        pass
    return info


def static_rows(cfg) -> int:
    """Rows of the generation program of a ``RunConfig`` with "best" pairing (3 teams a
    slot): islands x 3 x slots x K starts + Kc confirmation starts, live or not."""
    if cfg.pairing != "best":
        raise ValueError(f"config field 'pairing' = {cfg.pairing!r}: only the rows of the "
                         f"'best' pairing are counted here")
    return cfg.islands * 3 * cfg.slots * cfg.starts + cfg.confirm_starts


def peak_memory_bytes():
    import jax

    try:
        stats = jax.devices()[0].memory_stats()
        return None if stats is None else int(stats.get("peak_bytes_in_use", 0))
    except Exception:  # noqa: BLE001
        return None


def table(rows, cols):
    widths = [max(len(c), *(len(_fmt(r.get(c))) for r in rows)) for c in cols]
    out = ["  ".join(c.rjust(w) for c, w in zip(cols, widths))]
    for r in rows:
        out.append("  ".join(_fmt(r.get(c)).rjust(w) for c, w in zip(cols, widths)))
    return "\n".join(out)


def _fmt(v):
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e5 else f"{v:.3e}"
    return str(v)


def add_model_flags(ap, scene="ers7_obstacles.xml") -> None:
    """``--scene`` and ``--max-hidden``: the scene and the leg-module size of a benchmark's
    random population."""
    ap.add_argument("--scene", default=scene,
                    help="MJCF scene: a file name in models/ or a path "
                         "(default: %(default)s)")
    ap.add_argument("--max-hidden", type=int, default=3,
                    help="hidden neurons per leg module, leg module capacity 7 + N "
                         "(default: %(default)s)")


def add_gpu_batch_flags(ap) -> None:
    """``--pops`` and ``--timestep``: the worlds of one batch and the physics step, by
    default the gpu preset's (its static rows, :func:`static_rows`, and its step)."""
    from neuroevo.run import config

    gpu = config.from_preset("gpu")
    ap.add_argument("--pops", type=int, default=None,
                    help="worlds (default: the gpu preset's batch)")
    ap.add_argument("--timestep", type=float, default=gpu.timestep or 0.002,
                    help="physics step, s (default: the gpu preset's, %(default)s)")


def sorted_contact_sensors(mj_model):
    """A copy of ``mj_model`` whose contact sensors sort their matches by distance
    (``reduce="mindist"``; the ERS-7 model's count them unsorted, the same "found")."""
    import copy

    import mujoco

    m = copy.copy(mj_model)
    m.sensor_intprm[m.sensor_type == mujoco.mjtSensor.mjSENS_CONTACT, 1] = 1
    return m


def add_name_flag(ap, default=None, tail=" (default: %(default)s)") -> None:
    """``--name``: the result file's name for :func:`save`; ``tail`` ends its help (the
    default, and what ``--smoke`` appends)."""
    ap.add_argument("--name", default=default,
                    help="result file name in benchmarks/results/ (or $BENCH_OUT), without "
                         ".json" + tail)


def save(name, payload, out_dir=None):
    out = Path(out_dir or os.environ.get("BENCH_OUT") or RESULTS)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.json"
    path.write_text(json.dumps(payload, indent=2, default=float))
    return path


def coevo_state(p: int, max_hidden: int, seed: int = 0):
    """Co-evolution state of three populations of p slots, all alive (mutated seeds)."""
    import jax

    from neuroevo.core import network
    from neuroevo.evolution import coevolution
    from neuroevo.simulation import modules

    leg = modules.LegLayout(max_hidden=max_hidden)
    seeds = modules.seed_genomes(leg)
    keys = jax.random.split(jax.random.PRNGKey(seed), len(coevolution.POPULATIONS))
    params = coevolution.Params(
        {n: coevolution.variation_params(n, max_hidden) for n in coevolution.POPULATIONS},
        {n: coevolution.selection_params(n, mean_size=max(1.0, p / 2))
         for n in coevolution.POPULATIONS})
    pops = {n: coevolution.init_population(
                k, network.as_jax(seeds[n]), p, p, params.variation[n])
            for k, n in zip(keys, coevolution.POPULATIONS)}
    return coevolution.init_state(pops), modules.RobotLayout(leg), params


def timed(fn, *args, repeats=1):
    """(first-call seconds incl. compile, best steady-state seconds, last output)."""
    import jax

    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return first, best, out


def _pin(core_sets):
    """Pool initializer: pin this worker to one set of cores from the queue; the C
    backend's thread count follows (os.cpu_count)."""
    cores = core_sets.get()
    try:
        os.sched_setaffinity(0, cores)
    except (AttributeError, OSError):
        pass
    n = len(cores)
    os.cpu_count = lambda: n


def run_pinned(fn, jobs, cores: int, on_result=None) -> list:
    """``[fn(job) for job in jobs]`` in worker processes of ``cores`` CPU cores each (as
    many at once as this process's cores allow), in order; ``on_result(result)`` as each
    comes back (so that a run cut off keeps what finished)."""
    import multiprocessing as mp
    avail = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") \
        else list(range(os.cpu_count() or 1))
    n_par = max(1, min(len(jobs), len(avail) // cores))
    ctx = mp.get_context("spawn")
    core_sets = ctx.Queue()
    for slot in range(n_par):
        core_sets.put(set(avail[slot * cores:(slot + 1) * cores]) or set(avail))
    out = []
    with ctx.Pool(n_par, initializer=_pin, initargs=(core_sets,)) as pool:
        for r in pool.imap(fn, jobs, chunksize=1):
            out.append(r)
            if on_result is not None:
                on_result(r)
    return out
