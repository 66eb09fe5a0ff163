"""The population axis sharded over two (forced host) devices gives the single-device result.

Runs in a subprocess because ``--xla_force_host_platform_device_count`` must be set
before JAX initialises.
"""
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = textwrap.dedent("""
    import json, jax, numpy as np
    from neuroevo.simulation import rollout
    from sharded_population import population
    assert len(jax.devices()) == 2, jax.devices()
    env, spec, pop = population()
    key = jax.random.PRNGKey(0)
    single = rollout.make_rollout(env, spec, 25, common_random_numbers=False)
    r1 = single(pop, key, 0.1)
    sh = rollout.population_sharding()
    sharded = rollout.make_rollout(env, spec, 25, common_random_numbers=False, sharding=sh)
    r2 = sharded(rollout.shard_population(pop, sh), key, 0.1)
    # the live rows only (3 of 4), in sharded batches of 2 rows and the other 2
    from neuroevo.simulation import compaction
    keys = jax.random.split(key, 4)
    live = np.array([True, False, True, True])
    rk = single(pop, keys, 0.1)
    rc = jax.jit(lambda g, k, m: compaction.compacted(sharded, 0.6, 2)(g, k, 0.1, slot_mask=m))(
        rollout.shard_population(pop, sh), keys, live)
    print(json.dumps({"f1": np.asarray(r1.fitness).tolist(), "f2": np.asarray(r2.fitness).tolist(),
                      "d1": np.asarray(r1.distance).tolist(), "d2": np.asarray(r2.distance).tolist(),
                      "shards": len(r2.fitness.sharding.device_set),
                      "dk": np.asarray(rk.distance)[live].tolist(),
                      "dc": np.asarray(rc.distance)[live].tolist(),
                      "vc": np.asarray(rc.valid).tolist()}))
""")


def test_two_device_sharding_matches_single_device():
    flags = os.environ.get("XLA_FLAGS", "")    # tests/conftest.py's, plus two devices
    env = dict(os.environ, XLA_FLAGS=f"{flags} --xla_force_host_platform_device_count=2",
               JAX_PLATFORMS="cpu",
               PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests")]))
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                         text=True, timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["shards"] == 2
    # same program, split over devices: equal up to float reassociation
    assert max(abs(a - b) for a, b in zip(res["f1"], res["f2"])) <= 1e-4 * (1 + max(map(abs, res["f1"])))
    assert max(abs(a - b) for a, b in zip(res["d1"], res["d2"])) <= 1e-5
    assert max(abs(a - b) for a, b in zip(res["dk"], res["dc"])) <= 1e-5
    assert res["vc"][1] is False
    # the population really differs, so the comparison means something
    assert len(set(round(x, 6) for x in res["d1"])) > 1
