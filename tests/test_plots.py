"""Comparison plots (paper Figs. 4 and 6): files written, inputs accepted, obstacle geometry."""

import numpy as np
import pytest

from mjsoft import plots
from mjsoft.record import RecordWriter
from mjsoft.scene import Obstacle, Scene

GOAL = np.array([0.1, 0.05, 0.3])


def log(T=50, reach=1.0):
    t = np.linspace(0.0, 5.0, T)
    start = np.array([0.0, 0.0, 0.45])
    s = reach * (1 - np.exp(-t))[:, None]
    return {"time": t, "tip_measured": start + s * (GOAL - start), "goal": GOAL}


def test_writes_png_and_svg_from_logs(tmp_path):
    scene = Scene(obstacles=(Obstacle("box", (0.05, 0.0, 0.35), (0.3, 0.3, 0.002)),
                             Obstacle("sphere", (0.0, 0.05, 0.4), (0.02,)),
                             Obstacle("capsule", (0.1, 0.0, 0.4), (0.01, 0.03), (1.0, 0.0, 0.0)),
                             Obstacle("cylinder", (0.05, 0.05, 0.3), (0.01, 0.02))),
                  goal=tuple(GOAL), goal_tolerance=0.005)
    paths = plots.plot_comparison({"MFI": log(), "APF": log(40, reach=0.6)}, tmp_path / "sub" / "cmp",
                                  scene=scene, title="planar")
    assert [p.name for p in paths] == ["cmp.png", "cmp.svg"]
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    svg = paths[1].read_text()
    assert "<svg" in svg and "position error" in svg
    assert [p.name for p in (tmp_path / "sub").iterdir() if p.name.startswith(".")] == []


def test_accepts_record_folders(tmp_path):
    rec_log = log(10)
    with RecordWriter(tmp_path, "mfi") as rec:
        rec.write_task("# not a loadable task: the plot goes on without obstacles\n")
        rec.log.set_static(goal=GOAL)
        for k in range(10):
            rec.log.append(time=rec_log["time"][k], q_command=np.zeros(6), q_measured=np.zeros(6),
                           tip_command=rec_log["tip_measured"][k], tip_measured=rec_log["tip_measured"][k],
                           sensed_points=np.zeros((1, 3)), sensed_valid=[False], action=np.zeros(6),
                           status=0, qpos=np.zeros(2))
    paths = plots.plot_comparison({"MFI": rec.path, "APF": log(8)}, tmp_path / "cmp")
    assert all(p.stat().st_size > 1000 for p in paths)


def test_empty_input_is_an_error():
    with pytest.raises(ValueError):
        plots.plot_comparison({}, "x")


def test_nan_rows_are_skipped(tmp_path):
    bad = log(10)
    bad["tip_measured"][3] = np.nan
    assert len(plots.plot_comparison({"MFI": bad}, tmp_path / "nan")) == 2


def test_rotation_matches_mujoco_euler_convention():
    import mujoco

    euler = np.array([0.3, -0.5, 1.1])
    quat, mat = np.zeros(4), np.zeros(9)
    mujoco.mju_euler2Quat(quat, euler, "xyz")
    mujoco.mju_quat2Mat(mat, quat)
    np.testing.assert_allclose(plots.rotation_xyz(euler), mat.reshape(3, 3), atol=1e-12)
