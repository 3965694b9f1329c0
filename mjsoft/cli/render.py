"""``mjsoft render RECORD``: re-render a run record (video, still, GIF) from its logged qpos."""

from __future__ import annotations

import os
import pathlib
import time

from mjsoft import render, video
from mjsoft.cli.argtypes import check_output_file
from mjsoft.errors import MjsoftError
from mjsoft.record import load_record

VIDEO_SUFFIXES = (".mp4", ".gif")
FPS_RANGE = (1.0, 240.0)  # frames per second a video may have


def parse_size(text: str) -> tuple[int, int]:
    """'640x480' -> (640, 480)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise MjsoftError(f"size must look like 640x480, got {text!r}", key="--size") from None
    if w <= 0 or h <= 0:
        raise MjsoftError(f"size must be positive, got {text!r}", key="--size")
    return w, h


def check_fps(fps: float) -> float:
    lo, hi = FPS_RANGE
    if not (isinstance(fps, (int, float)) and lo <= fps <= hi):
        raise MjsoftError(f"must lie in {lo:g} .. {hi:g} frames per second, got {fps}", key="--fps")
    return float(fps)


def check_video_request(path, size: str, fps: float, camera: str, key: str = "--video") -> tuple[int, int]:
    """Check a video request before anything runs: the file type and place, ``WxH``, ``fps`` and the
    camera name (one of every model's cameras, or "free"). Returns (width, height)."""
    from mjsoft.model import CAMERAS

    path = check_output_file(path, key, VIDEO_SUFFIXES)
    wh = video.check_size(parse_size(size), path)
    check_fps(fps)
    if camera not in CAMERAS + ("free",):
        raise MjsoftError(f"no camera {camera!r}; the models have {', '.join(CAMERAS + ('free',))}", key="--camera")
    from mjsoft import render

    if not render.gl_available():      # before the run, not after it (a subprocess probe, cached)
        raise MjsoftError(f"no offscreen OpenGL here (MUJOCO_GL={os.environ.get('MUJOCO_GL', '')}), so no video: "
                          "install EGL (libegl1 libegl-mesa0) or OSMesa (libosmesa6)", key=key)
    return wh


def render_cmd(args) -> int:
    rec = load_record(args.record)
    size = parse_size(args.size)
    check_fps(args.fps)
    outputs = []
    video = args.video or (None if (args.still or args.gif) else rec.path / f"video_{args.camera}.mp4")
    if video:
        check_video_request(video, args.size, args.fps, args.camera)
    if args.still:
        check_output_file(args.still, "--still", (".png",))
    if args.gif:
        check_output_file(args.gif, "--gif", (".gif",))
    model = render.record_model(rec)
    if video:
        n = len(render.frame_indices(rec.log["time"], args.fps))
        t = time.perf_counter()
        render.render_record(rec, video, camera=args.camera, size=size, fps=args.fps, progress=not args.quiet,
                             model=model)
        dt = time.perf_counter() - t
        outputs.append(f"{video}: {n} frames {size[0]}x{size[1]} at {args.fps:g} fps in {dt:.1f} s "
                       f"({1e3 * dt / max(n, 1):.0f} ms/frame)")
    if args.still:
        render.still(rec, args.still, camera=args.camera, size=size, model=model, caption=True)
        outputs.append(str(args.still))
    if args.gif:
        render.render_record(rec, args.gif, camera=args.camera, size=(320, 240), fps=10.0, progress=not args.quiet,
                             model=model)
        outputs.append(str(args.gif))
    for line in outputs:
        print(f"wrote {line}")
    return 0


def register(sub) -> None:
    cam, (w, h), fps = render.DEFAULT_CAMERA, render.DEFAULT_SIZE, render.DEFAULT_FPS
    p = sub.add_parser("render", help="re-render a run record (video, still, GIF) without re-simulating",
                       description="Re-render a run record folder from its logged qpos and its model.xml. "
                       "Default output: RECORD/video_<camera>.mp4.")
    p.add_argument("record", help="a run record folder (renders/<run>), written with --log full")
    p.add_argument("--video", type=pathlib.Path, help="output video (.mp4 or .gif)")
    p.add_argument("--camera", default=cam, help=f"camera name in the model, or 'free' (default {cam})")
    p.add_argument("--size", default=f"{w}x{h}", help=f"WxH pixels (default {w}x{h})")
    p.add_argument("--fps", type=float, default=fps, help=f"frames per second (default {fps:g})")
    p.add_argument("--still", type=pathlib.Path, help="also write the last frame (captioned) as a PNG")
    p.add_argument("--gif", type=pathlib.Path, help="also write a small 320x240 10 fps GIF")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=render_cmd)
