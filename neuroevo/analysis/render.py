"""See a controller walk: the interactive MuJoCo viewer and offscreen MP4 videos (host).

Both run the controller in C MuJoCo through :mod:`neuroevo.simulation.episode` -- the same binding
(:func:`episode.bind_controller`), reset and control tick (a one-run ``episode.Trials``
in the C backend's worlds) as the speed protocol, at the controller's ``update_hz``
(125 Hz) -- and only add the pictures.

* :func:`replay_viewer`: ``mujoco.viewer.launch_passive``, real time, a camera that
  tracks the trunk; needs a display.
* :func:`render_video`: ``mujoco.Renderer`` offscreen -> MP4 (imageio + imageio-ffmpeg,
  H.264), a tracking camera that follows the trunk, an overlay of the time and the current
  forward speed (trunk displacement along its heading over the last 0.5 s), a tqdm bar.
* :func:`render_videos_subprocess`: the same in a fresh Python process (what the main job
  uses for ``best.mp4``: its process imported mujoco long before, with no GL backend for
  a headless machine; a child chooses one before mujoco is imported, and a GL crash
  cannot take the run down).
* :func:`choose_gl_backend`: the headless OpenGL backend. ``MUJOCO_GL`` if set; else, with
  a ``DISPLAY`` (or ``WAYLAND_DISPLAY``), MuJoCo's default (GLFW); else the first of EGL,
  OSMesa that can create a context (probed in a subprocess), written to ``MUJOCO_GL`` and
  ``PYOPENGL_PLATFORM``. Neither working raises :class:`RenderUnavailable` naming what to
  install. mujoco reads ``MUJOCO_GL`` when it is first imported, so call this first (the
  command line, :mod:`neuroevo.run.cli.replay`, does).

Command line: ``python experiments/replay.py CONTROLLER.json [--video out.mp4]
[--seconds 10] [--scene SCENE]`` (= ``neuroevo-replay``, :mod:`neuroevo.run.cli.replay`).
"""
from __future__ import annotations

import importlib
import math
import os
import subprocess
import sys
import time
from pathlib import Path

from neuroevo.core.files import REPO_ROOT, model_file   # numpy only: mujoco is not imported before MUJOCO_GL is set

#: Headless backends tried, in order, when neither MUJOCO_GL nor a display is set.
GL_CANDIDATES = ("egl", "osmesa")
INSTALL_HINT = ("install an OpenGL backend for headless rendering: OSMesa "
                "(`apt-get install libosmesa6`) or EGL (`apt-get install libegl1`, with "
                "Mesa or a GPU driver); or set MUJOCO_GL to a working backend")
#: Exit status of the command line when no GL backend works (render_videos_subprocess).
EXIT_NO_GL = 3

_PROBE = ("import mujoco\n"
          "c = mujoco.GLContext(16, 16)\n"
          "c.make_current()\n"
          "mujoco.MjrContext(mujoco.MjModel.from_xml_string('<mujoco/>'), 100)\n"
          "c.free()\n"
          "print('gl-ok')\n")
_probe_cache: dict[str, tuple[bool, str]] = {}
_chosen: str | None = None


class RenderUnavailable(RuntimeError):
    """No OpenGL backend can render here (the message says what to install)."""


def probe_gl_backend(backend: str, timeout: float = 60.0) -> tuple[bool, str]:
    """Whether ``backend`` ("egl", "osmesa", "glfw") can create an OpenGL context, tried in
    a fresh subprocess (a broken driver cannot hurt this process). ``(ok, detail)``."""
    if backend in _probe_cache:
        return _probe_cache[backend]
    try:
        env = {**os.environ, "MUJOCO_GL": backend}
        if backend in GL_CANDIDATES:   # PyOpenGL knows egl and osmesa (glfw: its default)
            env["PYOPENGL_PLATFORM"] = backend
        p = subprocess.run([sys.executable, "-c", _PROBE], env=env,
                           capture_output=True, text=True, timeout=timeout)
        ok = p.returncode == 0 and "gl-ok" in p.stdout
        lines = (p.stderr or p.stdout).strip().splitlines()
        detail = "ok" if ok else (lines[-1] if lines else f"exit status {p.returncode}")
    except (OSError, subprocess.SubprocessError) as e:
        ok, detail = False, f"{type(e).__name__}: {e}"
    _probe_cache[backend] = (ok, detail)
    return ok, detail


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) \
        or sys.platform in ("darwin", "win32")


def choose_gl_backend() -> str:
    """Choose (and export) the OpenGL backend for offscreen rendering; see the module doc.

    Returns the backend name (``"glfw"`` stands for MuJoCo's default with a display).
    Raises :class:`RenderUnavailable` if ``MUJOCO_GL`` is unset, there is no display and
    neither EGL nor OSMesa works, or if ``MUJOCO_GL`` names egl, osmesa or glfw and that
    backend cannot create a context (probed as the automatic choice is).
    """
    global _chosen
    if _chosen is not None:
        return _chosen
    env = os.environ.get("MUJOCO_GL", "").strip().lower()
    if env in GL_CANDIDATES + ("glfw",):   # set by hand: the same check as the automatic choice
        ok, detail = probe_gl_backend(env)
        if not ok:
            raise RenderUnavailable(f"MUJOCO_GL={env} cannot create an OpenGL context "
                                    f"({detail}): {INSTALL_HINT}")
        _chosen = env
    elif env:
        _chosen = env
    elif _has_display():
        _chosen = "glfw"
    else:
        tried = []
        for cand in GL_CANDIDATES:
            ok, detail = probe_gl_backend(cand)
            if ok:
                os.environ.update(MUJOCO_GL=cand, PYOPENGL_PLATFORM=cand)
                _chosen = cand
                break
            tried.append(f"{cand}: {detail}")
        else:
            raise RenderUnavailable(f"no OpenGL backend for headless rendering (no DISPLAY, "
                                    f"MUJOCO_GL unset; tried {'; '.join(tried)}): "
                                    f"{INSTALL_HINT}")
    _check_mujoco_import(_chosen)
    return _chosen


def _check_mujoco_import(backend: str) -> None:
    """mujoco picks its GL backend when imported: if it was imported before the choice
    and picked another one, point its renderer at the chosen backend."""
    if "mujoco" not in sys.modules or backend not in ("egl", "osmesa"):
        return
    try:
        from mujoco.rendering.classic import gl_context
    except ImportError:  # another mujoco layout: trust the environment
        return
    if getattr(gl_context, "_MUJOCO_GL", backend) == backend:
        return
    try:
        GLContext = importlib.import_module(f"mujoco.{backend}").GLContext
    except Exception as e:  # noqa: BLE001 (any import failure means: unusable here)
        raise RenderUnavailable(f"mujoco was imported before the GL backend was chosen and "
                                f"{backend} cannot be loaded now ({e}); set MUJOCO_GL="
                                f"{backend} before starting Python") from e
    gl_context.GLContext = GLContext


# ======================================================================================
# The simulation (a run of neuroevo.simulation.episode) and the camera
# ======================================================================================

def resolve_scene(scene) -> Path | None:
    """``None`` (the controller's own model), an existing path, or a name in ``models/``."""
    if scene is None:
        return None
    try:
        return model_file(scene)
    except FileNotFoundError as e:
        raise FileNotFoundError(f"scene {str(scene)!r}: neither a file nor a name in models/ "
                                f"(e.g. ers7_scene.xml, ers7_obstacles.xml): {e}") from None


def _episode(controller, scene, seed: int, noise: float):
    """``(controller, binding, run)``: a one-run ``episode.Trials`` with its view ``d``
    (a ``ball.BallEpisode`` for a follow-ball controller)."""
    import numpy as np

    from neuroevo.core import export
    from neuroevo.simulation import ball, episode

    ctrl = export.as_controller(controller)
    if ball.is_ball_controller(ctrl):   # tropism inputs: balls to follow, shown in the scene
        ep = ball.BallEpisode(ctrl, resolve_scene(scene), seed, float(noise))
        return ctrl, ep.b, ep
    b = episode.bind_controller(ctrl, resolve_scene(scene))
    ep = episode.Trials(b, ctrl, float(noise), [np.random.default_rng(seed)], view=True)
    return ctrl, b, ep


def _tracking_camera(b, distance: float, azimuth: float, elevation: float, cam=None):
    import mujoco
    cam = mujoco.MjvCamera() if cam is None else cam
    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    cam.trackbodyid = int(b.trunk_body)
    cam.fixedcamid = -1
    cam.distance, cam.azimuth, cam.elevation = float(distance), float(azimuth), float(elevation)
    return cam


class _ForwardSpeed:
    """Forward speed of the trunk: displacement along the current heading over the last
    ``window_s`` seconds (smooths the gait's rocking), m/s."""

    def __init__(self, dt: float, window_s: float = 0.5):
        from collections import deque
        self.dt = dt
        self.hist = deque(maxlen=max(1, int(round(window_s / dt))) + 1)

    def update(self, x: float, y: float, yaw: float) -> float:
        self.hist.append((x, y))
        if len(self.hist) < 2:
            return 0.0
        (x0, y0), k = self.hist[0], len(self.hist) - 1
        return ((x - x0) * math.cos(yaw) + (y - y0) * math.sin(yaw)) / (k * self.dt)


# ======================================================================================
# Video
# ======================================================================================

def _font(size: int):
    from PIL import ImageFont
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: fixed-size bitmap font
        return ImageFont.load_default()


def draw_overlay(frame, lines, font=None, warn: bool = False):
    """Text ``lines`` in a dark box at the top left of an (H, W, 3) uint8 frame (a new
    array). ``warn`` draws the last line in red."""
    import numpy as np
    from PIL import Image, ImageDraw

    img = Image.fromarray(np.ascontiguousarray(frame))
    font = font or _font(max(12, frame.shape[0] // 26))
    d = ImageDraw.Draw(img, "RGBA")
    pad, y = 6, 6
    boxes = [d.textbbox((0, 0), s, font=font) for s in lines]
    w = max(b[2] - b[0] for b in boxes) + 2 * pad
    h = sum(b[3] - b[1] + 4 for b in boxes) + 2 * pad
    d.rectangle([4, 4, 4 + w, 4 + h], fill=(0, 0, 0, 150))
    for k, (s, bb) in enumerate(zip(lines, boxes)):
        color = (255, 90, 90, 255) if warn and k == len(lines) - 1 else (255, 255, 255, 255)
        d.text((4 + pad, y + pad - bb[1]), s, font=font, fill=color)
        y += bb[3] - bb[1] + 4
    return np.asarray(img)


def render_video(controller, path, seconds: float = 10.0, scene=None, fps: int = 30,
                 width: int = 640, height: int = 480, progress: bool = True, seed: int = 0,
                 noise: float = 0.0, camera_distance: float = 0.9, azimuth: float = 135.0,
                 elevation: float = -20.0, label: str | None = None,
                 pretty: bool = False) -> dict:
    """Render ``seconds`` of the controller walking to an MP4 at ``path``.

    controller: Controller, dict or JSON path; scene: ``None`` (its own model), a path or
    a name in ``models/``. The episode starts from the ``home`` keyframe with
    ``U(-noise, noise)`` rad joint noise (``default_rng(seed)``), ticks at the controller's
    rate; frame k shows the state after the last tick at or before ``k / fps`` s. The
    camera tracks the trunk (``camera_distance`` m, ``azimuth`` / ``elevation`` deg). Each
    frame carries the time, the forward speed and, after a fall, "fallen".
    ``width`` and ``height`` must be even (H.264, yuv420p). ``pretty`` keeps MuJoCo's
    shadows and floor reflections (about 4x the rendering time with a software GL).

    Returns ``{"path", "frames", "fps", "seconds", "width", "height", "gl_backend",
    "fell", "distance_m"}``. Raises :class:`RenderUnavailable` without a GL backend.
    """
    _check_video_args(seconds, fps, width, height)
    backend = choose_gl_backend()
    ctrl, b, ep = _episode(controller, scene, seed, noise)
    m = b.model
    m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), int(width))
    m.vis.global_.offheight = max(int(m.vis.global_.offheight), int(height))
    cam = _tracking_camera(b, camera_distance, azimuth, elevation)
    n_frames = max(1, int(round(seconds * fps)))
    hz = ctrl.update_hz
    speed = _ForwardSpeed(1.0 / hz)
    x0, y0, _, yaw, _, fell = ep.pose()
    v = speed.update(x0, y0, yaw)
    label = label if label is not None else Path(str(ctrl.source)).name
    font = _font(max(12, height // 26))
    path = Path(path)
    bar, renderer, writer = _video_output(path, m, width, height, fps, n_frames, progress)
    try:
        for k in range(n_frames):
            target = int(math.floor(k * hz / fps + 1e-9))  # ticks done at frame k
            while ep.k[0] < target and not ep.diverged[0]:
                ep.tick()
                x, y, _, yaw, _, fallen = ep.pose()
                fell = fell or fallen
                v = speed.update(x, y, yaw)
            frame = _render_frame(renderer, ep.d, cam, pretty)
            writer.append_data(draw_overlay(frame, _status_lines(label, ep, hz, v, fell), font,
                                            warn=fell or ep.diverged[0]))
            bar.update(1)
    finally:
        writer.close()
        renderer.close()
        bar.close()
    x, y, *_ = ep.pose()
    return {"path": str(path), "frames": n_frames, "fps": fps, "seconds": n_frames / fps,
            "width": width, "height": height, "gl_backend": backend, "fell": bool(fell),
            "distance_m": float(math.hypot(x - x0, y - y0))}


def _check_video_args(seconds, fps, width, height):
    """ValueError unless the video's length, frame rate and (H.264: even) size are valid."""
    if not (seconds > 0 and math.isfinite(seconds)):
        raise ValueError(f"seconds must be a finite number > 0, got {seconds!r}")
    if fps < 1 or width < 16 or height < 16 or width % 2 or height % 2:
        raise ValueError(f"need fps >= 1 and even width, height >= 16 (H.264); got fps "
                         f"{fps}, {width}x{height}")


def _video_output(path: Path, m, width: int, height: int, fps: int, n_frames: int,
                  progress: bool):
    """``(bar, renderer, writer)`` of :func:`render_video`: the tqdm bar, a
    ``mujoco.Renderer`` of ``m`` and the MP4 writer of ``path`` (its folder created).
    Raises :class:`RenderUnavailable` if the renderer cannot start."""
    import imageio.v2 as imageio
    import mujoco
    from tqdm.auto import tqdm

    path.parent.mkdir(parents=True, exist_ok=True)
    bar = tqdm(total=n_frames, unit="frame", desc=f"rendering {path.name}",
               dynamic_ncols=True, disable=not progress)
    try:
        renderer = mujoco.Renderer(m, height=height, width=width)
    except mujoco.FatalError as e:   # no usable context after all (e.g. GLFW, no display)
        bar.close()
        raise RenderUnavailable(f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '')}: the renderer "
                                f"cannot start ({e}): {INSTALL_HINT}") from None
    writer = imageio.get_writer(str(path), format="FFMPEG", mode="I", fps=fps,
                                codec="libx264", pixelformat="yuv420p", quality=7,
                                macro_block_size=1, ffmpeg_log_level="error")
    return bar, renderer, writer


def _render_frame(renderer, d, cam, pretty: bool):
    """The picture of the state ``d`` from ``cam``; shadows and reflections only if
    ``pretty``."""
    import mujoco

    renderer.update_scene(d, camera=cam)
    if not pretty:
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
    return renderer.render()


def _status_lines(label, ep, hz, v, fell) -> list[str]:
    """The overlay's lines: the label, the time, the forward speed ``v`` (m/s) and, after a
    fall or a physics divergence, which."""
    lines = [label, f"t = {ep.k[0] / hz:5.2f} s", f"forward {100 * v:5.1f} cm/s"]
    if fell or ep.diverged[0]:
        lines.append("fallen" if not ep.diverged[0] else "physics diverged")
    return lines


def render_videos_subprocess(jobs, seconds: float = 6.0, width: int = 640,
                             height: int = 480, fps: int = 30, scene=None,
                             timeout: float = 900.0) -> list[tuple[bool, str]]:
    """:func:`render_video` of each ``(controller_path, video_path)`` in ``jobs``, in ONE
    fresh Python process, so the GL backend is chosen before mujoco is imported and a GL
    failure cannot hurt the caller. Returns one ``(ok, message)`` per job (the message:
    what was written, or why not); never raises for rendering problems."""
    import json
    jobs = [(str(c), str(v)) for c, v in jobs]
    spec = {"jobs": jobs, "seconds": float(seconds), "width": int(width),
            "height": int(height), "fps": int(fps), "scene": None if scene is None
            else str(scene)}
    code = ("import json, sys\nfrom neuroevo.analysis import render\n"
            "sys.exit(render._batch(json.loads(sys.argv[1])))\n")
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO_ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    try:
        p = subprocess.run([sys.executable, "-c", code, json.dumps(spec)], env=env,
                           capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return [(False, f"rendering took more than {timeout:.0f} s")] * len(jobs)
    except OSError as e:
        return [(False, f"cannot start the renderer: {e}")] * len(jobs)
    results = {}
    for line in p.stdout.splitlines():
        if line.startswith("@@render "):
            r = json.loads(line[len("@@render "):])
            results[r["index"]] = (bool(r["ok"]), r["message"])
    err = [x for x in p.stderr.strip().splitlines() if x.strip()]
    why = err[-1] if err else f"renderer exit status {p.returncode}"
    if p.returncode == EXIT_NO_GL:
        why = why.removeprefix("error: ")
    return [results.get(i, (False, why)) for i in range(len(jobs))]


def _batch(spec: dict) -> int:
    """Child side of :func:`render_videos_subprocess`: one ``@@render {json}`` line per job
    on stdout; exit status EXIT_NO_GL without a GL backend, 1 if a job failed."""
    import json
    try:
        choose_gl_backend()
    except RenderUnavailable as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_NO_GL
    status = 0
    for i, (ctrl, out) in enumerate(spec["jobs"]):
        try:
            r = render_video(ctrl, out, seconds=spec["seconds"], scene=spec.get("scene"),
                             fps=spec["fps"], width=spec["width"], height=spec["height"],
                             progress=False)
            msg = (f"wrote {out} ({r['seconds']:g} s video, {r['width']}x{r['height']}, "
                   f"GL {r['gl_backend']})")
            ok = True
        except Exception as e:  # noqa: BLE001 (reported to the parent, never raised)
            ok, msg, status = False, f"{type(e).__name__}: {e}", 1
        print("@@render " + json.dumps({"index": i, "ok": ok, "message": msg}), flush=True)
    return status


# ======================================================================================
# Interactive viewer
# ======================================================================================

def replay_viewer(controller, scene=None, seconds: float | None = None, seed: int = 0,
                  noise: float = 0.0, camera_distance: float = 0.9, azimuth: float = 135.0,
                  elevation: float = -20.0) -> None:
    """Open the interactive MuJoCo viewer (``mujoco.viewer.launch_passive``) and run the
    controller in real time at its ``update_hz``; the camera tracks the trunk (drag to
    orbit; double-click a body to track it instead). Runs for ``seconds`` (``None``: until
    the window is closed), then holds the final state until the window is closed."""
    if not _has_display() and not os.environ.get("MUJOCO_GL"):
        raise RenderUnavailable("the interactive viewer needs a display (DISPLAY is unset); "
                                "render a video instead: --video out.mp4")
    import mujoco
    import mujoco.viewer

    ctrl, b, ep = _episode(controller, scene, seed, noise)
    dt = 1.0 / ctrl.update_hz
    n_ticks = None if seconds is None else int(round(seconds * ctrl.update_hz))
    with mujoco.viewer.launch_passive(b.model, ep.d) as viewer:
        with viewer.lock():
            _tracking_camera(b, camera_distance, azimuth, elevation, viewer.cam)
        t0 = time.perf_counter()
        k0 = int(ep.k[0])
        while viewer.is_running():
            if (n_ticks is None or ep.k[0] < n_ticks) and not ep.diverged[0]:
                with viewer.lock():
                    ep.tick()
                viewer.sync()
                lag = t0 + (int(ep.k[0]) - k0) * dt - time.perf_counter()
                if lag > 0:
                    time.sleep(lag)
                elif lag < -0.25:  # far behind (slow machine): do not try to catch up
                    t0, k0 = time.perf_counter(), int(ep.k[0])
            else:
                viewer.sync()
                time.sleep(0.02)
