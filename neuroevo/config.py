"""Run configuration: one frozen dataclass, named presets, YAML round trip, CLI flags.

Shapes (population slots, network capacity, episode length) are Python ints that fix
the compiled code; every numeric setting that may change during a run (alpha, costs,
mutation rates, gamma) is copied into traced arrays of the evolution state and can be
changed through the run folder's ``settings.yaml`` (see :mod:`neuroevo.settings`).
"""
from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass, fields
from pathlib import Path

import yaml

from neuroevo.files import repo_relative

PAIRINGS = ("index", "best", "random-2", "random-4")
BACKENDS = ("auto", "mjx", "cmujoco")
SQUARES = ("signed", "plain")
#: physics steps that divide the 8 ms control tick (8, 4, 2 and 1 substeps)
TIMESTEPS = (0.001, 0.002, 0.004, 0.008)
#: how a team's fitness over its K starts is formed (evolution.team_fitness)
OBJECTIVES = ("mean", "mean-std", "quantile")
#: the fields ``--nominal`` sets: the nominal robot, no delays, the plain mean over starts
NOMINAL = dict(dr=False, latency="none", latency_cmd_ticks=0, latency_sensor_ticks=0,
               objective="mean", tune_episodes=1)


@dataclass(frozen=True)
class RunConfig:
    """Everything that defines a run of ``experiments/aibo_walk.py``.

    Units: seconds, Hz, radians. Defaults fit a 2-core CPU (finished in under 15 min).
    """

    run_dir: str = "runs/aibo_walk"
    seed: int = 0
    generations: int = 200
    # --- task -------------------------------------------------------------------
    scene: str = "ers7_obstacles.xml"        # evolution scene (low obstacles, as the paper)
    eval_scene: str = "ers7_scene.xml"       # flat scene of the speed protocol / export
    episode_s: float = 6.0                   # simulated seconds per evaluation
    init_noise: float = 0.02                 # rad, uniform joint perturbation at reset
    timestep: float | None = None            # evolution's physics step, s (None: the model's
                                             # 2 ms); the speed protocol keeps the model's
    alpha: float = 0.05                      # eq. 2 weight of the direction changes
    square: str = "signed"                   # "signed" x|x| or "plain" x^2 (eq. 2 verbatim)
    backend: str = "auto"                    # auto: MJX on an accelerator, C MuJoCo on a CPU
    # --- robustness: latency and domain randomisation (neuroevo/randomization.py) ---
    latency: str = "none"                    # "none" (0, 0) or "openr": command 4, sensor 1 ticks
    latency_cmd_ticks: int = 0               # + extra command delay, 8 ms ticks
    latency_sensor_ticks: int = 0            # + extra sensor delay, 8 ms ticks
    dr: bool = True                          # domain randomisation per evaluation (--nominal: off)
    dr_torque: float = 0.2                   # torque limit x U(1 -+ 0.2): battery, wear
    dr_speed: float = 0.1                    # no-load speed x U(1 -+ 0.1)
    dr_kp: float = 0.35                      # position gain x U(1 -+ 0.35): uncalibrated
    dr_armature: float = 0.4                 # rotor inertia x U(1 -+ 0.4): a guess
    dr_friction: float = 0.5                 # foot-ground friction x U(0.5, 1.5)
    dr_payload: float = 0.12                 # trunk + U(0, 0.12) x robot mass
    dr_slope_deg: float = 2.0                # floor pitch and roll U(-2, 2) deg
    dr_com_mm: float = 10.0                  # trunk centre of mass shift U(-10, 10) mm in x, y
    dr_sensor_noise_deg: float = 1.0         # joint-angle sensor noise, std U(0, 1) deg per robot
    dr_latency_cmd_max: int = 5              # command delay U{fixed .. 5} ticks (0-40 ms)
    dr_latency_sensor_max: int = 5           # sensor delay U{fixed .. 5} ticks (0-40 ms)
    obstacle_height_min: float = 0.0         # obstacle height x U(min, 1) per evaluation
                                             # (1: always the scene's 16 mm, as the paper;
                                             # 0: RESULTS.md "Obstacle heights from 0")
    # --- networks ---------------------------------------------------------------
    max_hidden: int = 3                      # evolvable hidden neurons per leg module
    cpg_freq_hz: float = 3.0                 # initial CPG frequency (the paper: 2.2 Hz; in
                                             # this model speed rises with it, RESULTS.md)
    cpg_alpha: float = 1.05                  # SO(2) gain
    # --- evolution (ENS3) -------------------------------------------------------
    pairing: str = "best"                    # co-evolution pairing, see coevolution.py
    islands: int = 1                         # I independent island sets (evolution.py)
    migrate_every: int = 10                  # M: ring migration of each island's best team
    starts: int = 2                          # K perturbed starts averaged per evaluation
    confirm_starts: int = 4                  # Kc fresh starts confirming a new best record
    objective: str = "mean"                  # team fitness over the K starts: "mean",
                                             # "mean-std" (mean - k std), "quantile" (q)
    objective_k: float = 1.0                 # k of "mean-std"
    objective_q: float = 0.25                # q of "quantile" (numpy's linear quantile)
    memory: float = 4.0                      # evaluations a survivor's fitness averages
    scan_generations: int = 1                # MJX: generations per device call (lax.scan)
    slots: int = 24                          # slot capacity of each population
    mean_size: float = 8.0                   # N-bar of ENS3 selection
    initial_size: int = 8
    gamma: float = 2.0                       # birth gamma (ISEE 0.55: too weak, RESULTS.md)
    cost_neuron: float = 2.5                 # c_N per hidden neuron (selection fitness)
    cost_synapse: float = 0.5                # c_S per synapse
    variation: str = "gentle"                # "gentle" (ISEE shipped configs) or "isee"
    coord_weight_limit: float = 0.08         # |w| bound of the connector -> CPG feedback
    # leg-module overrides of the variation preset (None: the preset's value)
    leg_p_w: float | None = 0.3              # per-synapse weight mutation probability
    leg_sigma_w: float | None = 0.2          # weight mutation width
    leg_p_b: float | None = None             # per-neuron bias mutation probability
    leg_sigma_b: float | None = 0.1          # bias mutation width (output bias = posture)
    # --- tuning stage (paper section 3, by machine: OpenAI-ES + optax.adam) -------
    tune_iterations: int = 150               # 0 = no tuning stage
    tune_pop: int = 32                       # ES samples per iteration (even)
    tune_sigma: float = 0.2
    tune_lr: float = 0.1
    tune_episode_s: float = 5.0
    tune_episodes: int = 2                   # robots per candidate and ES iteration (averaged)
    tune_dr_nominal: bool = True             # with dr: the first of them the nominal robot
    # --- bookkeeping ------------------------------------------------------------
    time_budget_min: float = 0.0             # stop evolving after this many minutes (0: off;
                                             # the generation count then depends on speed)
    checkpoint_every: int = 10
    keep_checkpoints: int = 3
    speed_trials: int = 10
    robustness_trials: int = 10              # trials per row of the end-of-run robustness
                                             # report (0: no report)
    robustness_random: int = 8               # random models in that report
    progress: bool = True

    def validate(self) -> "RunConfig":
        def need(cond, name, allowed):
            if not cond:
                raise ValueError(f"config field {name!r} = {getattr(self, name)!r}: "
                                 f"allowed {allowed}")
        need(self.generations >= 1, "generations", ">= 1")
        need(self.episode_s > 0, "episode_s", "> 0 seconds")
        need(0 <= self.init_noise <= 0.5, "init_noise", "0 .. 0.5 rad")
        need(self.timestep is None or self.timestep in TIMESTEPS, "timestep",
             f"unset (the model's) or one of {TIMESTEPS} s")
        need(self.alpha >= 0, "alpha", ">= 0")
        need(self.square in SQUARES, "square", SQUARES)
        need(self.backend in BACKENDS, "backend", BACKENDS)
        need(self.latency in ("none", "openr"), "latency", ("none", "openr"))
        for name in ("latency_cmd_ticks", "latency_sensor_ticks", "dr_latency_cmd_max",
                     "dr_latency_sensor_max"):   # randomization.MAX_LATENCY_TICKS = 8
            v = getattr(self, name)
            need(isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 8, name,
                 "a whole number of ticks 0 .. 8")
        need((4 if self.latency == "openr" else 0) + self.latency_cmd_ticks <= 8,
             "latency_cmd_ticks", "0 .. 8 minus the preset's 4 ('openr')")
        need((1 if self.latency == "openr" else 0) + self.latency_sensor_ticks <= 8,
             "latency_sensor_ticks", "0 .. 8 minus the preset's 1 ('openr')")
        for name in ("dr_torque", "dr_speed", "dr_kp", "dr_armature", "dr_friction"):
            need(0 <= getattr(self, name) < 1, name, "0 <= value < 1 (a +- fraction)")
        need(0 <= self.dr_payload <= 1, "dr_payload", "0 .. 1 (fraction of the robot mass)")
        need(0 <= self.dr_slope_deg <= 15, "dr_slope_deg", "0 .. 15 degrees")
        need(0 <= self.dr_com_mm <= 50, "dr_com_mm", "0 .. 50 mm")
        need(0 <= self.dr_sensor_noise_deg <= 10, "dr_sensor_noise_deg", "0 .. 10 degrees")
        need(0 <= self.obstacle_height_min <= 1, "obstacle_height_min",
             "0 .. 1 (a factor on the scene's obstacle height)")
        need(0 <= self.max_hidden <= 64, "max_hidden", "0 .. 64")
        need(0.2 <= self.cpg_freq_hz <= 10, "cpg_freq_hz", "0.2 .. 10 Hz")
        need(1.0 < self.cpg_alpha <= 1.3, "cpg_alpha", "(1, 1.3]")
        need(self.pairing in PAIRINGS, "pairing", PAIRINGS)
        need(self.slots >= 2, "slots", ">= 2")
        need(1 <= self.islands <= 4096, "islands", "1 .. 4096")
        need(self.migrate_every >= 0, "migrate_every", ">= 0 generations (0: never)")
        need(1 <= self.starts <= 64, "starts", "1 .. 64")
        need(1 <= self.confirm_starts <= 256, "confirm_starts", "1 .. 256")
        need(self.objective in OBJECTIVES, "objective", OBJECTIVES)
        need(0 <= self.objective_k <= 10, "objective_k", "0 .. 10 (multiples of the std)")
        need(0 <= self.objective_q <= 1, "objective_q", "0 .. 1 (a quantile)")
        need(1.0 <= self.memory <= 1e6, "memory", "1 .. 1e6 evaluations")
        need(1 <= self.scan_generations <= 1000, "scan_generations", "1 .. 1000")
        need(1 <= self.initial_size <= self.slots, "initial_size", f"1 .. slots ({self.slots})")
        need(0 < self.mean_size <= self.slots, "mean_size", f"(0, slots = {self.slots}]")
        for name in ("gamma", "cost_neuron", "cost_synapse"):
            need(getattr(self, name) >= 0, name, ">= 0")
        need(self.variation in ("gentle", "isee"), "variation", ("gentle", "isee"))
        need(self.coord_weight_limit > 0, "coord_weight_limit", "> 0")
        for name in ("leg_p_w", "leg_p_b"):
            v = getattr(self, name)
            need(v is None or 0 <= v <= 1, name, "0 .. 1 or unset")
        for name in ("leg_sigma_w", "leg_sigma_b"):
            v = getattr(self, name)
            need(v is None or v > 0, name, "> 0 or unset")
        need(self.checkpoint_every >= 1, "checkpoint_every", ">= 1")
        need(self.time_budget_min >= 0, "time_budget_min", ">= 0 minutes (0: no budget)")
        need(self.keep_checkpoints >= 2, "keep_checkpoints", ">= 2 (a corrupt latest falls back)")
        need(self.speed_trials >= 1, "speed_trials", ">= 1")
        need(self.robustness_trials >= 0, "robustness_trials", ">= 0 (0: no report)")
        need(self.robustness_random >= 0, "robustness_random", ">= 0")
        need(self.tune_iterations >= 0, "tune_iterations", ">= 0 (0: no tuning stage)")
        need(self.tune_pop >= 2 and self.tune_pop % 2 == 0, "tune_pop", "an even number >= 2")
        need(self.tune_sigma > 0, "tune_sigma", "> 0")
        need(self.tune_lr > 0, "tune_lr", "> 0")
        need(1 <= self.tune_episodes <= 64, "tune_episodes", "1 .. 64")
        need(self.tune_episode_s > 2.0, "tune_episode_s", "> 2 s (1.5 s run-up + timing)")
        return self

    @property
    def n_ticks(self) -> int:
        return int(round(self.episode_s * 125))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


#: Named presets; flags given on the command line override them.
PRESETS: dict[str, dict] = {
    # default: a 2-core laptop CPU, C MuJoCo backend, < 15 minutes
    "cpu": {},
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
                  **NOMINAL),   # the paper evolved the nominal robot
}


def from_preset(name: str, **overrides) -> RunConfig:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; allowed: {sorted(PRESETS)}")
    return RunConfig(**{**PRESETS[name], **overrides}).validate()


#: The config's sections, in the order of ``--help`` and of ``config.yaml``: every field
#: of :class:`RunConfig` belongs to exactly one (tests/test_engine.py checks it).
GROUPS: dict[str, tuple[str, ...]] = {
    "run": ("run_dir", "seed", "generations", "backend", "time_budget_min", "progress"),
    "task": ("scene", "episode_s", "init_noise", "timestep", "alpha", "square"),
    "robustness": ("latency", "latency_cmd_ticks", "latency_sensor_ticks", "dr", "dr_torque",
                   "dr_speed", "dr_kp", "dr_armature", "dr_friction", "dr_payload",
                   "dr_slope_deg", "dr_com_mm", "dr_sensor_noise_deg", "dr_latency_cmd_max",
                   "dr_latency_sensor_max",
                   "obstacle_height_min"),
    "network": ("max_hidden", "cpg_freq_hz", "cpg_alpha"),
    "evolution": ("pairing", "islands", "migrate_every", "starts", "confirm_starts", "objective",
                  "objective_k", "objective_q", "memory",
                  "scan_generations", "slots", "mean_size", "initial_size", "gamma",
                  "cost_neuron", "cost_synapse", "variation", "coord_weight_limit",
                  "leg_p_w", "leg_sigma_w", "leg_p_b", "leg_sigma_b"),
    "tuning": ("tune_iterations", "tune_pop", "tune_sigma", "tune_lr", "tune_episode_s",
               "tune_episodes", "tune_dr_nominal"),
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
ADDED_LATER = {"obstacle_height_min": 1.0,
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
        if key not in GROUPS:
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


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add one ``--flag`` per config field, in one ``--help`` section per config group
    (default: None = take the preset's value)."""
    parser.add_argument("--preset", default="cpu", choices=sorted(PRESETS),
                        help="named preset the flags override (default: cpu)")
    parser.add_argument("--nominal", action="store_true",
                        help="evolve and tune the nominal robot: no domain randomisation, "
                             "no delays, the mean over starts (sets " +
                             ", ".join(f"{k}={v}" for k, v in NOMINAL.items()) +
                             "; other flags still override)")
    by_name = {f.name: f for f in fields(RunConfig)}
    for group, names in GROUPS.items():
        section = parser.add_argument_group(group)
        for name in names:
            f = by_name[name]
            flag = "--" + name.replace("_", "-")
            if f.type in ("bool", bool):
                section.add_argument(flag, dest=name, action=argparse.BooleanOptionalAction,
                                     default=None)
            else:
                typ = {"int": int, "float": float, "str": str,
                       "float | None": float}.get(str(f.type), str)
                section.add_argument(flag, dest=name, type=typ, default=None,
                                     help=f"(default {f.default!r})")


def from_args(args: argparse.Namespace) -> RunConfig:
    overrides = {f.name: getattr(args, f.name) for f in fields(RunConfig)
                 if getattr(args, f.name, None) is not None}
    if getattr(args, "nominal", False):
        overrides = {**NOMINAL, **overrides}
    return from_preset(args.preset, **overrides)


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
