"""Offscreen rendering of records: frame sampling, captions and legend, framed cameras, colours, videos that
end on the final state, stills, GIFs, the CLI, model.xml.

Rendering tests skip cleanly where no offscreen OpenGL context can be made.
"""

import argparse
import os

import numpy as np
import pytest

from mjsoft import captions, render
from mjsoft.cli import render as render_cli
from mjsoft.errors import MjsoftError
from mjsoft.record import RecordWriter, load_record

mujoco = render.mujoco

needs_gl = pytest.mark.skipif(not render.gl_available(), reason="no offscreen OpenGL (MUJOCO_GL)")

# A two-link stand-in with the project's element names: links, tip and goal sites, an obstacle,
# the floor and the front/side cameras. Rendering does not depend on the arm's internals.
XML = """
<mujoco>
  <worldbody>
    <light pos="0 0 2"/>
    <geom name="floor" type="plane" size="1 1 .1" rgba=".8 .8 .8 1"/>
    <camera name="front" pos="0 -1.2 .3" xyaxes="1 0 0 0 0 1"/>
    <camera name="side" pos="1.2 0 .3" xyaxes="0 1 0 0 0 1"/>
    <geom name="obstacle0" type="box" pos=".2 0 .3" size=".02 .1 .1" rgba=".1 .1 .1 1"/>
    <body name="seg1_link1">
      <joint name="j1" type="hinge" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 0 0 .2" size=".02"/>
      <body name="seg1_link2" pos="0 0 .2">
        <joint name="j2" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 .2" size=".02"/>
        <site name="tip" pos="0 0 .2"/>
      </body>
    </body>
    <site name="goal" pos=".15 0 .35" size=".01" rgba="1 0 0 1"/>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_string(XML)


def make_record(out, model, name="run", steps=100, dt=0.01, phase=0.0, task="standin"):
    """A record of a swinging two-link arm, logged as the episode runner does."""
    data = mujoco.MjData(model)
    tip_id = model.site("tip").id
    with RecordWriter(out, name) as rec:
        rec.write_task(f'# stand-in task\nname = "{task}"\n')
        rec.write_params({"controller": "mfi"})
        rec.log.set_static(goal=[0.15, 0.0, 0.35])
        for k in range(steps):
            data.qpos[:] = [0.9 * np.sin(3 * k * dt + phase), 0.6 * np.sin(2 * k * dt)]
            mujoco.mj_kinematics(model, data)
            tip = data.site_xpos[tip_id].copy()
            sensed = np.array([[0.18, 0.0, tip[2]], [0.18, 0.0, 0.2]])
            rec.log.append(time=k * dt, q_command=np.zeros(6), q_measured=np.zeros(6), tip_command=tip,
                           tip_measured=tip, sensed_points=sensed, sensed_valid=[tip[0] > 0, True],
                           sensed_from=np.array([tip, [0.0, 0.0, 0.2]]), action=np.zeros(6),
                           status=1 if k == steps - 1 else 0, qpos=data.qpos)
        rec.write_metrics({"status": "reached"})
    return rec.path


def read_video(path):
    """(width, height), frames (F, h, w, 3) via the bundled ffmpeg (mediapy.read_video fails with it)."""
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    frames = np.stack([np.frombuffer(b, np.uint8).reshape(h, w, 3) for b in gen])
    return (w, h), frames


def test_frame_indices_sample_the_log_in_real_time():
    t = np.arange(100) * 0.01                                  # 1 s at 100 Hz, last step 0.99 s
    idx = render.frame_indices(t, fps=10)
    np.testing.assert_array_equal(idx, [*range(0, 100, 10), 99])  # frames at 0, 0.1, ... 1.0 s: the last row last
    assert len(render.frame_indices(np.arange(101) * 0.01, fps=10)) == 11
    for n, fps in ((397, 15), (2648, 15), (31, 20), (7, 3)):  # the video ends on the final logged state
        assert render.frame_indices(np.arange(n) * 0.01, fps)[-1] == n - 1
    np.testing.assert_array_equal(render.frame_indices(np.array([0.0, 0.5]), fps=4), [0, 0, 1])
    assert render.frame_indices(np.zeros(0), 20).size == 0


def test_parse_size():
    assert render_cli.parse_size("640x480") == (640, 480)
    for bad in ("640", "0x10", "axb"):
        with pytest.raises(MjsoftError, match="size"):
            render_cli.parse_size(bad)


def test_label_draws_text_in_the_corner():
    frame = np.full((48, 64, 3), 128, np.uint8)
    out = captions.label(frame, ["MFI", "t = 1.00 s"])
    assert out.shape == frame.shape and out.dtype == np.uint8
    assert (out[:24] != 128).any() and (out[32:] == 128).all()  # two lines at the top, nothing below
    assert (frame == 128).all()  # input untouched


def test_caption_names_task_controller_and_status(tmp_path):
    rec = load_record(make_record(tmp_path, mujoco.MjModel.from_xml_string(XML)))
    title = captions.run_title(rec)
    assert title == "standin  MFI" and captions.run_title(rec, "APF") == "standin  APF"
    assert captions.caption(rec.log, rec.n_steps - 1, title) == [title, "t =  0.99 s  reached"]
    assert captions.caption(rec.log, 0, title)[1].endswith("running")
    rec.metrics["task"] = "plane"  # a finished run's metrics name the task
    assert captions.run_title(rec) == "plane  MFI"


def test_legend_line_shows_each_colour_at_the_bottom():
    frame = np.full((120, 200, 3), 128, np.uint8)
    out = captions.legend(frame, render.LEGEND)
    assert (out[:80] == 128).all() and (out[100:] != 128).any()
    for _, rgba in render.LEGEND:
        swatch = (255 * np.asarray(rgba[:3])).astype(np.uint8)
        assert (out[100:] == swatch).all(axis=-1).sum() >= 9, rgba  # at least a 3x3 square of it


def test_colours_tell_the_markers_apart():
    mfi, apf, goal, sensed = (np.array(c[:3]) for c in (render.TRAIL_RGBA["MFI"], render.TRAIL_RGBA["APF"],
                                                        render.GOAL_RGBA, render.SENSED_RGBA))
    assert mfi.argmax() == 2 and apf.argmax() == 0 and goal.argmax() == 1  # blue, red, green
    assert min(np.abs(a - b).max() for a, b in ((goal, apf), (goal, mfi), (sensed, goal), (sensed, apf),
                                                (sensed, mfi))) > 0.5


@needs_gl
def test_short_render_has_the_right_frames(tmp_path, model):
    rec = make_record(tmp_path, model)
    video = render.render_record(rec, tmp_path / "v.mp4", model=model, size=(64, 48), fps=10,
                                 progress=False)
    assert video == tmp_path / "v.mp4"
    size, frames = read_video(video)
    assert size == (64, 48) and len(frames) == 11  # 0.99 s at 10 fps: 0, 0.1, ... 1.0 s (the final state)
    assert np.abs(frames[0].astype(int) - frames[-1]).mean() > 1.0  # the arm moved
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


@needs_gl
def test_record_round_trip_re_renders_frames(tmp_path, model):
    rec = load_record(make_record(tmp_path, model))
    src = render.FrameSource(rec, model=model, camera="side", size=(64, 48))
    try:
        a, b = src.render(0), src.render(rec.n_steps - 1)
        again = src.render(0)
    finally:
        src.close()
    assert a.shape == (48, 64, 3) and a.dtype == np.uint8
    assert not np.array_equal(a, b)
    np.testing.assert_array_equal(a, again)  # a frame depends only on the log row


@needs_gl
def test_decorations_are_drawn(tmp_path, model):
    rec = load_record(make_record(tmp_path, model))
    src = render.FrameSource(rec, model=model, size=(64, 48))
    try:
        plain_log = dict(rec.log, sensed_valid=np.zeros_like(rec.log["sensed_valid"]),
                         tip_measured=np.full_like(rec.log["tip_measured"], np.nan),
                         goal=np.full(3, np.nan))
        decorated = src.render(rec.n_steps - 1)
        src.log = plain_log
        plain = src.render(rec.n_steps - 1)
    finally:
        src.close()
    assert (decorated != plain).any()


@needs_gl
def test_side_by_side_holds_the_shorter_run(tmp_path, model):
    a = make_record(tmp_path, model, "mfi", steps=100)
    b = make_record(tmp_path, model, "apf", steps=50, phase=1.0)
    video = render.render_side_by_side(a, b, tmp_path / "cmp.mp4", size=(64, 48), fps=10,
                                       models=(model, None), progress=False)
    size, frames = read_video(video)
    assert size == (128, 48) and len(frames) == 11
    right = frames[:, :, 64:].astype(int)
    assert np.abs(right[6] - right[10]).mean() < np.abs(frames[0, :, :64].astype(int) - frames[9, :, :64]).mean()


@needs_gl
def test_still_and_gif(tmp_path, model):
    import mediapy

    rec = make_record(tmp_path, model)
    png = render.still(rec, tmp_path / "still.png", model=model, size=(64, 48))
    assert mediapy.read_image(png).shape[:2] == (48, 64)
    gif = render.render_record(rec, tmp_path / "a.gif", model=model, size=(32, 24), fps=5, progress=False)
    assert gif.stat().st_size > 0 and gif.read_bytes()[:3] == b"GIF"


@needs_gl
def test_bad_camera_size_or_model_is_a_user_error(tmp_path, model):
    rec = make_record(tmp_path, model)
    with pytest.raises(MjsoftError, match="no camera 'nope'.*front"):
        render.render_record(rec, tmp_path / "v.mp4", model=model, camera="nope", progress=False)
    with pytest.raises(MjsoftError, match="even"):
        render.render_record(rec, tmp_path / "v.mp4", model=model, size=(65, 48), progress=False)
    other = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><freejoint/><geom size='.1'/>"
                                           "</body></worldbody></mujoco>")
    with pytest.raises(MjsoftError, match="nq"):
        render.render_record(rec, tmp_path / "v.mp4", model=other, progress=False)
    assert not (tmp_path / "v.mp4").exists()


@needs_gl
def test_the_last_frame_is_the_final_logged_state(tmp_path, model):
    rec = load_record(make_record(tmp_path, model))   # 0.99 s; frames every 0.1 s used to stop at row 90
    _, frames = read_video(render.render_record(rec, tmp_path / "v.mp4", model=model, size=(128, 96), fps=10,
                                                progress=False, caption=False))
    src = render.FrameSource(rec, model=model, size=(128, 96))
    try:
        final, before = (src.render(i).astype(int) for i in (rec.n_steps - 1, 90))
    finally:
        src.close()
    last = frames[-1].astype(int)
    assert np.abs(last - final).mean() < 0.3 * np.abs(last - before).mean()


# The stand-in with obstacles far apart round the arm: a framed view must show every one of them.
SPREAD = XML.replace('<geom name="obstacle0"', '<geom name="obstacle1" type="sphere" pos="-.45 .35 .05" size=".03"/>'
                     '<geom name="obstacle2" type="box" pos=".4 -.3 .6" size=".03 .03 .03"/><geom name="obstacle0"')


def _pixel(scene: mujoco.MjvScene, point, aspect: float) -> np.ndarray:
    """Where ``point`` appears in the rendered image, in [-1, 1]^2 (x right, y up), by MuJoCo's GL camera."""
    cam = scene.camera[0]  # mono: the mean of the two eyes' cameras
    forward, up = np.array(cam.forward), np.array(cam.up)
    v = np.asarray(point) - (np.array(cam.pos) + np.array(scene.camera[1].pos)) / 2
    depth = v @ forward
    tan_v = cam.frustum_top / cam.frustum_near
    return np.array([v @ np.cross(forward, up) / (depth * tan_v * aspect), v @ up / (depth * tan_v)])


@needs_gl
@pytest.mark.parametrize("view", ["front", "side", "top", "oblique"])
def test_framed_views_see_every_obstacle_and_fill_the_image(tmp_path, view):
    model = mujoco.MjModel.from_xml_string(SPREAD)
    rec = load_record(make_record(tmp_path, model))
    w, h = 96, 64
    src = render.FrameSource(rec, model=model, camera=view, size=(w, h))
    try:
        src.render(0)  # sets the scene's GL camera
        centres = [src.data.geom_xpos[g] for g in range(model.ngeom) if model.geom(g).name.startswith("obstacle")]
        px = np.array([_pixel(src.renderer.scene, c, w / h) for c in centres])
        arm_tip = _pixel(src.renderer.scene, rec.log["tip_measured"][-1], w / h)
        framed = np.array([_pixel(src.renderer.scene, p, w / h) for p in src.points()])
    finally:
        src.close()
    assert len(centres) == 3 and np.all(np.abs(px) < 1), px
    assert np.all(np.abs(arm_tip) < 1) and np.all(np.abs(framed) < 1)
    assert np.ptp(framed, axis=0).max() > 1.2  # what is framed fills most of the image: not a dot in the middle


@needs_gl
def test_goal_and_sensed_points_are_drawn_in_their_colours(tmp_path):
    model = mujoco.MjModel.from_xml_string(XML)
    rec = load_record(make_record(tmp_path, model))
    src = render.FrameSource(rec, model=model, size=(160, 120))
    try:
        img = src.render(0).astype(int)  # the arm upright: the goal and the sensed point beside it, in view
        src.log = dict(rec.log, goal=np.full(3, np.nan), sensed_valid=np.zeros_like(rec.log["sensed_valid"]))
        model.site_rgba[model.site("goal").id, 3] = 0  # the model's own goal marker (recoloured green) off too
        plain = src.render(0).astype(int)
    finally:
        src.close()
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    green, magenta = (g > r + 60) & (g > b + 60), (r > g + 60) & (b > g + 60)
    assert green.sum() > 5 and magenta.sum() > 5
    pr, pg, pb = plain[..., 0], plain[..., 1], plain[..., 2]
    assert not ((pg > pr + 60) & (pg > pb + 60)).any() and not ((pr > pg + 60) & (pb > pg + 60)).any()


def _cli(argv):
    parser = argparse.ArgumentParser()
    render_cli.register(parser.add_subparsers())
    args = parser.parse_args(argv)
    return args.func(args)


def test_cli_on_a_missing_record_is_a_user_error(tmp_path):
    with pytest.raises(MjsoftError, match="no such directory"):
        _cli(["render", str(tmp_path / "nope")])


def _shipped_task():
    try:
        from mjsoft.model import build_model
        from mjsoft.tasks import available_tasks, load_task
    except ImportError:
        return None
    names = available_tasks()
    if not names:
        return None
    task = load_task(names[0])
    return task, build_model(task.arm, task.scene, plant=task.plant)


@needs_gl
def test_cli_rebuilds_the_model_of_an_older_record_from_its_task(tmp_path, capsys):
    found = _shipped_task()
    if found is None:
        pytest.skip("no shipped task or model builder yet")
    task, model = found
    with RecordWriter(tmp_path, "real") as rec:
        rec.write_task(task)
        rec.write_params({})
        rec.log.set_static(goal=task.goal)
        n = len(task.start_q)
        for k in range(3):
            qpos = model.qpos0.copy()
            rec.log.append(time=0.1 * k, q_command=np.zeros(n), q_measured=np.zeros(n),
                           tip_command=task.goal, tip_measured=task.goal, sensed_points=np.zeros((1, 3)),
                           sensed_valid=[False], action=np.zeros(n), status=0, qpos=qpos)
    video = tmp_path / "real.mp4"
    assert _cli(["render", str(rec.path), "--video", str(video), "--size", "64x48", "--fps", "10",
                 "--quiet"]) == 0
    assert "ms/frame" in capsys.readouterr().out
    assert read_video(video)[1].shape == (3, 48, 64, 3)


def test_gl_probe_reports_a_broken_backend():
    assert render.gl_available("not-a-backend") is False
    assert isinstance(render.gl_available(), bool)
    assert os.environ.get("MUJOCO_GL")  # set before mujoco was imported


def test_no_gl_is_one_line_user_error(monkeypatch, model):
    def broken(*args, **kwargs):
        raise RuntimeError("eglInitialize failed\nsecond line")

    monkeypatch.setattr(render.mujoco, "Renderer", broken)
    monkeypatch.setattr(render, "_use_osmesa", lambda: False)
    with pytest.raises(MjsoftError) as err:
        render.make_renderer(model, 64, 48)
    msg = str(err.value)
    assert "\n" not in msg and "eglInitialize failed" in msg and "osmesa" in msg.lower()


def test_empty_partial_record_is_a_user_error(tmp_path, model):
    with pytest.raises(KeyboardInterrupt):
        with RecordWriter(tmp_path, "empty") as rec:
            raise KeyboardInterrupt
    with pytest.raises(MjsoftError, match="no steps"):
        render.render_record(rec.path, tmp_path / "v.mp4", model=model, progress=False)


def test_non_finite_qpos_is_refused(tmp_path, model):
    rec = make_record(tmp_path, model, steps=5)
    with np.load(rec / "log.npz") as f:
        arrays = dict(f)
    arrays["qpos"][2] = np.nan
    np.savez(rec / "log.npz", **arrays)
    with pytest.raises(MjsoftError, match="non-finite values .*step 2"):
        render.still(rec, tmp_path / "s.png", model=model)
    assert not (tmp_path / "s.png").exists()


def test_outputs_are_checked_before_rendering(tmp_path, model):
    rec = make_record(tmp_path, model, steps=5)
    (tmp_path / "afile").write_text("x")
    for argv, words in ((["--still", str(tmp_path)], "must end in .png"),
                        (["--still", str(tmp_path / "afile" / "s.png")], "is a file, not a folder"),
                        (["--gif", str(tmp_path / "afile" / "s.gif")], "is a file, not a folder"),
                        (["--video", str(tmp_path / "v.avi")], "must end in .mp4 or .gif"),
                        (["--fps", "1e-9"], "--fps"), (["--size", "20000x20000"], "at most")):
        with pytest.raises(MjsoftError, match=words):
            _cli(["render", str(rec), "--quiet", *argv])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["afile", rec.name])


@needs_gl
def test_cli_renders_a_record_whose_task_is_gone(tmp_path, capsys):
    """The record's model.xml is all rendering needs: the task file it ran from is deleted and the
    record's own task.toml no longer parses."""
    import dataclasses

    from mjsoft import tasks
    from mjsoft.episode import run_episode

    task_file = tmp_path / "mine.toml"
    task_file.write_text(dataclasses.replace(tasks.load_task("plane"), duration=0.3).to_toml())
    _, path = run_episode(tasks.load_task(task_file), "mfi", seed=1, out_dir=tmp_path, name="rec")
    task_file.unlink()
    (path / "task.toml").write_text("# not a task any more\n")
    video = tmp_path / "rec.mp4"
    assert _cli(["render", str(path), "--video", str(video), "--size", "64x48", "--fps", "10", "--quiet",
                 "--still", str(tmp_path / "s.png")]) == 0
    assert read_video(video)[1].shape == (4, 48, 64, 3)   # 0.3 s at 10 fps: frames at 0, 0.1, 0.2, 0.3 s
    assert (tmp_path / "s.png").stat().st_size > 0
