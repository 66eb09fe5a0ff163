"""The evolution layer: ENS³ selection and variation (``selection``, ``variation``), the
three co-evolving populations (``coevolution``), the island model's generation program
(``generation``) with ring migration (``migration``), the run config's evolution section
(``config``) and the run-time ``settings.yaml`` (``settings``). Imports only the core and simulation layers; see docs/ARCHITECTURE.md.
"""
