"""The evolution run: generations, logs, run-time settings, checkpoints, export.

One generation (all of it pure and jitted except the host bookkeeping)::

    key_g = fold_in(key(seed), g)                      # so a resumed run repeats exactly
    pairing  = coevolution.pairing(state, k1, scheme)  # who is evaluated with whom
    batch    = coevolution.assemble_batch(state, pairing)   # (E, ...) robot networks
    result   = rollout(batch, k2, alpha)               # eq. 2, MJX or C MuJoCo
    state    = coevolution.tell(state, k3, result.fitness, pairing)  # ENS3 sel. + var.

A run folder holds ``config.yaml`` (resolved), ``settings.yaml`` (edit while it runs),
``log.jsonl`` (one line per generation), ``checkpoints/`` (orbax), ``best.json`` and
``best.cpp`` (the controller), ``plots/`` and ``summary.json``.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from neuroevo import checkpoint, coevolution, config as config_lib, modules, network, rollout
from neuroevo import selection, settings as settings_lib, variation
from neuroevo.envs import ers7

POPULATIONS = ("fore", "hind", "coord")


class BestRecord(NamedTuple):
    """The best composite evaluated so far (by eq. 2 fitness F)."""

    fore: network.Genome
    hind: network.Genome
    coord: network.Genome
    fitness: jax.Array      # ()
    distance: jax.Array     # () m
    generation: jax.Array   # () int32


class RunState(NamedTuple):
    """Everything a checkpoint holds (all arrays)."""

    evo: coevolution.CoevoState
    best: BestRecord
    alpha: jax.Array        # () eq. 2 alpha currently in force


def _variation_params(cfg: config_lib.RunConfig, kind: str):
    base = variation.gentle_variation_params() if cfg.variation == "gentle" \
        else variation.default_variation_params()
    if kind == "coord":
        # The CPG's structure is fixed (paper section 2): only biases and the
        # connector -> CPG feedback weights change, with small steps and |w| <= 0.08.
        base = base._replace(
            sigma_w=jnp.asarray(0.01, jnp.float32), sigma_b=jnp.asarray(0.003, jnp.float32),
            limit_w=jnp.asarray(cfg.coord_weight_limit, jnp.float32),
            limit_b=jnp.asarray(0.05, jnp.float32),
            p_insert_synapse=jnp.asarray(0.0, jnp.float32),
            p_insert_neuron=jnp.asarray(0.0, jnp.float32),
            p_delete_synapse=jnp.asarray(0.0, jnp.float32),
            p_delete_neuron=jnp.asarray(0.0, jnp.float32),
            max_hidden=jnp.asarray(0, jnp.int32))
    else:
        # variation counts the connector as a hidden neuron: +1 so that cfg.max_hidden
        # evolved hidden neurons fit
        base = base._replace(max_hidden=jnp.asarray(cfg.max_hidden + 1, jnp.int32))
        for field, value in (("p_w", cfg.leg_p_w), ("sigma_w", cfg.leg_sigma_w),
                             ("p_b", cfg.leg_p_b), ("sigma_b", cfg.leg_sigma_b)):
            if value is not None:
                base = base._replace(**{field: jnp.asarray(value, jnp.float32)})
    return base


def _selection_params(cfg: config_lib.RunConfig, kind: str):
    cost_n, cost_s = (0.0, 0.0) if kind == "coord" else (cfg.cost_neuron, cfg.cost_synapse)
    return selection.default_selection_params(cost_neuron=cost_n, cost_synapse=cost_s,
                                              gamma=cfg.gamma, mean_size=cfg.mean_size)


@dataclass
class Experiment:
    """Host-side handles of one run: compiled functions, layouts, the environment."""

    cfg: config_lib.RunConfig

    def __post_init__(self):
        cfg = self.cfg.validate()
        from neuroevo import backends

        self.leg_layout = modules.LegLayout(max_hidden=cfg.max_hidden)
        self.layout = modules.RobotLayout(self.leg_layout)
        self.io = ers7.default_io()
        self.spec = rollout.make_spec(self.layout, self.io)
        self.env = ers7.ERS7Env(scene=cfg.scene, init_noise=cfg.init_noise)
        self.backend = backends.resolve_backend(cfg.backend)
        # MJX: the population axis is split over all local devices (one device: the same
        # code path with a trivial mesh); across hosts call jax.distributed.initialize()
        # first and the mesh spans every process's devices.
        self.sharding = rollout.population_sharding() if self.backend == "mjx" else None
        kw = {"sharding": self.sharding} if self.sharding is not None else {}
        self.rollout = backends.make_population_rollout(
            self.backend, self.env, self.spec, cfg.n_ticks, square=cfg.square, **kw)
        scheme = cfg.pairing
        self.pair = jax.jit(lambda s, k: coevolution.pairing(s, k, scheme))
        self.assemble = jax.jit(coevolution.assemble_batch)
        self.tell = jax.jit(coevolution.tell)

    # ------------------------------------------------------------------ state
    def initial_state(self) -> RunState:
        cfg = self.cfg
        key = jax.random.PRNGKey(cfg.seed)
        kf, kh, kc = jax.random.split(jax.random.fold_in(key, 10_000_019), 3)
        seeds = modules.seed_genomes(self.leg_layout, cfg.cpg_freq_hz, 125.0, cfg.cpg_alpha)
        pops = {}
        for k, name in zip((kf, kh, kc), POPULATIONS):
            pops[name] = coevolution.init_population(
                k, network.as_jax(seeds[name]), cfg.slots, cfg.initial_size,
                _variation_params(cfg, name), _selection_params(cfg, name))
        evo = coevolution.init_state(pops)
        best = BestRecord(fore=network.as_jax(seeds["fore"]), hind=network.as_jax(seeds["hind"]),
                          coord=network.as_jax(seeds["coord"]),
                          fitness=jnp.asarray(rollout.WORST_FITNESS, jnp.float32),
                          distance=jnp.zeros((), jnp.float32),
                          generation=jnp.asarray(-1, jnp.int32))
        return RunState(evo=evo, best=best, alpha=jnp.asarray(cfg.alpha, jnp.float32))

    # ------------------------------------------------------------- generation
    def generation(self, state: RunState, gen: int):
        """Run generation ``gen``; returns (new state, metrics dict)."""
        key = jax.random.fold_in(jax.random.PRNGKey(self.cfg.seed), gen)
        k_pair, k_eval, k_tell = jax.random.split(key, 3)
        evo = state.evo
        pairing = self.pair(evo, k_pair)
        batch = self.assemble(evo, pairing)
        valid = np.asarray(pairing.valid)
        t0 = time.perf_counter()
        if self.sharding is not None:
            n = valid.shape[0]
            batch, _ = rollout.pad_population(batch, self.sharding.mesh.size)
            res = self.rollout(rollout.shard_population(batch, self.sharding), k_eval, state.alpha)
            res = jax.tree.map(lambda x: x[:n], rollout.gather_population(res))
        else:   # C MuJoCo: invalid pairing entries (dead slots) are not simulated at all
            res = jax.tree.map(np.asarray, self.rollout(batch, k_eval, state.alpha,
                                                        slot_mask=valid))
        t_sim = time.perf_counter() - t0
        fit = np.where(valid, res.fitness, -np.inf)
        i = int(np.argmax(fit))
        best = state.best
        if fit[i] > float(best.fitness):
            idx = coevolution.pairing_indices(pairing)
            best = BestRecord(
                fore=jax.tree.map(lambda x: x[int(idx["fore"][i])], evo.populations["fore"].genomes),
                hind=jax.tree.map(lambda x: x[int(idx["hind"][i])], evo.populations["hind"].genomes),
                coord=jax.tree.map(lambda x: x[int(idx["coord"][i])], evo.populations["coord"].genomes),
                fitness=jnp.asarray(fit[i], jnp.float32), distance=jnp.asarray(res.distance[i], jnp.float32),
                generation=jnp.asarray(gen, jnp.int32))
        evo = self.tell(evo, k_tell, jnp.asarray(res.fitness), pairing)
        ok = valid & (res.fitness > rollout.WORST_FITNESS)
        metrics = {
            "generation": gen,
            "evaluations": int(valid.sum()),
            "best_fitness": float(fit[i]),
            "mean_fitness": float(res.fitness[ok].mean()) if ok.any() else None,
            "best_distance_m": float(res.distance[i]),
            "best_speed_cm_s": float(100.0 * res.distance[i] / self.cfg.episode_s),
            "best_direction_changes": int(res.direction_changes[i]),
            "falls": int((res.fallen & valid).sum()),
            "diverged": int((~res.valid & valid).sum()),
            "alpha": float(state.alpha),
            "best_so_far": float(best.fitness),
            "sim_seconds": round(t_sim, 4),
        }
        for name in POPULATIONS:
            p = evo.populations[name]
            alive = np.asarray(p.alive)
            metrics[f"{name}_size"] = int(alive.sum())
            if name != "coord":
                metrics[f"{name}_hidden_mean"] = float(np.asarray(network.count_hidden(p.genomes))[alive].mean())
                metrics[f"{name}_synapses_mean"] = float(np.asarray(network.count_synapses(p.genomes))[alive].mean())
        return RunState(evo=evo, best=best, alpha=state.alpha), metrics

    # --------------------------------------------------------------- export
    def best_network(self, best: BestRecord) -> network.Genome:
        return jax.tree.map(np.asarray, modules.assemble(best.fore, best.hind, best.coord))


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
    tmp = path.with_suffix(".tmp")
    tmp.write_text("".join(x + "\n" for x in keep))
    os.replace(tmp, path)


def run(cfg: config_lib.RunConfig, resume: bool = False, finish: bool = True,
        stop_after: int | None = None, log=print) -> dict:
    """Run (or resume) an evolution; returns the summary dict.

    ``stop_after``: stop (as if killed) after that many generations of this call,
    without the final export; used by tests of resume.
    """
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

    exp = Experiment(cfg)
    state = exp.initial_state()
    mgr = checkpoint.manager(run_dir / "checkpoints", keep=cfg.keep_checkpoints)
    start = 0
    log_path = run_dir / "log.jsonl"
    if resume:
        got = checkpoint.restore_latest(mgr, state, warn=log)
        if got is None:
            log(f"no usable checkpoint in {run_dir / 'checkpoints'}; starting from generation 0")
        else:
            step, state, meta = got
            state = jax.tree.map(jnp.asarray, state)
            start = int(meta["next_generation"])
            log(f"resumed from checkpoint {step}: continuing at generation {start}")
    elif (run_dir / "checkpoints").exists() and mgr.all_steps():
        raise FileExistsError(f"{run_dir} already holds checkpoints; pass --resume to continue "
                              f"or choose another --run-dir")
    _truncate_log(log_path, start)
    settings_path = settings_lib.write_template(run_dir, state.alpha, state.evo)
    applied = {}

    bar = None
    if cfg.progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=cfg.generations, initial=start, unit="gen", dynamic_ncols=True)
    t_start = time.perf_counter()
    done_here = 0
    for gen in range(start, cfg.generations):
        # run-time settings, read between generations (ISEE style)
        try:
            parsed = settings_lib.parse_settings(settings_path, POPULATIONS)
            if parsed != applied:
                evo, alpha = settings_lib.apply_settings(state.evo, state.alpha, parsed)
                state = state._replace(evo=evo, alpha=alpha)
                log(f"generation {gen}: applied settings {dict((('.'.join(filter(None, k))), v) for k, v in parsed.items())}")
                applied = parsed
        except settings_lib.SettingsError as e:
            if str(e) != applied.get("__error__"):
                log(f"generation {gen}: settings not applied, old values kept: {e}")
            applied = {**applied, "__error__": str(e)}
        state, m = exp.generation(state, gen)
        m["wall_seconds"] = round(time.perf_counter() - t_start, 3)
        _write_jsonl(log_path, [m])
        if bar is not None:
            bar.update(1)
            bar.set_postfix(best=f"{m['best_fitness']:.4g}", mean=f"{(m['mean_fitness'] or 0):.4g}",
                            speed=f"{m['best_speed_cm_s']:.1f}cm/s",
                            syn=f"{m['fore_synapses_mean']:.0f}/{m['hind_synapses_mean']:.0f}")
        elif gen % 10 == 0:
            log(json.dumps(m))
        over_budget = cfg.time_budget_min > 0 and \
            time.perf_counter() - t_start > 60.0 * cfg.time_budget_min
        if (gen + 1) % cfg.checkpoint_every == 0 or gen + 1 == cfg.generations or over_budget:
            checkpoint.save(mgr, gen + 1, state, {"next_generation": gen + 1})
        done_here += 1
        if over_budget:
            log(f"time budget of {cfg.time_budget_min} min reached after generation {gen}")
            break
        if stop_after is not None and done_here >= stop_after:
            break
    if bar is not None:
        bar.close()
    mgr.close()
    summary = {"run_dir": str(run_dir), "generations": cfg.generations,
               "best_fitness": float(state.best.fitness),
               "best_generation": int(state.best.generation),
               "best_mjx_or_c_distance_m": float(state.best.distance),
               "backend": exp.backend}
    summary["generations_run"] = start + done_here
    if stop_after is not None and gen + 1 < cfg.generations:
        return summary | {"stopped_at": gen + 1}
    if finish:
        from neuroevo import report

        summary |= report.finish_run(exp, state, run_dir, log=log)
    tmp = run_dir / "summary.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2))
    os.replace(tmp, run_dir / "summary.json")
    return summary
