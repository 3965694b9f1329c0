"""Parallel sweeps on real episodes: same metrics as one process, job order, errors, Ctrl-C/SIGTERM, Ray."""

import os
import pathlib
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from mjsoft import MjsoftError, sweep, tasks
from mjsoft.episode import run_episode


def _strip(m: dict) -> dict:
    """The metrics without the controller's wall-clock timing (the one figure that is not deterministic)."""
    return {k: v for k, v in m.items() if k not in ("controller_us_per_step", "record")}


def _jobs(durations, controllers=("mfi", "apf"), **options):
    return [sweep.Job("plane", c, "kinematic", seed, {"duration": d, **options})
            for seed, d in enumerate(durations) for c in controllers]


def test_two_workers_equal_one_and_fresh_episodes_bit_for_bit():
    """Seed 0 is 8x longer than the rest, so the other worker finishes later jobs first: the results
    still come in job order and equal a one-process sweep and a fresh environment per episode."""
    import dataclasses

    jobs = _jobs([1.6, 0.2, 0.2, 0.2])
    serial = sweep.run_sweep(jobs, workers=1, progress=False)
    parallel = sweep.run_sweep(jobs, workers=2, progress=False)
    assert [(m["seed"], m["controller"]) for m in parallel] == [(j.seed, j.controller) for j in jobs]
    assert [_strip(m) for m in parallel] == [_strip(m) for m in serial]
    plane = tasks.load_task("plane").with_plant("kinematic")
    for job, m in zip(jobs, parallel):
        task = dataclasses.replace(plane, duration=job.options["duration"])
        fresh, _ = run_episode(task, job.controller, seed=job.seed, out_dir=None)
        assert _strip(m) == _strip(fresh)
    assert {m["steps"] for m in parallel} == {20, 160}


def test_worker_builds_each_model_once_per_key():
    sweep._CACHE.clear()
    sweep.run_sweep(_jobs([0.1, 0.1, 0.1], controllers=("mfi",)), progress=False)
    assert len(sweep._CACHE) == 1
    (task, env), = sweep._CACHE.values()
    assert task.plant == "kinematic" and task.duration == 0.1
    sweep.run_sweep(_jobs([0.1]), progress=False)
    assert list(sweep._CACHE.values()) == [(task, env)], "the same environment served the new seeds"
    # a loaded TaskSpec (what compare sends), each job its own unpickled copy as a worker gets it: one build
    import pickle

    sweep._CACHE.clear()
    loaded = tasks.load_task("plane").with_plant("kinematic")
    sweep.run_sweep([sweep.Job(pickle.loads(pickle.dumps(loaded)), "mfi", None, s, {"duration": 0.1}) for s in (0, 1)],
                    progress=False)
    assert len(sweep._CACHE) == 1


def test_worker_exception_names_the_job():
    jobs = _jobs([0.1, 0.1], controllers=("mfi",))
    jobs.insert(1, sweep.Job("plane", "pid", "kinematic", 7, {"duration": 0.1}))
    with pytest.raises(sweep.SweepError) as err:
        sweep.run_sweep(jobs, workers=2, progress=False)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith("job 1 (plane pid plant=kinematic seed=7): controller must be one of mfi, apf")
    assert "Traceback" in err.value.details
    assert isinstance(err.value, MjsoftError)


def test_bad_workers_and_executor_are_one_line_errors():
    with pytest.raises(MjsoftError, match="key 'workers'"):
        sweep.run_sweep([], workers=0)
    with pytest.raises(MjsoftError, match="key 'executor'"):
        sweep.run_sweep([], executor="dask")


_INTERRUPTED = """
import sys
from mjsoft import sweep
from mjsoft.episode import summary_line

if __name__ == "__main__":
    # Two short episodes, then long ones (about 10 s each): a sweep that waited for the running
    # episodes instead of stopping its workers would be late.
    jobs = [sweep.Job("plane", "mfi", "kinematic", s, {"duration": 0.5 if s < 2 else 60.0, "out": sys.argv[1]})
            for s in range(40)]
    try:
        sweep.run_sweep(jobs, workers=2, progress=False)
    except sweep.SweepInterrupted as stop:
        for m in stop.results:
            print(summary_line(m))
        print(stop)
        sys.exit(130)
    sys.exit(1)
"""


def _children(pid: int) -> list[int]:
    kids = []
    for stat in pathlib.Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        return pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_stops_every_worker_and_keeps_finished_episodes(tmp_path, signum):
    script = tmp_path / "sweep_script.py"
    script.write_text(textwrap.dedent(_INTERRUPTED))
    out = tmp_path / "records"
    proc = subprocess.Popen([sys.executable, str(script), str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    try:
        deadline = time.monotonic() + 60
        while not (out.exists() and any(p.name[0] != "." and not p.name.endswith(".partial") for p in out.iterdir())):
            assert proc.poll() is None and time.monotonic() < deadline, "no episode finished"
            time.sleep(0.05)
        workers = _children(proc.pid)
        assert len(workers) >= 2
        proc.send_signal(signum)
        t0 = time.monotonic()
        stdout, stderr = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert time.monotonic() - t0 < 4, "the sweep did not stop promptly"
    assert proc.returncode == 130, stderr
    lines = stdout.strip().splitlines()
    name = signal.Signals(signum).name
    assert lines[-1].startswith(f"sweep interrupted ({name}): ") and lines[-1].endswith(" of 40 episodes finished")
    finished = int(lines[-1].split(": ")[1].split()[0])
    assert 1 <= finished < 40 and len(lines) == finished + 1
    assert all(line.startswith("plane MFI plant=kinematic seed=") for line in lines[:-1])
    assert "Traceback" not in stderr
    time.sleep(0.5)
    assert not [p for p in workers if _alive(p)], "worker processes left behind"


def test_ray_executor_matches_the_process_pool(tmp_path):
    ray = pytest.importorskip("ray")
    jobs = _jobs([0.3, 0.2, 0.4], controllers=("mfi",), out=str(tmp_path))
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        remote = sweep.run_sweep(jobs, executor="ray", workers=2, progress=False)
    finally:
        ray.shutdown()
    local = sweep.run_sweep([sweep.Job(j.task, j.controller, j.plant, j.seed, {"duration": j.options["duration"]})
                             for j in jobs], progress=False)
    assert [_strip(m) for m in remote] == [_strip(m) for m in local]
    records = [pathlib.Path(m["record"]) for m in remote]
    assert [r.parent for r in records] == [tmp_path] * 3
    assert all((r / "metrics.json").exists() for r in records), sorted(os.listdir(tmp_path))
    assert [r.name.startswith(f"plane-mfi-kinematic-s{j.seed:04d}-") for r, j in zip(records, jobs)] == [True] * 3


def test_bench_sweep_times_real_episodes_and_prints_the_table():
    import io

    from mjsoft import sweep_bench
    out = io.StringIO()
    rows = sweep_bench.bench_sweep(1, plants=("kinematic",), episodes=2, duration=0.5, out=out)
    (row,) = rows
    assert row["workers"] == 1 and row["episodes"] == 2 and row["seconds"] > 0 and row["cpu_s_per_episode"] > 0
    assert row["speedup"] == row["efficiency_eps"] == row["cpu_ratio"] == 1.0
    assert row["eps_running"] >= row["eps"]            # the running span lies inside the whole sweep
    text = out.getvalue()
    assert "mjsoft bench sweep" in text and "kinematic" in text and "efficiency" in text
