"""Offscreen rendering of run records: videos, side-by-side comparisons and stills.

A record (:mod:`mjsoft.record`) logs the full MuJoCo ``qpos`` of every control step and keeps the compiled
model (``model.xml``), so a run is re-rendered without re-simulating: each frame sets ``qpos`` and runs
only the position stages (``mj_kinematics`` ...). Decorations drawn on top of the model's own geoms: the
goal (green sphere), the tip trail (MFI blue, APF red), and each valid sensed closest point (magenta
sphere with a connector to the arm point it was sensed from); a caption names the task, controller, time
and status, a legend line the markers. The named views are framed on the run (:mod:`mjsoft.framing`).

Settings for a CPU-only machine (Mesa llvmpipe through EGL): reflections off, ``visual.quality.offsamples
= 0`` (no MSAA), coarser round geoms, shadows from a small map (SHADOW_SIZE: the depth cue, about 10 ms of
CPU a 480x360 frame where MuJoCo's default map costs 40; ``mjsoft bench render`` prints the figures). ``MUJOCO_GL``
defaults to egl, else osmesa (:mod:`mjsoft.gl`); where EGL cannot make a context at render time, OSMesa is
tried. Files are written by :mod:`mjsoft.video`.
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

from mjsoft import captions, framing, video  # noqa: E402
from mjsoft.errors import MjsoftError  # noqa: E402
from mjsoft.record import Record, load_record  # noqa: E402

DEFAULT_CAMERA = "front"
DEFAULT_SIZE = (640, 480)
DEFAULT_FPS = 20.0

GOAL_RGBA = (0.1, 0.8, 0.25, 1.0)      # green: neither trail colour, apart from the orange arm
SENSED_RGBA = (0.9, 0.2, 0.9, 1.0)     # magenta: apart from the arm, the trails, the sky and the floor
TRAIL_RGBA = {"MFI": (0.12, 0.35, 0.95, 1.0), "APF": (0.9, 0.15, 0.15, 1.0)}
DEFAULT_TRAIL_RGBA = TRAIL_RGBA["MFI"]
LEGEND = (("goal", GOAL_RGBA), ("sensed obstacle point", SENSED_RGBA))
SHADOW_SIZE = 1024  # px, shadow map side (MuJoCo's default 4096 costs several times more on llvmpipe)
TESSELLATION = (12, 6)  # slices, stacks of round geoms (MuJoCo's 28, 16): the same look at video sizes, and the
                        # shadow pass draws every geom again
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


def make_renderer(model: mujoco.MjModel, width: int, height: int, *, shadow_size: int = 0) -> mujoco.Renderer:
    """A ``mujoco.Renderer`` with the fast settings (no reflections or MSAA, coarser round geoms; shadows
    only from a ``shadow_size`` map, 0 = none).

    Changes only ``model.vis`` (offscreen buffer, shadow map, tessellation, ``offsamples``), never the physics.
    Raises MjsoftError in one line when no offscreen GL context can be made.
    """
    model.vis.quality.offsamples = 0
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    model.vis.quality.numslices, model.vis.quality.numstacks = TESSELLATION
    if shadow_size:
        model.vis.quality.shadowsize = shadow_size
    errors = []
    for attempt in ("current", "osmesa"):
        if attempt == "osmesa" and not (os.environ.get("MUJOCO_GL") == "egl" and _use_osmesa()):
            break
        try:
            renderer = mujoco.Renderer(model, height=height, width=width, max_geom=10000)
        except Exception as err:  # noqa: BLE001 - GL failures come as many types
            errors.append(f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '')}: {str(err).splitlines()[0][:120]}")
            continue
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(shadow_size > 0)
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        return renderer
    raise MjsoftError("no offscreen OpenGL: " + "; ".join(errors)
                      + " (install EGL, e.g. libegl1, or OSMesa, libosmesa6, and set MUJOCO_GL)")


# ------------------------------------------------------------------------------------------- models

def record_model(record: Record) -> mujoco.MjModel:
    """The record's MuJoCo model: its ``model.xml``; a record written before records kept their model is
    rebuilt from its ``task.toml`` (mjsoft.tasks + mjsoft.model, with ``params.json``'s links per segment)."""
    if record.rig:
        raise MjsoftError("a rig run's record keeps commands and pressures, no simulated state to render",
                          file=str(record.path))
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
    before each frame time, held after the log ends; shape (F,). The last frame is at or after the end,
    so a video ends on the final logged state (the row that says how the episode ended)."""
    time = np.asarray(time, dtype=float)
    if time.size == 0:
        return np.zeros(0, dtype=int)
    t = time - time[0]
    n = int(np.ceil((t[-1] if duration is None else duration) * fps - 1e-9)) + 1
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
        camera: a view of :data:`mjsoft.framing.VIEWS` (framed on this record), a camera name in the model,
            "free", or an ``MjvCamera``.  size: (width, height), pixels.
        trail_rgba: colour of the tip trail.  shadow_size: the shadow map's side, px (0: no shadows).
        tendons: draw the chamber tendons (inside the arm; they double a frame's cost on a software renderer).
    """

    def __init__(self, record: Record, *, model: mujoco.MjModel | None = None,
                 renderer: mujoco.Renderer | None = None, camera: str | mujoco.MjvCamera = DEFAULT_CAMERA,
                 size: tuple[int, int] = DEFAULT_SIZE, trail_rgba=DEFAULT_TRAIL_RGBA,
                 shadow_size: int = SHADOW_SIZE, tendons: bool = False):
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
        self.camera = self._camera(camera, size)
        self.data = mujoco.MjData(self.model)
        self.renderer = renderer or make_renderer(self.model, *size, shadow_size=shadow_size)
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
        goal_site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "goal")
        if goal_site >= 0:  # the model's own goal marker, under the drawn one: the same colour
            self.model.site_rgba[goal_site] = GOAL_RGBA

    def points(self) -> np.ndarray:
        """What a framed camera must show of this record (:func:`mjsoft.framing.scene_points`)."""
        mocap = self.log["mocap_pos"][[0, -1]] if "mocap_pos" in self.log else None
        return framing.scene_points(self.model, self.log["qpos"][[0, -1]], self.log["tip_measured"],
                                    self.log["goal"], mocap)

    def _camera(self, name, size) -> int | mujoco.MjvCamera:
        if isinstance(name, mujoco.MjvCamera):
            return name
        if name in framing.VIEWS:
            return framing.framed_camera(self.points(), name, size[0] / size[1], self.model.vis.global_.fovy)
        if name == "free":
            return -1
        cid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        if cid < 0:
            names = [self.model.camera(i).name for i in range(self.model.ncam)]
            raise MjsoftError(f"no camera {name!r}; the model has {list(framing.VIEWS) + names + ['free']}",
                              key="camera")
        return cid

    def render(self, i: int) -> np.ndarray:
        """The frame of log row ``i``: uint8 array (height, width, 3)."""
        m, d, log = self.model, self.data, self.log
        d.qpos[:] = log["qpos"][i]
        if "mocap_pos" in log:          # moving obstacles
            d.mocap_pos[:] = log["mocap_pos"][i]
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


def render_record(record_path: Record | str | os.PathLike, video_path: str | os.PathLike, *,
                  camera: str = DEFAULT_CAMERA, size: tuple[int, int] = DEFAULT_SIZE,
                  fps: float = DEFAULT_FPS, progress: bool = True, model: mujoco.MjModel | None = None,
                  caption: bool = True) -> pathlib.Path:
    """Re-render a record (folder or Record) into a video (``.mp4`` H.264, or ``.gif``) at ``fps`` in real
    time, ``size`` (width, height) pixels, from ``camera`` (see :class:`FrameSource`); ``model``: the
    record's MjModel when the caller has it (else :func:`record_model`); ``caption``: task, controller,
    time and status in the corner and the markers' legend. The last frame is the final logged state.
    Returns the video path."""
    return _render([record_path], video_path, (None,), camera, size, fps, progress, (model,), caption)


def render_side_by_side(record_a: Record | str | os.PathLike, record_b: Record | str | os.PathLike,
                        video_path: str | os.PathLike, *, labels: tuple[str, str] = ("MFI", "APF"),
                        camera: str = DEFAULT_CAMERA, size: tuple[int, int] = (480, 360),
                        fps: float = DEFAULT_FPS, progress: bool = True,
                        models: tuple[mujoco.MjModel | None, mujoco.MjModel | None] = (None, None)
                        ) -> pathlib.Path:
    """Two records in one video, left and right, each panel labelled; ``size`` is one panel's.

    The shorter run holds its last frame until the longer one ends. Both panels are framed on both runs
    (one view); records of the same model share one model and renderer.
    """
    return _render([record_a, record_b], video_path, labels, camera, size, fps, progress, models, True)


def _loaded(record: Record | str | os.PathLike) -> Record:
    rec = record if isinstance(record, Record) else load_record(record)
    if rec.n_steps == 0:
        raise MjsoftError("the record has no steps to render", file=str(rec.path / "log.npz"))
    return rec


def _model_text(rec: Record) -> str:
    return rec.model_file.read_text() if rec.model_file is not None else rec.task_toml


def _captioned(src: FrameSource, i: int, title: str) -> np.ndarray:
    img = captions.label(src.render(i), captions.caption(src.log, i, title))
    return captions.legend(img, LEGEND + (("tip path", src.trail_rgba),))


def _render(records, video_path, labels, camera, size, fps, progress, models, caption) -> pathlib.Path:
    """Panels side by side, one per record (labelled, trail in the label's colour)."""
    recs = [_loaded(r) for r in records]
    w, h = video.check_size(size, video_path)
    srcs: list[FrameSource] = []
    try:
        for k, (rec, model, name) in enumerate(zip(recs, models, labels, strict=True)):
            same = k > 0 and model is None and _model_text(rec) == _model_text(recs[0])
            srcs.append(FrameSource(rec, model=srcs[0].model if same else model, camera=camera, size=(w, h),
                                    renderer=srcs[0].renderer if same else None,
                                    trail_rgba=TRAIL_RGBA.get(name, TRAIL_RGBA["APF"] if k else DEFAULT_TRAIL_RGBA)))
        if len(srcs) > 1 and camera in framing.VIEWS:
            cam = framing.framed_camera(np.concatenate([s.points() for s in srcs]), camera, w / h,
                                        srcs[0].model.vis.global_.fovy)
            for s in srcs:
                s.camera = cam
        duration = max(r.log["time"][-1] - r.log["time"][0] for r in recs)
        idx = [frame_indices(r.log["time"], fps, duration) for r in recs]
        titles = [captions.run_title(r, name) for r, name in zip(recs, labels, strict=True)]

        def frames():
            for rows in zip(*idx, strict=True):
                panels = [_captioned(s, i, title) if caption else s.render(i)
                          for s, i, title in zip(srcs, rows, titles, strict=True)]
                for panel in panels[1:]:
                    panel[:, :2] = 0  # a thin divider
                yield np.concatenate(panels, axis=1)

        name = recs[0].path.name if len(recs) == 1 else "comparison"
        return video.write_video(video_path, frames(), len(idx[0]), (h, len(recs) * w), fps, progress=progress,
                                 desc=f"render {name}")
    finally:
        for s in {id(s.renderer): s for s in srcs}.values():
            s.close()


def still(record_path: Record | str | os.PathLike, png_path: str | os.PathLike, *,
          camera: str = DEFAULT_CAMERA, size: tuple[int, int] = DEFAULT_SIZE, step: int = -1,
          model: mujoco.MjModel | None = None, caption: bool = False) -> pathlib.Path:
    """One frame of a record (default the last step, with the whole trail) as a PNG; ``caption`` as in
    :func:`render_record`."""
    rec = _loaded(record_path)
    w, h = video.check_size(size, png_path)
    src = FrameSource(rec, model=model, camera=camera, size=(w, h))
    try:
        i = range(rec.n_steps)[step]
        img = _captioned(src, i, captions.run_title(rec)) if caption else src.render(i)
    except IndexError:
        raise MjsoftError(f"step {step} outside 0..{rec.n_steps - 1}", key="step") from None
    finally:
        src.close()
    return video.write_image(png_path, img)
