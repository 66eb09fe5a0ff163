"""The paper's analysis of the evolved controller (section 3), on exported controllers.

Every function takes a controller (:class:`neuroevo.controller.Controller`, a controller
dict or a JSON path); every speed is the project's speed protocol
(:func:`neuroevo.evaluate.speed_protocol`: C MuJoCo, flat scene, flying start of 3 s,
time for one metre, ``trials`` runs with U(-0.05, 0.05) rad joint noise), summarised by
:func:`speed_summary`. Controller transforms return new controller dicts (valid
``neuroevo-controller/1``) and never modify their input.

One module per job (every name is importable from here, ``analysis.X``):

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
* :mod:`~neuroevo.analysis.robustness` -- :func:`robustness`: speed under
  single-parameter model changes, latency and random models of the
  domain-randomisation distribution; speed and stride vs CPG frequency on the nominal
  and the random models (``experiments/analyze.py --robustness``).
* :mod:`~neuroevo.analysis.paper` -- :func:`analyze`: all of the above, figures and a
  JSON-ready dict (``experiments/analyze.py``); :data:`PAPER`.

The figures themselves are drawn by :mod:`neuroevo.plots` (matplotlib, imported only
when a figure is asked for).

Neuron names follow ``modules.RobotLayout.names``: ``{leg}_S1..S3`` inputs,
``{leg}_M1..M3`` outputs, ``{leg}_C`` connectors, ``CPG5..CPG8`` the ring.
"""
from __future__ import annotations

# Re-exports: the public names of the submodules.
from neuroevo.analysis.gait import duty_factor, heading_drift
from neuroevo.analysis.paper import PAPER, analyze
from neuroevo.analysis.robustness import (PLAUSIBLE, format_robustness, robustness,
                                          robustness_grid, variant_model, worst_case)
from neuroevo.analysis.speed import speed_summary
from neuroevo.analysis.sweeps import frequency_sweep, input_lesions, lesion_study, posture_sweep
from neuroevo.analysis.transforms import (DEFAULT_LESIONS, OUTPUT_GROUPS, resolve_outputs,
                                          with_cpg_frequency, with_input_lesion, with_lesion,
                                          with_posture)

__all__ = [
    "OUTPUT_GROUPS", "speed_summary", "resolve_outputs", "duty_factor", "with_lesion",
    "lesion_study", "with_input_lesion", "input_lesions", "with_cpg_frequency",
    "frequency_sweep", "with_posture", "posture_sweep", "heading_drift", "analyze",
    "PLAUSIBLE", "robustness_grid", "variant_model", "robustness", "format_robustness",
    "worst_case",
    "PAPER", "DEFAULT_LESIONS",
]
