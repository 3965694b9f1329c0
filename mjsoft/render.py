"""Offscreen rendering of run records: videos, side-by-side comparisons, stills and GIFs.

A record (:mod:`mjsoft.record`) logs the full MuJoCo ``qpos`` of every control step, so a run is
re-rendered without re-simulating: the model is rebuilt from the record's ``task.toml``, each frame
sets ``qpos`` and runs only the position stages (``mj_kinematics`` ...). Decorations drawn on top of
the model's own geoms: the goal (red sphere), the tip trail (blue or the panel's colour), and each
valid sensed closest point (orange sphere with a connector to the arm point it was sensed from).

Settings for a CPU-only machine (Mesa llvmpipe through EGL): shadows and reflections off,
``visual.quality.offsamples = 0`` (no MSAA); the shadow map is what costs (../shared/design/
mujoco4_notes.md). ``MUJOCO_GL`` defaults to egl, else osmesa (:mod:`mjsoft.gl`); where EGL cannot make
a context at render time, OSMesa is tried.
Videos go through mediapy and the ffmpeg binary that imageio-ffmpeg ships.
"""

from __future__ import annotations

import functools
import os
import pathlib
import subprocess
import sys
import time as _time
from collections.abc import Sequence

from mjsoft.gl import choose_backend  # noqa: I001 - must precede the first mujoco import

choose_backend()

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from mjsoft.errors import MjsoftError  # noqa: E402
from mjsoft.record import STATUS_NAMES, Record, load_record  # noqa: E402

DEFAULT_CAMERA = "front"
DEFAULT_SIZE = (640, 480)
DEFAULT_FPS = 20.0

GOAL_RGBA = (0.9, 0.1, 0.1, 1.0)
SENSED_RGBA = (0.1, 0.85, 0.2, 1.0)  # green: stands out from the orange arm, blue sky, grey floor
TRAIL_RGBA = {"MFI": (0.12, 0.35, 0.95, 1.0), "APF": (0.9, 0.15, 0.15, 1.0)}
DEFAULT_TRAIL_RGBA = (0.12, 0.35, 0.95, 1.0)
MAX_TRAIL_SEGMENTS = 400  # trail points are subsampled beyond this, so the scene never overflows

_PROBE = ("import mujoco; m = mujoco.MjModel.from_xml_string('<mujoco/>'); "
          "r = mujoco.Renderer(m, 8, 8); r.render(); r.close()")


# ------------------------------------------------------------------------------------------- GL set-up

@functools.cache
def gl_available(backend: str | None = None) -> bool:
    """Whether an offscreen OpenGL context can be made (``backend`` as MUJOCO_GL; default the current).

    Probed in a subprocess, so a broken driver cannot crash or pollute this process. Cached.
    """
    env = dict(os.environ, MUJOCO_GL=backend or os.environ.get("MUJOCO_GL", "egl"))
    if backend:
        env.pop("PYOPENGL_PLATFORM", None)
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return proc.returncode == 0


def _use_osmesa() -> bool:
    """Swap MuJoCo's GL context class for OSMesa in this process; False where that cannot work."""
    if os.environ.get("PYOPENGL_PLATFORM", "osmesa") != "osmesa" and "OpenGL.GL" in sys.modules:
        return False  # PyOpenGL is already bound to another platform for this process
    try:
        os.environ["PYOPENGL_PLATFORM"] = "osmesa"
        from mujoco.osmesa import GLContext
        from mujoco.rendering.classic import gl_context
    except Exception:  # noqa: BLE001 - any import failure means no OSMesa here
        return False
    gl_context.GLContext = GLContext
    os.environ["MUJOCO_GL"] = "osmesa"
    return True


def make_renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    """A ``mujoco.Renderer`` with the fast settings (no shadows, reflections or MSAA).

    Changes only ``model.vis`` (offscreen buffer size, ``offsamples``), never the physics.
    Raises MjsoftError in one line when no offscreen GL context can be made.
    """
    model.vis.quality.offsamples = 0
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    errors = []
    for attempt in ("current", "osmesa"):
        if attempt == "osmesa" and not (os.environ.get("MUJOCO_GL") == "egl" and _use_osmesa()):
            break
        try:
            renderer = mujoco.Renderer(model, height=height, width=width, max_geom=10000)
        except Exception as err:  # noqa: BLE001 - GL failures come as many types
            errors.append(f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '')}: {str(err).splitlines()[0][:120]}")
            continue
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        return renderer
    raise MjsoftError("no offscreen OpenGL: " + "; ".join(errors)
                      + " (install EGL, e.g. libegl1, or OSMesa, libosmesa6, and set MUJOCO_GL)")


def _ffmpeg():
    import imageio_ffmpeg
    import mediapy

    mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())
    return mediapy


# ------------------------------------------------------------------------------------------- models

def _as_mjmodel(built) -> mujoco.MjModel:
    """The MjModel inside whatever the model builder returns (MjModel, MjSpec, Physics, tuple)."""
    if isinstance(built, mujoco.MjModel):
        return built
    if isinstance(built, mujoco.MjSpec):
        return built.compile()
    if isinstance(built, tuple):
        for item in built:
            if isinstance(item, (mujoco.MjModel, mujoco.MjSpec)):
                return _as_mjmodel(item)
    model = getattr(built, "model", None)  # dm_control Physics: physics.model.ptr
    if model is not None:
        return getattr(model, "ptr", model)
    raise TypeError(f"cannot get an MjModel from {type(built).__name__}")


def model_for_record(record: Record) -> mujoco.MjModel:
    """Rebuild the record's MuJoCo model from its ``task.toml`` (mjsoft.tasks + mjsoft.model).

    Builder options other than the defaults (``links_per_segment``, ``gravity``, ``timestep``) are
    read from ``params.json`` under ``"model"``, so a run with a non-default model re-renders too.
    """
    try:
        from mjsoft.model import build_model
        from mjsoft.tasks import load_task
    except ImportError as err:
        raise MjsoftError(f"cannot rebuild the model: {err}", file=str(record.task_file)) from None
    task = load_task(record.task_file)
    options = record.params.get("model") or {}
    if not isinstance(options, dict):
        raise MjsoftError("must be a table of build_model options", file=str(record.path / "params.json"),
                          key="model")
    try:
        built = build_model(task.arm, task.scene, plant=task.plant, **options)
    except TypeError as err:
        raise MjsoftError(f"bad build_model options: {err}", file=str(record.path / "params.json"),
                          key="model") from None
    return _as_mjmodel(built)


def _record(record: Record | str | os.PathLike) -> Record:
    return record if isinstance(record, Record) else load_record(record)


# ------------------------------------------------------------------------------------------- frames

def frame_indices(time: np.ndarray, fps: float) -> np.ndarray:
    """Log rows to show at ``fps`` in real time: the last step at or before each frame time, shape (F,)."""
    time = np.asarray(time, dtype=float)
    if time.size == 0:
        return np.zeros(0, dtype=int)
    n = int(np.floor((time[-1] - time[0]) * fps + 1e-9)) + 1
    t = time[0] + np.arange(n) / fps
    return np.clip(np.searchsorted(time, t + 1e-9, side="right") - 1, 0, time.size - 1)


def _add_geom(scene: mujoco.MjvScene, gtype, size, pos, rgba, mat=None) -> mujoco.MjvGeom | None:
    if scene.ngeom >= scene.maxgeom:
        return None
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, gtype, np.asarray(size, float), np.asarray(pos, float),
                        np.eye(3).ravel() if mat is None else mat, np.asarray(rgba, np.float32))
    g.category = mujoco.mjtCatBit.mjCAT_DECOR
    scene.ngeom += 1
    return g


def _add_segment(scene, a, b, width_px: float, rgba) -> None:
    """A line from a to b, ``width_px`` pixels wide. Lines cost ~0.02 ms each on llvmpipe, capsules
    ~0.1 ms (tessellated), so the trail and connectors are lines."""
    if np.linalg.norm(np.subtract(b, a)) < 1e-9:
        return
    g = _add_geom(scene, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3), rgba)
    if g is not None:
        mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, width_px, np.asarray(a, float),
                             np.asarray(b, float))


class FrameSource:
    """Renders the frames of one record: qpos from the log, position stages, decorations.

    Args:
        record: the loaded record.
        model: its MjModel (rebuilt from task.toml when None).
        renderer: a renderer to share (same model and size), else one is made.
        camera: camera name in the model, or "free" for MuJoCo's default free camera.
        size: (width, height), pixels.
        trail_rgba: colour of the tip trail.
        tendons: draw the chamber tendons (inside the arm; each is drawn as many capsules, which
            doubles the cost of a frame on a software renderer).
    """

    def __init__(self, record: Record, *, model: mujoco.MjModel | None = None,
                 renderer: mujoco.Renderer | None = None, camera: str = DEFAULT_CAMERA,
                 size: tuple[int, int] = DEFAULT_SIZE, trail_rgba=DEFAULT_TRAIL_RGBA,
                 tendons: bool = False):
        self.record, self.log = record, record.log
        self.model = model if model is not None else model_for_record(record)
        nq = self.log["qpos"].shape[1]
        if nq != self.model.nq:
            raise MjsoftError(f"log qpos has {nq} entries, the task's model has nq = {self.model.nq} "
                              "(model changed since the run?)", file=str(record.path / "log.npz"),
                              key="qpos")
        bad = np.flatnonzero(~np.isfinite(self.log["qpos"]).all(axis=1))
        if bad.size:
            raise MjsoftError(f"qpos has non-finite values (first at step {bad[0]}): nothing to draw there",
                              file=str(record.path / "log.npz"), key="qpos")
        self.camera = self._camera_id(camera)
        self.data = mujoco.MjData(self.model)
        self.renderer = renderer or make_renderer(self.model, *size)
        self.trail_rgba = trail_rgba
        self.option = mujoco.MjvOption()
        self.option.flags[mujoco.mjtVisFlag.mjVIS_TENDON] = int(tendons)
        self.line_px = max(2.0, size[1] / 120)
        tip = self.log["tip_measured"]
        finite = tip[np.all(np.isfinite(tip), axis=1)]
        reach = float(np.max(np.linalg.norm(finite, axis=1))) if len(finite) else 0.0
        self.scale = reach if reach > 1e-3 else max(float(self.model.stat.extent), 1e-2)
        tip_site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "tip")
        self._tip_site = tip_site if tip_site >= 0 else None

    def _camera_id(self, name: str) -> int:
        if name == "free":
            return -1
        cid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        if cid < 0:
            names = [self.model.camera(i).name for i in range(self.model.ncam)]
            raise MjsoftError(f"no camera {name!r}; the model has {names + ['free']}", key="camera")
        return cid

    def __len__(self) -> int:
        return self.record.n_steps

    def render(self, i: int) -> np.ndarray:
        """The frame of log row ``i``: uint8 array (height, width, 3)."""
        m, d, log = self.model, self.data, self.log
        d.qpos[:] = log["qpos"][i]
        # Position stages only: bodies, geoms, sites, cameras/lights, tendon paths. No dynamics.
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_camlight(m, d)
        if m.ntendon:
            mujoco.mj_tendon(m, d)
        if m.nflex:
            mujoco.mj_flex(m, d)
        r = self.renderer
        r.update_scene(d, camera=self.camera, scene_option=self.option)
        self._decorate(r.scene, i)
        return r.render()

    def _decorate(self, scene: mujoco.MjvScene, i: int) -> None:
        log, s = self.log, self.scale
        sphere = mujoco.mjtGeom.mjGEOM_SPHERE
        goal = log["goal"]
        if np.all(np.isfinite(goal)):
            _add_geom(scene, sphere, [0.025 * s, 0, 0], goal, GOAL_RGBA)
        # Tip trail: capsules joining (subsampled) logged tip positions up to now.
        tip = log["tip_measured"][: i + 1]
        step = max(1, int(np.ceil(len(tip) / MAX_TRAIL_SEGMENTS)))
        pts = np.concatenate([tip[::step], tip[-1:]]) if len(tip) else tip
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        for a, b in zip(pts[:-1], pts[1:], strict=True):
            _add_segment(scene, a, b, self.line_px, self.trail_rgba)
        # Sensed closest points, [tip, active points...]: sphere + connector to the arm point.
        valid = log["sensed_valid"][i]
        points = log["sensed_points"][i]
        origin = log["sensed_from"][i] if "sensed_from" in log else None
        for j in np.flatnonzero(valid):
            p = points[j]
            if not np.all(np.isfinite(p)):
                continue
            _add_geom(scene, sphere, [0.018 * s, 0, 0], p, SENSED_RGBA)
            if origin is not None:
                a = origin[j]
            elif j == 0 and self._tip_site is not None:
                a = self.data.site_xpos[self._tip_site]
            else:
                continue
            if np.all(np.isfinite(a)):
                _add_segment(scene, a, p, self.line_px, SENSED_RGBA)

    def close(self) -> None:
        self.renderer.close()


# ------------------------------------------------------------------------------------------- labels

@functools.cache
def _glyph(ch: str, px: int) -> np.ndarray:
    """Coverage mask (line height, advance) of one character, float32 in [0, 1]; Pillow's default font."""
    from PIL import Image, ImageDraw, ImageFont
    try:
        font = ImageFont.load_default(size=px)
    except TypeError:  # Pillow < 10.1: fixed bitmap font
        font = ImageFont.load_default()
    top, bottom = font.getbbox("Ag|")[1::2]
    width = max(1, int(np.ceil(font.getlength(ch))))
    img = Image.new("L", (width, bottom + 1))
    ImageDraw.Draw(img).text((0, 0), ch, fill=255, font=font)
    return np.asarray(img, dtype=np.float32)[max(0, top - 1):] / 255.0


def label(frame: np.ndarray, lines: Sequence[str]) -> np.ndarray:
    """Draw text lines, white on a black box, in the top-left corner of an RGB uint8 frame.

    Glyphs are rasterised once per character and size (cached) and composed with numpy, so a label
    costs ~0.1 ms a frame; without Pillow the frame is returned unchanged.
    """
    try:
        px = max(8, frame.shape[0] // 20)
        masks = [np.concatenate([_glyph(c, px) for c in line], axis=1) for line in lines if line]
    except ImportError:
        return frame
    out = np.array(frame, copy=True)
    y, pad = 2, 2
    for mask in masks:
        h = min(mask.shape[0], out.shape[0] - y - pad)
        w = min(mask.shape[1], out.shape[1] - 4 - pad)
        if h <= 0 or w <= 0:
            break
        out[y - 1: y + h + 1, 2: 4 + w + pad] = 0  # the box
        out[y: y + h, 4: 4 + w] = (255 * mask[:h, :w, None]).astype(np.uint8)
        y += h + pad
    return out


def _caption(log, i: int, name: str | None) -> list[str]:
    status = STATUS_NAMES.get(int(log["status"][i]), "?")
    text = f"t = {log['time'][i] - log['time'][0]:5.2f} s  {status}"
    return [name, text] if name else [text]


# ------------------------------------------------------------------------------------------- writing

VIDEO_SUFFIXES = (".mp4", ".gif")
MAX_SIDE = 8192          # px, largest frame side (MuJoCo's offscreen buffer)
FPS_RANGE = (1.0, 240.0)  # frames per second a video may have


def check_video_request(path, size: str, fps: float, camera: str, key: str = "--video") -> tuple[int, int]:
    """Check a video request before anything runs: the file type and place, ``WxH``, ``fps`` and the
    camera name (one of every model's cameras, or "free"). Returns (width, height)."""
    from mjsoft.model import CAMERAS
    from mjsoft.record import check_output_file

    path = check_output_file(path, key, VIDEO_SUFFIXES)
    wh = _check_size(parse_size(size), _codec(path))
    check_fps(fps)
    if camera not in CAMERAS + ("free",):
        raise MjsoftError(f"no camera {camera!r}; the models have {', '.join(CAMERAS + ('free',))}", key="--camera")
    return wh


def check_fps(fps: float) -> float:
    lo, hi = FPS_RANGE
    if not (isinstance(fps, (int, float)) and lo <= fps <= hi):
        raise MjsoftError(f"must lie in {lo:g} .. {hi:g} frames per second, got {fps}", key="--fps")
    return float(fps)


def _check_size(size, codec: str) -> tuple[int, int]:
    w, h = (int(v) for v in size)
    if w < 2 or h < 2:
        raise MjsoftError(f"image size must be at least 2x2, got {w}x{h}", key="size")
    if w > MAX_SIDE or h > MAX_SIDE:
        raise MjsoftError(f"image size must be at most {MAX_SIDE}x{MAX_SIDE}, got {w}x{h}", key="size")
    if codec == "h264" and (w % 2 or h % 2):
        raise MjsoftError(f"H.264 video needs an even width and height, got {w}x{h}", key="size")
    return w, h


def _tmp_for(path: pathlib.Path) -> pathlib.Path:
    return path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")


def _write_video(path, frames, n: int, shape_hw, fps: float, *, codec: str, progress: bool,
                 desc: str) -> pathlib.Path:
    """Stream ``n`` frames into ``path`` (written to a temporary name, then renamed)."""
    from tqdm import tqdm

    mediapy = _ffmpeg()
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_for(path)
    try:
        with mediapy.VideoWriter(tmp, shape=shape_hw, fps=fps, codec=codec) as writer:
            for frame in tqdm(frames, total=n, desc=desc, unit="frame", disable=not progress,
                              leave=False):
                writer.add_image(frame)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _codec(path) -> str:
    return "gif" if pathlib.Path(path).suffix.lower() == ".gif" else "h264"


def render_record(record_path: Record | str | os.PathLike, video_path: str | os.PathLike, *,
                  camera: str = DEFAULT_CAMERA, size: tuple[int, int] = DEFAULT_SIZE,
                  fps: float = DEFAULT_FPS, progress: bool = True, model: mujoco.MjModel | None = None,
                  caption: bool = True) -> pathlib.Path:
    """Re-render a record into a video (``.mp4`` H.264, or ``.gif``), in real time at ``fps``.

    Args:
        record_path: a record folder (or a loaded Record).
        video_path: output file; written to a temporary name first.
        camera: model camera name ("front", "side", ...) or "free".
        size: (width, height), pixels.
        fps: frames per second of the video; frames sample the log at the same rate.
        progress: show a tqdm bar.
        model: the record's MjModel, when the caller has it (else rebuilt from task.toml).
        caption: draw the time and status in the corner.

    Returns:
        The video path.
    """
    rec = _record(record_path)
    if rec.n_steps == 0:
        raise MjsoftError("the record has no steps to render", file=str(rec.path / "log.npz"))
    w, h = _check_size(size, _codec(video_path))
    src = FrameSource(rec, model=model, camera=camera, size=(w, h))
    idx = frame_indices(rec.log["time"], fps)
    try:
        frames = (label(src.render(i), _caption(rec.log, i, None)) if caption else src.render(i)
                  for i in idx)
        return _write_video(video_path, frames, len(idx), (h, w), fps, codec=_codec(video_path),
                            progress=progress, desc=f"render {rec.path.name}")
    finally:
        src.close()


def render_side_by_side(record_a: Record | str | os.PathLike, record_b: Record | str | os.PathLike,
                        video_path: str | os.PathLike, *, labels: tuple[str, str] = ("MFI", "APF"),
                        camera: str = DEFAULT_CAMERA, size: tuple[int, int] = (480, 360),
                        fps: float = DEFAULT_FPS, progress: bool = True,
                        models: tuple[mujoco.MjModel | None, mujoco.MjModel | None] = (None, None)
                        ) -> pathlib.Path:
    """Two records in one video, left and right, each panel labelled; ``size`` is one panel's.

    The shorter run holds its last frame until the longer one ends. Records of the same task share
    one model and renderer.
    """
    recs = [_record(record_a), _record(record_b)]
    for r in recs:
        if r.n_steps == 0:
            raise MjsoftError("the record has no steps to render", file=str(r.path / "log.npz"))
    w, h = _check_size(size, _codec(video_path))
    model_a = models[0] if models[0] is not None else model_for_record(recs[0])
    same = models[1] is None and recs[1].task_toml == recs[0].task_toml
    model_b = model_a if same else (models[1] if models[1] is not None else model_for_record(recs[1]))
    src_a = FrameSource(recs[0], model=model_a, camera=camera, size=(w, h),
                        trail_rgba=TRAIL_RGBA.get(labels[0], DEFAULT_TRAIL_RGBA))
    src_b = FrameSource(recs[1], model=model_b, camera=camera, size=(w, h),
                        renderer=src_a.renderer if same else None,
                        trail_rgba=TRAIL_RGBA.get(labels[1], TRAIL_RGBA["APF"]))
    t0 = [r.log["time"][0] if r.n_steps else 0.0 for r in recs]
    duration = max(r.log["time"][-1] - t for r, t in zip(recs, t0, strict=True) if r.n_steps) \
        if any(r.n_steps for r in recs) else 0.0
    n = int(np.floor(duration * fps + 1e-9)) + 1
    t = np.arange(n) / fps
    idx = [np.clip(np.searchsorted(r.log["time"] - t0[k], t + 1e-9, side="right") - 1, 0,
                   max(r.n_steps - 1, 0)) for k, r in enumerate(recs)]

    def frames():
        for ia, ib in zip(*idx, strict=True):
            left = label(src_a.render(ia), _caption(recs[0].log, ia, labels[0]))
            right = label(src_b.render(ib), _caption(recs[1].log, ib, labels[1]))
            right[:, :2] = 0  # a thin divider
            yield np.concatenate([left, right], axis=1)

    try:
        return _write_video(video_path, frames(), n, (h, 2 * w), fps, codec=_codec(video_path),
                            progress=progress, desc="render comparison")
    finally:
        src_a.close()
        if not same:
            src_b.close()


def still(record_path: Record | str | os.PathLike, png_path: str | os.PathLike, *,
          camera: str = DEFAULT_CAMERA, size: tuple[int, int] = DEFAULT_SIZE, step: int = -1,
          model: mujoco.MjModel | None = None, caption: bool = False) -> pathlib.Path:
    """One frame of a record (default the last step, with the whole trail) as a PNG."""
    rec = _record(record_path)
    if rec.n_steps == 0:
        raise MjsoftError("the record has no steps to render", file=str(rec.path / "log.npz"))
    w, h = _check_size(size, "png")
    src = FrameSource(rec, model=model, camera=camera, size=(w, h))
    try:
        i = range(rec.n_steps)[step]
        img = src.render(i)
    except IndexError:
        raise MjsoftError(f"step {step} outside 0..{rec.n_steps - 1}", key="step") from None
    finally:
        src.close()
    if caption:
        img = label(img, _caption(rec.log, i, None))
    mediapy = _ffmpeg()
    path = pathlib.Path(png_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_for(path)
    mediapy.write_image(tmp, img)
    os.replace(tmp, path)
    return path


def gif(record_path: Record | str | os.PathLike, gif_path: str | os.PathLike, *,
        camera: str = DEFAULT_CAMERA, size: tuple[int, int] = (320, 240), fps: float = 10.0,
        progress: bool = True, model: mujoco.MjModel | None = None) -> pathlib.Path:
    """A small animated GIF of a record (for a README): 320x240 at 10 fps is about 1 MB for 20 s."""
    if pathlib.Path(gif_path).suffix.lower() != ".gif":
        raise MjsoftError("a GIF file name must end in .gif", file=str(gif_path))
    return render_record(record_path, gif_path, camera=camera, size=size, fps=fps, progress=progress,
                         model=model)


# ------------------------------------------------------------------------------------------- CLI

def parse_size(text: str) -> tuple[int, int]:
    """'640x480' -> (640, 480)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise MjsoftError(f"size must look like 640x480, got {text!r}", key="--size") from None
    if w <= 0 or h <= 0:
        raise MjsoftError(f"size must be positive, got {text!r}", key="--size")
    return w, h


def _handler(args) -> int:
    from mjsoft.record import check_output_file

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
    model = model_for_record(rec)
    if video:
        n = len(frame_indices(rec.log["time"], args.fps))
        t = _time.perf_counter()
        render_record(rec, video, camera=args.camera, size=size, fps=args.fps,
                      progress=not args.quiet, model=model)
        dt = _time.perf_counter() - t
        outputs.append(f"{video}: {n} frames {size[0]}x{size[1]} at {args.fps:g} fps in {dt:.1f} s "
                       f"({1e3 * dt / max(n, 1):.0f} ms/frame)")
    if args.still:
        still(rec, args.still, camera=args.camera, size=size, model=model)
        outputs.append(str(args.still))
    if args.gif:
        gif(rec, args.gif, camera=args.camera, progress=not args.quiet, model=model)
        outputs.append(str(args.gif))
    for line in outputs:
        print(f"wrote {line}")
    return 0


def add_cli(subparsers) -> None:
    """Register ``mjsoft render RECORD``."""
    p = subparsers.add_parser("render", help="re-render a run record (video, still, GIF) without "
                              "re-simulating", description="Re-render a run record folder from its "
                              "logged qpos. Default output: RECORD/video_<camera>.mp4.")
    p.add_argument("record", help="a run record folder (renders/<run>)")
    p.add_argument("--video", type=pathlib.Path, help="output video (.mp4 or .gif)")
    p.add_argument("--camera", default=DEFAULT_CAMERA, help="camera name in the model, or 'free' "
                   f"(default {DEFAULT_CAMERA})")
    p.add_argument("--size", default="{}x{}".format(*DEFAULT_SIZE), help="WxH pixels (default 640x480)")
    p.add_argument("--fps", type=float, default=DEFAULT_FPS, help=f"frames per second (default {DEFAULT_FPS:g})")
    p.add_argument("--still", type=pathlib.Path, help="also write the last frame as a PNG")
    p.add_argument("--gif", type=pathlib.Path, help="also write a small 320x240 10 fps GIF")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_handler)
