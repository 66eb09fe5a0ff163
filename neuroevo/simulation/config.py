"""The simulation layer's sections of the run config (:class:`neuroevo.run.config.RunConfig`):
the task (the evaluation episode and its fitness) and robustness (latency and domain
randomisation per evaluation). Imports no jax or MuJoCo (see :mod:`neuroevo.core.config`).
"""
from __future__ import annotations

from dataclasses import dataclass

from neuroevo.core.config import Section, opt

SQUARES = ("signed", "plain")
#: physics steps that divide the 8 ms control tick (8, 4, 2 and 1 substeps)
TIMESTEPS = (0.001, 0.002, 0.004, 0.008)
#: walk: eq. 2 (walk straight ahead); follow-ball: walk to balls seen by the nose camera
#: (neuroevo/simulation/ball.py; C MuJoCo backend, use a ball scene such as ers7_ball.xml)
TASKS = ("walk", "follow-ball")
#: population rollouts (simulation/backends): auto = MJX on an accelerator, else C MuJoCo
BACKENDS = ("auto", "mjx", "cmujoco")


@dataclass(frozen=True)
class TaskSection(Section):
    """What evolution rewards, its scene and episode (:mod:`neuroevo.simulation.envs.ers7`,
    :mod:`neuroevo.simulation.ball`) and the fitness (:mod:`neuroevo.simulation.rollout`)."""

    SECTION = "task"
    ABOUT = ("the evaluation episode and its fitness (neuroevo.simulation.envs.ers7, "
             "neuroevo.simulation.rollout)")

    task: str = opt("walk", "what evolution rewards: walk = walk straight ahead (eq. 2); "
                    "follow-ball = walk to balls seen by the nose camera (either backend; "
                    "a ball scene such as ers7_ball.xml)", choices=TASKS)
    scene: str = opt("ers7_obstacles.xml", "evolution scene: a name in the package's models/ "
                     "(ers7_obstacles.xml: low obstacles, as the paper) or an MJCF path")
    episode_s: float = opt(6.0, "simulated seconds per evaluation (> 0)")
    init_noise: float = opt(0.02, "uniform joint perturbation at reset, rad (0 .. 0.5)")
    timestep: float | None = opt(None, "evolution's physics step, s (unset: the model's "
                                 "2 ms); the speed protocol keeps the model's",
                                 choices=TIMESTEPS)
    alpha: float = opt(0.05, "weight of the direction changes in the fitness (eq. 2, >= 0)")
    square: str = opt("signed", "square of the fitness terms: signed x|x| or plain x^2 "
                      "(eq. 2 verbatim)", choices=SQUARES)

    def check(self, need) -> None:
        need(self.episode_s > 0, "episode_s", "> 0 seconds")
        need(0 <= self.init_noise <= 0.5, "init_noise", "0 .. 0.5 rad")
        need(self.timestep is None or self.timestep in TIMESTEPS, "timestep",
             f"unset (the model's) or one of {TIMESTEPS} s")
        need(self.alpha >= 0, "alpha", ">= 0")
        need(self.square in SQUARES, "square", SQUARES)
        need(self.task in TASKS, "task", TASKS)

    @property
    def n_ticks(self) -> int:
        """Control ticks (8 ms) of an evaluation episode."""
        return int(round(self.episode_s * 125))


@dataclass(frozen=True)
class RobustnessSection(Section):
    """Latency, domain randomisation and obstacle heights per evaluation: the
    :class:`~neuroevo.simulation.randomization.Ranges` of
    :func:`neuroevo.simulation.randomization.from_config`."""

    SECTION = "robustness"
    ABOUT = "latency and domain randomisation per evaluation (neuroevo.simulation.randomization)"

    latency: str = opt("none", "servo latency preset: none (0, 0) or openr (command 4, "
                       "sensor 1 ticks)", choices=("none", "openr"))
    latency_cmd_ticks: int = opt(0, "extra command delay, 8 ms ticks (0 .. 8 with the preset)")
    latency_sensor_ticks: int = opt(0, "extra sensor delay, 8 ms ticks (0 .. 8 with the "
                                    "preset)")
    dr: bool = opt(True, "domain randomisation of the robot per evaluation (the dr_* "
                   "ranges; --nominal: off)")
    dr_torque: float = opt(0.2, "torque limit x U(1 -+ value): battery, wear (0 .. 1)")
    dr_speed: float = opt(0.1, "no-load speed x U(1 -+ value) (0 .. 1)")
    dr_kp: float = opt(0.35, "position gain x U(1 -+ value): uncalibrated servos (0 .. 1)")
    dr_armature: float = opt(0.4, "rotor inertia x U(1 -+ value) (0 .. 1)")
    dr_friction: float = opt(0.5, "foot-ground friction x U(1 -+ value) (0 .. 1)")
    dr_payload: float = opt(0.12, "trunk mass + U(0, value) x robot mass (0 .. 1)")
    dr_slope_deg: float = opt(2.0, "floor pitch and roll U(-value, value), deg (0 .. 15)")
    dr_com_mm: float = opt(10.0, "trunk centre-of-mass shift U(-value, value) mm in x and y "
                           "(0 .. 50)")
    dr_sensor_noise_deg: float = opt(1.0, "joint-angle sensor noise, std U(0, value) deg per "
                                     "robot (0 .. 10)")
    dr_latency_cmd_max: int = opt(5, "command delay U{fixed .. value} ticks, 0-40 ms with 5 "
                                  "(0 .. 8)")
    dr_latency_sensor_max: int = opt(5, "sensor delay U{fixed .. value} ticks, 0-40 ms with 5 "
                                     "(0 .. 8)")
    dr_widen_generations: int = opt(0, "the dr ranges widen linearly from the nominal robot "
                                    "to their full width over this many generations; the "
                                    "kept best follows the candidates meanwhile (0: full "
                                    "from the start; >= 0)")
    obstacle_height_min: float = opt(0.0, "obstacle height x U(value, 1) per evaluation "
                                     "(1: always the scene's 16 mm, as the paper; 0 .. 1)")

    def check(self, need) -> None:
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
        need(isinstance(self.dr_widen_generations, int) and not isinstance(
            self.dr_widen_generations, bool) and self.dr_widen_generations >= 0,
            "dr_widen_generations", "a whole number of generations >= 0")
        need(0 <= self.obstacle_height_min <= 1, "obstacle_height_min",
             "0 .. 1 (a factor on the scene's obstacle height)")
