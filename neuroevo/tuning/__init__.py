"""The tuning stage's pieces, one job per module (the driver and public facade is
:mod:`neuroevo.tune`, which re-exports their public names):

* :mod:`neuroevo.tuning.ring`: the CPG ring (``Roles.cpg``) of a network or controller.
* :mod:`neuroevo.tuning.space`: :class:`~neuroevo.tuning.space.ParamSpace`, the tuned
  parameters and theta -> genomes.
* :mod:`neuroevo.tuning.es`: the OpenAI-ES + optax loop (:func:`~neuroevo.tuning.es.es_optimize`).
* :mod:`neuroevo.tuning.objective`: the physics objective
  (:class:`~neuroevo.tuning.objective.SpeedObjective`).

A controller file's genome and wiring are ``network.from_controller`` and
``controller.reorder``; back to a file, ``export.to_dict(network.to_controller(...))``.
"""
