"""Cost of one network tick alone: the C backend's numpy float32 tick (P = 16, 64) and
the float64 reference tick (``controller.tick`` of a loaded file) (experiments/results/ers7_tuned.json).

Usage: ``python benchmarks/bench_tick.py [TREE]``: times the ``neuroevo`` of the repository
checkout TREE (default: this one), e.g. a ``git worktree`` of an older commit; before
the one tick (``neuroevo/core/controller.py``) it times ``cmujoco._NumpyTick``.
Prints one JSON line: the best of 40 runs of 125 ticks (200 for the reference), in us.
"""
from __future__ import annotations

import functools
import json
import sys
import time
from pathlib import Path

TREE = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).resolve().parents[1])
sys.path[:0] = [str(TREE), str(TREE / "benchmarks")]

import importlib  # noqa: E402
import importlib.util  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

import bench_backends as bb  # noqa: E402

LAYERED = importlib.util.find_spec("neuroevo.core") is not None   # neuroevo/core/, ...
if LAYERED:
    from neuroevo.core import export, network  # noqa: E402
    from neuroevo.simulation import rollout  # noqa: E402
    from neuroevo.simulation.backends import cmujoco  # noqa: E402
    from neuroevo.simulation.envs import ers7  # noqa: E402
else:   # trees before the layer subpackages: one flat package
    from neuroevo import export, network, rollout  # noqa: E402
    from neuroevo.backends import cmujoco  # noqa: E402
    from neuroevo.envs import ers7  # noqa: E402


def numpy_tick(genomes, spec):
    if hasattr(cmujoco, "_NumpyTick"):    # trees before neuroevo/controller.py
        return cmujoco._NumpyTick(genomes, jax.jit(network.effective_weights)(genomes),
                                  jax.tree.map(np.asarray, spec))
    C = importlib.import_module("neuroevo.core.controller" if LAYERED else "neuroevo.controller")
    if hasattr(network, "policy"):        # trees before the one controller record
        policy = C.as_numpy(jax.jit(network.policy)(genomes, spec), np.float32)
        return functools.partial(cmujoco._numpy_tick, policy)
    return functools.partial(C.tick, C.cast(jax.jit(network.to_controller)(genomes, spec)))


def best_per_call(fn, a0, inputs, runs):
    best = np.inf
    for _ in range(runs):
        a, t0 = a0, time.perf_counter()
        for q in inputs:
            a, _ = fn(a, q)
        best = min(best, (time.perf_counter() - t0) / len(inputs))
    return best * 1e6


def main():
    out = {}
    for p in (16, 64):
        genomes, layout = bb.population(p, 3)
        spec = rollout.make_spec(layout, ers7.default_io())
        a0 = np.broadcast_to(np.asarray(spec.initial_activation, np.float32),
                             (p, spec.initial_activation.shape[0]))
        q = np.random.default_rng(0).uniform(-0.5, 0.5, (125, p, 12)).astype(np.float32)
        out[f"numpy_tick_P{p}_us"] = best_per_call(numpy_tick(genomes, spec), a0, q, 40)
    c = export.load_controller(TREE / "experiments" / "results" / "ers7_tuned.json")
    if hasattr(export, "controller_tick"):   # trees before the one controller record
        tick, a0, k_in = functools.partial(export.controller_tick, c), c.a0, len(c.input_neuron)
    else:
        C = importlib.import_module("neuroevo.core.controller" if LAYERED else "neuroevo.controller")
        tick, a0, k_in = functools.partial(C.tick, c), c.initial_activation, len(c.input_index)
    s = np.random.default_rng(1).uniform(-0.5, 0.5, (200, k_in))
    out["reference_tick_us"] = best_per_call(tick, a0, s, 40)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
