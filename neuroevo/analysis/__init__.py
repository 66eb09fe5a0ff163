"""The analysis layer: the paper's analysis of the evolved controller (section 3, the six
modules below), the tuning stage (:mod:`~neuroevo.analysis.tune` and its parts in
:mod:`~neuroevo.analysis.tuning`), the figures (:mod:`~neuroevo.analysis.plots`), the
viewer and videos (:mod:`~neuroevo.analysis.render`) and the follow-ball protocol
(:mod:`~neuroevo.analysis.ball_protocol`), on exported controllers; the run config's tuning
section (:mod:`~neuroevo.analysis.config`). Imports only the
core, simulation and evolution layers; see docs/ARCHITECTURE.md.

Every function takes a controller (:class:`neuroevo.core.controller.Controller`, a controller
dict or a JSON path); every speed is the project's speed protocol
(:func:`neuroevo.simulation.evaluate.speed_protocol`: C MuJoCo, flat scene, flying start of 3 s,
time for one metre, ``trials`` runs with U(-0.05, 0.05) rad joint noise), summarised by
:func:`speed_summary`. Controller transforms return new controller dicts (valid
``neuroevo-controller/1``) and never modify their input.

The paper's analysis, one module per job (every name below is importable from here,
``analysis.X``; imported on first use, so that importing another module of this layer,
e.g. :mod:`~neuroevo.analysis.render`, which must not import mujoco before the GL backend
is chosen, does not import the analysis):

* :mod:`~neuroevo.analysis.transforms` -- controller transforms, no simulation:
  :func:`with_lesion` (outputs held at their resting set point),
  :func:`with_input_lesion` (sensors cut off), :func:`with_cpg_frequency` (the CPG ring
  rebuilt at another frequency), :func:`with_posture` (output biases shifted),
  :func:`resolve_outputs`, :data:`OUTPUT_GROUPS`.
* :mod:`~neuroevo.analysis.speed` -- :func:`speed_summary`, the measure of every study.
* :mod:`~neuroevo.analysis.gait` -- gait measures of recorded runs: :func:`duty_factor`
  (paper: beta = 0.58 +- 0.2 for all legs; gait diagram), :func:`heading_drift` (how
  straight it walks; the paper equalised the legs' signals by hand).
* :mod:`~neuroevo.analysis.sweeps` -- speed of transformed copies: :func:`lesion_study`
  (paper: the hind legs' sideways M2 movement adds 11.8 % speed), :func:`input_lesions`
  (paper: only one sensor input mattered), :func:`frequency_sweep` (paper: 1.8 Hz beat
  the initial 2.2 Hz), :func:`posture_sweep`.
* :mod:`~neuroevo.analysis.model_changes` -- :func:`robustness`: speed under
  single-parameter model changes, latency and random models of the
  domain-randomisation distribution; speed and stride vs CPG frequency on the nominal
  and the random models (``experiments/analyze.py --robustness``).
* :mod:`~neuroevo.analysis.paper` -- :func:`analyze`: all of the above, figures and a
  JSON-ready dict (``experiments/analyze.py``); :data:`PAPER`.

The figures themselves are drawn by :mod:`neuroevo.analysis.plots` (matplotlib, imported only
when a figure is asked for).

Neuron names follow ``modules.RobotLayout.names``: ``{leg}_S1..S3`` inputs,
``{leg}_M1..M3`` outputs, ``{leg}_C`` connectors, ``CPG5..CPG8`` the ring.
"""
from __future__ import annotations

import importlib

#: Re-exports: each public name of the paper's analysis -> the submodule defining it.
_EXPORTS = {
    **dict.fromkeys(("duty_factor", "heading_drift"), "gait"),
    **dict.fromkeys(("PAPER", "analyze"), "paper"),
    **dict.fromkeys(("PLAUSIBLE", "format_robustness", "robustness", "robustness_grid",
                     "variant_model", "worst_case"), "model_changes"),
    **dict.fromkeys(("speed_summary",), "speed"),
    **dict.fromkeys(("frequency_sweep", "input_lesions", "lesion_study", "posture_sweep"),
                    "sweeps"),
    **dict.fromkeys(("DEFAULT_LESIONS", "OUTPUT_GROUPS", "resolve_outputs",
                     "with_cpg_frequency", "with_input_lesion", "with_lesion", "with_posture"),
                    "transforms"),
}
_PAPER_MODULES = ("gait", "model_changes", "paper", "speed", "sweeps", "transforms")

__all__ = [
    "OUTPUT_GROUPS", "speed_summary", "resolve_outputs", "duty_factor", "with_lesion",
    "lesion_study", "with_input_lesion", "input_lesions", "with_cpg_frequency",
    "frequency_sweep", "with_posture", "posture_sweep", "heading_drift", "analyze",
    "PLAUSIBLE", "robustness_grid", "variant_model", "robustness", "format_robustness",
    "worst_case",
    "PAPER", "DEFAULT_LESIONS",
]


def _load() -> None:
    """Import the paper's six modules and bind every re-exported name here, as eager
    ``from neuroevo.analysis.X import ...`` lines would."""
    modules = {m: importlib.import_module(f"{__name__}.{m}") for m in _PAPER_MODULES}
    for name, m in _EXPORTS.items():
        globals()[name] = getattr(modules[m], name)


def __getattr__(name: str):
    if name in _EXPORTS or name in _PAPER_MODULES:
        _load()
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__) | set(_PAPER_MODULES))
