"""Closed-loop episodes end to end: one short episode per paper scene, metrics, records, CLI."""

import json
import subprocess
import sys

import numpy as np
import pytest

from mjsoft import MjsoftError, record, tasks
from mjsoft.episode import CONTROLLERS, compare, format_table, run_episode, summary_line

METRIC_KEYS = {"status", "reached", "time_to_goal_s", "final_error_m", "min_clearance_m", "collisions",
               "path_length_m", "max_actuator_violation_m"}


def _short(name, seconds):
    import dataclasses

    return dataclasses.replace(tasks.load_task(name), duration=seconds)


@pytest.mark.parametrize("name", tasks.available_tasks())
def test_short_mfi_episode_per_scene(name, tmp_path):
    """MFI moves the tip toward the goal from the start, keeps commands in range, logs everything."""
    task = _short(name, 3.0)
    m, path = run_episode(task, "mfi", seed=0, out_dir=tmp_path)
    assert METRIC_KEYS <= set(m) and m["status"] in ("reached", "timeout", "collision", "diverged")
    assert m["status"] != "diverged"
    rec = record.load_record(path)
    log = rec.log
    start_err = np.linalg.norm(log["tip_measured"][0] - log["goal"])
    end_err = np.linalg.norm(log["tip_measured"][-1] - log["goal"])
    assert end_err < start_err, "the tip did not approach the goal"
    q = log["q_command"][:, 2:] if task.arm.planar else log["q_command"]
    assert np.all(q >= task.arm.q_min - 1e-12) and np.all(q <= task.arm.q_max + 1e-12)
    assert np.all(np.isfinite(log["qpos"]))
    assert m["path_length_m"] > 0
    assert json.loads((path / "metrics.json").read_text())["status"] == m["status"]
    assert tasks.load_task(path / "task.toml").goal == tuple(log["goal"])
    # The last row of the per-step status says how the episode ended.
    assert record.STATUS_NAMES[int(log["status"][-1])] == m["status"]


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_episode_reuses_env_and_is_deterministic(controller):
    from mjsoft import suite

    task = _short("plane", 1.0)
    env = suite.make_environment(task, random=0)
    a, _ = run_episode(task, controller, seed=5, env=env, out_dir=None)
    b, _ = run_episode(task, controller, seed=5, env=env, out_dir=None)
    a.pop("controller_us_per_step"), b.pop("controller_us_per_step")
    assert a == b


def test_compare_table(tmp_path):
    task = _short("plane", 0.5)
    summary, folder = compare(task, 2, out_dir=tmp_path, progress=False)
    assert set(summary["table"]) == set(CONTROLLERS)
    assert summary["table"]["mfi"]["runs"] == 2
    text = format_table(summary)
    assert "MFI" in text and "APF" in text
    assert (folder / "compare.json").is_file()
    assert summary_line(summary["runs"]["mfi"][0]).startswith("plane MFI")


@pytest.mark.parametrize("argv,key", [
    (["--seed", "-1"], "--seed"), (["--seed", "x"], "--seed"),
    (["--video", "v.mp4", "--fps", "0"], "--fps"), (["--video", "v.mp4", "--size", "0x0"], "size"),
    (["--video", "v.mp4", "--camera", "nope"], "--camera"), (["--video", "v.avi"], "--video"),
])
def test_cli_run_bad_arguments_stop_before_the_run(tmp_path, argv, key):
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "mjsoft.cli", "run", "plane", "--out", str(out), *argv],
                         capture_output=True, text=True, cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr and key in res.stderr and res.stderr.strip().count("\n") == 0
    assert not out.exists()  # nothing simulated, no record


def test_cli_compare_needs_a_seed():
    res = subprocess.run([sys.executable, "-m", "mjsoft.cli", "compare", "plane", "--seeds", "0"],
                         capture_output=True, text=True)
    assert res.returncode == 2 and "--seeds" in res.stderr and "Traceback" not in res.stderr
    with pytest.raises(MjsoftError, match="seeds"):
        compare(tasks.load_task("plane"), 0, out_dir=None)


def test_cli_run_json(tmp_path):
    out = tmp_path / "new" / "folder" / "m.json"   # made as --video's folder is
    task_file = tmp_path / "short.toml"
    task_file.write_text(_short("plane", 0.5).to_toml())
    res = subprocess.run([sys.executable, "-m", "mjsoft.cli", "run", str(task_file), "--plant", "kinematic",
                          "--controller", "apf", "--out", str(tmp_path), "--json", str(out)],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    m = json.loads(out.read_text())
    assert METRIC_KEYS <= set(m) and m["controller"] == "apf" and m["plant"] == "kinematic"
    assert "record:" in res.stdout


def test_on_step_tape_replays_the_same_physics_steps():
    """What `bench episode` times as "raw": the episode's start state and per-step ctrl, replayed with
    bare mj_step, land on the episode's final state exactly (length plant)."""
    import mujoco

    from mjsoft import suite

    task = tasks.load_task("plane").with_plant("length")
    env = suite.make_environment(task, random=0, time_limit=0.5)
    tape = {"ctrl": []}

    def on_step(ph):
        if "start" not in tape:
            tape["start"] = mujoco.MjData(ph.model.ptr)
            mujoco.mj_copyData(tape["start"], ph.model.ptr, ph.data.ptr)
        else:
            tape["ctrl"].append(ph.data.ctrl.copy())

    m, _ = run_episode(task, "mfi", env=env, out_dir=None, log_steps=False, on_step=on_step)
    assert len(tape["ctrl"]) == m["steps"] == 50
    d = tape["start"]
    for ctrl in tape["ctrl"]:
        d.ctrl[:] = ctrl
        mujoco.mj_step(env.physics.model.ptr, d, env._n_sub_steps)
    np.testing.assert_array_equal(d.qpos, env.physics.data.qpos)
    assert d.time == env.physics.data.time
