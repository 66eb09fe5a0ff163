"""The tuning stage's physics objective: a batch of perturbed controllers (theta of a
:class:`neuroevo.analysis.tuning.space.ParamSpace`) run through
:func:`neuroevo.simulation.backends.make_population_rollout` (``backend="auto"``: batched MJX on an
accelerator, C MuJoCo on a CPU) on one scene (``scene``; :func:`neuroevo.analysis.tune.tune` passes
the controller's own ``model``, the flat scene for the main job's exports); common random
numbers (one reset key per iteration for the whole population).

Objective (per candidate, one episode of ``episode_s`` s, or the mean of ``episodes``)::

    speed = (x(T) - x(T_runup)) / (T - T_runup)           flying start, cm/s
    score = speed - drift_weight * drift                   walking
    score = FALL_SCORE + 10 * ticks_alive / T              fallen (below every walker)
    score = WORST_SCORE                                    simulation diverged

One rollout per episode, built with ``mark_tick = T_runup``: its ``RolloutResult``
carries the run-up distance (``mark_distance``) and the trunk pose (x, y, heading) at
the end of the run-up (``mark_pose``) and at the end (``end_pose``), so no second
rollout and no reading of a backend's worlds. ``drift`` = ``100 * |y(T) - y(T_runup)|
/ (x(T) - x(T_runup))`` cm of sideways (world y) displacement per metre walked,
penalised through the lateral speed ``100 |y(T) - y(T_runup)| / (T - T_runup)`` cm/s
(= speed * drift / 100, well behaved for slow candidates); both backends report it
(C MuJoCo's poses are float64, MJX's float32).

Domain randomisation (``randomization``: a :class:`neuroevo.simulation.randomization.Ranges`
or a dict like ``randomization.DEFAULT_RANGES``): every rollout call passes the ranges
to the backend, which draws one robot per reset key (``randomization.sample``); the ES
keeps common random numbers, so within an iteration every candidate meets the same
``episodes`` robots (keys split from the iteration key; the run-up rollout reuses the
episode's key, hence its robot), and each iteration meets new ones. The score is the
mean over those robots (a fall on any of them costs ``FALL_SCORE / episodes``), less
``score_k`` times their standard deviation (``score_k`` 0: the plain mean). With
``dr_nominal`` the first of the ``episodes`` robots is the nominal one (the score then
weighs the nominal robot 1 / episodes, the random ones the rest).

Validation (:meth:`SpeedObjective.validation`): one parameter vector on a fixed set of
robots, the nominal one first, scored by the mean of their lowest quarter: the tuning
stage's ``select="validated"`` keeps the ES centre that does best there.
"""
from __future__ import annotations

import warnings

import numpy as np

from neuroevo.analysis.tuning.space import ParamSpace

__all__ = ["FALL_SCORE", "WORST_SCORE", "VALIDATION_STREAM", "SpeedObjective",
           "BallObjective", "make_speed_objective", "ranges_dict"]

#: Score of a fallen individual (plus up to 10 for the time it stayed up).
FALL_SCORE = -1000.0
#: Score of a diverged simulation.
WORST_SCORE = -1.0e6
#: The jax key stream of the validation robots (ES iteration i folds in i).
VALIDATION_STREAM = 0x7A11D


class SpeedObjective:
    """``f(thetas, key) -> {"score", "speed_cm_s", "fallen", "drift_cm_per_m", ...}``.

    See the module docstring for the score. Built by :func:`make_speed_objective`.
    """

    def __init__(self, space: ParamSpace, backend="auto", episode_s=5.0, runup_s=1.5,
                 drift_weight=0.0, init_noise=0.05, episodes=1, scene="ers7_scene.xml",
                 nthread=None, env=None, randomization=None, dr_nominal=False,
                 physics="auto", score_k=0.0):
        from neuroevo.simulation import backends

        if not 0 <= runup_s < episode_s:
            raise ValueError(f"need 0 <= runup_s < episode_s, got {runup_s}, {episode_s}")
        self.space = space
        self.backend = backends.resolve_backend(backend)
        self.env = _env(self.backend, scene, init_noise, physics) if env is None else env
        dt = self.env.dt
        self.n_ticks = int(round(episode_s / dt))
        self.n_runup = int(round(runup_s / dt))
        self.measure_s = (self.n_ticks - self.n_runup) * dt
        self.drift_weight = float(drift_weight)
        self.episodes = int(episodes)
        kw = {"nthread": nthread} if (self.backend == "cmujoco" and nthread) else {}
        self.full = backends.make_population_rollout(self.backend, self.env, space.spec,
                                                     self.n_ticks, mark_tick=self.n_runup,
                                                     **kw)
        self.evaluations = 0
        self.randomization = _as_ranges(randomization)
        self._rkw = {} if self.randomization is None else {
            "randomization": self.randomization}
        self.dr_nominal = bool(dr_nominal)
        self.score_k = float(score_k)

    def episode(self, genomes, key, randomize=True):
        import jax
        g = jax.tree.map(np.ascontiguousarray, genomes)
        full = self.full(g, key, 0.0, **(self._rkw if randomize else {}))
        x1, y1, yaw1 = np.asarray(full.end_pose, np.float64).T
        x0, y0, yaw0 = np.asarray(full.mark_pose, np.float64).T
        fallen = np.asarray(full.fallen, bool)
        valid = np.asarray(full.valid, bool)
        bad = fallen | ~valid
        d0 = np.asarray(full.mark_distance, np.float64)
        d1 = np.asarray(full.distance, np.float64)
        speed = 100.0 * (d1 - d0) / self.measure_s
        dx = np.maximum(x1 - x0, 0.05)
        turn = np.degrees(np.angle(np.exp(1j * (yaw1 - yaw0)))) / dx
        out = {"speed_cm_s": np.where(bad, np.nan, speed), "fallen": fallen.astype(np.float64),
               "drift_cm_per_m": np.where(bad, np.nan, 100.0 * np.abs(y1 - y0) / dx),
               "turn_deg_per_m": np.where(bad, np.nan, turn)}
        score = speed
        if self.drift_weight:  # lateral speed, cm/s: drift_weight * speed * drift/100
            score = score - self.drift_weight * 100.0 * np.abs(y1 - y0) / self.measure_s
        ticks = np.asarray(full.ticks, np.float64)
        score = np.where(fallen, FALL_SCORE + 10.0 * ticks / self.n_ticks, score)
        out["score"] = np.where(valid, score, WORST_SCORE)
        self.evaluations += len(speed)
        return out

    def __call__(self, thetas, key):
        import jax
        genomes = self.space.genomes(thetas)
        if self.episodes == 1:
            return self.episode(genomes, key)
        outs = self._robots(genomes, jax.random.split(key, self.episodes), self.dr_nominal)
        res = {}
        for k in outs[0]:
            v = np.stack([o[k] for o in outs])
            if k == "score":   # the mean over the robots, less score_k x their spread
                res[k] = v.mean(0) - self.score_k * v.std(0) if self.score_k else v.mean(0)
            elif k == "fallen":
                res[k] = v.max(0)
            else:
                with warnings.catch_warnings():   # a column NaN on every robot stays NaN
                    warnings.simplefilter("ignore", RuntimeWarning)
                    res[k] = np.nanmean(v, 0) if np.isfinite(v).any() else v[0]
        return res

    def validation(self, robots: int, seed: int = 0):
        """``f(theta (D,)) -> float``: one parameter vector on ``robots`` fixed robots (the
        nominal one, then ``robots - 1`` drawn from the randomisation, if any, with reset
        keys of their own, never an ES iteration's), scored as the mean of the lowest
        quarter (at least one) of their per-robot scores; every call meets the same
        robots. For :func:`neuroevo.analysis.tuning.es.es_optimize`'s ``validate``."""
        import jax

        if robots < 1:
            raise ValueError(f"validation robots = {robots}: allowed >= 1")
        key = jax.random.fold_in(jax.random.PRNGKey(int(seed)), VALIDATION_STREAM)
        keys = jax.random.split(key, robots)
        worst = max(1, robots // 4)

        def score(theta) -> float:
            genomes = self.space.genomes(np.asarray(theta, np.float64).reshape(1, -1))
            outs = self._robots(genomes, keys, nominal_first=True)
            s = np.sort(np.concatenate([o["score"] for o in outs]))
            return float(s[:worst].mean())
        return score

    def _robots(self, genomes, keys, nominal_first: bool) -> list:
        """One output dict per key: with ``nominal_first`` the first key's robot is the
        nominal one (its own rollout), the others' in one rollout (:meth:`_together`)."""
        first = 1 if nominal_first else 0
        outs = [self.episode(genomes, keys[0], randomize=False)] if first else []
        return outs + (self._together(genomes, keys[first:]) if len(keys) > first else [])

    def _together(self, genomes, keys) -> list:
        """The episodes of ``keys`` (one each) in ONE population rollout (:func:`_tiled`).
        Returns one output dict per episode."""
        e = len(keys)
        p = int(np.shape(genomes.bias)[0])
        if e == 1:
            return [self.episode(genomes, keys[0])]
        out = self.episode(*_tiled(genomes, keys))
        return [{k: v[i * p:(i + 1) * p] for k, v in out.items()} for i in range(e)]


class BallObjective:
    """``f(thetas, key) -> {"score", "progress_m", "fallen"}`` of a follow-ball controller
    (:mod:`neuroevo.simulation.ball`): a candidate's score is the task's fitness (eq. 2
    with the progress toward the balls, ``alpha`` its direction-change weight), the mean
    over ``episodes`` episodes of ``episode_s`` s, each with its own ball draws and start;
    common random numbers: every candidate of an iteration meets the same draws (one
    population rollout, the candidates repeated once per episode). A diverged simulation
    scores ``WORST_SCORE``; a fall ends the episode's progress, as in evolution."""

    def __init__(self, space: ParamSpace, backend="auto", episode_s=8.0, episodes=4,
                 scene="ers7_ball.xml", alpha=0.05, init_noise=0.02, nthread=None,
                 physics="auto", square="signed"):
        from neuroevo.simulation import backends, ball

        if episodes < 1:
            raise ValueError(f"episodes = {episodes}: allowed >= 1")
        self.space, self.episodes, self.alpha = space, int(episodes), float(alpha)
        self.backend = backends.resolve_backend(backend)
        self.env = _env(self.backend, scene, init_noise, physics)
        kw = {"nthread": nthread} if (self.backend == "cmujoco" and nthread) else {}
        self.full = backends.make_population_rollout(
            self.backend, self.env, space.spec, int(round(episode_s / self.env.dt)),
            task=ball.BallTask(self.env.mj_model), square=square, **kw)
        self.evaluations = 0

    def __call__(self, thetas, key):
        import jax

        genomes = self.space.genomes(thetas)
        p, e = int(np.shape(genomes.bias)[0]), self.episodes
        r = self.full(*_tiled(genomes, jax.random.split(key, e)), self.alpha)
        valid = np.asarray(r.valid, bool).reshape(e, p)
        fit = np.where(valid, np.asarray(r.fitness, np.float64).reshape(e, p), WORST_SCORE)
        self.evaluations += e * p
        return {"score": fit.mean(0),
                "progress_m": np.asarray(r.distance, np.float64).reshape(e, p).mean(0),
                "fallen": np.asarray(r.fallen, np.float64).reshape(e, p).max(0)}


def _env(backend, scene, init_noise, physics):
    """The objective's ERS-7 environment on ``scene``: MJX physics jax or MuJoCo Warp
    (``physics``, announced), the C backend's C MuJoCo."""
    from neuroevo.core import physics as physics_lib
    from neuroevo.simulation.envs import ers7

    impl = physics_lib.resolve(physics) if backend == "mjx" else "jax"
    if backend == "mjx":
        physics_lib.announce(impl)
    return ers7.ERS7Env(scene=scene, init_noise=float(init_noise), physics=impl)


def _tiled(genomes, keys):
    """``(genomes, row keys)`` of one rollout holding one episode per key: the candidates
    repeated once per key, row keys ``keys[i]`` for the i-th block (the draws a rollout
    called with ``keys[i]`` alone gives every row: common random numbers)."""
    import jax

    p = int(np.shape(genomes.bias)[0])
    tiled = jax.tree.map(lambda x: np.concatenate([np.asarray(x)] * len(keys)), genomes)
    return tiled, np.repeat(np.asarray(keys), p, axis=0)


def _as_ranges(r):
    """None, a randomization.Ranges or a dict of (lo, hi) -> Ranges of arrays or None."""
    if r is None:
        return None
    from neuroevo.simulation import randomization as R
    return R.as_arrays(r if isinstance(r, R.Ranges) else R.Ranges(**dict(r)))


def ranges_dict(r) -> dict | None:
    """JSON-ready ``{field: [lo, hi]}`` of Ranges / dict (None stays None)."""
    r = _as_ranges(r)
    return None if r is None else {k: np.asarray(v).tolist()
                                   for k, v in r._asdict().items() if v is not None}


def make_speed_objective(space: ParamSpace, **kw) -> SpeedObjective:
    """The physics objective of :func:`tune` (keyword arguments: see SpeedObjective)."""
    return SpeedObjective(space, **kw)
