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


def _check(pop_size, select) -> None:
    """ValueError for an odd or too small population or an unknown ``select``."""
    if pop_size < 2 or pop_size % 2:
        raise ValueError(f"pop_size must be an even number >= 2 (antithetic pairs), "
                         f"got {pop_size}")
    if select not in ("final", "best"):
        raise ValueError(f"select must be 'final' or 'best', got {select!r}")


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
                sigma_final: float | None = None):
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
      score seen (each centre is scored with one iteration's key, so "best" is optimistic).
    callback(row): called after every iteration with the history row.

    Deterministic for a seed (numpy Generator for eps, jax key per iteration).
    Returns (theta (D,) float64, list of history rows).
    """
    import jax
    import jax.numpy as jnp

    _check(pop_size, select)
    theta = np.asarray(theta0, np.float64).reshape(-1).copy()
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7E5]))
    base_key = jax.random.PRNGKey(int(seed))
    opt = _optimizer(lr, lr_final, iterations)
    sig_ratio = _sigma_ratio(sigma, sigma_final, iterations)
    state = opt.init(jnp.asarray(theta, jnp.float32))
    rows = []
    best = (-math.inf, theta.copy(), -1)
    for it in range(int(iterations)):
        t0 = time.perf_counter()
        sig = float(sigma) * sig_ratio ** it
        eps, scores, extra = _sample(objective, theta, rng, sig, pop_size,
                                     jax.random.fold_in(base_key, it))
        s_pop, s_center = scores[:pop_size], float(scores[-1])
        if s_center > best[0]:
            best = (s_center, theta.copy(), it)
        grad = (centered_ranks(s_pop) @ eps) / (pop_size * sig) - weight_decay * theta
        upd, state = opt.update(jnp.asarray(-grad, jnp.float32), state,
                                jnp.asarray(theta, jnp.float32))
        theta = theta + np.asarray(upd, np.float64)
        row = _row(it, s_pop, s_center, extra, grad, theta, sig, pop_size, t0)
        rows.append(row)
        if callback is not None:
            callback(row)
    if select == "best" and best[2] >= 0:
        return best[1], rows
    return theta, rows
