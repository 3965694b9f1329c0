"""Offscreen rendering of run records: videos, side-by-side comparisons and stills.

A record (:mod:`mjsoft.record`) logs the full MuJoCo ``qpos`` of every control step and keeps the compiled
model (``model.xml``), so a run is re-rendered without re-simulating: each frame sets ``qpos`` and runs
only the position stages (``mj_kinematics`` ...). Decorations drawn on top of the model's own geoms: the
goal (red sphere), the tip trail (blue or the panel's colour), and each valid sensed closest point
(green sphere with a connector to the arm point it was sensed from).

Settings for a CPU-only machine (Mesa llvmpipe through EGL): shadows and reflections off,
``visual.quality.offsamples = 0`` (no MSAA); the shadow map is what costs. ``MUJOCO_GL`` defaults to egl,
else osmesa (:mod:`mjsoft.gl`); where EGL cannot make a context at render time, OSMesa is tried.
Videos go through mediapy and the ffmpeg binary that imageio-ffmpeg ships.
"""

from __future__ import annotations

import functools
import os
import pathlib
import subprocess
import sys

from mjsoft.gl import choose_backend  # noqa: I001 - must precede the first mujoco import

choose_backend()

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from mjsoft import captions  # noqa: E402
from mjsoft.errors import MjsoftError  # noqa: E402
from mjsoft.record import Record, load_record  # noqa: E402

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

def record_model(record: Record) -> mujoco.MjModel:
    """The record's MuJoCo model: its ``model.xml``; a record written before records kept their model is
    rebuilt from its ``task.toml`` (mjsoft.tasks + mjsoft.model, with ``params.json``'s links per segment)."""
    if record.model_file is not None:
        try:
            return mujoco.MjModel.from_xml_path(str(record.model_file))
        except ValueError as err:
            raise MjsoftError(f"not a loadable model ({str(err).splitlines()[0]})", file=str(record.model_file)) \
                from None
    from mjsoft.model import build_model
    from mjsoft.tasks import load_task

    task = load_task(record.task_file)
    links = (record.params.get("model") or {}).get("links_per_segment") or record.params.get("links_per_segment")
    return build_model(task.arm, task.scene, plant=task.plant, links_per_segment=links)


# ------------------------------------------------------------------------------------------- frames

def frame_indices(time: np.ndarray, fps: float, duration: float | None = None) -> np.ndarray:
    """Log rows to show at ``fps`` in real time for ``duration`` s (default the log's): the last step at or
    before each frame time, held after the log ends; shape (F,)."""
    time = np.asarray(time, dtype=float)
    if time.size == 0:
        return np.zeros(0, dtype=int)
    t = time - time[0]
    n = int(np.floor((t[-1] if duration is None else duration) * fps + 1e-9)) + 1
    return np.clip(np.searchsorted(t, np.arange(n) / fps + 1e-9, side="right") - 1, 0, time.size - 1)


def _add_geom(scene: mujoco.MjvScene, gtype, size, pos, rgba) -> mujoco.MjvGeom | None:
    if scene.ngeom >= scene.maxgeom:
        return None
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, gtype, np.asarray(size, float), np.asarray(pos, float),
                        np.eye(3).ravel(), np.asarray(rgba, np.float32))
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
        record: the loaded record.  model: its MjModel (None: :func:`record_model`).
        renderer: a renderer to share (same model and size), else one is made.
        camera: camera name in the model, or "free".  size: (width, height), pixels.
        trail_rgba: colour of the tip trail.
        tendons: draw the chamber tendons (inside the arm; they double a frame's cost on a software renderer).
    """

    def __init__(self, record: Record, *, model: mujoco.MjModel | None = None,
                 renderer: mujoco.Renderer | None = None, camera: str = DEFAULT_CAMERA,
                 size: tuple[int, int] = DEFAULT_SIZE, trail_rgba=DEFAULT_TRAIL_RGBA,
                 tendons: bool = False):
        self.record, self.log = record, record.log
        self.model = model if model is not None else record_model(record)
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

    def render(self, i: int) -> np.ndarray:
        """The frame of log row ``i``: uint8 array (height, width, 3)."""
        m, d, log = self.model, self.data, self.log
        d.qpos[:] = log["qpos"][i]
        d.mocap_pos[:] = log["mocap_pos"][i] if "mocap_pos" in log else d.mocap_pos    # moving obstacles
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


# ------------------------------------------------------------------------------------------- writing

MAX_SIDE = 8192          # px, largest frame side (MuJoCo's offscreen buffer)


def check_size(size, path) -> tuple[int, int]:
    """(width, height) for an image or video at ``path``: 2 .. MAX_SIDE, even for H.264 (``.mp4``)."""
    w, h = (int(v) for v in size)
    if w < 2 or h < 2:
        raise MjsoftError(f"image size must be at least 2x2, got {w}x{h}", key="size")
    if w > MAX_SIDE or h > MAX_SIDE:
        raise MjsoftError(f"image size must be at most {MAX_SIDE}x{MAX_SIDE}, got {w}x{h}", key="size")
    if _codec(path) == "h264" and (w % 2 or h % 2):
        raise MjsoftError(f"H.264 video needs an even width and height, got {w}x{h}", key="size")
    return w, h


def _written(path, write) -> pathlib.Path:
    """Call ``write(tmp)`` on a temporary sibling of ``path``, then rename it to ``path``."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _write_video(path, frames, n: int, shape_hw, fps: float, *, progress: bool, desc: str) -> pathlib.Path:
    """Stream ``n`` frames into ``path``."""
    from tqdm import tqdm

    def write(tmp):
        with _ffmpeg().VideoWriter(tmp, shape=shape_hw, fps=fps, codec=_codec(path)) as writer:
            for frame in tqdm(frames, total=n, desc=desc, unit="frame", disable=not progress, leave=False):
                writer.add_image(frame)

    return _written(path, write)


def _codec(path) -> str:
    suffix = pathlib.Path(path).suffix.lower()
    return {".gif": "gif", ".mp4": "h264"}.get(suffix, suffix[1:])


def render_record(record_path: Record | str | os.PathLike, video_path: str | os.PathLike, *,
                  camera: str = DEFAULT_CAMERA, size: tuple[int, int] = DEFAULT_SIZE,
                  fps: float = DEFAULT_FPS, progress: bool = True, model: mujoco.MjModel | None = None,
                  caption: bool = True) -> pathlib.Path:
    """Re-render a record (folder or Record) into a video (``.mp4`` H.264, or ``.gif``) at ``fps`` in real
    time, ``size`` (width, height) pixels, from ``camera`` (a model camera or "free"); ``model``: the
    record's MjModel when the caller has it (else :func:`record_model`); ``caption``: the time and status
    in the corner. Returns the video path."""
    return _render([record_path], video_path, (None,), camera, size, fps, progress, (model,), caption)


def render_side_by_side(record_a: Record | str | os.PathLike, record_b: Record | str | os.PathLike,
                        video_path: str | os.PathLike, *, labels: tuple[str, str] = ("MFI", "APF"),
                        camera: str = DEFAULT_CAMERA, size: tuple[int, int] = (480, 360),
                        fps: float = DEFAULT_FPS, progress: bool = True,
                        models: tuple[mujoco.MjModel | None, mujoco.MjModel | None] = (None, None)
                        ) -> pathlib.Path:
    """Two records in one video, left and right, each panel labelled; ``size`` is one panel's.

    The shorter run holds its last frame until the longer one ends. Records of the same model share
    one model and renderer.
    """
    return _render([record_a, record_b], video_path, labels, camera, size, fps, progress, models, True)


def _loaded(record: Record | str | os.PathLike) -> Record:
    rec = record if isinstance(record, Record) else load_record(record)
    if rec.n_steps == 0:
        raise MjsoftError("the record has no steps to render", file=str(rec.path / "log.npz"))
    return rec


def _model_text(rec: Record) -> str:
    return rec.model_file.read_text() if rec.model_file is not None else rec.task_toml


def _render(records, video_path, labels, camera, size, fps, progress, models, caption) -> pathlib.Path:
    """Panels side by side, one per record (labelled, trail in the label's colour)."""
    recs = [_loaded(r) for r in records]
    w, h = check_size(size, video_path)
    srcs: list[FrameSource] = []
    try:
        for k, (rec, model, name) in enumerate(zip(recs, models, labels, strict=True)):
            same = k > 0 and model is None and _model_text(rec) == _model_text(recs[0])
            srcs.append(FrameSource(rec, model=srcs[0].model if same else model, camera=camera, size=(w, h),
                                    renderer=srcs[0].renderer if same else None,
                                    trail_rgba=TRAIL_RGBA.get(name, TRAIL_RGBA["APF"] if k else DEFAULT_TRAIL_RGBA)))
        duration = max(r.log["time"][-1] - r.log["time"][0] for r in recs)
        idx = [frame_indices(r.log["time"], fps, duration) for r in recs]

        def frames():
            for rows in zip(*idx, strict=True):
                panels = [captions.label(s.render(i), captions.caption(s.log, i, name)) if caption else s.render(i)
                          for s, i, name in zip(srcs, rows, labels, strict=True)]
                for panel in panels[1:]:
                    panel[:, :2] = 0  # a thin divider
                yield np.concatenate(panels, axis=1)

        name = recs[0].path.name if len(recs) == 1 else "comparison"
        return _write_video(video_path, frames(), len(idx[0]), (h, len(recs) * w), fps, progress=progress,
                            desc=f"render {name}")
    finally:
        for s in {id(s.renderer): s for s in srcs}.values():
            s.close()


def still(record_path: Record | str | os.PathLike, png_path: str | os.PathLike, *,
          camera: str = DEFAULT_CAMERA, size: tuple[int, int] = DEFAULT_SIZE, step: int = -1,
          model: mujoco.MjModel | None = None, caption: bool = False) -> pathlib.Path:
    """One frame of a record (default the last step, with the whole trail) as a PNG."""
    rec = _loaded(record_path)
    w, h = check_size(size, png_path)
    src = FrameSource(rec, model=model, camera=camera, size=(w, h))
    try:
        i = range(rec.n_steps)[step]
        img = src.render(i)
    except IndexError:
        raise MjsoftError(f"step {step} outside 0..{rec.n_steps - 1}", key="step") from None
    finally:
        src.close()
    if caption:
        img = captions.label(img, captions.caption(rec.log, i, None))
    return _written(png_path, lambda tmp: _ffmpeg().write_image(tmp, img))
