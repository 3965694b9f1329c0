"""The sweeps on the command line: compare, validate and benchmark with --workers give the serial figures;
seed ranges; the benchmark's table, JSON, plot and stills; Ctrl-C/SIGTERM; bad arguments; Ray."""

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

from mjsoft.cli.main import main

REPO = pathlib.Path(__file__).resolve().parents[2]
SHORT = (REPO / "tasks" / "plane.toml").read_text().replace('name = "plane"', 'name = "short"') \
    .replace('plant = "length"', 'plant = "kinematic"')


def _task(folder: pathlib.Path, duration: float) -> pathlib.Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "short.toml"
    path.write_text(SHORT.replace("duration = 60.0", f"duration = {duration}"))
    return path


def _runs(path) -> dict:
    """compare.json's runs without the controller's wall-clock timing (the one figure that varies)."""
    runs = json.loads(pathlib.Path(path).read_text())["runs"]
    return {c: [{k: v for k, v in m.items() if k != "controller_us_per_step"} for m in ms] for c, ms in runs.items()}


def test_compare_with_two_workers_equals_one_from_the_first_seed(tmp_path, capsys):
    task = _task(tmp_path, 1.0)
    for w in ("1", "2"):
        assert main(["compare", str(task), "--seeds", "3", "--first-seed", "7", "--workers", w,
                     "--out", str(tmp_path / w), "--json", str(tmp_path / f"{w}.json")]) == 0
    out = capsys.readouterr().out
    assert out.count("short (kinematic plant), 3 seeds (7..9)") == 2
    one, two = _runs(tmp_path / "1.json"), _runs(tmp_path / "2.json")
    assert one == two
    assert [m["seed"] for m in two["mfi"]] == [7, 8, 9] and [m["seed"] for m in two["apf"]] == [7, 8, 9]
    folder = next((tmp_path / "2").iterdir())
    names = sorted(p.name for p in folder.iterdir() if p.is_dir())
    assert names == [f"short-{c}-kinematic-s{s:04d}" for c in ("apf", "mfi") for s in (7, 8, 9)]


def test_validate_split_over_workers_gives_the_serial_samples(tmp_path):
    for w in ("1", "2"):
        assert main(["validate", "--plant", "kinematic", "--samples", "6", "--seed", "4", "--workers", w,
                     "--json", str(tmp_path / f"{w}.json")]) == 0
    one, two = (json.loads((tmp_path / f"{w}.json").read_text()) for w in ("1", "2"))
    assert one.pop("wall_time_s") > 0 and two.pop("wall_time_s") > 0
    assert one == two and len(one["per_sample"]["tip_error_mm"]) == 6


def test_benchmark_prints_and_writes_the_table_plot_and_stills(tmp_path, capsys):
    _task(tmp_path / "mine", 2.0)
    stem = tmp_path / "bench" / "b"
    rc = main(["benchmark", "plate", "clutter", "moving", str(tmp_path / "mine"), "--seeds", "1", "--first-seed", "2",
               "--duration", "2", "--stills", "1", "--workers", "2", "--json", f"{stem}.json"])
    out = capsys.readouterr().out
    assert rc == 0, out
    data = json.loads(stem.with_suffix(".json").read_text())
    rows = {(r["family"], r["controller"]): r for r in data["rows"]}
    for fam in ("plate", "clutter", "mine"):
        for c in ("mfi", "apf"):
            r = rows[fam, c]
            assert r["n"] == 1 and r["seeds"] == [2] and r["plant"] == "kinematic"
            assert set(r) >= {"success", "success_rate", "ci_low", "ci_high", "failures", "median_time_to_goal_s",
                              "median_path_ratio", "min_clearance_m"}
            assert sum(r["failures"].values()) + r["success"] == 1
            assert any(line.split()[:3] == [fam, c, "kinematic"] for line in out.splitlines())
    # moving: runs once the motion tables load, else one line and the others go on
    assert ("moving", "mfi") in rows or "moving: 1 of 1 draws skipped: " in out
    if ("moving", "mfi") in rows:                  # and its rows by speed and head-on, one of which holds the draw
        assert sum(rows.get((f"moving {s}", "mfi"), {}).get("n", 0)
                   for s in ("crossing<=0.5x", "crossing>0.5x", "head-on")) == 1
    assert stem.with_suffix(".png").stat().st_size > 0 and stem.with_suffix(".svg").stat().st_size > 0
    stills = [line for line in out.splitlines() if line.startswith("still")]
    assert len(stills) == 1, out
    if stills[0].startswith("still: /"):
        assert pathlib.Path(stills[0].split()[1]).stat().st_size > 0


@pytest.mark.parametrize("argv", [
    ["compare", "plane", "--workers", "0"], ["validate", "--workers", "-1"], ["benchmark", "--workers", "two"],
    ["benchmark", "nosuchfamily", "--seeds", "1"], ["benchmark", "plate", "--controllers", "foo"],
    ["compare", "plane", "--address", "127.0.0.1:6379"]])
def test_bad_sweep_arguments_are_one_line_exit_2(argv, capsys):
    try:
        rc = main(argv)
    except SystemExit as stop:
        rc = stop.code
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "error" in err and "Traceback" not in err


def test_sigterm_stops_compare_keeps_the_finished_runs_and_exits_130(tmp_path):
    task = _task(tmp_path, 4.0)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "mjsoft.cli", "compare", str(task), "--seeds", "10", "--workers",
                             "2", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    try:
        deadline = time.monotonic() + 90
        while not any(p.is_dir() and p.name.startswith("short-") for p in out.glob("*/*")):
            assert proc.poll() is None and time.monotonic() < deadline, "no episode finished"
            time.sleep(0.05)
        time.sleep(0.5)                # its result on the way back to the parent
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 130, stderr
    assert "interrupted (SIGTERM)" in stdout and "MFI" in stdout and "Traceback" not in stderr
    summary = json.loads(next(out.glob("*/compare.json")).read_text())
    assert summary["interrupted"] == "SIGTERM" and 1 <= sum(map(len, summary["runs"].values())) < 20


def test_compare_on_ray_equals_the_process_pool(tmp_path, capsys):
    pytest.importorskip("ray")
    task = _task(tmp_path, 0.5)
    for name, extra in (("ray", ["--executor", "ray", "--workers", "2"]), ("pool", ["--workers", "2"])):
        assert main(["compare", str(task), "--seeds", "2", "--first-seed", "1", "--out", str(tmp_path / name),
                     "--json", str(tmp_path / f"{name}.json"), *extra]) == 0
    assert _runs(tmp_path / "ray.json") == _runs(tmp_path / "pool.json")
