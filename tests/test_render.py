"""neuroevo.analysis.render / experiments/replay.py: videos of a controller walking (headless).

The tests that render skip, with the renderer's own reason, where no OpenGL backend works
(`apt-get install libosmesa6` or `libegl1` provides one); the others need no GL.
"""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from neuroevo.analysis import render
from neuroevo.run import report
from neuroevo.run.cli import replay

ROOT = Path(__file__).resolve().parents[1]
TUNED = ROOT / "experiments" / "results" / "ers7_tuned.json"


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _read_video(path):
    import imageio.v2 as imageio
    r = imageio.get_reader(str(path))
    try:
        return np.stack([f for f in r]), r.get_meta_data()
    finally:
        r.close()


@pytest.fixture(scope="module")
def replay_video(tmp_path_factory):
    """experiments/replay.py --video: 10 frames at 160x120 (0.4 s at 25 fps)."""
    out = tmp_path_factory.mktemp("video") / "walk.mp4"
    p = subprocess.run([sys.executable, "experiments/replay.py", str(TUNED), "--video",
                        str(out), "--seconds", "0.4", "--fps", "25", "--width", "160",
                        "--height", "120"], cwd=ROOT, env=_env(), capture_output=True,
                       text=True, timeout=600)
    if p.returncode == render.EXIT_NO_GL:
        pytest.skip(f"no OpenGL backend for headless rendering: {p.stderr.strip()[-400:]}")
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-3000:]
    return out, p


def test_replay_writes_a_readable_mp4(replay_video):
    out, p = replay_video
    assert "wrote" in p.stdout and "10 frames" in p.stdout
    assert "frame" in p.stderr  # the tqdm bar
    frames, meta = _read_video(out)
    assert frames.shape == (10, 120, 160, 3), frames.shape
    assert meta.get("fps") == pytest.approx(25)
    assert frames.mean() > 20 and frames.std() > 10, "frames are (nearly) uniform/black"
    # the overlay: a dark box with light text at the top left
    box = frames[:, 6:30, 6:60].astype(float)
    assert (box > 200).any(axis=(1, 2, 3)).all(), "no overlay text on some frame"
    # the picture changes over time (the robot moves, the clock runs)
    assert np.abs(frames[-1].astype(float) - frames[0]).mean() > 0.5


def test_render_video_in_a_process_that_imported_mujoco_first(tmp_path):
    """The library call works where mujoco was imported (with no GL backend chosen)
    before neuroevo.analysis.render: the chosen backend is bound to mujoco's renderer then."""
    code = ("import sys, mujoco\n"
            "from neuroevo.simulation import evaluate\n"
            "from neuroevo.analysis import render\n"
            "try:\n"
            "    r = render.render_video(sys.argv[1], sys.argv[2], seconds=0.2, fps=20,\n"
            "                            width=96, height=64, progress=False)\n"
            "except render.RenderUnavailable as e:\n"
            "    print(e, file=sys.stderr); sys.exit(render.EXIT_NO_GL)\n"
            "print(r['frames'], r['gl_backend'])\n")
    out = tmp_path / "v.mp4"
    env = _env()
    if not (env.get("DISPLAY") or env.get("WAYLAND_DISPLAY")):
        env.pop("MUJOCO_GL", None)
        env.pop("PYOPENGL_PLATFORM", None)
    p = subprocess.run([sys.executable, "-c", code, str(TUNED), str(out)], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=600)
    if p.returncode == render.EXIT_NO_GL:
        pytest.skip(f"no OpenGL backend for headless rendering: {p.stderr.strip()[-400:]}")
    assert p.returncode == 0, p.stderr[-3000:]
    assert p.stdout.split()[0] == "4"
    frames, _ = _read_video(out)
    assert frames.shape == (4, 64, 96, 3) and frames.mean() > 20


def test_main_job_videos(tmp_path):
    """report.render_videos (what finish_run calls): best.mp4 and tuned.mp4 of a run
    folder, in one child process."""
    for n in ("best", "tuned"):
        shutil.copy(TUNED, tmp_path / f"{n}.json")
    msgs = []
    files = report.render_videos(tmp_path, ["best", "tuned"], seconds=0.2, log=msgs.append)
    if not files and msgs and "OpenGL" in msgs[-1]:
        pytest.skip(msgs[-1])
    assert files == {"best_video": "best.mp4", "tuned_video": "tuned.mp4"}, msgs
    assert len(msgs) == 1 and "best.mp4, tuned.mp4" in msgs[0]
    frames, _ = _read_video(tmp_path / "best.mp4")
    assert frames.shape == (6, 480, 640, 3)
    assert frames.mean() > 20


def test_main_job_videos_never_fail_the_run(tmp_path, monkeypatch):
    """Without rendering (or with a broken controller) one line is logged, nothing raised."""
    monkeypatch.setattr(render, "render_videos_subprocess",
                        lambda jobs, **kw: [(False, "no OpenGL backend: install libosmesa6")]
                        * len(jobs))
    msgs = []
    assert report.render_videos(tmp_path, ["best", "tuned"], log=msgs.append) == {}
    assert msgs == ["no video of best.json, tuned.json: no OpenGL backend: install libosmesa6"]

    def boom(jobs, **kw):
        raise OSError("fork failed")
    monkeypatch.setattr(render, "render_videos_subprocess", boom)
    msgs.clear()
    assert report.render_videos(tmp_path, ["best"], log=msgs.append) == {}
    assert len(msgs) == 1 and "fork failed" in msgs[0]


def test_no_gl_backend_names_what_to_install(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(render, "_chosen", None)
    monkeypatch.setattr(render, "_has_display", lambda: False)
    monkeypatch.setattr(render, "probe_gl_backend", lambda b: (False, f"{b} missing"))
    with pytest.raises(render.RenderUnavailable) as e:
        render.choose_gl_backend()
    msg = str(e.value)
    assert "apt-get install libosmesa6" in msg and "libegl1" in msg
    assert "egl: egl missing" in msg and "osmesa: osmesa missing" in msg
    assert "MUJOCO_GL" not in os.environ


def test_gl_backend_choice_order(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    monkeypatch.setattr(render, "_chosen", None)
    monkeypatch.setattr(render, "_has_display", lambda: False)
    monkeypatch.setattr(render, "_check_mujoco_import", lambda b: None)
    monkeypatch.setattr(render, "probe_gl_backend", lambda b: (b == "osmesa", "?"))
    assert render.choose_gl_backend() == "osmesa"
    assert os.environ["MUJOCO_GL"] == "osmesa" and os.environ["PYOPENGL_PLATFORM"] == "osmesa"
    monkeypatch.setattr(render, "_chosen", None)
    monkeypatch.setenv("MUJOCO_GL", "egl")      # the user's choice wins (probed, not replaced)
    probed = []
    monkeypatch.setattr(render, "probe_gl_backend", lambda b: (probed.append(b) or True, "ok"))
    assert render.choose_gl_backend() == "egl" and probed == ["egl"]


@pytest.mark.parametrize("backend", ["osmesa", "glfw", "egl"])
def test_failing_mujoco_gl_set_by_hand_says_what_to_install(monkeypatch, backend):
    """MUJOCO_GL set by hand to a backend that cannot create a context: the same clear
    error as the automatic choice (what to install), not mujoco's traceback."""
    monkeypatch.setattr(render, "_chosen", None)
    monkeypatch.setenv("MUJOCO_GL", backend)
    monkeypatch.setattr(render, "probe_gl_backend", lambda b: (False, f"{b}: no library"))
    with pytest.raises(render.RenderUnavailable) as e:
        render.choose_gl_backend()
    msg = str(e.value)
    assert f"MUJOCO_GL={backend}" in msg and f"{backend}: no library" in msg
    assert "apt-get install libosmesa6" in msg and "libegl1" in msg


def test_failing_mujoco_gl_command_line_has_no_traceback(tmp_path):
    """The command line with MUJOCO_GL=glfw and no display (GLFW cannot start): one error
    line naming what to install, exit status EXIT_NO_GL, no Python traceback."""
    env = _env()
    for k in ("DISPLAY", "WAYLAND_DISPLAY", "PYOPENGL_PLATFORM"):
        env.pop(k, None)
    env["MUJOCO_GL"] = "glfw"
    p = subprocess.run([sys.executable, str(ROOT / "experiments" / "replay.py"), str(TUNED),
                        "--video", str(tmp_path / "v.mp4"), "--seconds", "0.1"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == render.EXIT_NO_GL, (p.returncode, p.stderr[-2000:])
    assert "Traceback" not in p.stderr and "MUJOCO_GL=glfw" in p.stderr
    assert "apt-get install libosmesa6" in p.stderr
    assert not (tmp_path / "v.mp4").exists()


def test_viewer_without_display_says_so(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(render, "_has_display", lambda: False)
    with pytest.raises(render.RenderUnavailable, match="--video"):
        render.replay_viewer(TUNED)
    monkeypatch.setattr(render, "replay_viewer", lambda *a, **k: (_ for _ in ()).throw(
        render.RenderUnavailable("needs a display")))
    assert replay.main([str(TUNED)]) == render.EXIT_NO_GL


def test_forward_speed_and_overlay():
    fs = render._ForwardSpeed(dt=0.008, window_s=0.5)
    v = 0.0
    for k in range(200):  # 0.4 m/s along a heading of 30 degrees
        t, yaw = k * 0.008, np.radians(30)
        v = fs.update(0.4 * t * np.cos(yaw), 0.4 * t * np.sin(yaw), yaw)
    assert v == pytest.approx(0.4, rel=1e-9)
    frame = np.full((120, 160, 3), 128, np.uint8)
    out = render.draw_overlay(frame, ["t = 1.00 s", "forward 40.0 cm/s"])
    assert out.shape == frame.shape and out.dtype == np.uint8
    assert (out[4:30, 4:60] > 200).any() and (out[4:30, 4:60] < 100).any()
    assert (out[100:, 100:] == 128).all()  # the rest of the frame is untouched
    with pytest.raises(ValueError, match="even"):
        render.render_video(TUNED, "x.mp4", width=161)


def test_scene_names():
    assert render.resolve_scene(None) is None
    assert render.resolve_scene("ers7_obstacles.xml") == ROOT / "neuroevo" / "models" / "ers7_obstacles.xml"
    with pytest.raises(FileNotFoundError, match="models/"):
        render.resolve_scene("nope.xml")
