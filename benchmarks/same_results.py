"""Are two checkouts' results bit-identical? (a refactor's check)

Runs, once in each tree (its own ``neuroevo``, in a fresh subprocess): the C backend's
population rollout (numpy tick and jitted tick, 60 ticks) and MJX's (15 ticks), without
and with the default domain randomisation, latencies and obstacle draws (obstacle scene,
tests/test_backends.py's 8-genome population); ``randomization.apply_mjmodel`` of eight
factors; the speed protocol on ``experiments/results/ers7_tuned.json`` (2 trials, and 1
trial with 4 / 1 ticks of latency). Prints, per item, whether every array and number is
identical (NaN = NaN, same dtypes) and exits 1 if one is not.

Usage::

    git worktree add --detach ../old 820dad3
    python benchmarks/same_results.py ../old .      # about 2 minutes on 2 cores
"""
from __future__ import annotations

import os
import pickle
import subprocess
import sys
import tempfile

import numpy as np


def dump(tree: str, out: str) -> None:
    sys.path[:0] = [tree, os.path.join(tree, "tests")]
    import importlib.util

    import jax
    import neuroevo
    if importlib.util.find_spec("neuroevo.simulation") is not None:   # the layered package
        from neuroevo.simulation import evaluate, randomization as R, rollout
        from neuroevo.simulation.backends import cmujoco
        from neuroevo.simulation.envs import ers7
    else:   # a tree from before the layer subpackages: one flat package
        from neuroevo import evaluate, randomization as R, rollout
        from neuroevo.backends import cmujoco
        from neuroevo.envs import ers7
    import test_backends as tb
    assert os.path.realpath(neuroevo.__file__).startswith(os.path.realpath(tree))
    res = {}
    env = ers7.ERS7Env(scene="ers7_obstacles.xml", init_noise=0.02)
    genomes, layout = tb._population()
    spec = rollout.make_spec(layout, ers7.default_io())
    key = jax.random.PRNGKey(11)
    ranges = R.as_arrays(R.Ranges(**R.DEFAULT_RANGES, obstacle=(0.25, 1.0)))
    for name, rnd in (("none", None), ("dr", ranges)):
        for tick in ("numpy", "jax"):
            fn = cmujoco.make_rollout_cmujoco(env, spec, 60, common_random_numbers=False,
                                              controller=tick)
            res[f"cmujoco_{tick}_{name}"] = fn(genomes, key, 1.05, rnd)._asdict()
        fn = rollout.make_rollout(env, spec, 15, common_random_numbers=False)
        res[f"mjx_{name}"] = fn(genomes, key, 1.05, rnd)._asdict()
    p = R.Params(torque=0.8, speed=0.9, kp=0.7, armature=1.3, friction=0.5, payload=0.1,
                 slope=(0.02, -0.01), obstacle=0.5)
    m = R.apply_mjmodel(env.mj_model, p)
    res["apply_mjmodel"] = {f: R._model_array(m, f) for f in R.model_fields(p)}
    ctrl = os.path.join(tree, "experiments", "results", "ers7_tuned.json")
    res["speed_protocol"] = evaluate.speed_protocol(ctrl, trials=2, seed=0)
    res["speed_protocol_latency"] = evaluate.speed_protocol(
        ctrl, trials=1, seed=1, command_delay_ticks=4, sensor_delay_ticks=1)
    res = jax.tree.map(lambda x: np.array(x) if hasattr(x, "shape") else x, res)
    with open(out, "wb") as f:
        pickle.dump(res, f)


def same(a, b) -> bool:
    if isinstance(a, dict):
        return list(a) == list(b) and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind in "fc")
    if isinstance(a, float) and a != a:
        return b != b
    return a == b


def main(argv) -> int:
    if len(argv) != 2 or not all(os.path.isdir(t) for t in argv):
        print(__doc__)
        return 2
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, tree in enumerate(argv):
            out = os.path.join(tmp, f"{i}.pkl")
            env = dict(os.environ, PYTHONPATH=os.path.abspath(tree))
            subprocess.run([sys.executable, __file__, "--dump", os.path.abspath(tree), out],
                           check=True, env=env)
            with open(out, "rb") as f:
                results.append(pickle.load(f))
    old, new = results
    ok = True
    for name in old:
        s = name in new and same(old[name], new[name])
        ok &= s
        print(f"{name:28s} {'identical' if s else 'DIFFERENT'}")
    return 0 if ok and list(old) == list(new) else 1


if __name__ == "__main__":
    if sys.argv[1:2] == ["--dump"]:
        dump(*sys.argv[2:4])
    else:
        sys.exit(main(sys.argv[1:]))
