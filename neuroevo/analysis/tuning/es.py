"""OpenAI-ES (Salimans et al. 2017) with optax: antithetic Gaussian samples, centred-rank
fitness shaping, the gradient estimate fed to ``optax.adam`` (ascent: the negated
estimate is the "gradient" of a minimisation). Pure numpy/optax, any objective
``f(thetas (P, D), key) -> scores (P,)`` -- tested without physics.

Hand-written rather than evosax's ``Open_ES``: benchmarks/bench_es.py measures both on
the same budget and finds them indistinguishable (benchmarks/RESULTS.md, "Tuning ES:
evosax vs the hand-written loop"); this loop keeps every recorded tuning
stage reproducible from its seed and needs no extra dependency.
"""
from __future__ import annotations

import math
import time
from typing import Callable, Mapping

import numpy as np

__all__ = ["centered_ranks", "es_optimize"]


def centered_ranks(x) -> np.ndarray:
    """Centred ranks in [-0.5, 0.5] (ties broken by position; Salimans et al. 2017)."""
    x = np.asarray(x, np.float64).reshape(-1)
    r = np.empty(len(x), np.float64)
    r[np.argsort(x, kind="stable")] = np.arange(len(x))
    return r / max(len(x) - 1, 1) - 0.5


def _scores(out) -> tuple[np.ndarray, dict]:
    if isinstance(out, Mapping):
        extra = {k: np.asarray(v) for k, v in out.items() if k != "score"}
        return np.asarray(out["score"], np.float64), extra
    return np.asarray(out, np.float64), {}


def _optimizer(lr, lr_final, iterations):
    """optax.adam at ``lr``, cosine-decayed to ``lr_final`` over the run if given."""
    import optax

    sched = lr if lr_final is None else optax.cosine_decay_schedule(
        float(lr), max(int(iterations), 1), alpha=float(lr_final) / float(lr))
    return optax.adam(sched)


def _check(pop_size, select, validate=None, validate_every=1) -> None:
    """ValueError for an odd or too small population or an unknown ``select``."""
    if pop_size < 2 or pop_size % 2:
        raise ValueError(f"pop_size must be an even number >= 2 (antithetic pairs), "
                         f"got {pop_size}")
    if select not in ("final", "best", "validated"):
        raise ValueError(f"select must be 'final', 'best' or 'validated', got {select!r}")
    if select == "validated" and (validate is None or int(validate_every) < 1):
        raise ValueError("select='validated' needs a validate function and "
                         f"validate_every >= 1, got {validate!r}, {validate_every!r}")


def _sigma_ratio(sigma, sigma_final, iterations) -> float:
    """The per-iteration factor of the geometric sigma decay (1 without ``sigma_final``)."""
    return 1.0 if sigma_final is None else (float(sigma_final) / float(sigma)) ** (
        1.0 / max(int(iterations) - 1, 1))


def _sample(objective, theta, rng, sig, pop_size, key):
    """One iteration's antithetic perturbations eps (P, D) and the objective's scores
    (P + 1,) and diagnostics of ``theta + sig * eps`` and of the centre (the last row)."""
    eps = rng.standard_normal((pop_size // 2, theta.shape[0]))
    eps = np.concatenate([eps, -eps])
    cand = np.concatenate([theta + sig * eps, theta[None]])
    scores, extra = _scores(objective(cand, key))
    if scores.shape != (pop_size + 1,):
        raise ValueError(f"objective returned scores of shape {scores.shape}, "
                         f"expected ({pop_size + 1},)")
    return eps, scores, extra


def _row(it, s_pop, s_center, extra, grad, theta, sig, pop_size, t0) -> dict:
    """One history row: the iteration's scores, norms, sigma, wall time and the centre /
    population mean of every per-candidate diagnostic of the objective."""
    row = {"iteration": it, "center_score": s_center,
           "mean_score": float(s_pop.mean()), "max_score": float(s_pop.max()),
           "min_score": float(s_pop.min()), "grad_norm": float(np.linalg.norm(grad)),
           "theta_norm": float(np.linalg.norm(theta)), "sigma": sig,
           "wall_s": time.perf_counter() - t0}
    for k, v in extra.items():
        v = np.asarray(v, np.float64).reshape(-1)
        if v.shape == (pop_size + 1,):
            row[f"center_{k}"] = float(v[-1])
            row[f"mean_{k}"] = float(np.nanmean(v[:pop_size])) \
                if np.isfinite(v[:pop_size]).any() else None
    return row


def es_optimize(objective: Callable, theta0, iterations: int, pop_size: int = 16,
                sigma: float = 0.1, lr: float = 0.05, seed: int = 0, *,
                weight_decay: float = 0.0, callback: Callable | None = None,
                select: str = "final", lr_final: float | None = None,
                sigma_final: float | None = None, validate: Callable | None = None,
                validate_every: int = 10):
    """Maximise ``objective`` with OpenAI-ES + Adam.

    objective: ``f(thetas (M, D) float64, key) -> scores (M,)`` or a dict with "score"
      (M,) and optional diagnostics (M,) each; ``key`` is the iteration's jax PRNG key
      (common random numbers: the same for every candidate of an iteration). Row M-1 is
      the current centre theta (evaluated with the same key, for the history).
    pop_size: even number of perturbations (antithetic pairs +-eps).
    sigma: perturbation std (normalised units); lr: Adam step size.
    weight_decay: L2 pull of theta towards 0 (= the original controller), added to the
      ES gradient.
    lr_final, sigma_final: if given, lr follows a cosine decay from ``lr`` to ``lr_final``
      over the iterations (optax.cosine_decay_schedule) and sigma decays geometrically
      from ``sigma`` to ``sigma_final``.
    select: ``"final"`` returns the last centre, ``"best"`` the centre with the best
      score seen (each centre is scored with one iteration's key, so "best" is optimistic),
      ``"validated"`` the centre with the best ``validate(theta) -> float`` among theta0,
      every ``validate_every``-th centre and the final one (a fixed set of robots, the
      same for every centre: :meth:`SpeedObjective.validation`); the first best wins a
      tie. Validated rows carry ``validation_score``; the last row carries
      ``selected_iteration`` (the number of ES steps behind the returned theta).
    callback(row): called after every iteration with the history row.

    Deterministic for a seed (numpy Generator for eps, jax key per iteration).
    Returns (theta (D,) float64, list of history rows).
    """
    import jax
    import jax.numpy as jnp

    _check(pop_size, select, validate, validate_every)
    theta = np.asarray(theta0, np.float64).reshape(-1).copy()
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7E5]))
    base_key = jax.random.PRNGKey(int(seed))
    opt = _optimizer(lr, lr_final, iterations)
    sig_ratio = _sigma_ratio(sigma, sigma_final, iterations)
    state = opt.init(jnp.asarray(theta, jnp.float32))
    rows = []
    kept = _Selection(select, validate, validate_every)
    for it in range(int(iterations)):
        t0 = time.perf_counter()
        sig = float(sigma) * sig_ratio ** it
        eps, scores, extra = _sample(objective, theta, rng, sig, pop_size,
                                     jax.random.fold_in(base_key, it))
        s_pop, s_center = scores[:pop_size], float(scores[-1])
        grad = (centered_ranks(s_pop) @ eps) / (pop_size * sig) - weight_decay * theta
        upd, state = opt.update(jnp.asarray(-grad, jnp.float32), state,
                                jnp.asarray(theta, jnp.float32))
        centre, theta = theta, theta + np.asarray(upd, np.float64)
        row = _row(it, s_pop, s_center, extra, grad, theta, sig, pop_size, t0)
        kept.offer(centre, it, s_center, row)
        rows.append(row)
        if callback is not None:
            callback(row)
    return kept.result(theta, int(iterations), rows), rows


class _Selection:
    """The theta :func:`es_optimize` returns for its ``select``: the final centre; the
    centre of the best ES score (``"best"``); or the best by ``validate`` among the
    centres of steps 0, every, 2 every, ... and the final one (``"validated"``)."""

    def __init__(self, select, validate, every):
        self.select, self.validate, self.every = select, validate, int(every)
        self.score, self.theta, self.step = -math.inf, None, -1

    def _keep(self, score, theta, step):
        if score > self.score:
            self.score, self.theta, self.step = score, np.array(theta, np.float64), step

    def offer(self, theta, step, es_score, row, final=False):
        if self.select == "best" and not final:
            self._keep(es_score, theta, step)
        if self.select != "validated" or not (final or step % self.every == 0):
            return
        score = float(self.validate(np.array(theta, np.float64)))
        row["final_validation_score" if final else "validation_score"] = score
        self._keep(score, theta, step)

    def result(self, theta, iterations, rows):
        if self.select == "validated":
            self.offer(theta, iterations, None, rows[-1] if rows else {}, final=True)
            if rows:
                rows[-1]["selected_iteration"] = self.step
        return theta if self.select == "final" or self.theta is None else self.theta
