"""Benchmark statistics: the Wilson interval, the failure classes, the aggregation, table, JSON and plot."""

import json
import math

import matplotlib
import numpy as np
import pytest

from mjsoft import benchmark

Z = 1.96


@pytest.mark.parametrize("k, n, lo, hi", [
    (81, 100, 0.7222, 0.8749),     # the clutter figure, "95 % CI 72-87 %"
    (32, 60, 0.4089, 0.6537),      # the trap figure, "41-65 %"
    (0, 10, 0.0, 0.2775),          # upper end z^2 / (n + z^2)
    (10, 10, 0.7225, 1.0),
])
def test_wilson_against_known_values(k, n, lo, hi):
    a, b = benchmark.wilson(k, n)
    assert a == pytest.approx(lo, abs=1e-4) and b == pytest.approx(hi, abs=1e-4)


@pytest.mark.parametrize("k, n", [(1, 7), (81, 100), (199, 200), (3, 1000)])
def test_wilson_ends_are_where_the_score_test_is_at_z(k, n):
    """The interval is {p : |k/n - p| <= z sqrt(p (1 - p) / n)}: each end solves the equality."""
    for p in benchmark.wilson(k, n):
        if 0 < p < 1:
            assert abs(k / n - p) == pytest.approx(Z * math.sqrt(p * (1 - p) / n), rel=1e-9)
    assert benchmark.wilson(k, n)[0] < k / n < benchmark.wilson(k, n)[1]


def _tail(points, dt=0.01):
    points = np.asarray(points, float)
    return {"tip": points, "time": np.arange(len(points)) * dt}


def _episode(status="timeout", collisions=0, **kw):
    return {"family": "clutter", "seed": 0, "controller": "mfi", "plant": "kinematic", "status": status,
            "collisions": collisions, "time_to_goal_s": None, "path_length_m": 0.3, "min_clearance_m": 0.01,
            "goal": [0.2, 0.0, 0.4], **kw}


T = np.linspace(0, 10, 1001)                     # 10 s at 100 Hz


def test_failure_classes():
    goal = np.array([0.2, 0.0, 0.4])
    still = np.tile(goal + [0.0, 0.05, 0.0], (len(T), 1))                            # 50 mm away, not moving
    circle = goal + 0.06 * np.column_stack([np.cos(T / 3), np.sin(T / 3), 0 * T])  # 20 mm/s round the goal
    arriving = goal + np.outer(0.1 - 0.009 * T, [0, 1, 0])                          # 9 mm/s toward it
    creeping = np.tile(goal + [0.0, 0.006, 0.0], (len(T), 1))                       # 6 mm away, stopped
    assert benchmark.classify(_episode("reached", time_to_goal_s=8.0)) is None
    assert benchmark.classify(_episode("collision", collisions=3)) == "contact"
    assert benchmark.classify(_episode("diverged")) == "diverged"
    assert benchmark.classify(_episode(**_tail(still))) == "stall"
    assert benchmark.classify(_episode(**_tail(circle))) == "wander"
    assert benchmark.classify(_episode(**_tail(arriving))) == "timeout"
    assert benchmark.classify(_episode(**_tail(creeping))) == "timeout"
    assert benchmark.classify(_episode()) == "timeout"                              # no trajectory to tell
    # Only the last WINDOW s count: a tip that moved early and then stopped far away is a stall.
    early = np.vstack([arriving[:500], np.tile(arriving[500], (501, 1))])
    assert benchmark.classify(_episode(**_tail(early))) == "stall"


def _results():
    out = []
    for seed in range(10):
        won = seed < 7
        out.append(_episode("reached" if won else "timeout", seed=seed, time_to_goal_s=10.0 + seed if won else None,
                            path_length_m=0.2 + 0.01 * seed, straight_line_m=0.2, min_clearance_m=0.004 + 0.001 * seed))
        touched = seed == 0
        out.append(_episode("collision" if touched else "reached", seed=seed, controller="apf", collisions=int(touched),
                            time_to_goal_s=None if touched else 20.0, path_length_m=0.4, straight_line_m=0.2))
    out.append(_episode("reached", family="trap", seed=0, time_to_goal_s=30.0, path_length_m=0.5, straight_line_m=0.25,
                        min_clearance_m=None))
    return out


def test_aggregate_per_family_and_controller():
    rows = benchmark.aggregate(_results())
    assert [(r["family"], r["controller"]) for r in rows] == [("clutter", "mfi"), ("clutter", "apf"), ("trap", "mfi")]
    mfi, apf, trap = rows
    assert (mfi["n"], mfi["success"], mfi["success_rate"]) == (10, 7, 0.7)
    assert (mfi["ci_low"], mfi["ci_high"]) == benchmark.wilson(7, 10)
    assert mfi["failures"] == {"contact": 0, "stall": 0, "wander": 0, "timeout": 3, "diverged": 0}
    assert mfi["median_time_to_goal_s"] == 13.0                       # successes' times 10..16
    assert mfi["median_path_ratio"] == pytest.approx(0.23 / 0.2)      # successes' paths 0.20..0.26
    assert mfi["min_clearance_m"] == pytest.approx(0.004)
    assert mfi["seeds"] == list(range(10))
    assert mfi["failed"] == [[7, "timeout"], [8, "timeout"], [9, "timeout"]]     # which seeds to re-run
    assert apf["success"] == 9 and apf["failures"]["contact"] == 1 and apf["median_path_ratio"] == 2.0
    assert apf["failed"] == [[0, "contact"]]
    assert trap["n"] == 1 and trap["min_clearance_m"] is None and trap["ci_low"] == benchmark.wilson(1, 1)[0]


def test_moving_draws_get_rows_by_speed_and_head_on():
    """The moving target is on crossing obstacles at <= 0.5x the tip's speed; faster and head-on get rows too."""
    eps = [_episode("reached", family="moving", seed=0, speed_ratio=0.3, head_on=False, time_to_goal_s=20.0),
           _episode("timeout", family="moving", seed=1, speed_ratio=0.5, head_on=False),
           _episode("reached", family="moving", seed=2, speed_ratio=0.9, head_on=False, time_to_goal_s=21.0),
           _episode("reached", family="moving", seed=3, speed_ratio=0.4, head_on=True, time_to_goal_s=22.0)]
    rows = {r["family"]: r for r in benchmark.aggregate(eps)}
    assert list(rows) == ["moving", "moving crossing<=0.5x", "moving crossing>0.5x", "moving head-on"]
    assert (rows["moving"]["n"], rows["moving"]["success"]) == (4, 3) and "subset_of" not in rows["moving"]
    slow = rows["moving crossing<=0.5x"]
    assert (slow["seeds"], slow["success"], slow["failed"]) == ([0, 1], 1, [[1, "timeout"]])
    assert slow["subset_of"] == "moving"
    assert rows["moving crossing>0.5x"]["seeds"] == [2] and rows["moving head-on"]["seeds"] == [3]
    assert "moving head-on" in benchmark.format_table(list(rows.values()))


def test_table_json_and_plot(tmp_path):
    rows = benchmark.aggregate(_results())
    table = benchmark.format_table(rows)
    lines = table.splitlines()
    assert len(lines) == 4 and all(f in lines[0] for f in benchmark.FAILURES)
    assert "70.0%" in lines[1] and "39.7-89.2%" in lines[1] and "13.0s" in lines[1] and "4.0mm" in lines[1]
    back = json.loads(benchmark.write_json(rows, tmp_path / "b.json").read_text())
    assert back["rows"] == json.loads(json.dumps(rows))
    backend = matplotlib.get_backend()
    png, svg = benchmark.plot(rows, tmp_path / "success")
    assert matplotlib.get_backend() == backend
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    text = svg.read_text()
    assert text.lstrip().startswith("<?xml") and "clutter" in text and "trap" in text


@pytest.mark.parametrize("n", [6, 38, 40, 200])
def test_all_or_none_has_its_exact_bound_and_plots(tmp_path, n):
    """k = n has upper bound 1 and k = 0 lower bound 0 exactly (rounding put 200/200 a hair under 1,
    and the plot's error bar negative)."""
    assert benchmark.wilson(n, n)[1] == 1.0 and benchmark.wilson(0, n)[0] == 0.0
    lo, hi = benchmark.wilson(n, n)
    row = {"family": "plate", "controller": "mfi", "plant": "kinematic", "success_rate": 1.0,
           "ci_low": lo, "ci_high": hi}
    png, _ = benchmark.plot([row, {**row, "controller": "apf", "success_rate": 0.0, "ci_low": 0.0,
                                   "ci_high": benchmark.wilson(0, n)[1]}], tmp_path / "all")
    assert png.stat().st_size > 0


def test_wilson_rejects_impossible_counts():
    with pytest.raises(ValueError):
        benchmark.wilson(5, 3)
    assert benchmark.wilson(0, 0) == (0.0, 1.0)


def test_a_closed_loop_episode_feeds_the_statistics():
    """A short episode on a drawn scene, its tip kept by TipTrail, goes through classify and aggregate."""
    from mjsoft import scenes, tasks
    from mjsoft.episode import run_episode

    data = scenes.draw("clutter", 3)
    data["duration"] = 6.0
    task = tasks.task_from_dict(data)
    trail = benchmark.TipTrail(task.control_dt)
    m, _ = run_episode(task, "mfi", seed=3, out_dir=None, log="none", observers=(trail,))
    ep = {"family": "clutter", **m, **trail.fields(task.goal)}
    assert ep["straight_line_m"] == pytest.approx(np.linalg.norm(np.subtract(task.goal, (0, 0, 0.45))), abs=1e-6)
    assert ep["time"][-1] == pytest.approx(6.0) and ep["time"][-1] - ep["time"][0] >= benchmark.WINDOW
    (row,) = benchmark.aggregate([ep])
    assert row["n"] == 1 and sum(row["failures"].values()) + row["success"] == 1
    assert benchmark.classify(ep) in (None, "contact", "stall", "wander", "timeout")
