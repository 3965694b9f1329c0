"""``mjsoft drive`` end to end on the in-process fake board, and ``load_commands``."""

import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from mjsoft import cli
from mjsoft.backends import protocol as P
from mjsoft.backends.pneumatic import PneumaticBackend
from mjsoft.backends.replay import load_commands, read_journal
from mjsoft.errors import MjsoftError
from mjsoft.pressure_map import get_map


def _wild_commands(arm, T=40):
    t = np.linspace(0, 1, T)[:, None]
    q = np.tile(arm.q_max * 2.0 * t, 1)              # ramps past l_max: clipped, then saturated
    q[:, 3] = -1.0                                   # far below l_min
    return q


def _drive(tmp_path, *extra):
    out = tmp_path / "rec"
    rc = cli.main(["drive", "--dry-run", "--out", str(out), "--dt", "0.02", "--quiet", *extra])
    return rc, out


def _check_record(out, arm):
    with np.load(out / "log.npz") as log:
        pg, pm, q = log["p_guarded"], log["p_measured"], log["q_command"]
    metrics = json.loads((out / "metrics.json").read_text())
    frames = read_journal(out / "frames.jsonl")
    assert metrics["vent_acknowledged"] is True
    assert pg.shape == q.shape and pg.shape[1] == arm.n_chambers
    assert np.all(pg >= 0) and np.all(pg <= arm.pressure_max)
    steps = np.abs(np.diff(np.vstack([np.zeros((1, pg.shape[1])), pg]), axis=0))
    assert np.all(steps <= metrics["max_step"])
    assert metrics["p_guarded_max"] <= metrics["p_max"] == arm.pressure_max
    sent = [P.parse(f["sent"]) for f in frames if f.get("kind") == "set"]
    assert all(max(int(a) for a in s.args) <= arm.pressure_max for s in sent)
    return metrics, frames, pm


def test_drive_dry_run_replay_of_an_npy(tmp_path, arm):
    src = tmp_path / "q.npy"
    np.save(src, _wild_commands(arm))
    rc, out = _drive(tmp_path, "--replay", str(src), "--slew-rate", "1.5e5")    # 3 kPa a frame
    assert rc == 0
    metrics, frames, pm = _check_record(out, arm)
    assert metrics["status"] == "done" and metrics["n_frames"] == 40
    assert metrics["frames_length_clipped"] > 0 and metrics["frames_slew"] > 0
    assert np.nanmax(pm) > 0
    vents = [f for f in frames if f.get("kind") == "vent"]
    assert vents[-1]["reply"].startswith("ACK") and [f["rx"] for f in frames if "rx" in f][-1] == vents[-1]["reply"]


def test_drive_replays_its_own_record_and_a_csv(tmp_path, arm, capsys):
    src = tmp_path / "q.csv"
    np.savetxt(src, _wild_commands(arm, 20), delimiter=",", header="l11,l12,l13,l21,l22,l23")
    rc, first = _drive(tmp_path, "--replay", str(src))
    assert rc == 0
    rc = cli.main(["drive", "--dry-run", "--replay", str(first), "--out", str(tmp_path / "again"), "--quiet"])
    assert rc == 0
    metrics, _, _ = _check_record(tmp_path / "again", arm)
    assert metrics["n_frames"] == 20 and metrics["dt"] == 0.02        # dt taken from the record


def test_drive_fault_is_one_line_and_the_record_says_so(tmp_path, arm, capsys):
    src = tmp_path / "q.npy"
    np.save(src, np.tile(arm.l_mid, (30, 1)))
    rc, out = _drive(tmp_path, "--replay", str(src), "--fault", "reboot=10")
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "rebooted mid-run" in err[-1] and "Traceback" not in "".join(err)
    metrics, _, _ = _check_record(out, arm)
    assert metrics["status"] == "fault" and metrics["n_frames"] == 10


def test_drive_refuses_a_real_port_without_confirmation(tmp_path, board, arm, capsys, monkeypatch):
    monkeypatch.setattr("sys.stdin.isatty", lambda: False, raising=False)
    src = tmp_path / "q.npy"
    np.save(src, np.tile(arm.l_mid, (5, 1)))
    rc = cli.main(["drive", "--port", board.port, "--replay", str(src), "--out", str(tmp_path / "r")])
    assert rc == 2 and "without confirmation" in capsys.readouterr().err
    assert not board.received(P.ARM) and not board.received(P.SET)
    rc = cli.main(["drive", "--port", board.port, "--replay", str(src), "--out", str(tmp_path / "r2"),
                   "--yes", "--dt", "0.02", "--quiet"])
    assert rc == 0 and len(board.received(P.SET)) == 5 and board.state == "VENTED"


@pytest.mark.parametrize("content, words", [
    (np.zeros((5, 4)), r"shape \(T, 6\)"),
    (np.full((5, 6), np.nan), "row 0 has non-finite"),
    (np.zeros((5, 6), dtype=complex), "real numbers"),
])
def test_bad_replay_files_are_user_errors(tmp_path, arm, content, words):
    src = tmp_path / "bad.npy"
    np.save(src, content)
    with pytest.raises(MjsoftError, match=words):
        load_commands(src, arm.n_chambers)


def test_missing_replay_and_bad_arguments(tmp_path, capsys):
    assert cli.main(["drive", "--dry-run", "--replay", str(tmp_path / "nope")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert cli.main(["drive", "--replay", str(tmp_path / "nope")]) == 2
    assert "--port" in capsys.readouterr().err


def test_drive_with_the_calibrated_map(tmp_path, arm):
    src = tmp_path / "q.npy"
    np.save(src, np.tile(arm.q_max, (10, 1)))
    np.save(src, np.tile(arm.q_max, (20, 1)))            # 20 frames of 100 kPa: the ramp ends on the target
    rc, out = _drive(tmp_path, "--replay", str(src), "--map", "calibrated", "--slew-rate", "5e6")
    assert rc == 0
    with np.load(out / "log.npz") as log:
        np.testing.assert_allclose(log["p_guarded"][-1], np.rint(get_map(arm, "calibrated").pressure(arm.q_max)))


def test_drive_task_runs_the_policy_on_the_fake_board(tmp_path):
    tasks = pytest.importorskip("mjsoft.tasks")
    if "plane" not in tasks.available_tasks():
        pytest.skip("no shipped 'plane' task")
    rc, out = _drive(tmp_path, "--task", "plane", "--steps", "30")
    assert rc == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "done" and metrics["n_frames"] == 30 and metrics["source"] == "task plane"
    assert 0 < metrics["p_guarded_max"] <= metrics["p_max"]


def _spawn(args, **kw):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    return subprocess.Popen([sys.executable, "-m", "mjsoft.cli", *args], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)


def test_drive_vents_and_keeps_the_record_on_sigterm(tmp_path, arm):
    src = tmp_path / "q.npy"
    np.save(src, np.tile(arm.l_mid, (2000, 1)))          # 20 s at 100 Hz: far longer than the test
    out = tmp_path / "rec"
    child = _spawn(["drive", "--dry-run", "--replay", str(src), "--out", str(out), "--dt", "0.01"])
    try:
        line = child.stderr.readline()               # "frame 50: p = ..." once it is driving
        assert line.startswith("frame 50:"), line + child.stderr.read()
        child.send_signal(signal.SIGTERM)
        rc = child.wait(timeout=10)
        err = child.stderr.read()
    finally:
        if child.poll() is None:
            child.kill()
    assert rc == 128 + signal.SIGTERM
    metrics = json.loads((out / "metrics.json").read_text())
    vents = [f for f in read_journal(out / "frames.jsonl") if f.get("kind") == "vent"]
    assert metrics["status"] == "interrupted" and metrics["signal"] == "SIGTERM" and 0 < metrics["n_frames"] < 2000
    assert metrics["vent_acknowledged"] is True and P.parse_ack(P.parse(vents[-1]["reply"])).state == "VENTED"
    assert "stopped by SIGTERM" in err and "VENT acknowledged" in err


@pytest.mark.parametrize("where", [["--pty"], ["--tcp", "127.0.0.1:0"]])
def test_fake_device_command(where, arm):
    child = _spawn(["fake-device", *where, "--fault", "drop-ack=5"])
    try:
        port = child.stdout.readline().strip()
        assert port.startswith("/dev/") or port.startswith("socket://127.0.0.1:"), child.stderr.read()
        with PneumaticBackend(arm, port, ack_timeout=0.08, boot_timeout=2.0) as rig:
            reports = [rig.command(arm.l_mid) for _ in range(12)]
        assert any(r.missed for r in reports) and reports[-1].state == "ARMED"
        child.send_signal(signal.SIGINT)
        assert child.wait(timeout=5) == 0
    finally:
        if child.poll() is None:
            child.kill()


def test_fake_device_rejects_unknown_faults(capsys):
    assert cli.main(["fake-device", "--fault", "gremlins"]) == 2
    assert "unknown fault 'gremlins'" in capsys.readouterr().err


def test_load_commands_from_a_run_record(tmp_path, arm):
    rec = tmp_path / "run"
    rec.mkdir()
    q = np.tile(arm.l_mid, (7, 1))
    np.savez(rec / "log.npz", q_command=q, time=np.arange(7) * 0.01)
    (rec / "metrics.json").write_text(json.dumps({"status": "reached"}))
    got, meta = load_commands(rec, arm.n_chambers)
    np.testing.assert_array_equal(got, q)
    assert meta["dt"] == pytest.approx(0.01) and meta["status"] == "reached"


@pytest.mark.parametrize("text, words", [
    ("", "no rows"),
    ("l11,l12,l13,l21,l22,l23\n", "no rows"),
    ("0,0,0,0,0,0\n0,0,0\n", "line 2 has 3 values, expected 6"),
    ("a,b,c,d,e,f\n0,0,0,0,0,0\nx,0,0,0,0,0\n", "line 3 is not 6 comma-separated numbers"),
    ("0;0;0;0;0;0\n0;0;0;0;0;0\n", "line 2 is not"),
])
def test_bad_csv_replays_name_the_line(tmp_path, arm, text, words):
    src = tmp_path / "q.csv"
    src.write_text(text)
    with pytest.raises(MjsoftError, match=words):
        load_commands(src, arm.n_chambers)


@pytest.mark.parametrize("argv, words", [
    (["--ack-timeout", "nan"], "--ack-timeout"),      # a NaN deadline never expires
    (["--ack-timeout", "0"], "--ack-timeout"),
    (["--ack-timeout", "1"], "--ack-timeout"),
    (["--ack-timeout", "0.25"], "every 0.1 s"),       # the wait itself must keep the 100 ms promise
    (["--slew-rate", "1e12"], "--slew-rate"),         # 0 -> 293 kPa in one frame
    (["--dt", "5"], "--dt"),                          # one frame would be a 5 s pressure step
    (["--steps", "0"], "--steps"),
    (["--slew-rate", "-1"], "--slew-rate"),
])
def test_drive_arguments_are_checked_before_connecting(tmp_path, arm, capsys, argv, words):
    src = tmp_path / "q.npy"
    np.save(src, np.tile(arm.l_mid, (5, 1)))
    out = tmp_path / "rec"
    try:
        rc = cli.main(["drive", "--dry-run", "--replay", str(src), "--out", str(out), "--quiet", *argv])
    except SystemExit as stop:           # argparse's own type errors
        rc = stop.code
    err = capsys.readouterr().err.strip()
    assert rc == 2 and words in err and len(err.splitlines()) == 1
    assert not out.exists()              # nothing connected, nothing recorded


def test_drive_never_overwrites_a_folder(tmp_path, arm, capsys):
    src = tmp_path / "q.npy"
    np.save(src, np.tile(arm.l_mid, (5, 1)))
    rc, out = _drive(tmp_path, "--replay", str(src))
    assert rc == 0
    before = (out / "log.npz").read_bytes()
    rc, _ = _drive(tmp_path, "--replay", str(src))
    assert rc == 2 and "new or empty folder" in capsys.readouterr().err
    assert (out / "log.npz").read_bytes() == before
    (tmp_path / "afile").write_text("x")
    assert cli.main(["drive", "--dry-run", "--replay", str(src), "--out", str(tmp_path / "afile")]) == 2


def test_a_port_that_does_not_open_leaves_no_record(tmp_path, arm, capsys):
    src = tmp_path / "q.npy"
    np.save(src, np.tile(arm.l_mid, (5, 1)))
    out = tmp_path / "rec"
    rc = cli.main(["drive", "--port", str(tmp_path / "no-such-tty"), "--yes", "--replay", str(src), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and not out.exists()


def test_a_coarse_record_is_resampled_not_jumped(tmp_path, arm):
    """A 1 s record from l_min to l_max replays over the same time in small steps, not in one frame."""
    src = tmp_path / "coarse.npz"
    q = np.vstack([arm.q_min, arm.q_max, arm.q_max])
    np.savez(src, q_command=q, time=np.arange(3) * 1.0)
    out = tmp_path / "rec"
    assert cli.main(["drive", "--dry-run", "--replay", str(src), "--out", str(out), "--quiet"]) == 0
    metrics, _, _ = _check_record(out, arm)
    assert metrics["dt"] == pytest.approx(0.02) and metrics["n_frames"] == 101     # 2 s at 0.02 s
    assert metrics["step_max"] < 0.05 * arm.pressure_max


@pytest.mark.parametrize("argv", [["--channels", "-1"], ["--p-max", "nan"], ["--p-max", "inf"], ["--tau", "0"],
                                  ["--tcp", "127.0.0.1:99999"]])
def test_fake_device_bad_arguments(capsys, argv):
    try:
        rc = cli.main(["fake-device", *argv])
    except SystemExit as stop:
        rc = stop.code
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err


def test_a_rig_record_is_a_run_record(tmp_path, arm, capsys):
    """One record format: a drive record loads with load_record, with the simulation's per-step fields."""
    from mjsoft.kinematics import point_transform
    from mjsoft.record import load_record
    from mjsoft.steplog import LOG_FIELDS
    src = tmp_path / "q.npy"
    q = _wild_commands(arm, 25) * 0.3
    np.save(src, q)
    rc, out = _drive(tmp_path, "--replay", str(src))
    assert rc == 0
    rec = load_record(out)
    assert rec.rig and not rec.partial and rec.metrics["status"] == "done" and rec.n_steps == 25
    assert set(LOG_FIELDS) <= set(rec.log) and {"p_guarded", "p_measured", "seq"} <= set(rec.log)
    np.testing.assert_allclose(rec.log["q_command"], q, atol=1e-6)
    k = 10
    tip = point_transform(arm, rec.log["q_command"][k].astype(float), arm.n_segments, 1.0)[:3, 3]
    np.testing.assert_allclose(rec.log["tip_command"][k], tip, atol=1e-6)
    assert np.isnan(rec.log["tip_measured"]).all() and rec.log["qpos"].shape == (25, 0)
    assert np.isnan(rec.log["goal"]).all() and "no task was driven" in rec.task_toml
    dq = np.diff(rec.log["q_command"], axis=0) / np.diff(rec.log["time"])[:, None]
    np.testing.assert_allclose(rec.log["action"][1:], dq, rtol=1e-4, atol=1e-6)
    capsys.readouterr()
    assert cli.main(["render", str(out), "--still", str(tmp_path / "a.png")]) == 2
    err = capsys.readouterr().err
    assert "no simulated state" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_task_drive_record_keeps_the_task(tmp_path):
    """The record holds the episode's drawn task (its randomized scene) and its goal."""
    import tomllib
    tasks = pytest.importorskip("mjsoft.tasks")
    from mjsoft.record import load_record
    rc, out = _drive(tmp_path, "--task", "plane", "--steps", "12")
    assert rc == 0
    rec = load_record(out)
    drawn, task = tasks.task_from_dict(tomllib.loads(rec.task_toml)), tasks.load_task("plane")
    assert drawn.name == task.name and not any(drawn.randomize_obstacle_position) and rec.n_steps == 12
    assert len(drawn.obstacles) == len(task.obstacles)
    np.testing.assert_allclose(rec.log["goal"], drawn.goal)


def test_a_killed_rig_record_loads_as_partial(tmp_path, arm):
    from mjsoft.backends.replay import RigRecord
    from mjsoft.record import load_record
    RigRecord(tmp_path / "r", {"source": "test"}, arm)      # killed here: nothing more is written
    rec = load_record(tmp_path / "r", steps=False)
    assert rec.partial and rec.rig and rec.n_steps == 0
