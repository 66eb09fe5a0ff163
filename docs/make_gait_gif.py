"""Render the README's picture of the evolved gait: a short looping GIF.

    python docs/make_gait_gif.py                      # -> docs/figures/gait.gif
    python docs/make_gait_gif.py CONTROLLER.json --out walk.gif --seconds 3 --fps 12

The frames come from the project's renderer (``neuroevo.analysis.render.render_video``, the same
simulation as the speed protocol, camera tracking the trunk) as an MP4 in a temporary
folder; the GIF keeps frames from ``--start`` s on, on one shared 128-colour palette.
Needs an OpenGL backend (headless: ``MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa`` with
libosmesa6 installed).
"""
import argparse
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("controller", nargs="?", default="experiments/results/ers7_tuned.json",
                   help="controller JSON (default: %(default)s)")
    p.add_argument("--out", default="docs/figures/gait.gif", help="GIF path (default: %(default)s)")
    p.add_argument("--start", type=float, default=3.0,
                   help="seconds of walking skipped before the GIF starts (default: %(default)s)")
    p.add_argument("--seconds", type=float, default=2.5,
                   help="seconds the GIF shows (default: %(default)s)")
    p.add_argument("--fps", type=int, default=15, help="frames per second (default: %(default)s)")
    p.add_argument("--width", type=int, default=400,
                   help="frame width, even (default: %(default)s)")
    p.add_argument("--height", type=int, default=300,
                   help="frame height, even (default: %(default)s)")
    return p


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    import imageio.v2 as imageio
    from PIL import Image
    from neuroevo.analysis import render

    with tempfile.TemporaryDirectory() as tmp:
        mp4 = Path(tmp) / "walk.mp4"
        info = render.render_video(a.controller, mp4, seconds=a.start + a.seconds, fps=a.fps,
                                   width=a.width, height=a.height, progress=False)
        frames = [Image.fromarray(f) for f in imageio.mimread(str(mp4), memtest=False)]
    frames = frames[int(round(a.start * a.fps)):]
    palette = frames[len(frames) // 2].quantize(colors=128)
    frames = [f.quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(out, save_all=True, append_images=frames[1:], loop=0,
                   duration=round(1000 / a.fps), optimize=True)
    print(f"{out}: {len(frames)} frames, {out.stat().st_size / 1e6:.2f} MB "
          f"({info['gl_backend']}, fell: {info['fell']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
