"""Moving obstacles and imperfect sensing, end to end: task files, every plant, the sensor, records, renders.

The schema and the noise model themselves are tested in test_motion.py; here they run through the task
loader, the CLI, the physics (mocap bodies moved every step), the environment's sensor and a record.
"""

import copy
import subprocess
import sys

import numpy as np
import pytest

from mjsoft import episode, render, scenes, suite, tasks
from mjsoft.physics import SoftArmPhysics
from mjsoft.record import load_record
from mjsoft.scene import Scene
from mjsoft.sensing import ClosestPointSensor

MOVERS = [  # away from the straight arm (x = y = 0, z up to 0.45 m): no contact during the runs
    {"shape": "sphere", "position": [0.12, 0.0, 0.30], "size": [0.02],
     "motion": {"kind": "linear", "velocity": [0.0, 0.03, -0.01]}},
    {"shape": "box", "position": [-0.10, 0.05, 0.25], "size": [0.02, 0.01, 0.03], "euler": [0.3, 0.0, 0.5],
     "motion": {"kind": "sine", "amplitude": [0.0, 0.04, 0.01], "period": 0.4, "phase": 0.5}},
    {"shape": "capsule", "position": [0.0, 0.0, 0.0], "size": [0.01, 0.03],
     "motion": {"kind": "waypoints", "waypoints": [[0.0, 0.0, -0.12, 0.2], [0.3, 0.05, -0.12, 0.3]]}},
]


def task_dict(obstacles, **top):
    return {"name": "moving_test", "arm": "sim3", "duration": 1.0, "goal": {"position": [0.1, 0.0, 0.4]},
            "obstacle": copy.deepcopy(obstacles), **top}


def at(task, k, t):
    o = task.obstacles[k]
    return o.motion.position(o.position, t)


# --- the task schema ---------------------------------------------------------------------------------
def test_motion_and_noise_load_and_write_back_to_an_equal_task():
    data = task_dict(MOVERS, sensing={"noise": 0.002, "latency": 0.05, "dropout": 0.1, "margin": 0.02})
    task = tasks.task_from_dict(data)
    assert [o.motion.kind for o in task.obstacles] == ["linear", "sine", "waypoints"]
    assert (task.sensing_noise.noise, task.sensing_noise.latency, task.sensing_noise.dropout) == (0.002, 0.05, 0.1)
    import tomllib
    assert tasks.task_from_dict(tomllib.loads(task.to_toml())) == task


def test_randomize_shifts_the_start_and_a_waypoint_path_with_it():
    task = tasks.task_from_dict(task_dict(MOVERS, randomize={"obstacle_position": [0.01, 0.01, 0.01]}))
    s = task.sample(7)
    t = np.array([0.0, 0.1, 0.5])
    for k in range(3):
        delta = np.subtract(s.obstacles[k].position, task.obstacles[k].position)
        assert np.abs(delta).max() > 0
        np.testing.assert_allclose(at(s, k, t), at(task, k, t) + delta, atol=1e-12)


@pytest.mark.parametrize("table, key, reason", [
    ('[obstacle.motion]\nkind = "sine"\namplitude = [0.0, 0.05, 0.0]\nperiod = 0.0\n',
     "obstacle[0].motion.period", "must be positive"),
    ('[obstacle.motion]\nkind = "waypoints"\nwaypoints = [[1.0, 0.1, 0.0, 0.3], [0.5, 0.1, 0.1, 0.3]]\n',
     "obstacle[0].motion.waypoints", "times must increase"),
    ('[obstacle.motion]\nkind = "linear"\nvelocity = [0.0, 0.01, 0.0]\nperiod = 2.0\n',
     "obstacle[0].motion.period", "does not apply to kind"),
    ('[obstacle.motion]\nkind = "linear"\nvelocity = [0.0, 0.01, 0.0]\n\n[sensing]\ndropout = 1.0\n',
     "sensing.dropout", "must be below 1"),
    ('[obstacle.motion]\nkind = "linear"\nvelocity = [0.0, 0.01, 0.0]\n\n[sensing]\nlatency = -0.01\n',
     "sensing.latency", "must not be negative"),
])
def test_bad_motion_or_sensing_is_one_line_exit_2(tmp_path, table, key, reason):
    p = tmp_path / "bad.toml"
    p.write_text('name = "bad"\narm = "sim3"\nduration = 1.0\n[goal]\nposition = [0.1, 0.0, 0.4]\n'
                 '[[obstacle]]\nshape = "sphere"\nposition = [0.1, 0.0, 0.3]\nsize = [0.02]\n' + table)
    res = subprocess.run([sys.executable, "-m", "mjsoft.cli", "run", str(p), "--out", str(tmp_path / "out")],
                         capture_output=True, text=True)
    assert res.returncode == 2, res.stderr
    line = res.stderr.strip()
    assert "\n" not in line and "Traceback" not in line
    assert str(p) in line and key in line and reason in line
    assert not (tmp_path / "out").exists()


# --- the physics: every plant ------------------------------------------------------------------------
@pytest.mark.parametrize("plant", ["kinematic", "length", "pressure"])
def test_obstacles_follow_their_motion_on_every_plant(plant):
    """After every control step each moving obstacle sits where its motion says at the physics' time, and
    clearance and sensing see it there: the same as a static copy of the scene built at those poses."""
    task = tasks.task_from_dict(task_dict(MOVERS, plant=plant))
    env = suite.make_environment(task, random=0)
    env.reset()
    physics, hold = env.physics, env.physics.command()
    for _ in range(25):
        env.step(hold)
        t = physics.data.time
        pos = physics.obstacle_positions()
        for k in range(3):
            np.testing.assert_allclose(pos[k], at(task, k, t), atol=1e-12)
    assert physics.data.time == pytest.approx(0.25)
    assert np.linalg.norm(pos[0] - task.obstacles[0].position) > 0.005        # it did move
    frozen = Scene(obstacles=tuple(o.__class__(o.shape, tuple(pos[k]), o.size, o.euler)
                                   for k, o in enumerate(task.obstacles)))
    twin = SoftArmPhysics.build(task.arm, frozen, plant=plant)
    twin.data.qpos[:] = physics.data.qpos
    twin.forward()
    assert twin.min_clearance() == pytest.approx(physics.min_clearance(), abs=1e-9)
    query = physics.body_points([(s, x) for s in (1, 2, 3) for x in (0.5, 1.0)])
    moving = ClosestPointSensor(physics.model.ptr, physics.obstacle_geom_ids(), 0.2).sense(physics.data.ptr, query)
    still = ClosestPointSensor(twin.model.ptr, twin.obstacle_geom_ids(), 0.2).sense(twin.data.ptr, query)
    np.testing.assert_allclose(moving[0], still[0], atol=1e-9)
    assert moving[1].sum() > 0


@pytest.mark.parametrize("plant", ["length", "pressure"])
def test_a_moving_obstacle_pushes_a_dynamic_arm(plant):
    """A sphere swept through the standing arm touches it and moves it: contacts use the moving geometry
    at every physics step, not only at the control steps."""
    sweep = [{"shape": "sphere", "position": [0.06, 0.0, 0.40], "size": [0.02],
              "motion": {"kind": "linear", "velocity": [-0.15, 0.0, 0.0]}}]
    task = tasks.task_from_dict(task_dict(sweep, plant=plant))
    env = suite.make_environment(task, random=0)
    env.reset()
    physics, hold = env.physics, env.physics.command()
    tip0, contacts = physics.tip_position(), 0
    for _ in range(40):
        env.step(hold)
        contacts += physics.arm_obstacle_contacts()
    assert contacts > 0
    assert physics.tip_position()[0] < tip0[0] - 0.003        # pushed along the sphere's motion (-x)
    assert physics.status == "ok"


# --- imperfect sensing as the policy sees it ---------------------------------------------------------
WALL = [{"shape": "box", "position": [0.05, 0.0, 0.25], "size": [0.005, 0.1, 0.25],
         "motion": {"kind": "sine", "amplitude": [0.01, 0.0, 0.0], "period": 0.5}}]   # within r_l2 of every point


def sensed(sensing, seed=0, steps=40, query=False):
    task = tasks.task_from_dict(task_dict(WALL, sensing=sensing))
    env = suite.make_environment(task, random=seed)
    ts = env.reset()
    hold = env.physics.command()
    out = [ts.observation]
    for _ in range(steps):
        out.append(env.step(hold).observation)
    found = (np.array([o["sensed_points"] for o in out]), np.array([o["sensed_valid"] for o in out]))
    if query:                                    # the points each closest point is measured from
        return found + (np.array([np.vstack([o["tip_position"], o["body_points"]]) for o in out]),)
    return found


def test_sensing_off_is_the_true_sensor():
    clean, valid = sensed({})
    assert valid.all()                                   # the wall is within range of every point
    assert np.ptp(clean[:, :, 0], axis=0).min() > 0.005   # and it moves
    again, _ = sensed({"noise": 0.0, "latency": 0.0, "dropout": 0.0})
    np.testing.assert_array_equal(again, clean)


def test_latency_shows_the_points_that_old():
    clean, _ = sensed({})
    late, valid = sensed({"latency": 0.05})              # 5 control steps of 10 ms
    assert valid.all()
    for k in range(len(clean)):
        np.testing.assert_array_equal(late[k], clean[max(k - 5, 0)])


def test_noise_is_gaussian_with_its_deviation_and_follows_the_episode_seed():
    """The noise is on the measured surface point, then the margin is added: along the line of sight the
    reported point keeps the whole noise; across it the noise shrinks with the inflated over the true
    distance (the same angular error)."""
    margin = 0.02
    clean, _, query = sensed({"margin": margin}, query=True)
    noisy, valid = sensed({"noise": 0.002, "margin": margin})
    assert valid.all()
    ray = clean - query
    r_inf = np.linalg.norm(ray, axis=-1, keepdims=True)
    u = ray / r_inf
    err = noisy - clean
    along = (err * u).sum(axis=-1).ravel()
    assert abs(along.mean()) < 4 * 0.002 / np.sqrt(along.size)
    assert np.std(along) == pytest.approx(0.002, rel=0.08)
    assert np.mean(np.abs(along) < 0.002) == pytest.approx(0.683, abs=0.05)     # one sigma
    across = err - (err * u).sum(axis=-1, keepdims=True) * u
    scale = r_inf / (r_inf + margin)                                             # inflated / true distance
    assert np.sqrt(np.mean((across / scale) ** 2) * 3 / 2) == pytest.approx(0.002, rel=0.1)   # 2 of 3 axes
    np.testing.assert_array_equal(sensed({"noise": 0.002, "margin": margin})[0], noisy)   # same seed, same noise
    assert np.abs(sensed({"noise": 0.002, "margin": margin}, seed=1)[0] - noisy).max() > 1e-4   # another seed


def test_dropout_loses_points_with_its_probability():
    clean, _ = sensed({}, steps=60)
    points, valid = sensed({"dropout": 0.3}, steps=60)
    lost = valid < 0.5
    assert lost.mean() == pytest.approx(0.3, abs=0.05)
    assert not points[lost].any()                                   # a lost point is reported as nothing
    np.testing.assert_array_equal(points[~lost], clean[~lost])      # the others are the true ones


# --- records and renders -----------------------------------------------------------------------------
def test_a_record_of_a_moving_scene_logs_and_replays_the_motion(tmp_path):
    across = {"shape": "sphere", "position": [0.10, 0.0, 0.30], "size": [0.02],
              "motion": {"kind": "linear", "velocity": [0.06, 0.0, 0.0]}}       # across the front camera's view
    task = tasks.task_from_dict(task_dict([across]))
    m, folder = episode.run_episode(task, "mfi", seed=0, out_dir=tmp_path, name="moving")
    rec = load_record(folder)
    log = rec.log
    np.testing.assert_allclose(log["mocap_pos"][:, 0], at(task, 0, log["time"]), atol=1e-6)   # float32
    assert tasks.load_task(rec.task_file).obstacles[0].motion == task.obstacles[0].motion
    # A framed camera holds the obstacle where it ends, not only where it starts.
    from mjsoft import framing
    end = log["mocap_pos"][-1, 0]
    pts = framing.scene_points(render.record_model(rec), log["qpos"][[0, -1]], log["tip_measured"], log["goal"],
                               log["mocap_pos"][[0, -1]])
    assert np.linalg.norm(pts - end, axis=1).min() < 0.035          # its bounding-box corners, 0.02·√3 away
    if not render.gl_available():
        pytest.skip("no offscreen OpenGL (MUJOCO_GL)")
    frames = render.FrameSource(rec, size=(320, 240))
    last = len(log["time"]) - 1
    moved = frames.render(last)
    frames.log = {**log, "mocap_pos": np.repeat(log["mocap_pos"][:1], len(log["time"]), axis=0)}
    still = frames.render(last)
    np.testing.assert_array_equal(frames.render(0), render.FrameSource(rec, size=(320, 240)).render(0))
    # The dark obstacle (and its shadow) appears where it moved to and leaves where it was: +x, to the
    # right in the front view.
    darker = still.astype(int).sum(axis=2) - moved.astype(int).sum(axis=2)
    appear, left = darker > 90, darker < -90
    assert appear.sum() > 30 and left.sum() > 30
    cols = np.indices(darker.shape)[1]
    assert cols[appear].mean() > cols[left].mean() + 5


# --- closed loop on the benchmark's families --------------------------------------------------------
class Tape:
    def __init__(self):
        self.rows = []

    def on_reset(self, ts, physics):
        self.on_step(ts, physics, None)

    def on_step(self, ts, physics, action):
        self.rows.append((physics.data.time, physics.obstacle_positions(), ts.observation["sensed_points"].copy()))


@pytest.mark.parametrize("family", ["moving", "noisy"])
def test_a_family_draw_runs_closed_loop(family):
    data = scenes.draw(family, 0)
    data["duration"] = 4.0
    task = tasks.task_from_dict(data)
    tape = Tape()
    m, _ = episode.run_episode(task, "mfi", seed=0, out_dir=None, observers=[tape])
    assert m["status"] in episode.STATUSES and np.isfinite(m["final_error_m"])
    assert m["path_length_m"] > 0.02
    if family == "moving":
        for t, pos, _ in tape.rows:
            for k, o in enumerate(task.obstacles):
                if o.motion is not None:
                    np.testing.assert_allclose(pos[k], o.motion.position(o.position, t), atol=1e-12)
    else:
        assert task.sensing_noise.noise == 0.002 and task.sensing_noise.latency == 0.05
        twin = Tape()
        episode.run_episode(task, "mfi", seed=0, out_dir=None, observers=[twin])
        np.testing.assert_array_equal(np.array([r[2] for r in twin.rows]), np.array([r[2] for r in tape.rows]))


def test_an_exported_scene_holds_the_moving_obstacle_and_the_robot_file_does_not(tmp_path):
    from mjsoft import export
    from mjsoft._mujoco import mujoco

    task = tasks.task_from_dict(task_dict(MOVERS))
    paths = export.export(task, tmp_path)
    assert "mocap" not in paths["arm"].read_text()
    m = mujoco.MjModel.from_xml_path(str(paths["scene"]))
    assert m.nmocap == 3
    np.testing.assert_allclose(m.body("obstacle2").pos, at(task, 2, 0.0), atol=1e-12)   # a path's start
