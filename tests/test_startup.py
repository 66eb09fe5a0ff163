"""Start-up output a user sees is clean: no import noise (neuroevo/__init__.py drops
exactly mujoco.mjx's "Failed to import warp / mujoco_warp: No module named 'warp'")."""
import io
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


@pytest.mark.parametrize("script", ["experiments/aibo_walk.py", "experiments/tune.py",
                                    "experiments/replay.py"])
def test_help_prints_no_import_noise(script):
    p = subprocess.run([sys.executable, script, "--help"], cwd=ROOT, env=_env(),
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    out = p.stdout + p.stderr
    assert "usage:" in p.stdout
    for noise in ("failed to import", "warning"):
        assert noise not in out.lower(), f"{script} --help prints noise:\n{out[-3000:]}"


def test_mjx_import_is_quiet_but_other_output_is_kept():
    code = ("import neuroevo, sys\n"
            "print('before')\n"
            "import mujoco.mjx\n"
            "import mujoco.mjx.warp as w\n"
            "assert sys.stdout.__class__.__name__ != '_LineFilter'\n"
            "print('after', w.WARP_INSTALLED)\n")
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_env(),
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "Failed to import" not in p.stdout + p.stderr
    assert p.stdout.startswith("before\n") and "after " in p.stdout


def test_line_filter_drops_only_the_warp_lines():
    import neuroevo
    buf = io.StringIO()
    f = neuroevo._LineFilter(buf, neuroevo._WARP_NOISE)
    print("Failed to import warp:", "No module named 'warp'", file=f)
    print("Failed to import mujoco_warp:", "No module named 'warp'", file=f)
    print("Failed to import warp: CUDA driver too old", file=f)   # a real problem: kept
    print("Failed to import mujoco_warp: No module named 'numba'", file=f)  # kept
    f.write("partial")
    f.close_filter()
    assert buf.getvalue() == ("Failed to import warp: CUDA driver too old\n"
                              "Failed to import mujoco_warp: No module named 'numba'\n"
                              "partial")
