"""Machine tuning of an evolved controller's continuous parameters (paper section 3).

The paper tuned the CPG frequency (2.2 Hz -> 1.8 Hz) and the leg posture (output biases)
by hand after evolution, and equalised the legs' signals so that the robot walked
straight; it noted that "this was done manually, but could have been done using
evolution". This stage does it with an evolution strategy: its defaults (150 x 32, sigma
0.2, lr 0.1 -> 0.02) took the seed controller from 0 to 38 cm/s (speed protocol) in ~5 min
on 2 CPU cores (C MuJoCo). This module is the driver (:func:`tune`) and the public facade
of the pieces, one job per module:

* :mod:`neuroevo.analysis.tuning.ring`: the CPG ring (:func:`ring_of` of weights + roles,
  :func:`ring_info`, ring weights for a batch of frequencies).
* :mod:`neuroevo.analysis.tuning.space`: :class:`ParamSpace`, continuous parameters theta in
  named groups (:data:`GROUPS`), ``value = base + scale[group] * theta`` (theta = 0 is
  the original controller), a batch of theta -> a batch of genomes.
* :mod:`neuroevo.analysis.tuning.es`: :func:`es_optimize`, OpenAI-ES (antithetic samples,
  centred ranks) + ``optax.adam``, any objective ``f(thetas (P, D), key) -> scores``.
* :mod:`neuroevo.analysis.tuning.objective`: :class:`SpeedObjective` /
  :func:`make_speed_objective`, the physics objective (flying-start speed, drift
  penalty, falls, domain randomisation; the score is defined in its docstring).

Every name below stays importable from here (``from neuroevo.analysis import tune;
tune.ParamSpace``).
"""
from __future__ import annotations

import time
from typing import Callable, Mapping, Sequence

import numpy as np

from neuroevo.analysis.config import TuningSection
from neuroevo.analysis.tuning.es import centered_ranks, es_optimize
from neuroevo.analysis.tuning.objective import (FALL_SCORE, VALIDATION_STREAM, WORST_SCORE,
                                                BallObjective, SpeedObjective,
                                                make_speed_objective, ranges_dict)
from neuroevo.analysis.tuning.ring import ring_info, ring_of
from neuroevo.analysis.tuning.space import (DEFAULT_GROUPS, DEFAULT_SCALES, FREQ_BOUNDS, GROUPS,
                                   ParamSpace)
from neuroevo.core import export
from neuroevo.core.files import repo_relative
from neuroevo.simulation import ball, episode
from neuroevo.simulation.backends import device_description
from neuroevo.simulation.envs import ers7

__all__ = [
    "GROUPS", "DEFAULT_GROUPS", "DEFAULT_SCALES", "FALL_SCORE", "WORST_SCORE",
    "ring_info", "ParamSpace",
    "centered_ranks", "es_optimize", "make_speed_objective", "tune",
    # also re-exported (used by name elsewhere): the other pieces' public names
    "FREQ_BOUNDS", "ring_of", "SpeedObjective", "BallObjective", "ranges_dict",
    "VALIDATION_STREAM",
]


def tune(ctrl, iterations: int = TuningSection.tune_iterations,   # the tuning section's
         pop_size: int = TuningSection.tune_pop, sigma: float = TuningSection.tune_sigma,
         lr: float = TuningSection.tune_lr, seed: int = 0, backend: str = "auto",
         episode_s: float = TuningSection.tune_episode_s,
         runup_s: float = 1.5, *, groups: Sequence[str] = DEFAULT_GROUPS,
         scales: Mapping[str, float] | None = None, tie: str = "pairs",
         drift_weight: float = 0.5, init_noise: float = 0.05, episodes: int = 1,
         weight_decay: float = 0.0, select: str = "final",
         lr_final: float | None = 0.02, sigma_final: float | None = None,
         objective: Callable | None = None, nthread: int | None = None,
         callback: Callable | None = None, verbose: bool = False, randomization=None,
         dr_nominal: bool = False, scene=None, physics: str = "auto", score_k: float = 0.0,
         validate_robots: int = 16, validate_every: int = 10):
    """Tune a controller's continuous parameters with OpenAI-ES + Adam.

    ctrl: Controller / dict / JSON path (a controller of the ERS-7; with tropism inputs it
      is tuned on the follow-ball task, :class:`BallObjective`, the nominal robot, its
      "tropism" group added, runup_s and drift_weight unused). scene: the MJCF the
      objective simulates (a name in ``models/`` or a path); None = the controller's
      ``model``, the scene its speed protocol measures on (the main job's: the flat one).
    iterations, pop_size (even), sigma (normalised units), lr (Adam), seed: the ES
      (:func:`es_optimize`). backend: ``"auto"``, ``"mjx"`` or ``"cmujoco"``; physics:
      MJX's implementation (``"jax"``, ``"warp"``, ``"auto"``; MJX backend only).
    episode_s, runup_s: episode length and flying-start run-up (s); init_noise: rad,
      joint-angle reset noise (the speed protocol's 0.05); episodes: episodes per
      candidate per iteration (different keys, averaged); drift_weight: score penalty
      per cm/s of sideways (world y) speed, ``speed * drift_cm_per_m / 100``.
    groups, scales, tie: the :class:`ParamSpace` (default ``tie="pairs"``: left and right
      legs of a pair share their parameters, like the paper's modules; the connector ->
      CPG feedback weights stay per leg, so the tuner can still straighten the walk).
    objective: ``f(thetas (M, D), key) -> scores`` in place of the physics objective.
    weight_decay, select, lr_final, sigma_final: see :func:`es_optimize`; "validated"
      scores centres on ``validate_robots`` fixed robots every ``validate_every``
      iterations (:meth:`SpeedObjective.validation`; not with a custom ``objective``).
    randomization: the objective's (a Ranges or a dict like ``randomization.DEFAULT_RANGES``;
      None = the nominal robot); ``episodes`` > 1 averages over that many robots per
      iteration (less ``score_k`` times their std); ``dr_nominal``: the first is nominal.

    Returns (tuned controller dict, history dict: "rows" (one per iteration), "theta",
    "params" (raw values), "param_names", "config", "wall_s", "freq_hz_before/after").
    """
    t0 = time.perf_counter()
    settings = dict(episode_s=episode_s, runup_s=runup_s, drift_weight=drift_weight,
                    init_noise=init_noise, episodes=episodes, randomization=randomization,
                    dr_nominal=dr_nominal, score_k=score_k)   # recorded in config
    c, space, groups, scene, task, (objective, used_backend) = _setup(
        ctrl, objective, groups, scales, tie, scene, select, settings, backend=backend,
        nthread=nthread, physics=physics)
    validation = _validation(objective, select, validate_robots, validate_every, seed, settings)
    theta, rows = es_optimize(objective, np.zeros(space.dim), iterations, pop_size, sigma, lr,
                              seed, weight_decay=weight_decay, select=select,
                              callback=_progress(verbose, callback), lr_final=lr_final,
                              sigma_final=sigma_final, **validation)
    wall = time.perf_counter() - t0
    config = _stage_config(space, iterations=iterations, pop_size=pop_size, sigma=sigma, lr=lr,
                           seed=seed, backend=used_backend, groups=groups, tie=tie,
                           weight_decay=weight_decay, select=select, lr_final=lr_final,
                           sigma_final=sigma_final, scene=scene, **settings, **task)
    tuned = space.controller(theta, metadata=_tuned_metadata(c, space, theta, rows, wall, config))
    return tuned, _history(space, theta, rows, config, wall, objective)


def _setup(ctrl, objective, groups, scales, tie, scene, select, settings, **kw):
    """The stage's controller, parameter space, groups, scene, task entry of the config
    ({} or ``{"task": "follow-ball"}``) and ``(objective, backend)`` (:func:`_objective`)."""
    c = export.as_controller(ctrl)
    follow = ball.is_ball_controller(c)
    groups = tuple(groups) + (("tropism",) if follow and "tropism" not in groups else ())
    space = ParamSpace(c, groups=groups, scales=scales, tie=tie)
    scene = episode.controller_model_path(c) if scene is None else ers7.resolve_model_path(scene)
    if follow:
        _check_ball_settings(select, settings)
    return (c, space, groups, scene, {"task": "follow-ball"} if follow else {},
            _objective(objective, space, follow, scene=scene, **kw, **settings))


def _objective(objective, space, follow, **kw):
    """``(objective, "custom objective")`` for a given objective, else the physics objective
    (:func:`make_speed_objective` with ``kw``, or :class:`BallObjective` for a follow-ball
    controller) and its backend."""
    if objective is not None:
        return objective, "custom objective"
    if follow:
        objective = BallObjective(space, **{k: kw[k] for k in (
            "backend", "episode_s", "episodes", "scene", "init_noise", "nthread", "physics")})
    else:
        objective = make_speed_objective(space, **kw)
    return objective, objective.backend


def _check_ball_settings(select, settings):
    """ValueError for the speed objective's settings that a follow-ball tuning lacks."""
    if settings["randomization"] is not None or select == "validated":
        raise ValueError("a follow-ball controller is tuned on the nominal robot: "
                         "randomization and select='validated' are not available for it")
    if settings["score_k"] or settings["dr_nominal"]:
        raise ValueError("a follow-ball controller's score is the mean over its episodes: "
                         "score_k and dr_nominal are not available for it")


def _validation(objective, select, robots, every, seed, settings):
    """:func:`es_optimize`'s ``validate`` and ``validate_every`` for ``select="validated"``
    (none otherwise), recorded in ``settings``; ValueError for a custom objective."""
    if select != "validated":
        return {}
    if not hasattr(objective, "validation"):
        raise ValueError("select='validated' needs the physics objective (a custom "
                         "objective has no validation robots)")
    settings |= dict(validate_robots=int(robots), validate_every=int(every))
    return dict(validate=objective.validation(robots, seed), validate_every=int(every))


def _progress(verbose, callback):
    """The ES's per-iteration callback: a progress line if ``verbose``, then ``callback``."""
    def cb(row):
        if verbose:
            print(f"it {row['iteration']:3d}  centre {row['center_score']:8.2f}  "
                  f"mean {row['mean_score']:8.2f}  max {row['max_score']:8.2f}  "
                  f"|theta| {row['theta_norm']:.2f}  {row['wall_s']:.1f}s", flush=True)
        if callback is not None:
            callback(row)
    return cb


def _stage_config(space, *, iterations, pop_size, sigma, lr, seed, backend, episode_s,
                  runup_s, groups, tie, drift_weight, init_noise, episodes, weight_decay,
                  select, lr_final, sigma_final, scene, randomization, dr_nominal,
                  score_k=0.0, **validation) -> dict:
    """The tuning stage's settings as recorded in the history and the tuned controller's
    metadata (``backend``: the objective's, or ``"custom objective"``)."""
    return {"iterations": int(iterations), "pop_size": int(pop_size),
            "sigma": float(sigma), "lr": float(lr), "seed": int(seed),
            "backend": backend, "episode_s": float(episode_s),
            "runup_s": float(runup_s), "groups": list(groups),
            "scales": {g: space.scales[g] for g in groups}, "tie": tie,
            "drift_weight": float(drift_weight), "init_noise": float(init_noise),
            "episodes": int(episodes), "weight_decay": float(weight_decay),
            "select": select, "lr_final": lr_final, "sigma_final": sigma_final,
            "scene": repo_relative(scene),
            "randomization": ranges_dict(randomization),
            "dr_nominal": bool(dr_nominal), "score_k": float(score_k), **validation,
            "optimizer": "OpenAI-ES (antithetic, centred ranks) + optax.adam",
            "device": device_description(backend)}


def _tuned_metadata(c, space, theta, rows, wall, config) -> dict:
    """The tuned controller's metadata: the source's, plus ``tuned`` (this stage's
    config and result); an earlier ``tuned`` moves to the list ``tuning_stages``."""
    meta = dict(c.metadata)
    if "tuned" in meta:  # tuning an already tuned controller: keep the earlier stages
        meta["tuning_stages"] = list(meta.get("tuning_stages", [])) + [meta.pop("tuned")]
    meta["tuned"] = {"from": repo_relative(c.source), "freq_hz": space.frequency(theta),
                     "freq_hz_before": space.frequency(np.zeros(space.dim)),
                     "final_center_score": rows[-1]["center_score"] if rows else None,
                     **({"selected_iteration": rows[-1]["selected_iteration"]}
                        if rows and "selected_iteration" in rows[-1] else {}),
                     "wall_s": wall, **{k: v for k, v in config.items()
                                        if k not in ("scales",)}}
    return meta


def _history(space, theta, rows, config, wall, objective) -> dict:
    """The history dict of :func:`tune` (see its docstring)."""
    return {"rows": rows, "theta": theta.tolist(), "param_names": list(space.names),
            "param_groups": list(space.group_of),
            "params": space.describe(theta), "params_before": space.describe(
                np.zeros(space.dim)),
            "freq_hz_before": space.frequency(np.zeros(space.dim)),
            "freq_hz_after": space.frequency(theta), "config": config, "wall_s": wall,
            "evaluations": int(getattr(objective, "evaluations", 0))}


