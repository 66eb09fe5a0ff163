#!/usr/bin/env python3
"""The tuning stage's OpenAI-ES: the hand-written loop (``neuroevo.analysis.tuning.es.es_optimize``)
vs evosax's ``Open_ES`` with the same optax optimiser, on the same budget.

Both optimisers get the same population (antithetic pairs), the same constant sigma, the
same ``optax.adam`` with the tuning stage's cosine learning-rate decay (``lr`` ->
``lr_final``), the same iterations and the same seeds, and maximise the same objective
(evosax minimises: it is given the negated scores). The objective's noise / reset key of
iteration ``it`` is ``fold_in(PRNGKey(seed), it)`` for both (common random numbers within
an iteration). What differs is each library's own sampling and ranking: the hand loop
draws eps with numpy (float64) and breaks rank ties by position, evosax draws with
``jax.random`` (float32) and averages tied ranks; the hand loop also scores the centre
every iteration (its history and ``select="best"``), so it spends ``pop + 1``
evaluations per iteration against evosax's ``pop``.

(a) Analytic, noisy: ``sphere`` (shifted quadratic, optimum at a fixed random point),
``ellipsoid`` (the same with curvatures 1 .. 100) and ``rosenbrock`` (optimum at theta =
1; too hard for this budget: neither optimiser gets far from the start), ``--dim`` dimensions, Gaussian noise of std
``--noise`` on every evaluation; the result is the noise-free value at the final theta
(lower is better), over ``--seeds`` seeds.
(b) Physics (``--physics``): the tuning stage's ``SpeedObjective`` (C MuJoCo, flat
scene) on ``--controller`` with the default parameter groups (``tie="pairs"``); the
result is the final centre's mean score and speed on ``--eval-episodes`` held-out reset
keys (the same keys for both optimisers; higher is better).

    python benchmarks/bench_es.py                      # (a), 10 seeds
    python benchmarks/bench_es.py --physics            # (a) + (b)
    python benchmarks/bench_es.py --smoke

Wall time: ``wall_s_first`` is the first seed's run (for evosax it includes compiling
its jitted ask / tell), ``wall_s_median`` the median over seeds. Prints a table and writes ``benchmarks/results/bench_es.json`` (``--name``).
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

from common import ROOT, add_name_flag, device_info, save, table


# --------------------------------------------------------------------------- objectives

def _noise(key, m):
    import numpy as np
    return np.random.default_rng(np.asarray(key, np.uint32).tolist()).standard_normal(m)


def make_analytic(name, dim, noise):
    """(f(thetas (M, D), key) -> scores (M,) (to maximise, noisy), true loss (D,) -> float)."""
    import numpy as np

    if name == "sphere":
        shift = np.random.default_rng(1234).normal(0.0, 1.0, dim)

        def loss(th):
            return np.sum((np.atleast_2d(th) - shift) ** 2, -1)
    elif name == "ellipsoid":  # the sphere's optimum, curvatures 1 .. 100 (log-spaced)
        shift = np.random.default_rng(1234).normal(0.0, 1.0, dim)
        w = np.logspace(0.0, 2.0, dim)

        def loss(th):
            return np.sum(w * (np.atleast_2d(th) - shift) ** 2, -1)
    elif name == "rosenbrock":
        def loss(th):
            x = np.atleast_2d(th)
            return np.sum(100.0 * (x[:, 1:] - x[:, :-1] ** 2) ** 2 + (1.0 - x[:, :-1]) ** 2, -1)
    else:
        raise ValueError(name)

    def f(thetas, key):
        th = np.asarray(thetas, np.float64)
        return -loss(th) + noise * _noise(key, th.shape[0])

    return f, lambda th: float(loss(np.asarray(th, np.float64))[0])


# --------------------------------------------------------------------------- optimisers

def run_hand(objective, dim, cfg, seed):
    import numpy as np

    from neuroevo.analysis.tuning.es import es_optimize

    calls = [0]

    def obj(th, key):
        calls[0] += len(th)
        return objective(th, key)

    t0 = time.perf_counter()
    theta, _ = es_optimize(obj, np.zeros(dim), cfg["iterations"], cfg["pop"], cfg["sigma"],
                           cfg["lr"], seed, lr_final=cfg["lr_final"])
    return theta, calls[0], time.perf_counter() - t0


_EVOSAX = {}


def run_evosax(objective, dim, cfg, seed):
    import jax
    import jax.numpy as jnp
    import numpy as np
    import optax
    from evosax.algorithms import Open_ES

    from neuroevo.analysis.tuning.es import _optimizer

    calls = [0]
    t0 = time.perf_counter()
    ck = (dim, tuple(sorted(cfg.items())))
    if ck not in _EVOSAX:  # one instance per config: its jitted ask / tell compile once
        _EVOSAX[ck] = Open_ES(
            population_size=cfg["pop"], solution=jnp.zeros(dim),
            optimizer=_optimizer(cfg["lr"], cfg["lr_final"], cfg["iterations"]),
            std_schedule=optax.constant_schedule(cfg["sigma"]))
    es = _EVOSAX[ck]
    params = es.default_params
    base = jax.random.PRNGKey(seed)
    ask_base = jax.random.fold_in(base, 0x7E5)
    state = es.init(ask_base, jnp.zeros(dim), params)
    for it in range(cfg["iterations"]):
        k_ask, k_tell = jax.random.split(jax.random.fold_in(ask_base, it))
        pop, state = es.ask(k_ask, state, params)
        scores = np.asarray(objective(np.asarray(pop, np.float64),
                                      jax.random.fold_in(base, it)), np.float64)
        calls[0] += len(scores)
        state, _ = es.tell(k_tell, pop, jnp.asarray(-scores, jnp.float32), state, params)
    theta = np.asarray(state.mean, np.float64)
    return theta, calls[0], time.perf_counter() - t0


OPTIMISERS = {"hand": run_hand, "evosax": run_evosax}


# --------------------------------------------------------------------------- runs

def _summary(values):
    v = sorted(values)
    q = statistics.quantiles(v, n=4, method="inclusive") if len(v) > 1 else [v[0]] * 3
    return {"median": statistics.median(v), "q25": q[0], "q75": q[2], "min": v[0],
            "max": v[-1]}


def bench_analytic(args, opts):
    rows, runs = [], []
    cfg = {"iterations": args.iterations, "pop": args.pop, "sigma": args.sigma,
           "lr": args.lr, "lr_final": args.lr_final}
    for prob in args.problems:
        f, loss = make_analytic(prob, args.dim, args.noise)
        for name in opts:
            res = []
            for seed in range(args.seeds):
                theta, evals, wall = OPTIMISERS[name](f, args.dim, cfg, seed)
                res.append({"problem": prob, "optimizer": name, "seed": seed,
                            "final_loss": loss(theta), "evaluations": evals, "wall_s": wall})
            runs += res
            s = _summary([r["final_loss"] for r in res])
            rows.append({"problem": prob, "optimizer": name, "seeds": len(res),
                         "start_loss": loss([0.0] * args.dim),
                         "final_loss_median": s["median"], "final_loss_q25": s["q25"],
                         "final_loss_q75": s["q75"], "evaluations": res[0]["evaluations"],
                         "wall_s_first": res[0]["wall_s"],
                         "wall_s_median": statistics.median(r["wall_s"] for r in res)})
    return rows, runs, cfg


def bench_physics(args, opts):
    import jax
    import numpy as np

    from neuroevo.analysis import tune

    space = tune.ParamSpace(args.controller, tie="pairs")
    obj = tune.make_speed_objective(space, backend="cmujoco", episode_s=args.episode,
                                    runup_s=args.runup, drift_weight=0.5,
                                    nthread=args.nthread)
    cfg = {"iterations": args.phys_iterations, "pop": args.phys_pop, "sigma": args.sigma,
           "lr": args.lr, "lr_final": args.lr_final}
    eval_keys = [jax.random.PRNGKey(10_000 + k) for k in range(args.eval_episodes)]

    def held_out(theta):
        outs = [obj(np.asarray(theta)[None], k) for k in eval_keys]
        return (float(np.mean([o["score"][0] for o in outs])),
                float(np.nanmean([o["speed_cm_s"][0] for o in outs]))
                if any(np.isfinite(o["speed_cm_s"][0]) for o in outs) else None)

    score = lambda th, key: obj(th, key)["score"]  # noqa: E731
    start = held_out(np.zeros(space.dim))
    rows, runs = [], []
    for name in opts:
        res = []
        for seed in range(args.phys_seeds):
            theta, evals, wall = OPTIMISERS[name](score, space.dim, cfg, seed)
            s, v = held_out(theta)
            res.append({"problem": "speed", "optimizer": name, "seed": seed,
                        "final_score": s, "final_speed_cm_s": v, "evaluations": evals,
                        "wall_s": wall})
        runs += res
        sc = _summary([r["final_score"] for r in res])
        rows.append({"problem": "speed", "optimizer": name, "seeds": len(res),
                     "start_score": start[0], "final_score_median": sc["median"],
                     "final_score_q25": sc["q25"], "final_score_q75": sc["q75"],
                     "final_speed_median": statistics.median(
                         [r["final_speed_cm_s"] for r in res
                          if r["final_speed_cm_s"] is not None] or [float("nan")]),
                     "evaluations": res[0]["evaluations"], "wall_s_first": res[0]["wall_s"],
                     "wall_s_median": statistics.median(r["wall_s"] for r in res)})
    info = {"controller": os.path.relpath(os.path.abspath(args.controller), ROOT),
            "dim": space.dim, "episode_s": args.episode, "runup_s": args.runup,
            "drift_weight": 0.5, "eval_episodes": args.eval_episodes,
            "start_score": start[0], "start_speed_cm_s": start[1], **cfg}
    return rows, runs, info


def build_parser() -> argparse.ArgumentParser:
    """The command line of this benchmark (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--problems", nargs="+", default=["sphere", "ellipsoid", "rosenbrock"],
                    choices=("sphere", "ellipsoid", "rosenbrock"),
                    help="analytic problems of (a) (default: %(default)s)")
    ap.add_argument("--dim", type=int, default=30,
                    help="dimensions of the analytic problems (default: %(default)s)")
    ap.add_argument("--noise", type=float, default=1.0,
                    help="std of the Gaussian noise on every analytic evaluation, in loss "
                         "units (default: %(default)s)")
    ap.add_argument("--seeds", type=int, default=10,
                    help="seeds per analytic problem and optimiser (default: %(default)s)")
    ap.add_argument("--iterations", type=int, default=150,
                    help="ES iterations of (a) (default: %(default)s)")
    ap.add_argument("--pop", type=int, default=32,
                    help="ES population of (a), drawn in antithetic pairs (default: %(default)s)")
    ap.add_argument("--sigma", type=float, default=0.2,
                    help="ES noise std, constant, in parameter units (normalised units "
                         "for (b)) (default: %(default)s)")
    ap.add_argument("--lr", type=float, default=0.1,
                    help="Adam learning rate at the start, cosine decay to --lr-final "
                         "(default: %(default)s)")
    ap.add_argument("--lr-final", type=float, default=0.02,
                    help="Adam learning rate at the last iteration (default: %(default)s)")
    ap.add_argument("--optimizers", nargs="+", default=list(OPTIMISERS), choices=OPTIMISERS,
                    help="hand: neuroevo.analysis.tuning.es.es_optimize; evosax: evosax's Open_ES "
                         "(default: %(default)s)")
    ap.add_argument("--physics", action="store_true",
                    help="also (b), the tuning stage's speed objective (default: off)")
    ap.add_argument("--controller", default="experiments/results/ers7_cpu.json",
                    help="neuroevo-controller/1 JSON that (b) tunes, read only "
                         "(default: %(default)s)")
    ap.add_argument("--phys-iterations", type=int, default=30,
                    help="ES iterations of (b) (default: %(default)s)")
    ap.add_argument("--phys-pop", type=int, default=16,
                    help="ES population of (b), drawn in antithetic pairs (default: %(default)s)")
    ap.add_argument("--phys-seeds", type=int, default=5,
                    help="seeds per optimiser of (b) (default: %(default)s)")
    ap.add_argument("--episode", type=float, default=3.0,
                    help="episode of (b), run-up included, s (default: %(default)s)")
    ap.add_argument("--runup", type=float, default=1.0,
                    help="flying-start run-up of (b), s (default: %(default)s)")
    ap.add_argument("--eval-episodes", type=int, default=8,
                    help="held-out reset keys that score (b)'s final centre "
                         "(default: %(default)s)")
    ap.add_argument("--nthread", type=int, default=2,
                    help="C MuJoCo threads of (b) (default: %(default)s)")
    ap.add_argument("--smoke", action="store_true",
                    help="tiny run of (a) and (b) for CI: 5 dimensions, 2 seeds, 4 "
                         "iterations, population 4 (default: off)")
    add_name_flag(ap, tail=" (default: bench_es, with --smoke bench_es_smoke)")
    return ap


def main(argv=None):
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.smoke:
        args.dim, args.seeds, args.iterations, args.pop = 5, 2, 4, 4
        args.physics, args.phys_iterations, args.phys_pop, args.phys_seeds = True, 2, 2, 1
        args.episode, args.runup, args.eval_episodes, args.nthread = 0.4, 0.1, 1, 1
    name = args.name or ("bench_es_smoke" if args.smoke else "bench_es")

    import numpy as np

    info = device_info()
    rows, runs, cfg = bench_analytic(args, args.optimizers)
    print(table(rows, ["problem", "optimizer", "seeds", "start_loss", "final_loss_median",
                       "final_loss_q25", "final_loss_q75", "evaluations", "wall_s_first",
                       "wall_s_median"]))
    payload = {"benchmark": "bench_es", "device": info, "args": vars(args),
               "analytic": {"config": cfg, "rows": rows, "runs": runs}}
    import importlib.metadata as md
    payload["versions"] = {p: md.version(p) for p in ("evosax", "optax", "flax")}
    if args.physics:
        prow, pruns, pinfo = bench_physics(args, args.optimizers)
        print(table(prow, ["problem", "optimizer", "seeds", "start_score",
                           "final_score_median", "final_score_q25", "final_score_q75",
                           "final_speed_median", "evaluations", "wall_s_first",
                           "wall_s_median"]))
        payload["physics"] = {"config": pinfo, "rows": prow, "runs": pruns}
    payload["complete"] = bool(np.all([np.isfinite(r["final_loss"]) for r in runs]))
    print("wrote", save(name, payload))


if __name__ == "__main__":
    main()
