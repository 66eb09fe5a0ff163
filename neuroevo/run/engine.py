"""The evolution run: generations, logs, run-time settings, checkpoints, export.

One generation is one device program (:mod:`neuroevo.evolution.generation`): pairing, assembly,
the rollout of every team of every island over K common starts (plus the last
candidate on fresh starts), the best-record update, ENS3 tell and the ring migration;
on MJX jitted as a whole (``scan_generations`` of them per host round trip), on the C
backend as jitted ``prepare`` / ``finish`` around the host rollout. The host only reads
``settings.yaml``, logs and checkpoints. Keys are ``fold_in(key(seed), g)``, so a
resumed run repeats the uninterrupted one exactly.

A run folder holds ``config.yaml`` (resolved), ``settings.yaml`` (edit while it runs),
``log.jsonl`` (one line per generation), ``checkpoints/`` (orbax), ``best.json`` and
``best.cpp`` (the controller) and ``summary.json``; :func:`neuroevo.run.report.main_job`
(``experiments/aibo_walk.py``) then measures and tunes it and adds ``plots/``.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
import jax
import jax.numpy as jnp
import numpy as np

from neuroevo.run import config as config_lib
from neuroevo.core import network, physics
from neuroevo.core.files import atomic_write_text
from neuroevo.evolution import coevolution, generation
from neuroevo.evolution import settings as settings_lib
from neuroevo.run import checkpoint
from neuroevo.simulation import compaction, decompose, modules, randomization
from neuroevo.simulation import ball, rollout
from neuroevo.simulation.envs import ers7

POPULATIONS = coevolution.POPULATIONS

# The run state and its best record live with the device program (neuroevo.evolution.generation).
RunState = generation.RunState


@dataclass
class Experiment:
    """Host-side handles of one run: compiled functions, layouts, the environment."""

    cfg: config_lib.RunConfig

    def __post_init__(self):
        cfg = self.cfg.validate()
        from neuroevo.simulation import backends

        self.leg_layout = modules.LegLayout(max_hidden=cfg.max_hidden)
        ball_task = cfg.task == "follow-ball"   # the tropism inputs (neuroevo/simulation/ball.py)
        self.layout = modules.RobotLayout(self.leg_layout, ball.tropism.N_INPUTS if ball_task else 0)
        self.spec = rollout.make_spec(self.layout, ball.io_map() if ball_task else ers7.default_io())
        self.backend = backends.resolve_backend(cfg.backend)
        # MJX physics (jax / MuJoCo Warp); the C backend simulates with C MuJoCo
        self.physics = physics.resolve(cfg.physics) if self.backend == "mjx" else "jax"
        self.env = ers7.ERS7Env(scene=cfg.scene, init_noise=cfg.init_noise,
                                timestep=cfg.timestep, physics=self.physics)
        if self.backend == "mjx":
            physics.announce(self.physics)
        # MJX: the population axis is split over all local devices (one device: the same
        # code path with a trivial mesh); across hosts call jax.distributed.initialize()
        # first and the mesh spans every process's devices.
        self.sharding = rollout.population_sharding() if self.backend == "mjx" else None
        kw = {"sharding": self.sharding} if self.sharding is not None else {}
        if ball_task:
            kw["task"] = ball.BallTask(   # camera rate, delay, noise drawn with --dr
                self.env.mj_model, camera_ranges=ball.tropism.CameraRanges() if cfg.dr else None)
        self.rollout = backends.make_population_rollout(
            self.backend, self.env, self.spec, cfg.n_ticks, square=cfg.square, **kw)
        # latency and domain randomisation (None: off), traced arguments of the program
        self.randomization = randomization.from_config(cfg)
        n_dev = self.sharding.mesh.size if self.sharding is not None else 1
        self.plan = generation.Plan(islands=cfg.islands, starts=cfg.starts,
                                   confirm_starts=cfg.confirm_starts,
                                   migrate_every=cfg.migrate_every, scheme=cfg.pairing,
                                   pad_multiple=n_dev, seed=cfg.seed,
                                   objective=cfg.objective, objective_k=cfg.objective_k,
                                   objective_q=cfg.objective_q,
                                   widen_generations=cfg.dr_widen_generations)
        # MJX: one device program per generation (several with scan_generations > 1)
        mjx = self.backend == "mjx"
        masked = mjx and cfg.rollout_capacity < 1      # the live rows first, in fewer rows
        evo_rollout = (compaction.compacted(self.rollout, cfg.rollout_capacity, n_dev)
                       if masked else self.rollout)
        self.step = (generation.make_generation(self.plan, evo_rollout, masked=masked) if mjx
                     else generation.make_host_generation(self.plan, evo_rollout))
        self.scan = max(1, int(cfg.scan_generations)) if mjx else 1
        self.step_many = (generation.make_generation(self.plan, evo_rollout, scan=self.scan,
                                                     masked=masked)
                          if self.scan > 1 else None)

    # ------------------------------------------------------------------ state
    def initial_state(self) -> RunState:
        cfg = self.cfg
        key = jax.random.PRNGKey(cfg.seed)
        seeds = (decompose.module_genomes(cfg.init_controller, self.layout)
                 if cfg.init_controller else
                 modules.seed_genomes(self.leg_layout, cfg.cpg_freq_hz, float(ers7.CONTROL_HZ),
                                      cfg.cpg_alpha, tropism=self.layout.tropism))
        var = {n: coevolution.variation_params(
            n, cfg.max_hidden, cfg.variation, cfg.coord_weight_limit, p_w=cfg.leg_p_w,
            sigma_w=cfg.leg_sigma_w, p_b=cfg.leg_p_b, sigma_b=cfg.leg_sigma_b) for n in POPULATIONS}
        sel = {n: coevolution.selection_params(
            n, cost_neuron=cfg.cost_neuron, cost_synapse=cfg.cost_synapse, gamma=cfg.gamma,
            mean_size=cfg.mean_size, memory=cfg.memory) for n in POPULATIONS}
        evo = generation.init_islands(jax.random.fold_in(key, 10_000_019), seeds, cfg.islands,
                                     cfg.slots, cfg.initial_size, var)
        params = generation.island_params(coevolution.Params(var, sel), cfg.islands)
        return self.place(generation.init_run_state(evo, params, seeds, cfg.alpha))

    def place(self, state: RunState) -> RunState:
        """``state`` on the device(s) as the generation program returns it: on MJX
        replicated over the population mesh. jit specialises on its inputs' shardings, so a
        state given otherwise (the initial one, a restored checkpoint) would compile the
        whole generation a second time at generation 1 (≈ 70 s on an H100, measured)."""
        if self.sharding is None:
            return jax.tree.map(jnp.asarray, state)
        from jax.sharding import NamedSharding, PartitionSpec

        return rollout.put_global(state, NamedSharding(self.sharding.mesh, PartitionSpec()))

    # ------------------------------------------------------------- generation
    def _host_metrics(self, m: dict, t_sim: float) -> dict:
        m["best_speed_cm_s"] = 100.0 * m["best_distance_m"] / self.cfg.episode_s \
            if m["best_distance_m"] is not None else None
        m["sim_seconds"] = round(t_sim, 4)
        return m

    def generation(self, state: RunState, gen: int):
        """Run generation ``gen``; returns (new state, metrics dict)."""
        t0 = time.perf_counter()
        state, m = self.step(state, jnp.asarray(gen, jnp.int32), self.randomization)
        m = generation.metrics_to_host(jax.block_until_ready(m))
        return state, self._host_metrics(m, time.perf_counter() - t0)

    def generations(self, state: RunState, gen: int):
        """Run ``self.scan`` generations from ``gen`` in one device call (MJX with
        ``scan_generations > 1``); returns (state, [metrics of each])."""
        t0 = time.perf_counter()
        state, m = self.step_many(state, jnp.asarray(gen, jnp.int32), self.randomization)
        m = jax.block_until_ready(m)
        dt = (time.perf_counter() - t0) / self.scan
        return state, [self._host_metrics(generation.metrics_to_host(m, i), dt)
                       for i in range(self.scan)]

    def export_best(self, state: RunState, run_dir, name: str = "best") -> Path:
        """Write ``<name>.json`` (neuroevo-controller/1) and ``<name>.cpp`` of the kept
        best composite."""
        from neuroevo.core import cpp, export
        from neuroevo.simulation.backends import device_description

        cfg = self.cfg
        best = state.best
        net = jax.tree.map(np.asarray, modules.assemble(best.fore, best.hind, best.coord))
        ctrl = network.to_controller(net, self.spec)
        d = export.to_dict(ctrl._replace(info=ctrl.info.replace(
            model=f"models/{cfg.eval_scene}")), metadata={
                "generation": int(best.generation), "fitness": float(best.fitness),
                "seed": cfg.seed, "cpg_freq_hz": cfg.cpg_freq_hz, "scene": cfg.scene,
                "backend": self.backend, "command": config_lib.run_command(cfg),
                "device": device_description(self.backend),
                **({"physics": self.physics} if self.backend == "mjx" else {})})
        path = export.save_controller(d, Path(run_dir) / f"{name}.json")
        cpp.save_cpp(export.load_controller(path), Path(run_dir) / f"{name}.cpp")
        return path


def _write_jsonl(path: Path, rows):
    with open(path, "a") as f:
        for r in rows:
            f.write(json.dumps(r) + "\n")
        f.flush()
        os.fsync(f.fileno())


def _truncate_log(path: Path, upto_gen: int):
    """Keep only log lines of generations < upto_gen (after a resume)."""
    if not path.exists():
        return
    keep = []
    for line in path.read_text().splitlines():
        try:
            if json.loads(line)["generation"] < upto_gen:
                keep.append(line)
        except (ValueError, KeyError):
            pass
    atomic_write_text(path, "".join(x + "\n" for x in keep))


def _run_config(cfg: config_lib.RunConfig, resume: bool, log):
    """(config, run folder): the folder is created; on resume its ``config.yaml`` wins
    (differing flags are logged and ignored, ``progress`` is the caller's). The config
    is saved to the folder."""
    cfg = cfg.validate()
    run_dir = Path(cfg.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    cfg_path = run_dir / "config.yaml"
    if resume and cfg_path.exists():
        saved = config_lib.load_config(cfg_path)
        new = cfg.to_dict()
        diff = {k: (v, new[k]) for k, v in saved.to_dict().items()
                if k != "progress" and new[k] != v}
        if diff:
            log(f"note: resuming with the run folder's config; ignoring differing flags {diff}")
        cfg = config_lib.RunConfig(**{**saved.to_dict(), "progress": cfg.progress})
    config_lib.save_config(cfg, cfg_path)
    return cfg, run_dir


def _start(exp: Experiment, mgr, state: RunState, run_dir: Path, resume: bool, log):
    """(state, first generation): on resume the latest usable checkpoint, placed as the
    generation program wants it (:meth:`Experiment.place`; else ``state`` from generation
    0); a fresh run refuses a folder that already holds checkpoints."""
    if resume:
        got = checkpoint.restore_latest(mgr, state, warn=log)
        if got is None:
            log(f"no usable checkpoint in {run_dir / 'checkpoints'}; starting from generation 0")
            return state, 0
        step, state, meta = got
        start = int(meta["next_generation"])
        log(f"resumed from checkpoint {step}: continuing at generation {start}")
        return exp.place(state), start
    if (run_dir / "checkpoints").exists() and mgr.all_steps():
        raise FileExistsError(f"{run_dir} already holds checkpoints; pass --resume to continue "
                              f"or choose another --run-dir")
    return state, 0


def _read_settings(state: RunState, settings_path: Path, applied: dict, gen: int, log):
    """Run-time settings, read between generations (ISEE style): ``settings.yaml`` is
    applied to ``state`` when it differs from ``applied`` (the last values read); a bad
    file keeps the old values (its error logged once). Returns (state, applied)."""
    try:
        parsed = settings_lib.parse_settings(settings_path, POPULATIONS)
        if parsed != applied:
            params, alpha = settings_lib.apply_settings(state.params, state.alpha, parsed)
            state = state._replace(params=params, alpha=alpha)
            log(f"generation {gen}: applied settings {dict((('.'.join(filter(None, k))), v) for k, v in parsed.items())}")
            applied = parsed
    except settings_lib.SettingsError as e:
        if str(e) != applied.get("__error__"):
            log(f"generation {gen}: settings not applied, old values kept: {e}")
        applied = {**applied, "__error__": str(e)}
    return state, applied


def _show(rows, bar, log):
    """Progress of the generations ``rows``: the bar's postfix, or with the bar disabled
    every 10th generation's metrics logged."""
    for m in rows:
        if not bar.disable:
            bar.update(1)
            bar.set_postfix(best=f"{(m['best_fitness'] or 0):.4g}",
                            mean=f"{(m['mean_fitness'] or 0):.4g}",
                            kept=f"{m['best_so_far']:.4g}",
                            speed=f"{(m['best_speed_cm_s'] or 0):.1f}cm/s")
        elif m["generation"] % 10 == 0:
            log(json.dumps(m))


def _best_fields(best: generation.BestRecord) -> dict:
    return {"best_fitness": float(best.fitness), "best_generation": int(best.generation),
            "best_distance_m": float(best.distance)}


#: Why the summary's best_fitness may differ from the log's last best_so_far.
BEST_FITNESS_NOTE = ("best_fitness is the record's mean fitness over confirm_starts fresh "
                     "starts; a generation's candidate is confirmed in the next generation, "
                     "so the last one's is confirmed after the loop and replaces the "
                     "log's last best_so_far when it beats it (best_replaced_at_finish)")


def _summary(exp: Experiment, state: RunState, run_dir: Path, gen: int, stopped: bool,
             finish: bool, log) -> dict:
    """The run's summary after generation ``gen``; unless ``stopped`` (by ``stop_after``)
    it is written to ``summary.json``, with ``finish`` after the last candidate's
    confirmation and the export of ``best.json`` / ``best.cpp``
    (:meth:`Experiment.export_best`; measuring it: :func:`neuroevo.run.report.finish_run`)."""
    summary = {"run_dir": str(run_dir), "generations": exp.cfg.generations,
               **_best_fields(state.best), "backend": exp.backend, "generations_run": gen}
    if stopped:
        return summary | {"stopped_at": gen}
    if finish:
        logged = float(state.best.fitness)   # the log's last best_so_far
        state = generation.confirm_last(state, exp.plan, gen, exp.rollout, exp.backend != "mjx",
                                       randomization=exp.randomization)
        summary |= {**_best_fields(state.best), "best_fitness_spread": float(state.best.spread),
                    "last_logged_best_so_far": logged,
                    "best_replaced_at_finish": bool(float(state.best.fitness) != logged),
                    "best_fitness_note": BEST_FITNESS_NOTE}
        exp.export_best(state, run_dir)
    atomic_write_text(run_dir / "summary.json", json.dumps(summary, indent=2))
    return summary


def run(cfg: config_lib.RunConfig, resume: bool = False, finish: bool = True,
        stop_after: int | None = None, log=print) -> dict:
    """Run (or resume) an evolution; returns the summary dict.

    ``stop_after``: stop (as if killed) after that many generations of this call,
    without the final export; used by tests of resume.
    """
    cfg, run_dir = _run_config(cfg, resume, log)
    exp = Experiment(cfg)
    state = exp.initial_state()
    mgr = checkpoint.manager(run_dir / "checkpoints", keep=cfg.keep_checkpoints)
    state, start = _start(exp, mgr, state, run_dir, resume, log)
    log_path = run_dir / "log.jsonl"
    _truncate_log(log_path, start)
    settings_path = settings_lib.write_template(run_dir, state.alpha, state.params)
    applied = {}

    from tqdm.auto import tqdm

    bar = tqdm(total=cfg.generations, initial=start, unit="gen", dynamic_ncols=True,
               disable=not cfg.progress)
    t_start = time.perf_counter()
    gen = start
    while gen < cfg.generations:
        state, applied = _read_settings(state, settings_path, applied, gen, log)
        if exp.step_many is not None and gen + exp.scan <= cfg.generations:
            state, rows = exp.generations(state, gen)
        else:
            state, m = exp.generation(state, gen)
            rows = [m]
        for m in rows:
            m["wall_seconds"] = round(time.perf_counter() - t_start, 3)
        _write_jsonl(log_path, rows)
        _show(rows, bar, log)
        first, gen = gen, gen + len(rows)
        over_budget = cfg.time_budget_min > 0 and \
            time.perf_counter() - t_start > 60.0 * cfg.time_budget_min
        crossed = gen // cfg.checkpoint_every > first // cfg.checkpoint_every
        if crossed or gen == cfg.generations or over_budget:
            checkpoint.save(mgr, gen, state, {"next_generation": gen})
        if over_budget:
            log(f"time budget of {cfg.time_budget_min} min reached after generation {gen - 1}")
            break
        if stop_after is not None and gen - start >= stop_after:
            break
    bar.close()
    mgr.close()
    return _summary(exp, state, run_dir, gen, stop_after is not None and gen < cfg.generations,
                    finish, log)
