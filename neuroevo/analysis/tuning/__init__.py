"""The tuning stage's pieces, one job per module (the driver and public facade is
:mod:`neuroevo.analysis.tune`, which re-exports their public names):

* :mod:`neuroevo.analysis.tuning.ring`: the CPG ring (``Roles.cpg``) of a network or controller.
* :mod:`neuroevo.analysis.tuning.space`:
  :class:`~neuroevo.analysis.tuning.space.ParamSpace`, the tuned parameters and theta ->
  genomes.
* :mod:`neuroevo.analysis.tuning.es`: the OpenAI-ES + optax loop
  (:func:`~neuroevo.analysis.tuning.es.es_optimize`).
* :mod:`neuroevo.analysis.tuning.objective`: the physics objective
  (:class:`~neuroevo.analysis.tuning.objective.SpeedObjective`).

A controller file's genome and wiring are ``network.from_controller`` and
``controller.reorder``; back to a file, ``export.to_dict(network.to_controller(...))``.
"""
