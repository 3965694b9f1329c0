"""Comparison plots (paper Figs. 4 and 6): figures returned, the caller's backend kept, files written,
inputs accepted, the 3-D box and legend, obstacle geometry."""

import numpy as np
import pytest

from mjsoft import plots
from mjsoft.record import RecordWriter
from mjsoft.scene import Obstacle, Scene, rotation

GOAL = np.array([0.1, 0.05, 0.3])


def log(T=50, reach=1.0):
    t = np.linspace(0.0, 5.0, T)
    start = np.array([0.0, 0.0, 0.45])
    s = reach * (1 - np.exp(-t))[:, None]
    return {"time": t, "tip_measured": start + s * (GOAL - start), "goal": GOAL}


SCENE = Scene(obstacles=(Obstacle("box", (0.05, 0.0, 0.35), (0.3, 0.3, 0.002)),
                             Obstacle("sphere", (0.0, 0.05, 0.4), (0.02,)),
                             Obstacle("capsule", (0.1, 0.0, 0.4), (0.01, 0.03), (1.0, 0.0, 0.0)),
                             Obstacle("cylinder", (0.05, 0.05, 0.3), (0.01, 0.02))),
              goal=tuple(GOAL), goal_tolerance=0.005)


def test_writes_png_and_svg_from_logs(tmp_path):
    fig = plots.plot_comparison({"MFI": log(), "APF": log(40, reach=0.6)}, scene=SCENE, title="planar")
    paths = plots.save(fig, tmp_path / "sub" / "cmp.png", tmp_path / "sub" / "cmp.svg")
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
    paths = plots.save(plots.plot_comparison({"MFI": rec.path, "APF": log(8)}), tmp_path / "cmp.png")
    assert all(p.stat().st_size > 1000 for p in paths)


def test_empty_input_is_an_error():
    with pytest.raises(ValueError):
        plots.plot_comparison({})


def test_nan_rows_are_skipped(tmp_path):
    bad = log(10)
    bad["tip_measured"][3] = np.nan
    (ax3, _) = plots.plot_comparison({"MFI": bad}).axes
    assert len(ax3.lines[0].get_data_3d()[0]) == 9


def test_the_callers_backend_and_pyplot_are_left_alone(tmp_path):
    import matplotlib
    import matplotlib.pyplot as plt
    from matplotlib.figure import Figure

    before = matplotlib.get_backend()
    plt.switch_backend("svg")  # any backend but Agg: the plot must neither switch it nor open a pyplot figure
    try:
        figures = plt.get_fignums()
        fig = plots.plot_comparison({"MFI": log()}, scene=SCENE)
        assert isinstance(fig, Figure) and matplotlib.get_backend() == "svg" and plt.get_fignums() == figures
        fig.savefig(tmp_path / "own.png")  # the caller saves it ...
        assert (tmp_path / "own.png").read_bytes()[:4] == b"\x89PNG"
        shown = plt.figure()               # ... or draws into a pyplot figure, to show it
        assert plots.plot_comparison({"MFI": log()}, fig=shown) is shown and shown.number in plt.get_fignums()
        plt.close(shown)
    finally:
        plt.switch_backend(before)


def test_the_3d_box_holds_the_obstacles_with_equal_aspect_and_a_full_legend():
    plate = Scene(obstacles=(Obstacle("box", (0.05, 0.0, 0.35), (0.1, 0.1, 0.002), (-1.57, 1.22, 0.0)),),
                  goal=tuple(GOAL))
    fig = plots.plot_comparison({"MFI": log(), "APF": log(40, reach=0.6)}, scene=plate)
    ax3 = fig.axes[0]
    lo = np.array([ax3.get_xlim()[0], ax3.get_ylim()[0], ax3.get_zlim()[0]])
    hi = np.array([ax3.get_xlim()[1], ax3.get_ylim()[1], ax3.get_zlim()[1]])
    corners = rotation(plate.obstacles[0].euler) @ np.diag([0.1, 0.1, 0.002])
    for signs in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3):
        c = np.array(plate.obstacles[0].position) + corners @ signs
        assert np.all(c >= lo - 1e-9) and np.all(c <= hi + 1e-9), c
    aspect = ax3.get_box_aspect()
    np.testing.assert_allclose(aspect / aspect.max(), (hi - lo) / (hi - lo).max(), rtol=1e-6)
    labels = [t.get_text() for t in ax3.get_legend().get_texts()]
    assert labels == ["MFI", "APF", "start", "end", "goal", "obstacle"]
    colours = [h.get_color() for h in ax3.get_legend().legend_handles[:2]]
    assert colours == [plots.COLOURS["MFI"], plots.COLOURS["APF"]]


def test_validation_plot_is_a_figure(tmp_path):
    shape = {"rod": [[0, 0, 0], [0.01, 0, 0.1]], "kinematics": [[0, 0, 0], [0.011, 0, 0.1]]}
    result = {"shapes": [shape], "arm": "sim3", "plant": "length", "gravity": False, "arm_length_m": 0.45,
              "per_sample": {"max_bend_rad": np.array([0.1, 0.5]), "tip_error_mm": np.array([0.1, 0.4]),
                             "body_error_mm": np.array([0.2, 0.5])}}
    fig = plots.plot_validation(result)
    assert [ax.get_title() for ax in fig.axes][1:] == ["shapes, x-z projection", "shapes, y-z projection"]
    assert plots.save(fig, tmp_path / "v.png")[0].stat().st_size > 1000


def test_rotation_matches_mujoco_euler_convention():
    import mujoco

    euler = np.array([0.3, -0.5, 1.1])
    quat, mat = np.zeros(4), np.zeros(9)
    mujoco.mju_euler2Quat(quat, euler, "xyz")
    mujoco.mju_quat2Mat(mat, quat)
    np.testing.assert_allclose(rotation(euler), mat.reshape(3, 3), atol=1e-12)
