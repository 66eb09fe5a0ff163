"""Two JAX processes (``jax.distributed``, one CPU device each) run one sharded MJX
population rollout and give the single-process result.

This is the multi-host path of docs/guide.md ("Several hosts") on one machine: the
coordinator on localhost, CPU collectives over gloo (connected right after start-up), ``rollout.shard_population``
building each process's shards with ``jax.make_array_from_callback`` and
``rollout.gather_population`` reading the result back with
``multihost_utils.process_allgather``. Each process is a subprocess
(``jax.distributed.initialize`` must come before any other JAX call).
"""
import json
import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

# argv: process id (-1: a plain single process), number of processes, coordinator port
SCRIPT = textwrap.dedent("""
    import json, sys
    import jax
    pid, n_proc, port = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    if pid >= 0:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(coordinator_address=f"127.0.0.1:{port}",
                                   num_processes=n_proc, process_id=pid)
        # gloo connects at the first collective and gives up if a peer is 30 s late:
        # connect now, while both processes are at the same point (docs/guide.md, "Several hosts")
        from jax.experimental import multihost_utils
        multihost_utils.sync_global_devices("start")
    import numpy as np
    from neuroevo.simulation import rollout
    from sharded_population import population    # tests/sharded_population.py
    env, spec, pop = population()
    pop = jax.tree.map(np.asarray, pop)       # the same host population in every process
    sh = rollout.population_sharding()        # the mesh over every process's devices
    fn = rollout.make_rollout(env, spec, 25, common_random_numbers=False, sharding=sh)
    res = fn(rollout.shard_population(pop, sh), jax.random.PRNGKey(0), 0.1)
    local = [s.index for s in res.fitness.addressable_shards]
    out = rollout.gather_population(res)
    print("@@result " + json.dumps({
        "processes": jax.process_count(), "devices": len(sh.mesh.devices.flat),
        "local_rows": [[i[0].start, i[0].stop] for i in local],
        "fitness": np.asarray(out.fitness).tolist(),
        "distance": np.asarray(out.distance).tolist()}), flush=True)
""")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _result(stdout: str) -> dict:
    lines = [x for x in stdout.splitlines() if x.startswith("@@result ")]
    assert lines, stdout[-2000:]
    return json.loads(lines[-1][len("@@result "):])


@pytest.mark.slow
def test_two_processes_match_one():
    env = dict(os.environ, JAX_PLATFORMS="cpu",
               PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests")]))
    env["XLA_FLAGS"] = " ".join(f for f in env.get("XLA_FLAGS", "").split()
                                if "device_count" not in f)   # one device per process
    port = str(_free_port())
    procs = [subprocess.Popen([sys.executable, "-c", SCRIPT, str(i), "2", port], env=env,
                              cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for i in range(2)]
    try:   # a process left waiting for its peer would hold the port: kill both on failure
        single = subprocess.run([sys.executable, "-c", SCRIPT, "-1", "1", "0"], env=env,
                                cwd=ROOT, capture_output=True, text=True, timeout=900)
        done = [p.communicate(timeout=900) for p in procs]
    finally:
        for p in procs:
            p.kill()
    outs = []
    for p, (so, se) in zip(procs, done):
        assert p.returncode == 0, se[-3000:]
        outs.append(_result(so))
    assert single.returncode == 0, single.stderr[-3000:]
    ref = _result(single.stdout)
    assert ref["processes"] == 1 and ref["devices"] == 1
    for r in outs:
        assert r["processes"] == 2 and r["devices"] == 2
        # every process holds one half of the 4 rows, and the halves differ
        (start, stop), = r["local_rows"]
        assert stop - start == 2
    assert outs[0]["local_rows"] != outs[1]["local_rows"]
    # both processes read back the same whole result ...
    assert outs[0]["fitness"] == outs[1]["fitness"]
    assert outs[0]["distance"] == outs[1]["distance"]
    # ... which is the one-process result (the tolerances of tests/test_sharding.py: the
    # same program split over devices, equal up to float reassociation)
    f1, f2 = np.array(ref["fitness"]), np.array(outs[0]["fitness"])
    assert np.max(np.abs(f1 - f2)) <= 1e-4 * (1 + np.max(np.abs(f1)))
    assert np.max(np.abs(np.array(ref["distance"]) - np.array(outs[0]["distance"]))) <= 1e-5
    # the rows really differ, so the comparison means something
    assert len(set(np.round(ref["distance"], 6))) > 1
