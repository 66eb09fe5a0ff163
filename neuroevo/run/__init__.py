"""The run layer, the top: the run config made of every layer's sections, its presets
and YAML (``config``) and its flags (``config_flags``), the host loop of a run
(``engine``), its orbax checkpoints (``checkpoint``), the main job and the end of a run
(``report``) and the command lines (``cli``). It imports the layers below; nothing below
imports it; see docs/ARCHITECTURE.md.
"""
