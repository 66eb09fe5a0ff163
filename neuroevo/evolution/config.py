"""The evolution layer's section of the run config (:class:`neuroevo.run.config.RunConfig`):
ENS3 co-evolution. Imports no jax (see :mod:`neuroevo.core.config`); the numeric
settings a run may change while it runs are in :mod:`neuroevo.evolution.settings`.
"""
from __future__ import annotations

from dataclasses import dataclass

from neuroevo.core.config import Section, opt

PAIRINGS = ("index", "best", "random-2", "random-4")
#: how a team's fitness over its K starts is formed (generation.team_fitness)
OBJECTIVES = ("mean", "mean-std", "quantile")


@dataclass(frozen=True)
class EvolutionSection(Section):
    """ENS3 co-evolution: islands and starts (:mod:`neuroevo.evolution.generation`),
    selection (:mod:`neuroevo.evolution.selection`), variation
    (:mod:`neuroevo.evolution.variation`) and pairing (:mod:`neuroevo.evolution.coevolution`)."""

    SECTION = "evolution"
    ABOUT = ("ENS3 co-evolution (neuroevo.evolution.generation, neuroevo.evolution.selection, "
             "neuroevo.evolution.variation, neuroevo.evolution.coevolution)")

    pairing: str = opt("best", "co-evolution pairing of the leg and coordination modules",
                       choices=PAIRINGS)
    islands: int = opt(1, "independent island sets (1 .. 4096)")
    migrate_every: int = opt(10, "ring migration of each island's best team every this many "
                             "generations (0: never)")
    starts: int = opt(2, "perturbed starts averaged per evaluation (1 .. 64)")
    confirm_starts: int = opt(4, "fresh starts that confirm a new best record (1 .. 256)")
    objective: str = opt("mean-std", "team fitness over its K starts: mean, mean-std (mean - k "
                         "std) or quantile (a low quantile q)", choices=OBJECTIVES)
    objective_k: float = opt(1.0, "k of the mean-std objective (>= 0)")
    objective_q: float = opt(0.25, "q of the quantile objective, numpy's linear quantile "
                             "(0 .. 1)")
    memory: float = opt(4.0, "evaluations a survivor's fitness averages (1 .. 1e6)")
    scan_generations: int = opt(1, "MJX: generations per device call, lax.scan (1 .. 1000)")
    rollout_capacity: float = opt(1.0, "MJX: rows of a generation's rollout batch as a share "
                                  "of its static rows, live rows first; live rows beyond "
                                  "it run in a second batch (1: every row, live or not; "
                                  "0 < value <= 1)")
    slots: int = opt(24, "slot capacity of each population (>= 2)")
    mean_size: float = opt(8.0, "N-bar of ENS3 selection, the mean population size "
                           "(0 < value <= slots)")
    initial_size: int = opt(8, "individuals at the start (1 .. slots)")
    gamma: float = opt(2.0, "birth gamma of ENS3 selection (>= 0; ISEE's 0.55 is weak here)")
    cost_neuron: float = opt(2.5, "selection-fitness cost per hidden neuron (>= 0)")
    cost_synapse: float = opt(0.5, "selection-fitness cost per synapse (>= 0)")
    variation: str = opt("gentle", "variation preset: gentle (ISEE's shipped configs) or isee",
                         choices=("gentle", "isee"))
    coord_weight_limit: float = opt(0.08, "|w| bound of the connector -> CPG feedback (> 0)")
    # leg-module overrides of the variation preset (None: the preset's value)
    leg_p_w: float | None = opt(0.3, "leg modules: per-synapse weight mutation probability "
                                "(0 .. 1; unset: the variation preset's)")
    leg_sigma_w: float | None = opt(0.2, "leg modules: weight mutation width (> 0; unset: "
                                    "the preset's)")
    leg_p_b: float | None = opt(None, "leg modules: per-neuron bias mutation probability "
                                "(0 .. 1; unset: the preset's)")
    leg_sigma_b: float | None = opt(0.1, "leg modules: bias mutation width, the output bias "
                                    "being the posture (> 0; unset: the preset's)")

    def check(self, need) -> None:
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
        need(0 < self.rollout_capacity <= 1, "rollout_capacity", "0 < value <= 1")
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
