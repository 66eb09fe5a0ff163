"""The analysis layer's section of the run config (:class:`neuroevo.run.config.RunConfig`):
the tuning stage after evolution, whose settings are the defaults of
:func:`neuroevo.analysis.tune.tune`. Imports no jax or MuJoCo (see :mod:`neuroevo.core.config`).
"""
from __future__ import annotations

from dataclasses import dataclass

from neuroevo.core.config import Section, opt


@dataclass(frozen=True)
class TuningSection(Section):
    """The tuning stage (paper section 3, by machine: OpenAI-ES + optax.adam) of
    :func:`neuroevo.analysis.tune.tune`."""

    SECTION = "tuning"
    ABOUT = "the tuning stage after evolution, OpenAI-ES + Adam (neuroevo.analysis.tune)"

    tune_iterations: int = opt(120, "ES iterations of the tuning stage (0: no tuning)")
    tune_pop: int = opt(32, "ES samples per iteration (an even number >= 2)")
    tune_sigma: float = opt(0.2, "ES noise, normalised parameter units (> 0)")
    tune_lr: float = opt(0.1, "Adam learning rate of the ES (> 0)")
    tune_episode_s: float = opt(
        5.0, "tuning episode, simulated s (> 2: 1.5 s run-up + timing)")
    tune_episodes: int = opt(2, "robots per candidate and ES iteration, averaged (>= 1)")
    tune_dr_nominal: bool = opt(True, "with dr: the first of those robots is the nominal one")
    tune_score_k: float = opt(0.0, "a candidate's score: the mean over those robots less this "
                              "times their standard deviation (0 .. 4)")
    tune_select: str = opt("final", "the tuned controller: the final ES centre, or the centre "
                           "that does best on fixed validation robots (validated)",
                           choices=("final", "validated"))
    tune_validate_robots: int = opt(16, "validated: robots the centres are scored on, the "
                                    "nominal one and random ones; the score is the mean of "
                                    "their worst quarter (1 .. 256)")
    tune_validate_every: int = opt(10, "validated: score the centre every this many "
                                   "iterations, and the first and final ones (>= 1)")

    def check(self, need) -> None:
        need(self.tune_iterations >= 0, "tune_iterations", ">= 0 (0: no tuning stage)")
        need(self.tune_pop >= 2 and self.tune_pop % 2 == 0, "tune_pop", "an even number >= 2")
        need(self.tune_sigma > 0, "tune_sigma", "> 0")
        need(self.tune_lr > 0, "tune_lr", "> 0")
        need(1 <= self.tune_episodes <= 64, "tune_episodes", "1 .. 64")
        need(0 <= self.tune_score_k <= 4, "tune_score_k", "0 .. 4")
        need(1 <= self.tune_validate_robots <= 256, "tune_validate_robots", "1 .. 256")
        need(self.tune_validate_every >= 1, "tune_validate_every", ">= 1")
        need(self.tune_episode_s > 2.0, "tune_episode_s", "> 2 s (1.5 s run-up + timing)")
