"""Run configuration: one frozen dataclass, named presets, YAML round trip, CLI flags.

Shapes (population slots, network capacity, episode length) are Python ints that fix
the compiled code; every numeric setting that may change during a run (alpha, costs,
mutation rates, gamma) is copied into traced arrays of the evolution state and can be
changed through the run folder's ``settings.yaml`` (see :mod:`neuroevo.evolution.settings`).

Each field carries its help text and allowed values (``_opt``) beside its definition;
:mod:`neuroevo.core.config_flags` builds the command line's flags from them, and
:func:`run_command` writes a config as the command line that makes its run.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from pathlib import Path

import yaml

from neuroevo.core.files import repo_relative

PAIRINGS = ("index", "best", "random-2", "random-4")
BACKENDS = ("auto", "mjx", "cmujoco")
#: MJX physics implementations (neuroevo/core/physics.py)
PHYSICS = ("auto", "jax", "warp")
SQUARES = ("signed", "plain")
#: physics steps that divide the 8 ms control tick (8, 4, 2 and 1 substeps)
TIMESTEPS = (0.001, 0.002, 0.004, 0.008)
#: walk: eq. 2 (walk straight ahead); follow-ball: walk to balls seen by the nose camera
#: (neuroevo/simulation/ball.py; C MuJoCo backend, use a ball scene such as ers7_ball.xml)
TASKS = ("walk", "follow-ball")
#: how a team's fitness over its K starts is formed (generation.team_fitness)
OBJECTIVES = ("mean", "mean-std", "quantile")
#: the fields ``--nominal`` sets: the nominal robot, no delays, the plain mean over starts
NOMINAL = dict(dr=False, latency="none", latency_cmd_ticks=0, latency_sensor_ticks=0,
               objective="mean", tune_episodes=1)


def _opt(default, help: str, choices=None):
    """A config field: its default, and the help text (and allowed values) of its flag."""
    return dataclasses.field(default=default, metadata={"help": help, "choices": choices})


@dataclass(frozen=True)
class RunConfig:
    """Everything that defines a run of ``experiments/aibo_walk.py``.

    Units: seconds, Hz, radians. Defaults fit a 2-core CPU (finished in under 15 min).
    """

    run_dir: str = _opt("runs/aibo_walk", "run folder: config, log, checkpoints, controllers, "
                        "plots (created; --resume continues the one there)")
    seed: int = _opt(0, "seed of the whole run (same seed, same result on a CPU)")
    generations: int = _opt(140, "evolution generations (>= 1)")
    # --- task -------------------------------------------------------------------
    task: str = _opt("walk", "what evolution rewards: walk = walk straight ahead (eq. 2); "
                     "follow-ball = walk to balls seen by the nose camera (C MuJoCo backend, "
                     "a ball scene such as ers7_ball.xml)", choices=TASKS)
    scene: str = _opt("ers7_obstacles.xml", "evolution scene: a name in the package's models/ "
                      "(ers7_obstacles.xml: low obstacles, as the paper) or an MJCF path")
    eval_scene: str = _opt("ers7_scene.xml", "flat scene of the speed protocol and the "
                           "exported controller (a name in models/ or a path)")
    episode_s: float = _opt(6.0, "simulated seconds per evaluation (> 0)")
    init_noise: float = _opt(0.02, "uniform joint perturbation at reset, rad (0 .. 0.5)")
    timestep: float | None = _opt(None, "evolution's physics step, s (unset: the model's "
                                  "2 ms); the speed protocol keeps the model's",
                                  choices=TIMESTEPS)
    alpha: float = _opt(0.05, "weight of the direction changes in the fitness (eq. 2, >= 0)")
    square: str = _opt("signed", "square of the fitness terms: signed x|x| or plain x^2 "
                       "(eq. 2 verbatim)", choices=SQUARES)
    backend: str = _opt("auto", "physics of evolution: auto = MJX on an accelerator, "
                        "C MuJoCo on a CPU", choices=BACKENDS)
    physics: str = _opt("auto", "MJX physics: jax, warp (MuJoCo Warp) or auto = warp on a GPU "
                        "with warp-lang installed, else jax", choices=PHYSICS)
    # --- robustness: latency and domain randomisation (neuroevo/simulation/randomization.py) ---
    latency: str = _opt("none", "servo latency preset: none (0, 0) or openr (command 4, "
                        "sensor 1 ticks)", choices=("none", "openr"))
    latency_cmd_ticks: int = _opt(0, "extra command delay, 8 ms ticks (0 .. 8 with the preset)")
    latency_sensor_ticks: int = _opt(0, "extra sensor delay, 8 ms ticks (0 .. 8 with the "
                                     "preset)")
    dr: bool = _opt(True, "domain randomisation of the robot per evaluation (the dr_* "
                    "ranges; --nominal: off)")
    dr_torque: float = _opt(0.2, "torque limit x U(1 -+ value): battery, wear (0 .. 1)")
    dr_speed: float = _opt(0.1, "no-load speed x U(1 -+ value) (0 .. 1)")
    dr_kp: float = _opt(0.35, "position gain x U(1 -+ value): uncalibrated servos (0 .. 1)")
    dr_armature: float = _opt(0.4, "rotor inertia x U(1 -+ value) (0 .. 1)")
    dr_friction: float = _opt(0.5, "foot-ground friction x U(1 -+ value) (0 .. 1)")
    dr_payload: float = _opt(0.12, "trunk mass + U(0, value) x robot mass (0 .. 1)")
    dr_slope_deg: float = _opt(2.0, "floor pitch and roll U(-value, value), deg (0 .. 15)")
    dr_com_mm: float = _opt(10.0, "trunk centre-of-mass shift U(-value, value) mm in x and y "
                            "(0 .. 50)")
    dr_sensor_noise_deg: float = _opt(1.0, "joint-angle sensor noise, std U(0, value) deg per "
                                      "robot (0 .. 10)")
    dr_latency_cmd_max: int = _opt(5, "command delay U{fixed .. value} ticks, 0-40 ms with 5 "
                                   "(0 .. 8)")
    dr_latency_sensor_max: int = _opt(5, "sensor delay U{fixed .. value} ticks, 0-40 ms with 5 "
                                      "(0 .. 8)")
    dr_widen_generations: int = _opt(0, "the dr ranges widen linearly from the nominal robot "
                                     "to their full width over this many generations; the "
                                     "kept best follows the candidates meanwhile (0: full "
                                     "from the start; >= 0)")
    obstacle_height_min: float = _opt(0.0, "obstacle height x U(value, 1) per evaluation "
                                      "(1: always the scene's 16 mm, as the paper; 0 .. 1)")
    # --- networks ---------------------------------------------------------------
    max_hidden: int = _opt(3, "evolvable hidden neurons per leg module (0 .. 64)")
    cpg_freq_hz: float = _opt(3.0, "initial CPG frequency, Hz (the paper: 2.2; in this model "
                              "speed rises with it; 0.2 .. 10)")
    cpg_alpha: float = _opt(1.05, "SO(2) oscillator gain, (1, 1.3]")
    # --- evolution (ENS3) -------------------------------------------------------
    pairing: str = _opt("best", "co-evolution pairing of the leg and coordination modules",
                        choices=PAIRINGS)
    islands: int = _opt(1, "independent island sets (1 .. 4096)")
    migrate_every: int = _opt(10, "ring migration of each island's best team every this many "
                              "generations (0: never)")
    starts: int = _opt(2, "perturbed starts averaged per evaluation (1 .. 64)")
    confirm_starts: int = _opt(4, "fresh starts that confirm a new best record (1 .. 256)")
    objective: str = _opt("mean-std", "team fitness over its K starts: mean, mean-std (mean - k "
                          "std) or quantile (a low quantile q)", choices=OBJECTIVES)
    objective_k: float = _opt(1.0, "k of the mean-std objective (>= 0)")
    objective_q: float = _opt(0.25, "q of the quantile objective, numpy's linear quantile "
                              "(0 .. 1)")
    memory: float = _opt(4.0, "evaluations a survivor's fitness averages (1 .. 1e6)")
    scan_generations: int = _opt(1, "MJX: generations per device call, lax.scan (1 .. 1000)")
    slots: int = _opt(24, "slot capacity of each population (>= 2)")
    mean_size: float = _opt(8.0, "N-bar of ENS3 selection, the mean population size "
                            "(0 < value <= slots)")
    initial_size: int = _opt(8, "individuals at the start (1 .. slots)")
    gamma: float = _opt(2.0, "birth gamma of ENS3 selection (>= 0; ISEE's 0.55 is weak here)")
    cost_neuron: float = _opt(2.5, "selection-fitness cost per hidden neuron (>= 0)")
    cost_synapse: float = _opt(0.5, "selection-fitness cost per synapse (>= 0)")
    variation: str = _opt("gentle", "variation preset: gentle (ISEE's shipped configs) or isee",
                          choices=("gentle", "isee"))
    coord_weight_limit: float = _opt(0.08, "|w| bound of the connector -> CPG feedback (> 0)")
    # leg-module overrides of the variation preset (None: the preset's value)
    leg_p_w: float | None = _opt(0.3, "leg modules: per-synapse weight mutation probability "
                                 "(0 .. 1; unset: the variation preset's)")
    leg_sigma_w: float | None = _opt(0.2, "leg modules: weight mutation width (> 0; unset: "
                                     "the preset's)")
    leg_p_b: float | None = _opt(None, "leg modules: per-neuron bias mutation probability "
                                 "(0 .. 1; unset: the preset's)")
    leg_sigma_b: float | None = _opt(0.1, "leg modules: bias mutation width, the output bias "
                                     "being the posture (> 0; unset: the preset's)")
    # --- tuning stage (paper section 3, by machine: OpenAI-ES + optax.adam) -------
    tune_iterations: int = _opt(120, "ES iterations of the tuning stage (0: no tuning)")
    tune_pop: int = _opt(32, "ES samples per iteration (an even number >= 2)")
    tune_sigma: float = _opt(0.2, "ES noise, normalised parameter units (> 0)")
    tune_lr: float = _opt(0.1, "Adam learning rate of the ES (> 0)")
    tune_episode_s: float = _opt(
        5.0, "tuning episode, simulated s (> 2: 1.5 s run-up + timing)")
    tune_episodes: int = _opt(2, "robots per candidate and ES iteration, averaged (>= 1)")
    tune_dr_nominal: bool = _opt(True, "with dr: the first of those robots is the nominal one")
    tune_score_k: float = _opt(0.0, "a candidate's score: the mean over those robots less this "
                               "times their standard deviation (0 .. 4)")
    # --- bookkeeping ------------------------------------------------------------
    time_budget_min: float = _opt(0.0, "stop evolving after this many minutes (0: off; the "
                                  "generation count then depends on the machine's speed)")
    checkpoint_every: int = _opt(10, "generations between checkpoints (>= 1)")
    keep_checkpoints: int = _opt(3, "checkpoints kept (>= 2: a corrupt latest falls back)")
    speed_trials: int = _opt(
        10, "trials of the speed protocol of the best controllers (>= 1)")
    robustness_trials: int = _opt(10, "trials per row of the end-of-run robustness report "
                                  "(0: no report)")
    robustness_random: int = _opt(8, "random models in that report (>= 0)")
    progress: bool = _opt(True, "progress bar and per-generation log lines")

    def validate(self) -> "RunConfig":
        """The config itself if every field holds an allowed value, else a ValueError
        naming the first field that does not, its value and what it allows."""
        def need(cond, name, allowed):
            if not cond:
                raise ValueError(f"config field {name!r} = {getattr(self, name)!r}: "
                                 f"allowed {allowed}")
        for check in (_check_task, _check_robustness, _check_evolution, _check_run):
            check(self, need)
        return self

    @property
    def n_ticks(self) -> int:
        return int(round(self.episode_s * 125))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _check_task(cfg: RunConfig, need) -> None:
    """``need(condition, field, allowed)`` of :meth:`RunConfig.validate` for the fields
    of generations, the task, its episode and fitness, the physics."""
    need(cfg.generations >= 1, "generations", ">= 1")
    need(cfg.episode_s > 0, "episode_s", "> 0 seconds")
    need(0 <= cfg.init_noise <= 0.5, "init_noise", "0 .. 0.5 rad")
    need(cfg.timestep is None or cfg.timestep in TIMESTEPS, "timestep",
         f"unset (the model's) or one of {TIMESTEPS} s")
    need(cfg.alpha >= 0, "alpha", ">= 0")
    need(cfg.square in SQUARES, "square", SQUARES)
    need(cfg.task in TASKS, "task", TASKS)
    need(cfg.task == "walk" or cfg.backend in ("auto", "cmujoco"), "backend",
         "'cmujoco' or 'auto' for task 'follow-ball' (no MJX version yet)")
    need(cfg.backend in BACKENDS, "backend", BACKENDS)
    need(cfg.physics in PHYSICS, "physics", PHYSICS)


def _check_robustness(cfg: RunConfig, need) -> None:
    """``need(condition, field, allowed)`` of :meth:`RunConfig.validate` for the fields
    of latency, domain randomisation and obstacle heights."""
    need(cfg.latency in ("none", "openr"), "latency", ("none", "openr"))
    for name in ("latency_cmd_ticks", "latency_sensor_ticks", "dr_latency_cmd_max",
                 "dr_latency_sensor_max"):   # randomization.MAX_LATENCY_TICKS = 8
        v = getattr(cfg, name)
        need(isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 8, name,
             "a whole number of ticks 0 .. 8")
    need((4 if cfg.latency == "openr" else 0) + cfg.latency_cmd_ticks <= 8,
         "latency_cmd_ticks", "0 .. 8 minus the preset's 4 ('openr')")
    need((1 if cfg.latency == "openr" else 0) + cfg.latency_sensor_ticks <= 8,
         "latency_sensor_ticks", "0 .. 8 minus the preset's 1 ('openr')")
    for name in ("dr_torque", "dr_speed", "dr_kp", "dr_armature", "dr_friction"):
        need(0 <= getattr(cfg, name) < 1, name, "0 <= value < 1 (a +- fraction)")
    need(0 <= cfg.dr_payload <= 1, "dr_payload", "0 .. 1 (fraction of the robot mass)")
    need(0 <= cfg.dr_slope_deg <= 15, "dr_slope_deg", "0 .. 15 degrees")
    need(0 <= cfg.dr_com_mm <= 50, "dr_com_mm", "0 .. 50 mm")
    need(0 <= cfg.dr_sensor_noise_deg <= 10, "dr_sensor_noise_deg", "0 .. 10 degrees")
    need(isinstance(cfg.dr_widen_generations, int) and not isinstance(
        cfg.dr_widen_generations, bool) and cfg.dr_widen_generations >= 0,
        "dr_widen_generations", "a whole number of generations >= 0")
    need(0 <= cfg.obstacle_height_min <= 1, "obstacle_height_min",
         "0 .. 1 (a factor on the scene's obstacle height)")


def _check_evolution(cfg: RunConfig, need) -> None:
    """``need(condition, field, allowed)`` of :meth:`RunConfig.validate` for the fields
    of the networks and ENS3 co-evolution."""
    need(0 <= cfg.max_hidden <= 64, "max_hidden", "0 .. 64")
    need(0.2 <= cfg.cpg_freq_hz <= 10, "cpg_freq_hz", "0.2 .. 10 Hz")
    need(1.0 < cfg.cpg_alpha <= 1.3, "cpg_alpha", "(1, 1.3]")
    need(cfg.pairing in PAIRINGS, "pairing", PAIRINGS)
    need(cfg.slots >= 2, "slots", ">= 2")
    need(1 <= cfg.islands <= 4096, "islands", "1 .. 4096")
    need(cfg.migrate_every >= 0, "migrate_every", ">= 0 generations (0: never)")
    need(1 <= cfg.starts <= 64, "starts", "1 .. 64")
    need(1 <= cfg.confirm_starts <= 256, "confirm_starts", "1 .. 256")
    need(cfg.objective in OBJECTIVES, "objective", OBJECTIVES)
    need(0 <= cfg.objective_k <= 10, "objective_k", "0 .. 10 (multiples of the std)")
    need(0 <= cfg.objective_q <= 1, "objective_q", "0 .. 1 (a quantile)")
    need(1.0 <= cfg.memory <= 1e6, "memory", "1 .. 1e6 evaluations")
    need(1 <= cfg.scan_generations <= 1000, "scan_generations", "1 .. 1000")
    need(1 <= cfg.initial_size <= cfg.slots, "initial_size", f"1 .. slots ({cfg.slots})")
    need(0 < cfg.mean_size <= cfg.slots, "mean_size", f"(0, slots = {cfg.slots}]")
    for name in ("gamma", "cost_neuron", "cost_synapse"):
        need(getattr(cfg, name) >= 0, name, ">= 0")
    need(cfg.variation in ("gentle", "isee"), "variation", ("gentle", "isee"))
    need(cfg.coord_weight_limit > 0, "coord_weight_limit", "> 0")
    for name in ("leg_p_w", "leg_p_b"):
        v = getattr(cfg, name)
        need(v is None or 0 <= v <= 1, name, "0 .. 1 or unset")
    for name in ("leg_sigma_w", "leg_sigma_b"):
        v = getattr(cfg, name)
        need(v is None or v > 0, name, "> 0 or unset")


def _check_run(cfg: RunConfig, need) -> None:
    """``need(condition, field, allowed)`` of :meth:`RunConfig.validate` for the fields
    of checkpoints, time budget, protocol and the tuning stage."""
    need(cfg.checkpoint_every >= 1, "checkpoint_every", ">= 1")
    need(cfg.time_budget_min >= 0, "time_budget_min", ">= 0 minutes (0: no budget)")
    need(cfg.keep_checkpoints >= 2, "keep_checkpoints", ">= 2 (a corrupt latest falls back)")
    need(cfg.speed_trials >= 1, "speed_trials", ">= 1")
    need(cfg.robustness_trials >= 0, "robustness_trials", ">= 0 (0: no report)")
    need(cfg.robustness_random >= 0, "robustness_random", ">= 0")
    need(cfg.tune_iterations >= 0, "tune_iterations", ">= 0 (0: no tuning stage)")
    need(cfg.tune_pop >= 2 and cfg.tune_pop % 2 == 0, "tune_pop", "an even number >= 2")
    need(cfg.tune_sigma > 0, "tune_sigma", "> 0")
    need(cfg.tune_lr > 0, "tune_lr", "> 0")
    need(1 <= cfg.tune_episodes <= 64, "tune_episodes", "1 .. 64")
    need(0 <= cfg.tune_score_k <= 4, "tune_score_k", "0 .. 4")
    need(cfg.tune_episode_s > 2.0, "tune_episode_s", "> 2 s (1.5 s run-up + timing)")

#: Named presets; flags given on the command line override them.
PRESETS: dict[str, dict] = {
    # default (RunConfig's own defaults): a 2-core laptop CPU, C MuJoCo backend, < 15
    # minutes. Under the robust defaults a generation costs ~2 s on two free cores (C
    # MuJoCo steps most of it) and a tuning iteration ~1.3-1.6 s (two randomised episodes a
    # sample): 140 generations and 120 iterations leave time for the robustness report of
    # both controllers
    "cpu": dict(),
    # a smoke run for CI and tests: seconds, not minutes
    # (two islands, two starts and a memory, so that the engine tests cover them; robust
    # like the default, so that they cover its program too; no robustness report: its
    # 24 rows of a non-walking controller, each trial timing out after 20 s, take minutes)
    "tiny": dict(generations=3, episode_s=1.0, slots=6, mean_size=3.0, initial_size=3,
                 max_hidden=2, checkpoint_every=1, speed_trials=2, tune_iterations=1,
                 tune_pop=4, tune_episode_s=2.5, islands=2, starts=2, memory=4.0,
                 migrate_every=2, confirm_starts=2, robustness_trials=0),
    # one GPU (MJX): 24 islands x 3 populations x 112 slots, "best" pairing (E = 336 team
    # rows per island) x 2 common starts + 8 confirmation starts = 16,136 robots per
    # generation, the batch at which an H100 saturates (benchmarks/RESULTS.md: 2.27-2.36 M
    # physics steps/s from 16 k robots on). The program is static, so every slot is
    # simulated; ENS3's populations (N-bar 56) hold ~80 of the 112 slots in 4-s runs, so
    # 0.66-0.76 of the rows are live teams (16 x 170 slots: 53-57 %). 4 s episodes;
    # obstacle heights x U(0, 1) and domain randomisation with delays, as the cpu preset
    # (docs/robustness.md, section 0; the measurements below were of the nominal robot:
    # RESULTS.md, "The gpu preset forecast on C MuJoCo": two of these islands for 30
    # generations walk 5.1 cm/s faster without --dr over 6 seeds; "Shapes of the gpu
    # preset's batch": 2 x 112 beats 4 x 56, 1 x 224, 2 x 96 (fuller: 0.72-0.94 live, but
    # 3.4 cm/s slower over 4 seeds) and 3-s episodes). A 4 ms physics step (2 substeps a
    # tick: the bench's 9,365 robot-s/s at 16 k robots against 4,721 at 2 ms) runs twice
    # the generations in the same minutes; the speed protocol keeps the model's 2 ms
    # (RESULTS.md, "Evolution at a 4 ms step": 39.32 against 37.57 cm/s over 6 seeds)
    "gpu": dict(generations=400, episode_s=4.0, islands=24, slots=112, mean_size=56.0,
                initial_size=56, starts=2, memory=4.0, gamma=2.0, migrate_every=5,
                confirm_starts=8, leg_sigma_w=0.2, leg_p_w=0.3, leg_sigma_b=0.1,
                max_hidden=3, checkpoint_every=10, tune_iterations=300, tune_pop=512,
                timestep=0.004),
    # the paper's budget: 4320 generations of an ENS3 population of about 70, 10 s each
    # (the paper's settings throughout: the nominal robot, one start, the last draw decides, ISEE gamma,
    # the gentle preset's own mutation widths, the 2.2 Hz CPG, fixed 16 mm obstacles)
    "paper": dict(generations=4320, episode_s=10.0, slots=128, mean_size=50.0,
                  initial_size=50, max_hidden=6, checkpoint_every=100, variation="gentle",
                  islands=1, starts=1, memory=1.0, gamma=0.55, cpg_freq_hz=2.2,
                  leg_p_w=None, leg_sigma_w=None, leg_sigma_b=None, obstacle_height_min=1.0,
                  tune_iterations=150, **NOMINAL),   # the paper evolved the nominal robot
}


def from_preset(name: str, **overrides) -> RunConfig:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; allowed: {sorted(PRESETS)}")
    return RunConfig(**{**PRESETS[name], **overrides}).validate()


#: The config's sections, in the order of ``--help`` and of ``config.yaml``: every field
#: of :class:`RunConfig` belongs to exactly one (tests/test_engine.py checks it).
GROUPS: dict[str, tuple[str, ...]] = {
    "run": ("run_dir", "seed", "generations", "backend", "physics", "time_budget_min",
            "progress"),
    "task": ("task", "scene", "episode_s", "init_noise", "timestep", "alpha", "square"),
    "robustness": ("latency", "latency_cmd_ticks", "latency_sensor_ticks", "dr", "dr_torque",
                   "dr_speed", "dr_kp", "dr_armature", "dr_friction", "dr_payload",
                   "dr_slope_deg", "dr_com_mm", "dr_sensor_noise_deg", "dr_latency_cmd_max",
                   "dr_latency_sensor_max", "dr_widen_generations",
                   "obstacle_height_min"),
    "network": ("max_hidden", "cpg_freq_hz", "cpg_alpha"),
    "evolution": ("pairing", "islands", "migrate_every", "starts", "confirm_starts", "objective",
                  "objective_k", "objective_q", "memory",
                  "scan_generations", "slots", "mean_size", "initial_size", "gamma",
                  "cost_neuron", "cost_synapse", "variation", "coord_weight_limit",
                  "leg_p_w", "leg_sigma_w", "leg_p_b", "leg_sigma_b"),
    "tuning": ("tune_iterations", "tune_pop", "tune_sigma", "tune_lr", "tune_episode_s",
               "tune_episodes", "tune_dr_nominal", "tune_score_k"),
    "protocol": ("eval_scene", "speed_trials", "robustness_trials", "robustness_random"),
    "checkpoints": ("checkpoint_every", "keep_checkpoints"),
}


def grouped(cfg: RunConfig) -> dict[str, dict]:
    """The config as ``{section: {field: value}}`` (the layout of ``config.yaml``)."""
    return {g: {name: getattr(cfg, name) for name in names} for g, names in GROUPS.items()}


def save_config(cfg: RunConfig, path) -> None:
    Path(path).write_text(yaml.safe_dump(grouped(cfg), sort_keys=False))


#: Fields whose default changed when they were added, with the value every run before them
#: had: a config.yaml without the field (an older run folder, e.g. resumed) keeps it, so
#: that ``--resume`` continues the same program.
ADDED_LATER = {"obstacle_height_min": 1.0, "physics": "jax", "objective": "mean",
               "dr_com_mm": 0.0, "dr_sensor_noise_deg": 0.0}


def load_config(path) -> RunConfig:
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise ValueError(f"cannot read run config {path}: {e}") from e
    if not isinstance(data, dict):
        raise ValueError(f"run config {path}: expected a mapping of fields")
    data = {**ADDED_LATER, **_flatten(data, path)}   # ADDED_LATER: a folder from before them
    unknown = sorted(set(data) - {f.name for f in fields(RunConfig)})
    if unknown:
        raise ValueError(f"run config {path}: unknown fields {unknown}")
    return RunConfig(**data).validate()


def _flatten(data: dict, path) -> dict:
    """Grouped (``{section: {field: value}}``) or flat (run folders before the sections)
    config mapping -> flat ``{field: value}``; a field in the wrong section is an error."""
    flat = {}
    for key, value in data.items():
        # (a field may share its section's name: the task section's "task")
        if key not in GROUPS or (not isinstance(value, dict)
                                 and key in {f.name for f in fields(RunConfig)}):
            flat[key] = value
            continue
        if not isinstance(value, dict):
            raise ValueError(f"run config {path}: section {key!r} must be a mapping of fields")
        wrong = sorted(set(value) - set(GROUPS[key]))
        if wrong:
            raise ValueError(f"run config {path}: fields {wrong} do not belong to section "
                             f"{key!r} (its fields: {list(GROUPS[key])})")
        flat.update(value)
    return flat


def run_command(cfg: RunConfig) -> str:
    """The ``experiments/aibo_walk.py`` command line that makes a run with config ``cfg``:
    every field that differs from ``RunConfig``'s defaults (the ``cpu`` preset) as a flag;
    ``progress`` is left out (it changes no result)."""
    import shlex

    args = ["python", "experiments/aibo_walk.py"]
    for f in fields(RunConfig):
        v = getattr(cfg, f.name)
        if f.name == "progress" or v == f.default:
            continue
        flag = "--" + f.name.replace("_", "-")
        if isinstance(v, bool):
            args.append(flag if v else "--no-" + flag[2:])
        else:
            args += [flag, shlex.quote(repo_relative(v) if f.name == "run_dir"
                                       else str(v))]
    return " ".join(args)
