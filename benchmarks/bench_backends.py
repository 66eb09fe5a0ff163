"""Throughput of the population-rollout backends on this machine's CPU.

Compares, for each population size P, on the same cores and the same worlds:

* ``cmujoco``: :func:`neuroevo.simulation.backends.cmujoco.make_rollout_cmujoco`, the controller in
  the loop (eq. 1 tick between control steps, by default in numpy; eq. 2 afterwards in
  jitted JAX), with ``mask_done=False`` so that every world is stepped every tick (the
  same physics workload as the baselines); also with ``controller="jax"`` (the jitted
  ``controller.tick``) and with the default ``mask_done=True`` (reported with
  the physics steps it actually ran);
* ``bare rollout``: ``mujoco.rollout.Rollout(nthread).rollout`` replaying the very set
  points the closed-loop run produced (open loop, one call for all P x T x substeps
  steps, full state and sensor recording, which ``mujoco.rollout`` always does);
* ``bare batch``: ``mujoco.batch.Batch.rollout`` replaying the same set points (one
  call, nothing recorded): the C engine of the ``cmujoco`` backend without any Python;
* ``mjx``: :func:`neuroevo.simulation.rollout.make_rollout` on the CPU (JAX's XLA CPU backend).

Both replays must end in the closed-loop run's final state (checked: "same worlds and
steps"). Compile/first-call time and run time are reported separately; run times are the
best of ``--reps`` runs, interleaved across the C variants so that load from other
processes hits all of them alike (the load average is recorded), with the process CPU
time of the best run beside it. MJX runs in a fresh subprocess per population (its own
compile, best of ``--reps``), killed and retried when it hangs: on this machine the
MJX-on-CPU rollout at P = 128 (not 16 or 64) several times hung for good inside XLA, all
threads asleep in ``block_until_ready``, also in a fresh process that had created no C
MuJoCo thread pool (not root-caused; jax 0.10.2 / mujoco-mjx 3.17.0).
The table also times three ways of stepping the worlds once per control tick, physics
only (``Batch.step``, ``Rollout`` per tick, ``MjData`` per world in a thread pool):
the choice the backend made.

Physics steps/s = P * T * substeps / run time; control ticks/s = P * T / run time;
robot-seconds/s = P * T * dt / run time (simulated seconds per wall second).

Usage::

    python benchmarks/bench_backends.py             # P = 16, 64, 128; T = 125 ticks (1 s)
    python benchmarks/bench_backends.py --smoke     # tiny, < 1 minute, no MJX (CI)

Writes ``benchmarks/results/backends_cpu.json`` (``--out`` to change; the smoke run
writes ``backends_cpu_smoke.json``).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from common import add_model_flags  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import mujoco.batch  # noqa: E402
import mujoco.rollout  # noqa: E402

from neuroevo.core import network  # noqa: E402
from neuroevo.simulation import modules, rollout  # noqa: E402
from neuroevo.simulation.backends import cmujoco  # noqa: E402
from neuroevo.simulation.envs import ers7  # noqa: E402


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def versions() -> dict:
    from importlib import metadata

    out = {"python": platform.python_version()}
    for pkg in ("jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def population(p: int, max_hidden: int, seed: int = 0):
    """Seed legs + coordination genome, then mutated copies (weights of present synapses
    and biases perturbed): a realistic mix of walkers and fallers."""
    leg = modules.LegLayout(max_hidden=max_hidden)
    base = modules.assemble(network.as_jax(modules.seed_leg_genome("fore", leg)),
                            network.as_jax(modules.seed_leg_genome("hind", leg)),
                            network.as_jax(modules.coordination_genome(2.2, 125.0, 1.05)))
    rng = np.random.default_rng(seed)
    w0, m0, b0 = (np.asarray(base.weights), np.asarray(base.syn_mask), np.asarray(base.bias))
    gs = [base]
    for i in range(p - 1):
        w = w0 + rng.normal(size=w0.shape).astype(np.float32) * 0.2 * (1 + i % 3) * m0
        b = b0 + rng.normal(size=b0.shape).astype(np.float32) * 0.1 * (i % 2)
        gs.append(base._replace(weights=jnp.asarray(w, jnp.float32),
                                bias=jnp.asarray(b, jnp.float32)))
    return network.stack(gs), modules.RobotLayout(leg)


def rates(p, T, substeps, dt, seconds):
    return {"physics_steps_per_s": p * T * substeps / seconds,
            "control_ticks_per_s": p * T / seconds,
            "robot_seconds_per_s": p * T * dt / seconds}


def mjx_worker(p, T, reps, scene, max_hidden):
    """(Subprocess) MJX-on-CPU rollout of the benchmark population: first call, best run."""
    env = ers7.ERS7Env(scene=scene, init_noise=0.02)
    genomes, layout = population(p, max_hidden)
    spec = rollout.make_spec(layout, ers7.default_io())
    key = jax.random.PRNGKey(0)
    t0 = time.perf_counter()
    fm = rollout.make_rollout(env, spec, T)
    r = jax.block_until_ready(fm(genomes, key, 0.5))
    first = time.perf_counter() - t0
    best, best_cpu = np.inf, np.inf
    for _ in range(reps):
        c0, t0 = time.process_time(), time.perf_counter()
        jax.block_until_ready(fm(genomes, key, 0.5))
        dt = time.perf_counter() - t0
        if dt < best:
            best, best_cpu = dt, time.process_time() - c0
    return {"first_call_s": first, "run_s": best, "run_cpu_s": best_cpu,
            "fitness": np.asarray(r.fitness).tolist(), "load_average": list(os.getloadavg())}


def _cpu_ticks(pid):
    """utime + stime of a process (clock ticks) from /proc, or None off Linux."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return int(fields[11]) + int(fields[12])
    except (OSError, IndexError, ValueError):
        return None


def run_mjx_worker(p, T, reps, scene, max_hidden, timeout_s=900, idle_s=45, tries=3):
    """Run :func:`mjx_worker` in a fresh process, killed and retried (``tries`` times in
    all) if it runs past ``timeout_s`` or uses < 2 % of a core for ``idle_s`` (the hang
    of the module docstring: every thread asleep). Returns its dict, or None."""
    import subprocess
    import tempfile

    cmd = [sys.executable, str(Path(__file__).resolve()), "--_mjx-worker",
           json.dumps([p, T, reps, scene, max_hidden])]
    for attempt in range(tries):
        with tempfile.TemporaryFile("w+") as fout, tempfile.TemporaryFile("w+") as ferr:
            proc = subprocess.Popen(cmd, stdout=fout, stderr=ferr, text=True)
            t0 = time.perf_counter()
            hz = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
            w_cpu, w_start = _cpu_ticks(proc.pid), t0      # idle-detection window
            why = None
            while proc.poll() is None:
                time.sleep(1.0)
                now, cpu = time.perf_counter(), _cpu_ticks(proc.pid)
                if now - t0 > timeout_s:
                    why = f"ran past {timeout_s} s"
                elif cpu is not None and w_cpu is not None and now - w_start > idle_s:
                    # a hung XLA process still wakes a timer thread now and then
                    if (cpu - w_cpu) / hz < 0.02 * (now - w_start):
                        why = f"hung (< 2 % of a core for {idle_s} s)"
                    w_cpu, w_start = cpu, now
                if why:
                    proc.kill()
                    proc.wait()
                    break
            fout.seek(0)
            ferr.seek(0)
            stdout, stderr = fout.read(), ferr.read()
        if why is None:
            for line in stdout.splitlines()[::-1]:
                if line.startswith("MJX_RESULT "):
                    res = json.loads(line[len("MJX_RESULT "):])
                    res["tries"] = attempt + 1
                    return res
            why = f"failed (rc {proc.returncode}): {stderr[-1500:]}"
        print(f"MJX worker P={p}, try {attempt + 1}: {why}", file=sys.stderr, flush=True)
    return None


def bench_stepping(m, init_rows, controls, sub, nthread, reps):
    """Physics only, one C call per control tick (what a closed loop needs), three ways:
    ``mujoco.batch.Batch.step`` (the backend's choice), ``mujoco.rollout.Rollout`` per
    tick (state rows in and out), one ``MjData`` per world in a ``ThreadPoolExecutor``
    (``mj_step`` releases the GIL). Returns the best run times, s."""
    from concurrent.futures import ThreadPoolExecutor

    p, nsteps, nu = controls.shape
    T = nsteps // sub
    spec_full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nstate = init_rows.shape[1]
    out = {}

    bb = mujoco.batch.Batch(m, p, nthread=nthread)
    bctrl = bb.bind("ctrl")

    def load_batch():   # FULLPHYSICS rows: time, qpos, qvel, (act: none), ...
        bb.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
        bb.bind("qpos")[:] = init_rows[:, 1:1 + m.nq]
        bb.bind("qvel")[:] = init_rows[:, 1 + m.nq:1 + m.nq + m.nv]
        bb.forward()

    def run_batch():
        for t in range(T):
            bctrl[:] = controls[:, t * sub]
            bb.step(nstep=sub)

    roll = mujoco.rollout.Rollout(nthread=nthread)
    datas = [mujoco.MjData(m) for _ in range(nthread)]
    st = np.empty((p, sub, nstate))
    sens = np.empty((p, sub, m.nsensordata))

    def run_rollout():
        s0 = init_rows.copy()
        for t in range(T):
            roll.rollout(m, datas, s0, controls[:, t * sub:(t + 1) * sub], state=st,
                         sensordata=sens)
            s0[:] = st[:, -1]

    worlds = [mujoco.MjData(m) for _ in range(p)]
    pool = ThreadPoolExecutor(nthread)
    chunks = np.array_split(np.arange(p), nthread)

    def load_worlds():
        for i, dd in enumerate(worlds):
            mujoco.mj_setState(m, dd, init_rows[i], spec_full)

    def chunk(idx, t):
        for i in idx:
            dd = worlds[i]
            dd.ctrl[:] = controls[i, t * sub]
            mujoco.mj_step(m, dd, sub)

    def run_pool():
        for t in range(T):
            list(pool.map(chunk, chunks, [t] * len(chunks)))

    cases = {"batch_step_per_tick": (load_batch, run_batch),
             "rollout_per_tick": (lambda: None, run_rollout),
             "threadpool_mjdata_per_tick": (load_worlds, run_pool)}
    for _ in range(reps):
        for name, (load, run) in cases.items():
            load()
            t0 = time.perf_counter()
            run()
            out[name] = min(out.get(name, np.inf), time.perf_counter() - t0)
    pool.shutdown()
    roll.close()
    return out


def bench_one(env, spec, genomes, p, T, reps, nthread, do_mjx, scene, max_hidden):
    key = jax.random.PRNGKey(0)
    sub, dt = env.substeps, env.dt
    m = env.mj_model
    out = {"population": p, "ticks": T, "substeps": sub,
           "physics_steps": p * T * sub}

    # --- C backend (closed loop), all worlds stepped every tick
    t0 = time.perf_counter()
    fc = cmujoco.make_rollout_cmujoco(env, spec, T, nthread=nthread, mask_done=False)
    res = jax.block_until_ready(fc(genomes, key, 0.5))
    c_first = time.perf_counter() - t0
    # record the set points of the closed-loop run (for the open-loop replays)
    ctrl_log = np.zeros((T, p, m.nu))

    def hook(t, w):
        ctrl_log[t] = w.ctrl

    fc(genomes, key, 0.5, _hook=hook)
    w = fc.worlds(p)
    final_qpos = w.qpos.copy()
    assert fc.timings["ticks_run"] == T, "a world diverged: no common workload"

    # default (masked) C backend; the jitted JAX network tick (controller='jax')
    fcm = cmujoco.make_rollout_cmujoco(env, spec, T, nthread=nthread)
    fcm(genomes, key, 0.5)
    fcn = cmujoco.make_rollout_cmujoco(env, spec, T, nthread=nthread, mask_done=False,
                                       controller="jax")
    t0 = time.perf_counter()
    fcn(genomes, key, 0.5)
    cn_first = time.perf_counter() - t0

    # initial states of the same worlds (mjSTATE_FULLPHYSICS rows for mujoco.rollout)
    q_init = np.asarray(fc._initial_joints(key, p), np.float64)
    d = mujoco.MjData(m)
    spec_full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nstate = mujoco.mj_stateSize(m, spec_full)
    init_rows = np.zeros((p, nstate))
    for i in range(p):
        mujoco.mj_resetDataKeyframe(m, d, fc._key_id)
        d.qpos[:] = fc._home_qpos
        d.qpos[fc._qpos_adr] = q_init[i]
        d.qvel[:] = 0.0
        d.ctrl[:] = fc._home_ctrl
        mujoco.mj_forward(m, d)
        mujoco.mj_getState(m, d, init_rows[i], spec_full)
    controls = np.ascontiguousarray(np.repeat(ctrl_log.transpose(1, 0, 2), sub, axis=1))
    roll = mujoco.rollout.Rollout(nthread=nthread)
    datas = [mujoco.MjData(m) for _ in range(nthread)]
    r_state = np.empty((p, T * sub, nstate))
    r_sens = np.empty((p, T * sub, m.nsensordata))

    def bare_rollout():
        roll.rollout(m, datas, init_rows, controls, state=r_state, sensordata=r_sens)

    bb = mujoco.batch.Batch(m, p, nthread=nthread)
    bq = bb.bind("qpos")

    def batch_reset():
        bb.reset(keyframe=fc._key_id, stage=mujoco.mjtStage.mjSTAGE_NONE)
        bq[:] = fc._home_qpos
        bq[:, fc._qpos_adr] = q_init
        bb.bind("qvel")[:] = 0.0
        bb.bind("ctrl")[:] = fc._home_ctrl
        bb.forward()

    def bare_batch():
        bb.rollout(T * sub, control=controls, record=())

    # first calls (thread pool start, checks) and the "same worlds" check
    bare_rollout()
    # mjSTATE_FULLPHYSICS rows: time, qpos, qvel, ...; the last row is after the last step
    same_rollout = float(np.max(np.abs(r_state[:, -1, 1:1 + m.nq] - final_qpos)))
    batch_reset()
    bare_batch()
    same_batch = float(np.max(np.abs(bq - final_qpos)))

    mjx = run_mjx_worker(p, T, reps, scene, max_hidden) if do_mjx else None
    mjx_first = mjx["first_call_s"] if mjx else None
    if mjx:
        out["mjx_vs_c_max_abs_fitness_diff"] = float(np.max(np.abs(
            np.asarray(mjx["fitness"]) - np.asarray(res.fitness))))
        out["mjx_vs_c_same_ranking"] = bool(np.array_equal(
            np.argsort(-np.asarray(mjx["fitness"]), kind="stable"),
            np.argsort(-np.asarray(res.fitness), kind="stable")))
        out["mjx_load_average"] = mjx["load_average"]
        out["mjx_worker_tries"] = mjx["tries"]
    elif do_mjx:
        out["mjx_error"] = "MJX worker failed, hung or timed out on every try (see stderr)"

    cases = {
        "cmujoco": lambda: jax.block_until_ready(fc(genomes, key, 0.5)),
        "bare_rollout": bare_rollout,
        "bare_batch": bare_batch,
        "cmujoco_jax_tick": lambda: jax.block_until_ready(fcn(genomes, key, 0.5)),
        "cmujoco_masked": lambda: jax.block_until_ready(fcm(genomes, key, 0.5)),
    }
    best = {k: np.inf for k in cases}
    cpu = {k: np.inf for k in cases}      # process CPU time (all threads) of the best run
    for _ in range(reps):                  # interleaved: load hits every backend alike
        for name, run in cases.items():
            if name == "bare_batch":
                batch_reset()
            c0, t0 = time.process_time(), time.perf_counter()
            run()
            dt_wall, dt_cpu = time.perf_counter() - t0, time.process_time() - c0
            if dt_wall < best[name]:
                best[name], cpu[name] = dt_wall, dt_cpu
    masked_steps = fcm.timings["physics_steps"]
    if mjx:
        best["mjx"], cpu["mjx"] = mjx["run_s"], mjx["run_cpu_s"]
    roll.close()
    step_alt = bench_stepping(m, init_rows, controls, sub, nthread, reps)
    out["physics_only_per_tick_s"] = step_alt
    out["physics_only_per_tick_steps_per_s"] = {k: p * T * sub / v for k, v in step_alt.items()}

    out["same_worlds_max_abs_qpos_diff"] = {"bare_rollout": same_rollout,
                                            "bare_batch": same_batch}
    out["compile_or_first_call_s"] = {"cmujoco": c_first, "cmujoco_jax_tick": cn_first,
                                      "mjx": mjx_first}
    out["compile_s_estimate"] = {   # first call minus a steady-state call
        k: (v - best[k]) if v is not None else None
        for k, v in out["compile_or_first_call_s"].items()}
    out["run_s"] = {k: float(v) for k, v in best.items()}
    out["run_cpu_s"] = {k: float(v) for k, v in cpu.items()}
    out["rates"] = {k: rates(p, T, sub, dt, v) for k, v in best.items()}
    out["cmujoco_masked_physics_steps_run"] = int(masked_steps)
    out["cmujoco_breakdown_s"] = {k: v for k, v in fc.timings.items()}
    c = best["cmujoco"]
    out["ratios"] = {
        "cmujoco_over_bare_rollout": best["bare_rollout"] / c,
        "cmujoco_over_bare_batch": best["bare_batch"] / c,
        "cmujoco_jax_tick_over_bare_rollout": best["bare_rollout"] / best["cmujoco_jax_tick"],
        "cmujoco_jax_tick_over_bare_batch": best["bare_batch"] / best["cmujoco_jax_tick"],
        "cmujoco_over_mjx": (best["mjx"] / c) if "mjx" in best else None,
        "cmujoco_over_mjx_cpu_time": (cpu["mjx"] / cpu["cmujoco"]) if "mjx" in cpu else None,
    }
    return out


def build_parser() -> argparse.ArgumentParser:
    """The command line of this benchmark (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pops", default="16,64,128",
                    help="population sizes P, comma separated (default: %(default)s)")
    ap.add_argument("--ticks", type=int, default=125,
                    help="control ticks per rollout, 8 ms each (default: %(default)s = 1 s)")
    ap.add_argument("--reps", type=int, default=5,
                    help="timed runs per backend, the best kept (default: %(default)s)")
    ap.add_argument("--nthread", type=int, default=None,
                    help="C MuJoCo threads (default: all CPUs)")
    add_model_flags(ap, scene="ers7_scene.xml")
    ap.add_argument("--no-mjx", action="store_true",
                    help="skip the MJX-on-CPU backend (default: MJX runs, except with "
                         "--smoke)")
    ap.add_argument("--mjx", action="store_true",
                    help="run MJX also with --smoke (default: off)")
    ap.add_argument("--smoke", action="store_true",
                    help="tiny run for CI (P = 4, 8; 25 ticks; 1 rep; no MJX): < 1 minute")
    ap.add_argument("--out", default=None,
                    help="JSON output path (default: benchmarks/results/backends_cpu.json, "
                         "with --smoke backends_cpu_smoke.json)")
    ap.add_argument("--_mjx-worker", dest="mjx_worker", default=None, help=argparse.SUPPRESS)
    return ap


def main(argv=None):
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.mjx_worker:
        res = mjx_worker(*json.loads(args.mjx_worker))
        print("MJX_RESULT " + json.dumps(res), flush=True)
        return res

    if args.smoke:
        pops, T, reps = [4, 8], 25, 1
        do_mjx = args.mjx
        out_path = args.out or ROOT / "benchmarks/results/backends_cpu_smoke.json"
    else:
        pops, T, reps = [int(x) for x in args.pops.split(",")], args.ticks, args.reps
        do_mjx = not args.no_mjx
        out_path = args.out or ROOT / "benchmarks/results/backends_cpu.json"
    nthread = args.nthread or os.cpu_count() or 1

    env = ers7.ERS7Env(scene=args.scene, init_noise=0.02)
    t_start = time.perf_counter()
    load0 = os.getloadavg()
    rows = []
    for p in pops:
        genomes, layout = population(p, args.max_hidden)
        spec = rollout.make_spec(layout, ers7.default_io())
        rows.append(bench_one(env, spec, genomes, p, T, reps, nthread, do_mjx, args.scene,
                              args.max_hidden))
        print(f"P={p}: done ({time.perf_counter() - t_start:.0f} s)", file=sys.stderr, flush=True)

    report = {
        "benchmark": "bench_backends",
        "device": {"kind": "cpu", "cpu": cpu_name(), "cores": os.cpu_count(),
                   "jax_default_backend": jax.default_backend(),
                   "platform": platform.platform()},
        "versions": versions(),
        "config": {"scene": args.scene, "ticks": T, "substeps": env.substeps,
                   "control_dt_s": env.dt, "timestep_s": float(env.mj_model.opt.timestep),
                   "nthread": nthread, "reps": reps, "max_hidden": args.max_hidden,
                   "populations": pops, "smoke": bool(args.smoke), "mjx": do_mjx},
        "load_average_before_after": [list(load0), list(os.getloadavg())],
        "results": rows,
        "wall_s": time.perf_counter() - t_start,
    }
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(report, indent=2))

    # ---- table
    print(f"\nC MuJoCo backend vs bare C MuJoCo vs MJX-on-CPU -- {cpu_name()}, "
          f"{os.cpu_count()} cores, nthread={nthread}; T={T} ticks x {env.substeps} "
          f"substeps ({T * env.dt:g} s), best of {reps}; load avg "
          f"{load0[0]:.1f} -> {os.getloadavg()[0]:.1f}")
    hdr = (f"{'P':>5} {'backend':<17} {'first call s':>12} {'run s':>8} {'cpu s':>7} "
           f"{'steps/s':>10} {'ticks/s':>9} {'robot-s/s':>9}")
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        p = r["population"]
        for k in ("cmujoco", "cmujoco_jax_tick", "cmujoco_masked", "bare_batch",
                  "bare_rollout", "mjx"):
            if k not in r["rates"]:
                continue
            rt = r["rates"][k]
            first = r["compile_or_first_call_s"].get(k)
            first = f"{first:12.2f}" if first is not None else f"{'':>12}"
            name = {"cmujoco_masked": "cmujoco (masked)",
                    "cmujoco_jax_tick": "cmujoco (jax tick)"}.get(k, k)
            note = ""
            if k == "cmujoco_masked":
                # steps actually run (fallen worlds are not stepped): its own rate
                note = f"  ({r['cmujoco_masked_physics_steps_run']} of {r['physics_steps']} steps run)"
            print(f"{p:>5} {name:<17} {first} {r['run_s'][k]:8.3f} {r['run_cpu_s'][k]:7.3f} "
                  f"{rt['physics_steps_per_s']:10.0f} {rt['control_ticks_per_s']:9.0f} "
                  f"{rt['robot_seconds_per_s']:9.1f}{note}")
        alt = r["physics_only_per_tick_steps_per_s"]
        print(f"{'':>5} physics only, one C call per tick (steps/s): "
              + ", ".join(f"{k} {v:.0f}" for k, v in alt.items()))
        ra = r["ratios"]
        mj = (f"{ra['cmujoco_over_mjx']:.1f}x (cpu time {ra['cmujoco_over_mjx_cpu_time']:.1f}x)"
              if ra["cmujoco_over_mjx"] else "n/a")
        print(f"{'':>5} ratios: cmujoco / bare rollout {ra['cmujoco_over_bare_rollout']:.2f}x, "
              f"/ bare batch {ra['cmujoco_over_bare_batch']:.2f}x, / mjx {mj}; "
              f"jax tick / bare rollout {ra['cmujoco_jax_tick_over_bare_rollout']:.2f}x, "
              f"/ bare batch {ra['cmujoco_jax_tick_over_bare_batch']:.2f}x")
    print(f"\nwrote {out_path}")
    return report


if __name__ == "__main__":
    main()
