"""The simulation layer: the ERS-7 world (``envs``), the assembled robot network
(``modules``), population rollouts and eq. 2 (``rollout``; the live rows only:
``compaction``) behind the MJX and C MuJoCo backends (``backends``), latency and domain
randomisation (``randomization``, ``dr_model``, ``dr_latency``), the follow-ball task
(``tropism``, ``ball``; in the MJX rollout ``ball_jax``) and one
controller in C MuJoCo with the speed protocol (``episode``, ``evaluate``); the run
config's task and robustness sections (``config``). Imports only
the core layer below it; see docs/ARCHITECTURE.md.
"""
