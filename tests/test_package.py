"""The package installs anywhere: its files keep normal modes, its robot models are package
data found by name, and a wheel installed into a fresh virtual environment outside the
checkout runs the tiny preset's main job from a directory outside the checkout."""
import json
import os
import shutil
import site
import stat
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from neuroevo.core import files
from neuroevo.simulation.envs import ers7

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o027, 0o640), (0o002, 0o664)])
def test_atomic_write_keeps_normal_modes(tmp_path, umask, mode):
    """As ``open(path, "w")``: 0666 less the umask (mkstemp alone gives 0600)."""
    old = os.umask(umask)
    try:
        files.atomic_write_text(tmp_path / "a" / "x.json", "{}\n")
        with open(tmp_path / "plain.txt", "w") as f:
            f.write("x")
    finally:
        os.umask(old)
    got = stat.S_IMODE((tmp_path / "a" / "x.json").stat().st_mode)
    assert got == mode == stat.S_IMODE((tmp_path / "plain.txt").stat().st_mode), oct(got)
    assert (tmp_path / "a" / "x.json").read_text() == "{}\n"
    assert not list((tmp_path / "a").glob(".*.tmp"))


def test_models_are_package_data_found_by_name(tmp_path, monkeypatch):
    pkg = Path(files.__file__).parents[1]   # neuroevo/ (files is neuroevo/core/files.py)
    assert files.MODELS_DIR == ers7.MODELS_DIR == pkg / "models"
    scene = files.MODELS_DIR / "ers7_scene.xml"
    # a name, the form written into controller files, and the env's resolver
    assert files.model_file("ers7_scene.xml") == scene.resolve()
    assert files.model_file("models/ers7_scene.xml") == scene.resolve()
    assert ers7.resolve_model_path("ers7_obstacles.xml").name == "ers7_obstacles.xml"
    assert files.repo_relative(scene) == "models/ers7_scene.xml"
    # a scene given as a path (relative to the cwd) wins over the package's of that name
    own = tmp_path / "models"
    own.mkdir()
    for n in ("ers7.xml", "ers7_scene.xml"):
        shutil.copy(files.MODELS_DIR / n, own / n)
    monkeypatch.chdir(tmp_path)
    assert files.model_file("models/ers7_scene.xml") == (own / "ers7_scene.xml").resolve()
    assert files.model_file(own / "ers7_scene.xml") == (own / "ers7_scene.xml").resolve()
    with pytest.raises(FileNotFoundError, match="nope.xml.*tried.*ers7_scene.xml"):
        files.model_file("nope.xml")


def _clean_env() -> dict:
    """This process's environment without the checkout on the path."""
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}


def _fresh_venv(tmp_path, wheel: Path) -> Path:
    """A virtual environment of the base interpreter with ``wheel`` installed in it (by this
    environment's pip, ``--python``, no index); then it is given this environment's
    installed dependencies through a ``.pth`` line, so that no network is needed. A
    directory named in a .pth is not a site directory: its own .pth files (e.g. an
    editable neuroevo of the checkout) are not read, so neuroevo comes from the wheel."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps",
                    "--no-index", "--ignore-installed", "-q", str(wheel)], check=True,
                   timeout=600, env=_clean_env())
    purelib = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig."
                                   "get_paths()['purelib'])"], check=True, text=True,
                                  capture_output=True).stdout.strip())
    assert (purelib / "neuroevo" / "models" / "ers7.xml").is_file()
    deps = [p for p in site.getsitepackages() + [sysconfig.get_paths()["purelib"]]
            if Path(p).is_dir()]
    (purelib / "parent_env.pth").write_text("\n".join(dict.fromkeys(deps)) + "\n")
    return venv


@pytest.mark.slow
def test_wheel_in_a_fresh_venv_runs_the_tiny_preset(tmp_path):
    """Build a wheel (no network, no build isolation) from a copy of the sources, install it
    into a fresh venv, and run ``neuroevo-walk --preset tiny`` from a folder outside the
    checkout: the run folder holds the exported controller, its speed and the figures."""
    src = tmp_path / "src"      # a copy: the build writes build/ and egg-info beside it
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(ROOT / name, src / name if src.exists() else (src.mkdir() or src / name))
    shutil.copytree(ROOT / "neuroevo", src / "neuroevo",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "--no-index", "-q", str(src), "-w", str(wheels)], check=True, timeout=600)
    (whl,) = wheels.glob("neuroevo-*.whl")
    venv = _fresh_venv(tmp_path, whl)
    work = tmp_path / "work"
    work.mkdir()
    env = _clean_env()
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    where = subprocess.run([str(venv / "bin" / "python"), "-c", "import neuroevo, neuroevo."
                            "core.files as f; print(neuroevo.__file__); print(f.MODELS_DIR)"],
                           cwd=work, env=env, capture_output=True, text=True)
    assert where.returncode == 0, where.stderr[-2000:]
    pkg, models = where.stdout.split()
    assert Path(pkg).is_relative_to(venv) and not Path(pkg).is_relative_to(ROOT), pkg
    assert (Path(models) / "ers7_obstacles.xml").is_file()
    for cmd in ("neuroevo-walk", "neuroevo-replay", "neuroevo-analyze", "neuroevo-tune",
                "neuroevo-speed"):
        assert (venv / "bin" / cmd).is_file(), cmd
    p = subprocess.run([str(venv / "bin" / "neuroevo-walk"), "--preset", "tiny", "--run-dir",
                        "run", "--no-progress"], cwd=work, env=env, capture_output=True,
                       text=True, timeout=1800)
    assert p.returncode == 0, (p.stdout[-2000:], p.stderr[-4000:])
    run = work / "run"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["generations_run"] == 3 and summary["final_controller"] == "tuned.json"
    best = json.loads((run / "best.json").read_text())
    assert best["model"] == "models/ers7_scene.xml"
    for name in ("best.cpp", "speed.json", "tuned.json", "tuned_speed.json",
                 "plots/fitness.png", "plots/tuning.png", "plots/gait.png"):
        assert (run / name).is_file(), name
    assert json.loads((run / "speed.json").read_text())["protocol"]["model"] == \
        "models/ers7_scene.xml"
