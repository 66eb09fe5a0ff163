"""Tests of neuroevo.core.export: genome -> Controller -> JSON -> Controller round trip,
validation, C++."""
from __future__ import annotations

import copy
import json
import re
import shutil
import subprocess
from collections import namedtuple
from pathlib import Path

import numpy as np
import pytest

from neuroevo.core import controller as C
from neuroevo.core import network as nw
from neuroevo.core.cpp import HEADER_NAME, controller_to_cpp, runtime_header, save_cpp
from neuroevo.core.export import (FORMAT, ControllerFormatError, controller_from_dict,
                             load_controller, save_controller, to_dict)


IO = namedtuple("IO", "input_scale input_offset output_scale output_offset")
LEGS = ("LF", "RF", "LH", "RH")
JOINTS = [f"{leg}_j{k}" for leg in LEGS for k in (1, 2, 3)]
SENSORS = [f"{j}_pos" for j in JOINTS]


def random_genome(seed: int, capacity: int = 40):
    """A flat network in the robot's spirit: slots 0-11 inputs, 12-23 outputs, the rest
    hidden (some dead); random synapses, including dead ones and ones into inputs."""
    rng = np.random.default_rng(seed)
    g = nw.empty_genome(capacity)
    role = np.full(capacity, nw.HIDDEN, np.int8)
    role[:12] = nw.INPUT
    role[12:24] = nw.OUTPUT
    alive = np.ones(capacity, bool)
    alive[24:] = rng.random(capacity - 24) < 0.6
    alive[30] = False  # at least one dead hidden neuron
    syn = rng.random((capacity, capacity)) < 0.25
    syn[30, 0] = syn[0, 13] = syn[13, 30] = True  # dead neuron / into-input synapses
    w = (rng.normal(size=(capacity, capacity)) * 0.9).astype(np.float32)
    w[~syn] = rng.normal(size=int((~syn).sum()))  # garbage where no synapse: ignored
    bias = (rng.normal(size=capacity) * 0.4).astype(np.float32)
    g = g._replace(weights=w, syn_mask=syn, bias=bias, alive=alive, role=role)
    io = IO(input_scale=rng.uniform(0.5, 2, 12), input_offset=rng.normal(0, .3, 12),
               output_scale=rng.uniform(0.2, 1, 12), output_offset=rng.normal(0, .5, 12))
    in_idx = np.arange(12)
    out_idx = np.arange(12, 24)[rng.permutation(12)]
    names = [f"n{i}" for i in range(capacity)]
    a0 = rng.normal(size=capacity) * 0.3
    return g, names, in_idx, out_idx, io, a0


def genome_to_controller(g, names, in_idx, out_idx, io, a0, sensor_names=None,
                         actuator_names=None, metadata=None, **info):
    """``export.to_dict`` of ``network.to_controller(g, wiring)``, the wiring built from
    the arguments (kinds from the genome's roles; ERS-7 names by default)."""
    from neuroevo.simulation.envs import ers7
    kinds = tuple(("input", "output", "hidden")[int(r)] for r in np.asarray(g.role).reshape(-1))
    wiring = C.Controller(
        None, None, None, None, input_index=np.asarray(in_idx),
        input_scale=np.asarray(io.input_scale), input_offset=np.asarray(io.input_offset),
        output_index=np.asarray(out_idx), output_scale=np.asarray(io.output_scale),
        output_offset=np.asarray(io.output_offset), initial_activation=np.asarray(a0),
        info=C.Info(names=tuple(names), kinds=kinds[:len(names)],
                    sensors=tuple(sensor_names or ers7.SENSOR_NAMES),
                    actuators=tuple(actuator_names or ers7.JOINT_NAMES), **info))
    return to_dict(nw.to_controller(g, wiring), metadata=metadata)


def make_dict(seed=0, **kw):
    g, names, in_idx, out_idx, io, a0 = random_genome(seed)
    return genome_to_controller(g, names, in_idx, out_idx, io, a0,
                                sensor_names=SENSORS, actuator_names=JOINTS, **kw)


def genome_tick(g, a, q, in_idx, out_idx, io):
    """The training-side tick: scale sensors into the inputs, eq. 1, map the outputs."""
    import jax.numpy as jnp
    a = jnp.asarray(a, jnp.float32).at[in_idx].set(
        jnp.asarray(io.input_scale * q + io.input_offset, jnp.float32))
    a = C.update(nw.effective_weights(g), g.bias, g.role == nw.INPUT, g.alive, a, jnp)
    u = io.output_offset + io.output_scale * np.tanh(np.asarray(a, np.float64)[out_idx])
    return np.asarray(a), u


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_round_trip_matches_network_step(tmp_path, seed):
    g, names, in_idx, out_idx, io, a0 = random_genome(seed)
    d = genome_to_controller(g, names, in_idx, out_idx, io, a0, sensor_names=SENSORS,
                             actuator_names=JOINTS, metadata={"seed": np.int64(seed)})
    p = save_controller(d, tmp_path / "c.json")
    c = load_controller(p)
    alive = np.flatnonzero(g.alive)
    assert c.n == len(alive)
    assert list(c.names) == [names[s] for s in alive]
    assert c.metadata == {"seed": seed}
    # dead neurons / synapses / synapses into inputs are not written
    live = g.syn_mask & g.alive[:, None] & g.alive[None, :] & (g.role != nw.INPUT)[:, None]
    assert c.n_synapses == int(live.sum())
    np.testing.assert_array_equal(c.weights, np.asarray(g.weights, np.float64)[np.ix_(alive, alive)]
                                  * live[np.ix_(alive, alive)])
    assert "n30" not in c.names

    gj = nw.as_jax(g)
    rng = np.random.default_rng(100 + seed)
    a_g = np.where(g.alive, a0, 0.0).astype(np.float32)
    a_c = c.initial_activation.copy()
    worst_free = worst_forced = 0.0
    for _ in range(100):
        q = rng.normal(0, 0.5, 12)
        a_g_prev = a_g
        a_g, u_g = genome_tick(gj, a_g, q, in_idx, out_idx, io)
        # teacher-forced: one tick from the same state (float32 vs float64 only)
        a_f, u_f = C.tick(c, np.asarray(a_g_prev, np.float64)[alive], q)
        worst_forced = max(worst_forced, np.abs(u_f - u_g).max(),
                           np.abs(a_f - a_g[alive]).max())
        # free run of both
        a_c, u_c = C.tick(c, a_c, q)
        worst_free = max(worst_free, np.abs(u_c - u_g).max())
    print(f"one tick (same state) {worst_forced:.3g}, free run of 100 ticks {worst_free:.3g}")
    assert worst_forced < 1e-5, worst_forced
    assert worst_free < 1e-4, worst_free


def random_leg_module(rng, kind, layout):
    """A seed leg module with random weights/biases and some random hidden neurons and
    synapses (some free slots stay dead)."""
    from neuroevo.simulation import modules
    g = jax_to_np(modules.seed_leg_genome(kind, layout))
    n = g.bias.shape[0]
    alive = g.alive.copy()
    free = np.arange(modules.FIRST_FREE_SLOT, n)
    alive[free[: len(free) // 2 + 1]] = True               # the rest stay dead
    syn = g.syn_mask | (rng.random((n, n)) < 0.3)
    syn[:, ~alive] = False
    syn[~alive, :] = False
    syn[list(modules.SENSOR_SLOTS), :] = False              # nothing ends on an input
    w = rng.normal(0, 0.8, (n, n)).astype(np.float32)
    bias = rng.normal(0, 0.3, n).astype(np.float32)
    bias[list(modules.SENSOR_SLOTS)] = 0.0
    return g._replace(weights=w, syn_mask=syn, alive=alive, bias=bias)


def jax_to_np(g):
    import jax
    return jax.tree.map(lambda x: np.array(x), g)


def test_round_trip_assembled_robot_network(tmp_path):
    """A random assembled robot network (modules replicated, CPG included) -> JSON ->
    load -> ticks equal to eq. 1 of the genome with the ERS-7 input/output mapping."""
    from neuroevo.simulation import modules
    from neuroevo.simulation.envs import ers7
    rng = np.random.default_rng(7)
    lay = modules.RobotLayout()
    fore = random_leg_module(rng, "fore", lay.leg)
    hind = random_leg_module(rng, "hind", lay.leg)
    g = jax_to_np(modules.assemble(fore, hind, modules.coordination_genome(freq_hz=1.8)))
    io = namedtuple("IO", "input_scale input_offset output_scale output_offset")(
        **jax_to_np(ers7.default_io()))
    a0 = modules.initial_activation(lay)
    d = genome_to_controller(g, lay.names, lay.input_index, lay.output_index, io, a0)
    c = load_controller(save_controller(d, tmp_path / "robot.json"))
    assert c.n == int(g.alive.sum()) < lay.capacity     # dead slots are not written
    assert [i["sensor"] for i in d["inputs"]] == list(ers7.SENSOR_NAMES)
    assert [o["actuator"] for o in d["outputs"]] == list(ers7.JOINT_NAMES)
    assert {"CPG5", "CPG8", "LF_C", "RH_M3"} <= set(c.names)
    alive = np.flatnonzero(g.alive)
    gj = nw.as_jax(g)
    a_g = np.where(g.alive, a0, 0.0).astype(np.float32)
    a_c = c.initial_activation.copy()
    worst = 0.0
    for _ in range(150):
        q = np.asarray(ers7.HOME) + rng.normal(0, 0.3, 12)
        a_g, u_g = genome_tick(gj, a_g, q, lay.input_index, lay.output_index, io)
        a_c, u_c = C.tick(c, a_c, q)
        worst = max(worst, np.abs(u_c - u_g).max(), np.abs(a_c - a_g[alive]).max())
    print(f"assembled robot network: max |diff| vs the genome over 150 ticks = {worst:.3g}")
    assert worst < 1e-4, worst


def test_validation_errors(tmp_path):
    base = make_dict(0)
    controller_from_dict(base)

    def bad(mutate, *needles):
        d = copy.deepcopy(base)
        mutate(d)
        p = tmp_path / "bad.json"
        p.write_text(json.dumps(d))
        with pytest.raises(ControllerFormatError) as e:
            load_controller(p)
        msg = str(e.value)
        assert str(p) in msg, msg
        for s in needles:
            assert s in msg, msg
        return msg

    bad(lambda d: d.update(format="neuroevo-controller/0"), "format", FORMAT)
    bad(lambda d: d.pop("format"), "format", "missing")
    bad(lambda d: d.update(extra=1), "extra", "allowed")
    bad(lambda d: d["neurons"][3].update(id=7), "neurons[3].id", "0..")
    bad(lambda d: d["neurons"][2].update(kind="hiden"), "neurons[2].kind", "'hidden'",
        "'input'", "'output'")
    bad(lambda d: d["synapses"].append({"from": 13, "to": 0, "weight": 1.0}),
        "synapses[", ".to", "input")
    bad(lambda d: d["synapses"].append({"from": 1, "to": 999, "weight": 1.0}),
        ".to", "existing neuron")
    bad(lambda d: d["synapses"][0].update(weight=float("nan")), "synapses[0].weight",
        "finite")
    bad(lambda d: d["neurons"][5].update(bias=float("inf")), "neurons[5].bias", "finite")
    bad(lambda d: d["initial_activation"].pop(), "initial_activation", "one value per")
    bad(lambda d: d.update(update_hz=0), "update_hz", "> 0")
    bad(lambda d: d.update(update_hz=-125), "update_hz", "> 0")
    bad(lambda d: d["outputs"][1].update(actuator=d["outputs"][0]["actuator"]),
        "outputs[1].actuator", "duplicated")
    bad(lambda d: d["inputs"][0].update(neuron=d["outputs"][0]["neuron"]),
        "inputs[0].neuron", "'input'")
    bad(lambda d: d["outputs"][0].update(neuron=0), "outputs[0].neuron", "'output'")
    bad(lambda d: d["synapses"].append(dict(d["synapses"][0])), "duplicate synapse")
    bad(lambda d: d["synapses"][0].update(weight="0.1"), "synapses[0].weight", "number")

    p = tmp_path / "notjson.json"
    p.write_text("{not json")
    with pytest.raises(ControllerFormatError, match="not valid JSON"):
        load_controller(p)
    with pytest.raises(ControllerFormatError, match="cannot read"):
        load_controller(tmp_path / "missing.json")


def test_save_is_atomic_and_validates(tmp_path):
    d = make_dict(1)
    p = tmp_path / "sub" / "c.json"
    save_controller(d, p)
    assert json.loads(p.read_text()) == json.loads(json.dumps(d))
    d2 = copy.deepcopy(d)
    d2["update_hz"] = -1
    with pytest.raises(ControllerFormatError):
        save_controller(d2, p)
    assert json.loads(p.read_text())["update_hz"] == 125  # old file untouched
    assert [x.name for x in p.parent.iterdir()] == ["c.json"]  # no temp files left


def test_genome_errors():
    g, names, in_idx, out_idx, io, a0 = random_genome(0)
    with pytest.raises(ValueError, match="not alive"):
        genome_to_controller(g._replace(alive=np.where(np.arange(40) == 3, False, g.alive)),
                             names, in_idx, out_idx, io, a0, sensor_names=SENSORS,
                             actuator_names=JOINTS)
    with pytest.raises(ValueError, match="expected 'output'"):
        genome_to_controller(g, names, in_idx, in_idx, io, a0, sensor_names=SENSORS,
                             actuator_names=JOINTS)
    with pytest.raises(ValueError, match="ONE network"):
        genome_to_controller(nw.stack([g, g]), names, in_idx, out_idx, io, a0,
                             sensor_names=SENSORS, actuator_names=JOINTS)


# ---------------------------------------------------------------------------- C++ port

CPP_MAIN = r"""
#include "controller.h"
#include <cstdio>
#include <cstring>
int main(int argc, char** argv) {
  const bool use_float = argc > 1 && std::strcmp(argv[1], "float") == 0;
  TestController c;
  int T = 0;
  if (std::scanf("%d", &T) != 1) return 2;
  double s[TestController::kNumSensors + 1], u[TestController::kNumActuators + 1];
  float sf[TestController::kNumSensors + 1], uf[TestController::kNumActuators + 1];
  for (int t = 0; t < T; ++t) {
    if (t == T / 2) c.reset();
    for (int k = 0; k < TestController::kNumSensors; ++k) {
      if (std::scanf("%lf", &s[k]) != 1) return 3;
      sf[k] = static_cast<float>(s[k]);
    }
    if (use_float) {
      c.tick(sf, uf);
      for (int k = 0; k < TestController::kNumActuators; ++k) u[k] = uf[k];
    } else {
      c.tick(s, u);
    }
    for (int k = 0; k < TestController::kNumActuators; ++k) std::printf("%.17g ", u[k]);
    std::printf("\n");
  }
  return 0;
}
"""

CPP_TOL_DOUBLE = 1e-9   # measured ~1e-15 (summation order only)
CPP_TOL_FLOAT = 1e-4    # float I/O, double state; measured ~1e-6


@pytest.mark.skipif(shutil.which("g++") is None, reason="g++ not installed: cannot "
                    "compile the generated C++ controller")
@pytest.mark.parametrize("seed", [0, 3])
def test_cpp_matches_numpy(tmp_path, seed):
    c = controller_from_dict(make_dict(seed, metadata={"note": "*/ tricky comment"}))
    save_cpp(c, tmp_path / "controller.h", class_name="TestController")
    assert (tmp_path / HEADER_NAME).read_bytes() == runtime_header().encode()
    (tmp_path / "main.cpp").write_text(CPP_MAIN)
    exe = tmp_path / "ctrl"
    r = subprocess.run(["g++", "-std=c++11", "-O2", "-Wall", "-Wextra", "-Werror",
                        "-o", str(exe), str(tmp_path / "main.cpp")],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr

    T = 200
    rng = np.random.default_rng(seed)
    S = rng.normal(0, 0.5, (T, 12))
    stdin = f"{T}\n" + "\n".join(" ".join(repr(float(x)) for x in row) for row in S)
    ref = np.zeros((T, 12))
    a = c.initial_activation
    for t in range(T):
        if t == T // 2:
            a = c.initial_activation  # the C++ main calls reset() here
        a, ref[t] = C.tick(c, a, S[t])
    for mode, tol in (("double", CPP_TOL_DOUBLE), ("float", CPP_TOL_FLOAT)):
        r = subprocess.run([str(exe), mode], input=stdin, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        out = np.array([[float(x) for x in line.split()] for line in
                        r.stdout.strip().splitlines()])
        assert out.shape == (T, 12)
        err = np.abs(out - ref).max()
        print(f"C++ ({mode}) vs numpy: max |ctrl diff| over {T} ticks = {err:.3g}")
        assert err < tol, (mode, err)


def test_cpp_text_names_sensors_and_actuators():
    """The .cpp names its class, includes the runtime header (which has the class API) and
    lists every sensor and actuator with its index."""
    c = controller_from_dict(make_dict(0))
    src = controller_to_cpp(c)
    assert f'#include "{HEADER_NAME}"' in src
    assert "class Ers7Controller : public neuroevo::Controller<" in src
    assert "NEUROEVO_C_ABI(Ers7Controller)" in src
    h = runtime_header()
    assert "void reset()" in h and "void tick(const float* sensors, float* ctrl)" in h
    assert "void tick(const double* sensors, double* ctrl)" in h
    assert "const double* activation() const" in h
    for k, name in enumerate(SENSORS):
        assert f"{k}: {name} -> " in src
    for k, name in enumerate(JOINTS):
        assert f"{k}: {name} <- " in src
    with pytest.raises(ValueError, match="identifier"):
        controller_to_cpp(c, class_name="9bad name")


# ---------------------------------------------------------------------------- C ABI

C_MAIN = r"""
#include <stdio.h>

void neuroevo_reset(void);
void neuroevo_step(const double* inputs, double* outputs);

int main(void) {
  int T = 0, n_in = 0, n_out = 0, t, k;
  double s[256], u[256];
  if (scanf("%d %d %d", &T, &n_in, &n_out) != 3 || n_in > 256 || n_out > 256) return 2;
  neuroevo_reset();
  for (t = 0; t < T; ++t) {
    if (t == T / 2) neuroevo_reset();
    for (k = 0; k < n_in; ++k)
      if (scanf("%lf", &s[k]) != 1) return 3;
    neuroevo_step(s, u);
    for (k = 0; k < n_out; ++k) printf("%.17g ", u[k]);
    printf("\n");
  }
  return 0;
}
"""

C_ABI_TOL = 1e-12   # double all the way; measured ~1e-15 (summation order only)
_HAVE_C = shutil.which("gcc") is not None and shutil.which("g++") is not None
_ROOT = Path(__file__).resolve().parents[1]


def _build_c_caller(tmp_path, cpp_path, extra_cpp_flags=()):
    """gcc-compile the C caller, g++-compile the controller, link; (returncode, exe, log)."""
    (tmp_path / "main.c").write_text(C_MAIN)
    steps = [["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-c",
              str(tmp_path / "main.c"), "-o", str(tmp_path / "main.o")],
             ["g++", "-std=c++11", "-O2", "-Wall", "-Wextra", "-Werror", *extra_cpp_flags,
              "-x", "c++", "-c", str(cpp_path), "-o", str(tmp_path / "ctrl.o")],
             ["g++", str(tmp_path / "main.o"), str(tmp_path / "ctrl.o"), "-o",
              str(tmp_path / "caller")]]
    for cmd in steps:
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
        if r.returncode:
            return r.returncode, None, f"{' '.join(cmd)}\n{r.stderr}"
    return 0, tmp_path / "caller", ""


def _reference(c, S):
    """numpy reference outputs of ``S`` (T, n_in), with the reset at T // 2 of C_MAIN."""
    T = len(S)
    ref = np.zeros((T, len(c.output_index)))
    a = c.initial_activation
    for t in range(T):
        if t == T // 2:
            a = c.initial_activation
        a, ref[t] = C.tick(c, a, S[t])
    return ref


@pytest.mark.skipif(not _HAVE_C, reason="gcc/g++ not installed: cannot compile the C caller "
                    "and the generated C++ controller")
@pytest.mark.parametrize("which", ["random0", "random3", "ers7_tuned"])
def test_c_abi_matches_reference_tick(tmp_path, which):
    """A C translation unit (gcc) calls neuroevo_reset / neuroevo_step of the generated
    C++ (g++); its outputs match the numpy reference tick to 1e-12."""
    if which == "ers7_tuned":
        c = load_controller(_ROOT / "experiments" / "results" / "ers7_tuned.json")
        rng = np.random.default_rng(7)
        # joint angles around the home posture, like the robot's sensors
        S = c.output_offset[None, :] + rng.normal(0, 0.3, (300, len(c.input_index)))
    else:
        seed = int(which[-1])
        c = controller_from_dict(make_dict(seed))
        rng = np.random.default_rng(seed)
        S = rng.normal(0, 0.5, (300, len(c.input_index)))
    cpp = save_cpp(c, tmp_path / "controller.cpp")
    rc, exe, log = _build_c_caller(tmp_path, cpp)
    assert rc == 0, log
    T = len(S)
    stdin = f"{T} {S.shape[1]} {len(c.output_index)}\n" + "\n".join(
        " ".join(repr(float(x)) for x in row) for row in S)
    r = subprocess.run([str(exe)], input=stdin, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = np.array([[float(x) for x in line.split()] for line in r.stdout.strip().splitlines()])
    ref = _reference(c, S)
    assert out.shape == ref.shape
    err = np.abs(out - ref).max()
    print(f"C ABI vs numpy ({which}): max |set point diff| over {T} ticks = {err:.3g}")
    assert err < C_ABI_TOL, err
    assert np.abs(np.diff(ref, axis=0)).max() > 1e-3  # the sequence is not trivial


@pytest.mark.skipif(not _HAVE_C, reason="gcc/g++ not installed")
def test_c_abi_can_be_left_out(tmp_path):
    """-DNEUROEVO_NO_C_ABI removes the two symbols (the link of the C caller fails)."""
    cpp = save_cpp(controller_from_dict(make_dict(0)), tmp_path / "controller.cpp")
    rc, _, log = _build_c_caller(tmp_path, cpp, ["-DNEUROEVO_NO_C_ABI"])
    assert rc != 0 and "neuroevo_step" in log, log


def test_c_abi_text_and_relative_source(tmp_path):
    c = load_controller(_ROOT / "experiments" / "results" / "ers7_tuned.json")
    src = controller_to_cpp(c)
    assert "NEUROEVO_C_ABI(Ers7Controller)" in src
    assert 'extern "C" void neuroevo_reset(void)' in runtime_header()
    assert 'extern "C" void neuroevo_step(const double* inputs, double* outputs)' in \
        runtime_header()
    assert "// Source: experiments/results/ers7_tuned.json;" in src  # repo-relative
    outside = tmp_path / "elsewhere" / "ctrl.json"
    save_controller(c, outside)
    assert "// Source: ctrl.json;" in controller_to_cpp(load_controller(outside))
    assert str(tmp_path) not in controller_to_cpp(load_controller(outside))


def test_repo_relative():
    from neuroevo.core.files import REPO_ROOT, repo_relative
    assert repo_relative(REPO_ROOT / "experiments" / "results" / "x.json") == \
        "experiments/results/x.json"
    assert repo_relative("/somewhere/else/run/best.json") == "best.json"
    assert repo_relative("<dict>") == "<dict>"


def _without_source_line(src: str) -> str:
    return "\n".join(x for x in src.splitlines() if not x.startswith("// Source: "))


def _committed(suffix: str) -> list:
    """The committed files under experiments/results/ whose name ends with ``suffix``."""
    r = subprocess.run(["git", "ls-files", "experiments/results"], cwd=_ROOT,
                       capture_output=True, text=True)
    if r.returncode:
        pytest.skip("not a git checkout")
    return [p for p in r.stdout.split() if p.endswith(suffix)]


def test_committed_cpp_files_are_regenerated():
    """Every committed experiments/results/**/*.cpp is save_cpp of its .json (so each has
    the C ABI), up to the "// Source:" line (a copied pair, e.g. a run folder's best.json
    and best.cpp committed as ers7_cpu.json/.cpp, names where it was generated), which
    must hold no absolute path; the runtime header beside each is the committed one."""
    cpps = _committed(".cpp")
    assert cpps
    for rel in cpps:
        assert (_ROOT / rel).with_name(HEADER_NAME).is_file(), f"{rel}: no {HEADER_NAME}"
        j = (_ROOT / rel).with_suffix(".json")
        assert j.is_file(), f"{rel} has no {j.name} beside it"
        want = controller_to_cpp(load_controller(j))
        have = (_ROOT / rel).read_text()
        assert _without_source_line(have) == _without_source_line(want), \
            f"{rel} is stale: rerun cpp.save_cpp({j.name!r}, {Path(rel).name!r})"
        source = next(x for x in have.splitlines() if x.startswith("// Source: "))
        assert not re.search(r"(^|[^\w.])/(tmp|home|root|work|Users)/", source), source


def test_committed_controllers_round_trip_exactly():
    """Every committed controller file: load -> to_dict gives the file's dict exactly
    (the record holds everything a file says)."""
    root = Path(__file__).resolve().parents[1] / "experiments" / "results"
    n = 0
    for p in sorted(root.rglob("*.json")):
        d = json.loads(p.read_text())
        if isinstance(d, dict) and d.get("format") == FORMAT:
            assert to_dict(load_controller(p)) == d, p
            n += 1
    assert n >= 10


def test_committed_runtime_header_is_the_one_save_cpp_writes(tmp_path):
    """One committed neuroevo_controller.h (experiments/results/), byte-identical to the one
    save_cpp writes beside any .cpp, whatever the controller or the folder."""
    assert _committed(HEADER_NAME) == [f"experiments/results/{HEADER_NAME}"]
    committed = (_ROOT / "experiments" / "results" / HEADER_NAME).read_bytes()
    for k, (d, c) in enumerate([
            ("a", load_controller(_ROOT / "experiments" / "results" / "ers7_tuned.json")),
            ("b", controller_from_dict(make_dict(3)))]):
        cpp = save_cpp(c, tmp_path / d / "ctrl.cpp", class_name=f"C{k}")
        assert cpp.with_name(HEADER_NAME).read_bytes() == committed
    save_cpp(c, tmp_path / "b" / "ctrl.cpp")   # again: the header stays the same
    assert (tmp_path / "b" / HEADER_NAME).read_bytes() == committed


@pytest.mark.skipif(not _HAVE_C, reason="gcc/g++ not installed")
def test_committed_cpp_compiles_with_only_its_folders_header(tmp_path):
    """A committed .cpp copied with nothing but the header of its folder compiles alone
    (the C caller links, from another working directory, no -I), matches the reference
    tick, and two controllers share one program under NEUROEVO_NO_C_ABI."""
    res = _ROOT / "experiments" / "results"
    ship = tmp_path / "robot"
    ship.mkdir()
    for name in ("ers7_cpu.cpp", HEADER_NAME):
        shutil.copy(res / name, ship / name)
    build = tmp_path / "build"
    build.mkdir()
    rc, exe, log = _build_c_caller(build, ship / "ers7_cpu.cpp")
    assert rc == 0, log
    c = load_controller(res / "ers7_cpu.json")
    S = c.output_offset[None, :] + np.random.default_rng(1).normal(0, 0.3, (50, 12))
    stdin = f"{len(S)} 12 12\n" + "\n".join(" ".join(repr(float(x)) for x in r) for r in S)
    r = subprocess.run([str(exe)], input=stdin, capture_output=True, text=True)
    out = np.array([[float(x) for x in line.split()] for line in r.stdout.strip().splitlines()])
    assert np.abs(out - _reference(c, S)).max() < C_ABI_TOL
    save_cpp(c, ship / "other.cpp", class_name="Other")
    (build / "two.cpp").write_text(
        '#define NEUROEVO_NO_C_ABI\n#include "../robot/ers7_cpu.cpp"\n'
        '#include "../robot/other.cpp"\n'
        "int main() { Ers7Controller a; Other b; double s[12] = {0}, u[12], v[12];\n"
        "  a.tick(s, u); b.tick(s, v);\n"
        "  return (u[0] == v[0] && b.update_hz() == 125.0) ? 0 : 1; }\n")
    r = subprocess.run(["g++", "-std=c++11", "-Wall", "-Wextra", "-Werror", "two.cpp", "-o",
                        "two"], cwd=build, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert subprocess.run([str(build / "two")]).returncode == 0
