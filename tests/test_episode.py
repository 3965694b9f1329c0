"""Closed-loop episodes end to end: one short episode per paper scene, metrics, observers, records, CLI."""

import json
import subprocess
import sys

import numpy as np
import pytest

from mjsoft import MjsoftError, record, steplog, tasks
from mjsoft.episode import CONTROLLERS, compare, format_table, model_xml, run_episode, summary_line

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
    assert np.all(q >= task.arm.q_min - 1e-8) and np.all(q <= task.arm.q_max + 1e-8)  # float32 log
    assert np.all(np.isfinite(log["qpos"]))
    assert m["path_length_m"] > 0
    assert json.loads((path / "metrics.json").read_text())["status"] == m["status"]
    assert tasks.load_task(path / "task.toml").goal == tuple(log["goal"])
    # The last row of the per-step status says how the episode ended.
    assert steplog.STATUS_NAMES[int(log["status"][-1])] == m["status"]


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_episode_reuses_env_and_is_deterministic(controller):
    from mjsoft import suite

    task = _short("plane", 1.0)
    env = suite.make_environment(task, random=0)
    a, _ = run_episode(task, controller, seed=5, env=env, out_dir=None)
    b, _ = run_episode(task, controller, seed=5, env=env, out_dir=None)
    a.pop("controller_us_per_step"), b.pop("controller_us_per_step")
    assert a == b


def test_compare_table_seed_range_and_record_names(tmp_path):
    task = _short("plane", 0.5)
    summary, folder = compare(task, 2, first_seed=7, out_dir=tmp_path, progress=False)
    assert set(summary["table"]) == set(CONTROLLERS)
    assert summary["table"]["mfi"]["runs"] == 2
    assert [m["seed"] for m in summary["runs"]["apf"]] == [7, 8]
    text = format_table(summary)
    assert "MFI" in text and "APF" in text and "7..8" in text
    assert (folder / "compare.json").is_file()
    assert summary_line(summary["runs"]["mfi"][0]).startswith("plane MFI")
    # Default levels: the first seed's records are full (plot, video), the others summaries.
    names = sorted(p.name for p in folder.iterdir() if p.is_dir())
    assert names == ["plane-apf-length-s0007", "plane-apf-length-s0008", "plane-mfi-length-s0007",
                     "plane-mfi-length-s0008"]
    assert (folder / "plane-mfi-length-s0007" / "log.npz").is_file()
    assert (folder / "plane-mfi-length-s0007" / "model.xml").is_file()
    assert not (folder / "plane-mfi-length-s0008" / "log.npz").exists()
    summary_rec = record.load_record(folder / "plane-mfi-length-s0008", steps=False)
    assert summary_rec.n_steps == 0 and summary_rec.metrics == summary["runs"]["mfi"][1]


def test_a_seed_gives_the_same_metrics_in_a_range_as_alone(tmp_path):
    task = _short("plane", 0.5).with_plant("kinematic")
    ranged, _ = compare(task, 2, first_seed=3, out_dir=tmp_path, progress=False, log="none")
    alone, path = run_episode(task, "apf", seed=4, out_dir=tmp_path, log="none")
    assert path is None and list(tmp_path.iterdir()) == []   # --log none writes nothing
    for m in (alone, ranged["runs"]["apf"][1]):
        m.pop("controller_us_per_step")
    assert alone == ranged["runs"]["apf"][1]


def test_record_keeps_the_model_it_ran_on(tmp_path):
    """model.xml alone gives the logged tip: the record renders without its task (seeded obstacles moved)."""
    import mujoco

    task = _short("plane", 0.3)
    m, path = run_episode(task, "mfi", seed=2, out_dir=tmp_path, name="rec")
    rec = record.load_record(path)
    model = mujoco.MjModel.from_xml_path(str(rec.model_file))
    data = mujoco.MjData(model)
    for i in (0, rec.n_steps - 1):
        data.qpos[:] = rec.log["qpos"][i]
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(data.site("tip").xpos, rec.log["tip_measured"][i], atol=1e-6)
    sampled = tasks.load_task(rec.task_file)
    for k, ob in enumerate(sampled.obstacles):
        np.testing.assert_allclose(model.geom(f"obstacle{k}").pos, ob.position, atol=1e-6)  # MJCF: 6 digits
    assert rec.log["qpos"].dtype == np.float32 and rec.log["time"].dtype == np.float64
    assert model_xml(sampled, _physics(sampled)) == rec.model_file.read_text()
    assert (path.stat().st_mode & 0o077) != 0  # a normal folder, not 0700


def _physics(task):
    from mjsoft import suite

    return suite.make_environment(task, random=0).physics


@pytest.mark.parametrize("argv,key", [
    (["--seed", "-1"], "--seed"), (["--seed", "x"], "--seed"),
    (["--video", "v.mp4", "--fps", "0"], "--fps"), (["--video", "v.mp4", "--size", "0x0"], "size"),
    (["--video", "v.mp4", "--camera", "nope"], "--camera"), (["--video", "v.avi"], "--video"),
])
def test_cli_run_bad_arguments_stop_before_the_run(tmp_path, argv, key):
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "mjsoft", "run", "plane", "--out", str(out), *argv],
                         capture_output=True, text=True, cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr and key in res.stderr and res.stderr.strip().count("\n") == 0
    assert not out.exists()  # nothing simulated, no record


def test_cli_compare_needs_a_seed():
    res = subprocess.run([sys.executable, "-m", "mjsoft", "compare", "plane", "--seeds", "0"],
                         capture_output=True, text=True)
    assert res.returncode == 2 and "--seeds" in res.stderr and "Traceback" not in res.stderr
    with pytest.raises(MjsoftError, match="seeds"):
        compare(tasks.load_task("plane"), 0, out_dir=None)


def test_cli_run_json(tmp_path):
    out = tmp_path / "new" / "folder" / "m.json"   # made as --video's folder is
    task_file = tmp_path / "short.toml"
    task_file.write_text(_short("plane", 0.5).to_toml())
    res = subprocess.run([sys.executable, "-m", "mjsoft", "run", str(task_file), "--plant", "kinematic",
                          "--controller", "apf", "--out", str(tmp_path), "--json", str(out)],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    m = json.loads(out.read_text())
    assert METRIC_KEYS <= set(m) and m["controller"] == "apf" and m["plant"] == "kinematic"
    assert "record:" in res.stdout


def test_tape_observer_replays_the_same_physics_steps():
    """What `bench episode` times as "raw": the episode's start state and per-step ctrl, replayed with
    bare mj_step, land on the episode's final state exactly (length plant)."""
    from mjsoft import suite
    from mjsoft.cli.bench import Tape

    task = tasks.load_task("plane").with_plant("length")
    env = suite.make_environment(task, random=0, time_limit=0.5)
    tape = Tape()
    m, _ = run_episode(task, "mfi", env=env, out_dir=None, observers=[tape])
    assert len(tape.ctrl) == m["steps"] == 50
    tape.replay(env.physics.model.ptr, env._n_sub_steps)
    np.testing.assert_array_equal(tape.start.qpos, env.physics.data.qpos)
    assert tape.start.time == env.physics.data.time


def test_cli_log_levels_and_video_needs_a_log(tmp_path):
    task_file = tmp_path / "short.toml"
    task_file.write_text(_short("plane", 0.3).to_toml())
    base = [sys.executable, "-m", "mjsoft", "run", str(task_file), "--plant", "kinematic"]
    res = subprocess.run([*base, "--out", str(tmp_path / "s"), "--log", "summary"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    (rec,) = (tmp_path / "s").iterdir()
    assert rec.name.startswith("plane-mfi-kinematic-s0000-")
    assert sorted(p.name for p in rec.iterdir()) == ["metrics.json", "params.json", "task.toml", "versions.json"]
    res = subprocess.run([*base, "--out", str(tmp_path / "n"), "--log", "none", "--json", str(tmp_path / "m.json")],
                         capture_output=True, text=True)
    assert res.returncode == 0 and not (tmp_path / "n").exists() and (tmp_path / "m.json").is_file()
    res = subprocess.run([*base, "--out", str(tmp_path / "v"), "--log", "summary", "--video", str(tmp_path / "v.mp4")],
                         capture_output=True, text=True)
    assert res.returncode == 2 and "--log summary" in res.stderr and not (tmp_path / "v").exists()


def test_a_closed_stdout_ends_quietly():
    """`mjsoft ... | head`: the reader goes away; no BrokenPipeError traceback."""
    proc = subprocess.Popen([sys.executable, "-m", "mjsoft", "--help"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()   # before the help is written
    err = proc.stderr.read().decode()
    assert proc.wait() in (0, 141) and "Traceback" not in err and "BrokenPipe" not in err
