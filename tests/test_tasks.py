"""Task files: the shipped ones load; every kind of mistake is one MjsoftError naming file and key."""

import pathlib
import subprocess
import sys

import numpy as np
import pytest

from mjsoft import MjsoftError
from mjsoft.tasks import available_tasks, load_task

GOOD = """\
name = "t"
arm = "sim3"
base = "fixed"
plant = "kinematic"
duration = 5.0

[goal]
position = [0.2, 0.0, 0.3]
tolerance = 0.005

[[obstacle]]
shape = "box"
position = [0.12, 0.0, 0.40]
size = [0.10, 0.10, 0.002]
euler = [0.0, 0.4, 0.0]

[randomize]
goal = [0.02, 0.02, 0.02]
obstacle_position = [0.01, 0.01, 0.01]
"""


def write(tmp_path, text):
    p = tmp_path / "task.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("name", available_tasks())
def test_shipped_tasks_load_and_round_trip(name, tmp_path):
    task = load_task(name)
    assert task.duration > 0 and len(task.start_q) == task.arm.n_chambers
    again = load_task(write(tmp_path, task.to_toml()))
    assert again == task


@pytest.mark.parametrize("path", sorted((pathlib.Path(__file__).parents[1] / "docs" / "scenes").rglob("*.toml")),
                         ids=lambda p: p.stem)
def test_documented_user_scenes_load_and_round_trip(path, tmp_path):
    # docs/scenes: user-style task files (not suite tasks) that docs/navigation.md reports results on.
    task = load_task(path)
    assert task.name == path.stem and task.obstacles
    assert load_task(write(tmp_path, task.to_toml())) == task


def test_sensing_table_and_its_defaults(tmp_path):
    from mjsoft.navigation import Sensing

    assert load_task(write(tmp_path, GOOD)).sensing == Sensing() == Sensing(3, 0.06, None)
    text = GOOD + "\n[sensing]\nactive_points_per_segment = 4\nrange = 0.05\nmargin = 0.01\n"
    task = load_task(write(tmp_path, text))
    assert task.sensing == Sensing(active_points_per_segment=4, range=0.05, margin=0.01)
    assert load_task(write(tmp_path, task.to_toml())) == task
    # The shared settings of [controller] reach APF, the sensing reaches neither as a parameter.
    task = load_task(write(tmp_path, GOOD + "\n[controller]\ndamping = 0.03\nv_d = 0.01\n"))
    assert task.controller_overrides("apf") == {"damping": 0.03}


def test_defaults_and_sampling(tmp_path):
    task = load_task(write(tmp_path, GOOD))
    np.testing.assert_array_equal(task.start_q, task.arm.q_min)
    a, b, c = task.sample(0), task.sample(0), task.sample(1)
    assert a == b and a != c
    assert np.all(np.abs(np.subtract(a.goal, task.goal)) <= 0.02)
    assert a.randomize_goal == (0.0, 0.0, 0.0)


def test_arm_path_relative_to_task_file(tmp_path):
    from mjsoft.resources import models_dir

    (tmp_path / "my_arm.toml").write_text((models_dir() / "proto2.toml").read_text().replace('"proto2"', '"mine"'))
    text = GOOD.replace('arm = "sim3"', 'arm = "my_arm.toml"').replace("[0.2, 0.0, 0.3]", "[0.03, 0.0, 0.08]")
    task = load_task(write(tmp_path, text))
    assert task.arm.name == "mine" and task.arm.n_segments == 2


def test_goal_at_the_edge_of_reach_is_accepted(tmp_path):
    # Straight up at l_max is reachable (0.582 m for sim3), and a planar base carries the reach +-1 m.
    load_task(write(tmp_path, GOOD.replace("[0.2, 0.0, 0.3]", "[0.0, 0.0, 0.56]")))
    planar = GOOD.replace('base = "fixed"', 'base = "planar"').replace("[0.2, 0.0, 0.3]", "[1.3, 0.0, 0.3]")
    load_task(write(tmp_path, planar))


def test_arm_path_is_relative_to_the_task_file_not_the_working_directory(tmp_path, monkeypatch):
    from mjsoft.resources import models_dir

    (tmp_path / "sub").mkdir()
    (tmp_path / "cwd").mkdir()
    proto = (models_dir() / "proto2.toml").read_text()
    (tmp_path / "sub" / "arm.toml").write_text(proto.replace('"proto2"', '"beside_the_task"'))
    (tmp_path / "cwd" / "arm.toml").write_text(proto.replace('"proto2"', '"in_the_cwd"'))
    (tmp_path / "sub" / "t.toml").write_text(
        GOOD.replace('arm = "sim3"', 'arm = "arm.toml"').replace("[0.2, 0.0, 0.3]", "[0.03, 0.0, 0.08]"))
    monkeypatch.chdir(tmp_path / "cwd")
    assert load_task("../sub/t.toml").arm.name == "beside_the_task"


def test_a_folder_named_like_a_shipped_task_does_not_hide_it(tmp_path, monkeypatch):
    (tmp_path / "plane").mkdir()
    (tmp_path / "sim3").mkdir()
    monkeypatch.chdir(tmp_path)
    assert load_task("plane").name == "plane"
    from mjsoft import load_arm

    assert load_arm("sim3").name == "sim3"


BAD = [
    (GOOD.replace('name = "t"\n', ""), "name", "missing"),
    (GOOD.replace('arm = "sim3"', 'arm = "nope"'), "arm", "no such arm"),
    (GOOD.replace('plant = "kinematic"', 'plant = "hydraulic"'), "plant", "one of"),
    (GOOD.replace("duration = 5.0", "duration = -1.0"), "duration", "positive"),
    (GOOD.replace("duration = 5.0", "duration = nan"), "duration", "finite"),
    (GOOD.replace("duration = 5.0", 'duration = "long"'), "duration", "number"),
    (GOOD + "\nspeed = 3\n", "randomize.speed", "unknown key"),
    ("speed = 3\n" + GOOD, "speed", "unknown key"),
    (GOOD.replace('shape = "box"', 'shape = "torus"'), "obstacle[0].shape", "one of"),
    (GOOD.replace("size = [0.10, 0.10, 0.002]", "size = [0.1, 0.1]"), "obstacle[0].size", "3 entries"),
    (GOOD.replace("size = [0.10, 0.10, 0.002]", "size = [0.1, -0.1, 0.002]"), "obstacle[0].size", "positive"),
    (GOOD.replace("position = [0.2, 0.0, 0.3]", "position = [0.2, 0.0]"), "goal.position", "3 entries"),
    (GOOD.replace("tolerance = 0.005", "tolerance = 0"), "goal.tolerance", "positive"),
    (GOOD.replace("duration = 5.0", "duration = 5.0\nstart_q = [0.0, 0.0]"), "start_q", "9 entries"),
    (GOOD.replace("duration = 5.0", "duration = 5.0\nstart_q = [0.1, 0, 0, 0, 0, 0, 0, 0, 0]"), "start_q",
     "outside"),
    (GOOD.replace("goal = [0.02, 0.02, 0.02]", "goal = [-0.02, 0.02, 0.02]"), "randomize.goal", "negative"),
    (GOOD + "\n[controller]\nv_dd = 0.02\n", "controller.v_dd", "unknown"),
    (GOOD + "\n[controller]\nv_d = -0.02\n", "controller.v_d", "positive"),
    (GOOD + "\n[controller.apf]\nbogus = 1\n", "controller.apf.bogus", "unknown"),
    (GOOD.replace("[0.2, 0.0, 0.3]", "[2.0, 0.0, 0.3]"), "goal.position", "reach"),
    (GOOD.replace('base = "fixed"', 'base = "fixed"\nstart_base = [0.1, 0.0]'), "start_base", "planar"),
    (GOOD.replace('base = "fixed"', 'base = "planar"\nstart_base = [1.5, 0.0]'), "start_base", "travel"),
    # sim3's reach: 3 x (0.15 + 0.044) = 0.582 m, plus the tolerance and the [randomize] range (34.6 mm).
    (GOOD.replace("[0.2, 0.0, 0.3]", "[0.0, 0.0, 0.63]"), "goal.position", "reach"),
    (GOOD.replace('base = "fixed"', 'base = "planar"').replace("[0.2, 0.0, 0.3]", "[1.0, 0.0, 0.7]"),
     "goal.position", "reach"),
    (GOOD.replace("duration = 5.0", "duration = 5.0\nsettle_time = 5.0"), "settle_time", "shorter than duration"),
    (GOOD + "\n[controller]\nr_l2 = 0.1\n", "controller.r_l2", "unknown"),           # a [sensing] key
    (GOOD + "\n[controller.apf]\nactive_points_per_segment = 2\n", "controller.apf.active_points_per_segment",
     "unknown"),
    (GOOD + "\n[sensing]\nrange = 0.0\n", "sensing.range", "positive"),
    (GOOD + "\n[sensing]\nrange = 0.015\n", "controller.r_l1", "below the sensing range"),
    (GOOD + "\n[sensing]\nrange = 0.05\n[controller.apf]\nr_l1 = 0.05\n", "controller.apf.r_l1",
     "below the sensing range"),
    (GOOD + "\n[sensing]\nmargin = -0.01\n", "sensing.margin", "non-negative"),
    (GOOD + "\n[sensing]\nactive_points_per_segment = 3.5\n", "sensing.active_points_per_segment", "integer"),
    (GOOD + "\n[sensing]\ncutoff = 0.05\n", "sensing.cutoff", "unknown"),
    (GOOD + "\n[controller]\ndamping = 0.0\n", "controller.damping", "positive"),
    (GOOD.replace("duration = 5.0", "duration = 5.0\ncontrol_dt = 1e-300"), "control_dt", "at least"),
    (GOOD + "\n[sensing]\nactive_points_per_segment = 100000000\n", "sensing.active_points_per_segment",
     "1 .. 20"),
    (GOOD + "\n[controller]\nv_d = " + "9" * 400 + "\n", "controller.v_d", "finite"),
    (GOOD.replace("duration = 5.0", "duration = " + "9" * 400), "duration", "finite"),
    ("name = \n", None, "not valid TOML"),
]


@pytest.mark.parametrize("text,key,reason", BAD)
def test_bad_task_files(tmp_path, text, key, reason):
    p = write(tmp_path, text)
    with pytest.raises(MjsoftError) as info:
        load_task(p)
    msg = str(info.value)
    assert str(p) in msg and reason in msg and "\n" not in msg
    if key:
        assert f"'{key}'" in msg


def test_cli_bad_task_exit_2_no_traceback_no_run(tmp_path):
    p = write(tmp_path, GOOD.replace("tolerance = 0.005", "tolerance = -1"))
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "mjsoft.cli", "run", str(p), "--out", str(out)],
                         capture_output=True, text=True)
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr and "goal.tolerance" in res.stderr
    assert res.stderr.strip().count("\n") == 0
    assert not out.exists()  # no half-run
