"""Run configuration: :class:`RunConfig`, composed of the sections of every layer, named
presets, YAML round trip, the command line of a config.

Each section is a frozen dataclass defined in the ``config`` module of the layer whose
modules read its settings (:mod:`neuroevo.core.config` says which and why); the run layer's
own are here: the run as a whole, the end-of-run protocol and the checkpoints.
:class:`RunConfig` inherits them all, so that its fields stay flat (``cfg.dr_torque``),
and :data:`GROUPS`, the sections of ``config.yaml`` and of ``--help``, is read off them.

Shapes (population slots, network capacity, episode length) are Python ints that fix
the compiled code; every numeric setting that may change during a run (alpha, costs,
mutation rates, gamma) is copied into traced arrays of the evolution state and can be
changed through the run folder's ``settings.yaml`` (see :mod:`neuroevo.evolution.settings`).

:mod:`neuroevo.run.config_flags` builds the command line's flags from the fields, and
:func:`run_command` writes a config as the command line that makes its run.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import yaml

from neuroevo.analysis.config import TuningSection
from neuroevo.core.config import NetworkSection, Section, opt
from neuroevo.core.files import repo_relative
from neuroevo.core.physics import PHYSICS
from neuroevo.evolution.config import EvolutionSection
from neuroevo.simulation.config import BACKENDS, RobustnessSection, TaskSection

#: the fields ``--nominal`` sets: the nominal robot, no delays, the plain mean over starts
NOMINAL = dict(dr=False, latency="none", latency_cmd_ticks=0, latency_sensor_ticks=0,
               objective="mean", tune_episodes=1)


@dataclass(frozen=True)
class RunSection(Section):
    """The run as a whole: its folder, seed, length, backend and budget
    (:mod:`neuroevo.run.engine`, :mod:`neuroevo.run.report`)."""

    SECTION = "run"
    ABOUT = "the run as a whole (neuroevo.run.engine, neuroevo.run.report)"

    run_dir: str = opt("runs/aibo_walk", "run folder: config, log, checkpoints, controllers, "
                       "plots (created; --resume continues the one there)")
    seed: int = opt(0, "seed of the whole run (same seed, same result on a CPU)")
    generations: int = opt(140, "evolution generations (>= 1)")
    backend: str = opt("auto", "physics of evolution: auto = MJX on an accelerator, "
                       "C MuJoCo on a CPU", choices=BACKENDS)
    physics: str = opt("auto", "MJX physics: jax, warp (MuJoCo Warp) or auto = warp on a GPU "
                       "with warp-lang installed, else jax", choices=PHYSICS)
    time_budget_min: float = opt(0.0, "stop evolving after this many minutes (0: off; the "
                                 "generation count then depends on the machine's speed)")
    progress: bool = opt(True, "progress bar and per-generation log lines")

    def check(self, need) -> None:
        need(self.generations >= 1, "generations", ">= 1")
        need(self.backend in BACKENDS, "backend", BACKENDS)
        need(self.physics in PHYSICS, "physics", PHYSICS)
        need(self.time_budget_min >= 0, "time_budget_min", ">= 0 minutes (0: no budget)")


@dataclass(frozen=True)
class ProtocolSection(Section):
    """The end of a run (:func:`neuroevo.run.report.finish_run`): the speed protocol of
    the best controllers (:mod:`neuroevo.simulation.evaluate`) on the flat scene, and the
    robustness report (:mod:`neuroevo.analysis.model_changes`)."""

    SECTION = "protocol"
    ABOUT = "the speed protocol of the best controllers (neuroevo.simulation.evaluate)"

    eval_scene: str = opt("ers7_scene.xml", "flat scene of the speed protocol and the "
                          "exported controller (a name in models/ or a path)")
    speed_trials: int = opt(
        10, "trials of the speed protocol of the best controllers (>= 1)")
    robustness_trials: int = opt(10, "trials per row of the end-of-run robustness report "
                                 "(0: no report)")
    robustness_random: int = opt(8, "random models in that report (>= 0)")

    def check(self, need) -> None:
        need(self.speed_trials >= 1, "speed_trials", ">= 1")
        need(self.robustness_trials >= 0, "robustness_trials", ">= 0 (0: no report)")
        need(self.robustness_random >= 0, "robustness_random", ">= 0")


@dataclass(frozen=True)
class CheckpointsSection(Section):
    """Orbax checkpoints of the run folder (:mod:`neuroevo.run.checkpoint`, written by
    :func:`neuroevo.run.engine.run`)."""

    SECTION = "checkpoints"
    ABOUT = "Orbax checkpoints of the run folder (neuroevo.run.checkpoint)"

    checkpoint_every: int = opt(10, "generations between checkpoints (>= 1)")
    keep_checkpoints: int = opt(3, "checkpoints kept (>= 2: a corrupt latest falls back)")

    def check(self, need) -> None:
        need(self.checkpoint_every >= 1, "checkpoint_every", ">= 1")
        need(self.keep_checkpoints >= 2, "keep_checkpoints", ">= 2 (a corrupt latest falls back)")


#: The config's sections, in the order of ``--help`` and of ``config.yaml``.
SECTIONS: tuple[type[Section], ...] = (
    RunSection, TaskSection, RobustnessSection, NetworkSection, EvolutionSection,
    TuningSection, ProtocolSection, CheckpointsSection)


@dataclass(frozen=True)
class RunConfig(*reversed(SECTIONS)):   # (a dataclass lists its last base's fields first)
    """Everything that defines a run of ``experiments/aibo_walk.py``: the fields of every
    section of :data:`SECTIONS`, in that order.

    Units: seconds, Hz, radians. Defaults fit a 2-core CPU (finished in under 15 min).
    """


#: Each section's fields, by section name: every field of :class:`RunConfig` belongs to
#: exactly one (tests/test_engine.py checks it).
GROUPS: dict[str, tuple[str, ...]] = {s.SECTION: s.names() for s in SECTIONS}

#: The flag order of :func:`run_command` (that of every command line written so far, in
#: results' metadata): the run, the task with the evaluation scene and the backend, the
#: robustness, network, evolution and tuning sections, then the bookkeeping. A field
#: missing here comes after these, in field order.
COMMAND_ORDER: tuple[str, ...] = (
    "run_dir", "seed", "generations", "task", "scene", "eval_scene", "episode_s",
    "init_noise", "timestep", "alpha", "square", "backend", "physics",
    *RobustnessSection.names(), *NetworkSection.names(), *EvolutionSection.names(),
    *TuningSection.names(), "time_budget_min", "checkpoint_every", "keep_checkpoints",
    "speed_trials", "robustness_trials", "robustness_random", "progress")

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
    # (RESULTS.md, "Evolution at a 4 ms step": 39.32 against 37.57 cm/s over 6 seeds).
    # The rollout simulates the live rows only, in a batch of 80 % of the static rows
    # (the walk runs on one H200 had 0.50-0.78 live; more live rows run in a second
    # batch): compaction.py
    "gpu": dict(generations=400, episode_s=4.0, islands=24, slots=112, mean_size=56.0,
                initial_size=56, starts=2, memory=4.0, gamma=2.0, migrate_every=5,
                confirm_starts=8, leg_sigma_w=0.2, leg_p_w=0.3, leg_sigma_b=0.1,
                max_hidden=3, checkpoint_every=10, tune_iterations=300, tune_pop=512,
                timestep=0.004, rollout_capacity=0.8),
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
    every field that differs from ``RunConfig``'s defaults (the ``cpu`` preset) as a flag,
    in :data:`COMMAND_ORDER`; ``progress`` is left out (it changes no result)."""
    import shlex

    by_name = {f.name: f for f in fields(RunConfig)}
    args = ["python", "experiments/aibo_walk.py"]
    for name in [*COMMAND_ORDER, *(n for n in by_name if n not in COMMAND_ORDER)]:
        v = getattr(cfg, name)
        if name == "progress" or v == by_name[name].default:
            continue
        flag = "--" + name.replace("_", "-")
        if isinstance(v, bool):
            args.append(flag if v else "--no-" + flag[2:])
        else:
            args += [flag, shlex.quote(repo_relative(v) if name == "run_dir"
                                       else str(v))]
    return " ".join(args)
