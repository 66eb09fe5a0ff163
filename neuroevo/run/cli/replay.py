"""``neuroevo-replay`` / ``experiments/replay.py``: see a controller walk, in the viewer or
as an MP4 (:mod:`neuroevo.analysis.render`; neither module imports mujoco before :func:`main` has
chosen the GL backend)."""
import argparse
import sys
from pathlib import Path

from neuroevo.analysis import render


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=None,
        description="Replay a neuroevo-controller/1 controller in C MuJoCo: the interactive "
                    "viewer (real time, 125 Hz control), or with --video an offscreen MP4 "
                    "(tracking camera, time and forward-speed overlay). Headless: the GL "
                    "backend (EGL, else OSMesa) is chosen automatically.")
    p.add_argument("controller", type=Path, help="controller JSON (neuroevo-controller/1)")
    p.add_argument("--video", type=Path, default=None,
                   help="write an MP4 here instead of opening the viewer")
    p.add_argument("--seconds", type=float, default=None,
                   help="simulated seconds (default: 10 for --video, until the window is "
                        "closed for the viewer)")
    p.add_argument("--scene", default=None,
                   help="MJCF scene: a path or a name in models/ (default: the controller's "
                        "model, the flat scene)")
    p.add_argument("--fps", type=int, default=30, help="video frames per second (default 30)")
    p.add_argument("--width", type=int, default=640, help="video width in pixels (even)")
    p.add_argument("--height", type=int, default=480, help="video height in pixels (even)")
    p.add_argument("--seed", type=int, default=0, help="seed of the initial joint noise")
    p.add_argument("--noise", type=float, default=0.0,
                   help="U(-n, n) rad joint noise at reset (default 0)")
    p.add_argument("--distance", type=float, default=0.9, help="camera distance (m)")
    p.add_argument("--azimuth", type=float, default=135.0, help="camera azimuth (deg)")
    p.add_argument("--elevation", type=float, default=-20.0, help="camera elevation (deg)")
    p.add_argument("--pretty", action="store_true",
                   help="video with shadows and floor reflections (slower)")
    p.add_argument("--no-progress", dest="progress", action="store_false",
                   help="no tqdm progress bar")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.video is not None:
            render.choose_gl_backend()  # before anything imports mujoco's GL
            res = render.render_video(
                args.controller, args.video,
                seconds=10.0 if args.seconds is None else args.seconds, scene=args.scene,
                fps=args.fps, width=args.width, height=args.height, progress=args.progress,
                seed=args.seed, noise=args.noise, camera_distance=args.distance,
                azimuth=args.azimuth, elevation=args.elevation, pretty=args.pretty)
            print(f"wrote {res['path']}: {res['frames']} frames, {res['width']}x"
                  f"{res['height']} at {res['fps']} fps ({res['seconds']:.1f} s, GL "
                  f"{res['gl_backend']}{', fell' if res['fell'] else ''})")
        else:
            render.replay_viewer(args.controller, scene=args.scene, seconds=args.seconds,
                                 seed=args.seed, noise=args.noise,
                                 camera_distance=args.distance, azimuth=args.azimuth,
                                 elevation=args.elevation)
    except (render.RenderUnavailable, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return render.EXIT_NO_GL if isinstance(e, render.RenderUnavailable) else 2
    return 0

if __name__ == "__main__":
    sys.exit(main())
