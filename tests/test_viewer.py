"""The interactive viewer under a virtual display (Xvfb): a live policy, a record replayed, ``mjsoft view``.

Each run is a subprocess with ``DISPLAY`` on a fresh Xvfb server and ``MUJOCO_GL=glfw``, as on a
desktop; the tests skip where Xvfb is not installed.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from mjsoft import episode, suite, tasks
from mjsoft.cli import view as view_cli
from mjsoft.errors import MjsoftError

needs_xvfb = pytest.mark.skipif(shutil.which("Xvfb") is None, reason="Xvfb is not installed (apt-get install xvfb)")


@pytest.fixture(scope="module")
def display():
    """A private Xvfb server; yields its DISPLAY."""
    read, write = os.pipe()
    server = subprocess.Popen(["Xvfb", "-displayfd", str(write), "-screen", "0", "1024x768x24", "-nolisten", "tcp"],
                              pass_fds=(write,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(write)
    with os.fdopen(read) as f:
        number = f.readline().strip()   # Xvfb writes its display number once it accepts clients
    if not number:
        server.kill()
        pytest.skip("Xvfb did not start")
    yield f":{number}"
    server.terminate()
    server.wait(timeout=10)


def _run(code: str, display: str) -> tuple[subprocess.CompletedProcess, float]:
    env = {k: v for k, v in os.environ.items() if k != "WAYLAND_DISPLAY"}
    env.update(DISPLAY=display, MUJOCO_GL="glfw")
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    return proc, time.perf_counter() - t0


@needs_xvfb
def test_view_task_runs_the_policy_at_real_time(display):
    code = ("import json, time; from mjsoft.viewer import view_task\n"
            "t0 = time.perf_counter()\n"
            "out = view_task('plane', 'apf', 'kinematic', 1, duration=0.4)\n"
            "print(json.dumps(dict(out, wall_s=time.perf_counter() - t0)))")
    proc, _ = _run(code, display)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["steps"] == 40 and out["sim_time_s"] == pytest.approx(0.4)
    assert out["status"] == "ok" and out["goal_distance_m"] > 0
    assert out["wall_s"] >= 0.4   # paced to the simulated time, not as fast as it can step


@needs_xvfb
def test_view_record_replays_the_logged_rows(display, tmp_path):
    task = tasks.load_task("plane").with_plant("kinematic")
    env = suite.make_environment(task, random=0, time_limit=0.5)
    metrics, path = episode.run_episode(task, "mfi", seed=0, out_dir=tmp_path, env=env)
    # The same run as if it had diverged at row 10: replayed up to its last finite state.
    broken = tmp_path / "broken"
    shutil.copytree(path, broken)
    with np.load(path / "log.npz") as npz:
        log = dict(npz)
    log["qpos"][10:] = np.nan
    np.savez(broken / "log.npz", **log)
    code = ("import json; from mjsoft.viewer import view_record\n"
            f"print(json.dumps(view_record({str(path)!r}, max_steps=20, speed=4.0)))\n"
            f"print(json.dumps(view_record({str(broken)!r}, max_steps=20, speed=4.0)))")
    proc, _ = _run(code, display)
    assert proc.returncode == 0, proc.stderr[-3000:]
    whole, cut = (json.loads(line) for line in proc.stdout.strip().splitlines()[-2:])
    assert whole["rows"] == 21 and whole["sim_time_s"] == pytest.approx(0.2)
    assert whole["status"] == metrics["status"]
    assert cut["rows"] == 10 and cut["sim_time_s"] == pytest.approx(0.09)


@needs_xvfb
def test_mjsoft_view_command(display):
    code = ("import argparse, sys; from mjsoft.cli import view as view_cli\n"
            "p = argparse.ArgumentParser(prog='mjsoft'); view_cli.register(p.add_subparsers(dest='command'))\n"
            "args = p.parse_args(['view', 'plane', '--plant', 'kinematic', '--duration', '0.2', '--speed', '4'])\n"
            "sys.exit(args.func(args))")
    proc, _ = _run(code, display)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "20 steps to t = 0.20 s" in proc.stdout


def _parser():
    p = argparse.ArgumentParser(prog="mjsoft")
    view_cli.register(p.add_subparsers(dest="command"))
    return p


def test_view_arguments():
    args = _parser().parse_args(["view", "shelves", "--controller", "apf", "--seed", "3", "--duration", "1.5"])
    assert (args.target, args.controller, args.seed, args.duration, args.plant) == ("shelves", "apf", 3, 1.5, None)
    assert args.func is not None and args.speed == 1.0


@pytest.mark.parametrize("argv", [["view", "plane", "--seed", "-1"], ["view", "plane", "--controller", "pid"],
                                  ["view", "plane", "--duration", "nan"], ["view", "plane", "--speed", "0"]])
def test_bad_view_arguments_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        _parser().parse_args(argv)
    assert exc.value.code == 2
    assert "Traceback" not in capsys.readouterr().err


def test_no_display_is_a_one_line_error(monkeypatch):
    from mjsoft import viewer

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(MjsoftError, match="DISPLAY"):
        viewer.view_task("plane", duration=0.1)
    with pytest.raises(MjsoftError, match="DISPLAY"):
        viewer.view_record("no-such-record")


def test_bad_seed_and_limits_are_one_line_errors(monkeypatch):
    from mjsoft import viewer

    monkeypatch.setenv("DISPLAY", ":0")   # checked before any window is opened
    for kwargs, key in [({"seed": -1}, "seed"), ({"seed": 1.5}, "seed"), ({"duration": -1.0}, "duration"),
                        ({"max_steps": 2.5}, "max_steps"), ({"controller": "pid"}, "controller")]:
        with pytest.raises(MjsoftError, match=key):
            viewer.view_task("plane", **kwargs)
