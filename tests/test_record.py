"""Run records: StepLog, atomic RecordWriter (complete and interrupted runs), load_record validation."""

import json

import numpy as np
import pytest

from mjsoft import record
from mjsoft.errors import MjsoftError
from mjsoft.record import REQUIRED_FILES, RecordWriter, default_name, load_record, remove_stale_temporaries, versions
from mjsoft.steplog import LOG_FIELDS, StepLog

N, S, NQ = 6, 3, 4


def step(k: int) -> dict:
    """One control step with the agreed field names and shapes (n = 6, 1 + M = 3, nq = 4)."""
    t = 0.01 * k
    tip = np.array([0.1 * np.sin(t), 0.0, 0.3])
    return dict(time=t, q_command=np.full(N, t), q_measured=np.full(N, t), tip_command=tip,
                tip_measured=tip, sensed_points=np.zeros((S, 3)), sensed_valid=[k % 2 == 0, False, True],
                action=np.zeros(N), status=0, qpos=np.full(NQ, t))


def write(out, name="run", steps=5, metrics=None):
    with RecordWriter(out, name) as rec:
        rec.write_task("name = 'demo'\n")
        rec.write_params({"policy": "mfi", "seed": np.int64(3), "gain": np.float32(0.5)})
        rec.log.set_static(goal=[0.1, 0.0, 0.3])
        for k in range(steps):
            rec.log.append(**step(k))
        rec.write_metrics(metrics or {"status": "reached", "time_to_goal": 0.04})
    return rec


def no_temporaries(folder):
    return [p.name for p in folder.iterdir() if p.name.startswith(".")] == []


def test_steplog_stacks_rows_with_dtypes():
    log = StepLog()
    for k in range(4):
        log.append(**step(k))
    log.set_static(goal=(1, 2, 3))
    a = log.arrays()
    assert len(log) == 4
    assert a["q_command"].shape == (4, N) and a["sensed_points"].shape == (4, S, 3)
    assert a["status"].dtype == np.int8 and a["sensed_valid"].dtype == np.bool_
    assert a["goal"].dtype == np.float64 and a["goal"].shape == (3,)
    assert a["qpos"].dtype == np.float32 and a["time"].dtype == np.float64
    log.reset()
    assert len(log) == 0 and log.arrays() == {}


def test_steplog_copies_and_rejects_changed_shapes_or_fields():
    log = StepLog()
    row = step(0)
    log.append(**row)
    row["qpos"][:] = 99.0  # the runner reuses its buffers: the log must have copied
    assert log.arrays()["qpos"][0, 0] == 0.0
    with pytest.raises(ValueError, match="qpos"):
        log.append(**dict(step(1), qpos=np.zeros(NQ + 1)))
    with pytest.raises(ValueError, match="missing"):
        log.append(**{k: v for k, v in step(1).items() if k != "action"})
    assert len(log) == 1


def test_complete_record_round_trip(tmp_path):
    rec = write(tmp_path)
    assert rec.path == tmp_path / "run" and not rec.partial
    assert sorted(p.name for p in rec.path.iterdir()) == sorted(REQUIRED_FILES)
    assert no_temporaries(tmp_path) and no_temporaries(rec.path)
    r = load_record(rec.path)
    assert not r.partial and r.n_steps == 5
    assert r.metrics == {"status": "reached", "time_to_goal": 0.04}
    assert r.params == {"policy": "mfi", "seed": 3, "gain": 0.5}
    assert r.task_toml == "name = 'demo'\n"
    assert set(LOG_FIELDS) <= set(r.log) and "goal" in r.log
    np.testing.assert_allclose(r.log["time"], 0.01 * np.arange(5))
    assert r.versions["mujoco"] and r.versions["mjsoft"]


def test_taken_name_gets_a_number(tmp_path):
    assert write(tmp_path).path.name == "run"
    assert write(tmp_path).path.name == "run-2"
    assert write(tmp_path).path.name == "run-3"


def test_versions_and_default_name():
    v = versions()
    assert {"mjsoft", "mujoco", "numpy", "python"} <= set(v)
    name = default_name("planar wall", "mfi")
    assert name.startswith("planar-wall-mfi-2") and "/" not in name
    assert default_name("plane", "mfi", "length", "s0007", stamp=False) == "plane-mfi-length-s0007"


@pytest.mark.parametrize("exc", [RuntimeError("solver blew up"), KeyboardInterrupt()])
def test_interrupted_run_leaves_a_loadable_partial_record(tmp_path, exc):
    with pytest.raises(type(exc)):
        with RecordWriter(tmp_path, "run") as rec:
            rec.write_task("name = 'demo'\n")
            rec.write_params({"policy": "apf"})
            rec.log.set_static(goal=[0.1, 0.0, 0.3])
            for k in range(7):
                rec.log.append(**step(k))
            raise exc
    assert rec.partial and rec.path == tmp_path / "run.partial"
    assert no_temporaries(tmp_path) and no_temporaries(rec.path)
    r = load_record(rec.path)
    assert r.partial and r.n_steps == 7
    assert r.metrics["status"] == "interrupted" and r.metrics["steps"] == 7
    assert type(exc).__name__ in r.metrics["reason"]


def test_interrupt_before_any_step_still_loads(tmp_path):
    with pytest.raises(ValueError):
        with RecordWriter(tmp_path, "early") as rec:
            raise ValueError("bad task")
    r = load_record(rec.path)
    assert r.partial and r.n_steps == 0 and r.params == {}
    assert no_temporaries(tmp_path)


def test_metrics_written_before_an_interrupt_are_kept(tmp_path):
    with pytest.raises(RuntimeError):
        with RecordWriter(tmp_path, "late") as rec:
            rec.log.append(**step(0))
            rec.log.set_static(goal=[0, 0, 0])
            rec.write_metrics({"status": "reached"})
            raise RuntimeError("failed writing media")
    r = load_record(rec.path)
    assert r.metrics["status"] == "interrupted"
    assert r.metrics["metrics_before_interrupt"] == {"status": "reached"}


def test_invalid_log_fails_at_the_end_of_the_run_not_at_load(tmp_path):
    with pytest.raises(MjsoftError, match="goal"):
        with RecordWriter(tmp_path, "nogoal") as rec:
            rec.log.append(**step(0))  # goal never set
    assert (tmp_path / "nogoal.partial").is_dir() and no_temporaries(tmp_path)


def test_stale_temporaries_are_hidden_and_removable(tmp_path):
    import os
    import subprocess
    import sys

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    dead_pid = int(dead.stdout)
    host = record._host()
    (tmp_path / f".run.tmp-{host}-{dead_pid}-abc").mkdir()
    (tmp_path / f".live.tmp-{host}-{os.getpid()}-xyz").mkdir()      # a writer that still runs: kept
    (tmp_path / f".other.tmp-{host}x-{dead_pid}-abc").mkdir()       # another host's (a shared folder): kept
    assert [p.name for p in remove_stale_temporaries(tmp_path)] == [f".run.tmp-{host}-{dead_pid}-abc"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [f".live.tmp-{host}-{os.getpid()}-xyz",
                                                           f".other.tmp-{host}x-{dead_pid}-abc"]


def test_a_new_record_sweeps_leftovers_of_killed_runs(tmp_path):
    """SIGKILL mid-run leaves the hidden working folder; the next record in that folder removes it."""
    import signal
    import subprocess
    import sys

    code = ("import sys, time; from mjsoft.record import RecordWriter\n"
            "w = RecordWriter(sys.argv[1], 'killed').__enter__(); print(w.path, flush=True); time.sleep(60)")
    proc = subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    left = proc.stdout.readline().strip()
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert left and (tmp_path / left.split("/")[-1]).is_dir()
    write(tmp_path, "next")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["next"]


@pytest.mark.parametrize("name", REQUIRED_FILES)
def test_missing_file_names_it(tmp_path, name):
    rec = write(tmp_path)
    (rec.path / name).unlink()
    with pytest.raises(MjsoftError, match=name) as err:
        load_record(rec.path)
    assert err.value.file.endswith(name)


@pytest.mark.parametrize("name", ["params.json", "versions.json", "metrics.json", "log.npz"])
def test_corrupt_file_names_it(tmp_path, name):
    rec = write(tmp_path)
    path = rec.path / name
    path.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])  # truncated, as by a crash
    with pytest.raises(MjsoftError, match="corrupt") as err:
        load_record(rec.path)
    assert err.value.file.endswith(name)


def test_log_shape_errors_name_the_array(tmp_path):
    rec = write(tmp_path)
    with np.load(rec.path / "log.npz") as npz:
        arrays = dict(npz)
    arrays["qpos"] = arrays["qpos"][:-1]
    np.savez(rec.path / "log.npz", **arrays)
    with pytest.raises(MjsoftError, match="qpos") as err:
        load_record(rec.path)
    assert err.value.key == "qpos"
    del arrays["qpos"]
    np.savez(rec.path / "log.npz", **arrays)
    with pytest.raises(MjsoftError, match="lacks"):
        load_record(rec.path)


def test_metrics_need_a_status_and_folder_must_exist(tmp_path):
    rec = write(tmp_path)
    (rec.path / "metrics.json").write_text(json.dumps({"steps": 5}))
    with pytest.raises(MjsoftError, match="status"):
        load_record(rec.path)
    with pytest.raises(MjsoftError, match="no such directory"):
        load_record(tmp_path / "nope")


def test_writer_must_be_open(tmp_path):
    w = RecordWriter(tmp_path, "x")
    with pytest.raises(RuntimeError):
        w.write_params({})
    with pytest.raises(MjsoftError):
        RecordWriter(tmp_path, "../escape")


def test_summary_record_has_no_log_and_loads_without_one(tmp_path):
    with RecordWriter(tmp_path, "summary", steps=False) as rec:
        rec.write_task("name = 'demo'\n")
        rec.write_params({})
        rec.write_metrics({"status": "timeout"})
    assert not (rec.path / "log.npz").exists()
    with pytest.raises(MjsoftError, match="log.npz"):
        load_record(rec.path)
    r = load_record(rec.path, steps=False)
    assert r.n_steps == 0 and r.metrics["status"] == "timeout" and r.model_file is None


def test_model_file_is_kept(tmp_path):
    with RecordWriter(tmp_path, "m") as rec:
        rec.write_task("name = 'demo'\n")
        rec.log.set_static(goal=[0, 0, 0])
        rec.log.append(**step(0))
        rec.write_model("<mujoco/>")
    r = load_record(rec.path)
    assert r.model_file.read_text() == "<mujoco/>"
