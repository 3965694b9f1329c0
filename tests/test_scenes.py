"""Benchmark scenes: deterministic per seed, never infeasible (checked here with MuJoCo's own distances),
loadable task files, and one short closed-loop episode per static family."""

import copy
import math
import tomllib

import mujoco
import numpy as np
import pytest

from mjsoft import kinematics, scenes, tasks
from mjsoft.arm import load_arm
from mjsoft.config import Table
from mjsoft.episode import run_episode
from mjsoft.errors import MjsoftError
from mjsoft.motion import motion_from_table, sensing_noise_from_table
from mjsoft.scene import rotation
from mjsoft.scenes import feasibility

STATIC = ("plate", "shelves", "clutter", "trap")


class MujocoDistance:
    """Signed distances from spheres at given points to the obstacles, by mujoco.mj_geomDistance."""

    def __init__(self, obstacles, radius):
        def attr(v):
            return " ".join(map(str, v))

        geoms = "".join(f'<geom name="o{i}" type="{o["shape"]}" pos="{attr(o["position"])}" size="{attr(o["size"])}" '
                        f'euler="{attr(o.get("euler", (0, 0, 0)))}"/>' for i, o in enumerate(obstacles))
        xml = (f'<mujoco><compiler angle="radian"/><worldbody>{geoms}'
               f'<body name="p" mocap="true"><geom name="probe" type="sphere" size="{radius}" contype="0" '
               'conaffinity="0"/></body></worldbody></mujoco>')
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        self.probe = self.model.geom("probe").id
        self.n = len(obstacles)

    def __call__(self, points, shifts=None):
        """Smallest distance over points (K, 3) and obstacle shifts {i: (T, 3)} from their file position."""
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        home = d.geom_xpos[: self.n].copy()
        best = math.inf
        for i in range(self.n):
            for shift in (shifts or {}).get(i, [np.zeros(3)]):
                d.geom_xpos[i] = home[i] + shift
                for p in points:
                    d.geom_xpos[self.probe] = p
                    best = min(best, mujoco.mj_geomDistance(m, d, i, self.probe, 1.0, None))
            d.geom_xpos[i] = home[i]
        return best


def backbone(arm, q, base):
    """Backbone points by Eq. (21) one point at a time (a different code path from the check's)."""
    return np.array([kinematics.point_transform(arm, q, s, k / 30, base)[:3, 3]
                     for s in range(1, arm.n_segments + 1) for k in range(31)])


def shifts(data, times):
    out = {}
    for i, o in enumerate(data["obstacle"]):
        if "motion" in o:
            m = motion_from_table(Table(o["motion"], None, "motion"))
            out[i] = m.position(o["position"], times) - np.asarray(o["position"])
    return out


def test_distance_agrees_with_mujoco():
    rng = np.random.default_rng(3)
    obstacles = [{"shape": "box", "position": [0.1, 0.0, 0.4], "size": [0.03, 0.02, 0.002], "euler": [-1.2, 0.7, 0.3]},
                 {"shape": "capsule", "position": [0.0, 0.1, 0.3], "size": [0.01, 0.04], "euler": [0.4, -2.0, 1.0]},
                 {"shape": "sphere", "position": [0.0, 0.0, 0.5], "size": [0.02]},
                 {"shape": "cylinder", "position": [-0.1, 0.0, 0.3], "size": [0.02, 0.03], "euler": [1.0, 0.2, 0]}]
    points = rng.uniform([-0.2, -0.1, 0.2], [0.2, 0.2, 0.6], (60, 3))
    for o in obstacles:
        ours = feasibility.distance(o, points)
        ref = [MujocoDistance([o], 1e-6)([p]) + 1e-6 for p in points]
        np.testing.assert_allclose(ours, ref, atol=1e-6)


def test_euler_of_inverts_mujoco_rotation():
    for angles in ((0.3, -0.4, 1.2), (-1.5707963, 1.2217305, 0.0), (2.0, 0.1, -2.5)):
        R = rotation(angles)
        quat = np.zeros(4)
        mujoco.mju_euler2Quat(quat, np.asarray(angles), "xyz")
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, quat)
        np.testing.assert_allclose(R, mat.reshape(3, 3), atol=1e-12)
        np.testing.assert_allclose(rotation(scenes.euler_of(R)), R, atol=1e-12)


@pytest.mark.parametrize("family", scenes.FAMILIES)
def test_draws_are_deterministic_per_seed(family):
    a, b = scenes.draw(family, 5), scenes.draw(family, 5)
    assert a == b
    assert scenes.draw(family, 6) != a
    assert scenes.draw(family, 5, base="planar") != a


@pytest.mark.parametrize("family", scenes.FAMILIES)
def test_every_draw_is_feasible_by_an_independent_check(family):
    """For a few dozen seeds: the start and a goal configuration clear every obstacle, measured with
    MuJoCo's distances on spheres of the arm's outer radius along the backbone, at every 0.5 s of a moving one."""
    times = np.arange(0.0, scenes.DURATION + 1e-9, 0.5)
    for seed, base in [(s, "fixed") for s in range(16)] + [(s, "planar") for s in range(8)]:
        data, witness = scenes.draw(family, seed, base=base, with_witness=True)
        arm = load_arm("models/sim3.toml").with_base(base)
        radius = max(s.outer_radius for s in arm.segments)
        q = np.asarray(witness.q)
        assert np.all(q >= arm.q_min - 1e-12) and np.all(q <= arm.q_max + 1e-12)
        b = None if witness.base is None else np.asarray(witness.base)
        goal = np.asarray(data["goal"]["position"])
        assert np.linalg.norm(kinematics.point_transform(arm, q, base_xy=b)[:3, 3] - goal) < data["goal"]["tolerance"]
        dist = MujocoDistance(data["obstacle"], radius)
        sh = shifts(data, times)
        start_base = np.zeros(2) if arm.planar else None
        assert dist(backbone(arm, arm.q_min, start_base), sh) >= scenes.GAP - 1e-9, (family, seed, base, "start")
        assert dist(backbone(arm, q, b), sh) >= scenes.GAP - 1e-9, (family, seed, base, "goal")


def _straight_path_blocked(data):
    s0 = np.array([0.0, 0.0, load_arm("models/sim3.toml").total_length])
    path = s0 + np.linspace(0, 1, 400)[:, None] * (np.asarray(data["goal"]["position"]) - s0)
    return min(feasibility.distance(o, path).min() for o in data["obstacle"]) < 0


@pytest.mark.parametrize("seed", range(10))
def test_families_hold_what_they_promise(seed):
    plate = scenes.draw("plate", seed)
    assert len(plate["obstacle"]) == 1 and _straight_path_blocked(plate)
    n = rotation(plate["obstacle"][0]["euler"])[:, 2]
    way = np.asarray(plate["goal"]["position"]) - [0, 0, 0.45]
    tilt = math.degrees(math.acos(abs(n @ way) / np.linalg.norm(way)))
    assert 5 - 1e-3 <= tilt <= 40 + 1e-3
    assert 2 <= len(scenes.draw("shelves", seed)["obstacle"]) <= 3
    trap = scenes.draw("trap", seed)
    assert 3 <= len(trap["obstacle"]) <= 5 and all(o["shape"] == "box" for o in trap["obstacle"])
    assert _straight_path_blocked(trap)
    clutter = scenes.draw("clutter", seed)
    assert 4 <= len(clutter["obstacle"]) <= 12
    assert {o["shape"] for o in clutter["obstacle"]} <= {"sphere", "capsule", "box"}
    moving = scenes.draw("moving", seed)
    assert 1 <= len(moving["obstacle"]) <= 3 and all("motion" in o for o in moving["obstacle"])
    summary = scenes.motion_summary(moving)
    assert 0.25 - 1e-3 <= summary["speed_ratio"] <= 1.0 + 1e-3
    noisy = scenes.draw("noisy", seed)
    assert sensing_noise_from_table(Table(noisy["sensing"], None, "sensing")).noise == 0.002
    assert noisy["sensing"]["latency"] == 0.05


def test_moving_draws_include_head_on_and_crossing():
    kinds = {scenes.motion_summary(scenes.draw("moving", s))["head_on"] for s in range(12)}
    assert kinds == {True, False}


def test_slow_moving_draws_stay_at_half_the_tip_speed_or_less():
    summaries = [scenes.motion_summary(scenes.draw("moving_slow", s)) for s in range(12)]
    assert all(0.25 - 1e-3 <= m["speed_ratio"] <= 0.5 + 1e-3 for m in summaries)
    assert {m["head_on"] for m in summaries} == {True, False}


@pytest.mark.parametrize("family", scenes.FAMILIES)
def test_draws_are_task_files(family, tmp_path):
    data = scenes.draw(family, 2, base="planar")
    assert tomllib.loads(scenes.to_toml(data)) == data
    static = copy.deepcopy(data)
    for o in static["obstacle"]:
        if "motion" in o:
            motion_from_table(Table(o.pop("motion"), None, "motion"))
    if family == "noisy":
        sensing_noise_from_table(Table(static.pop("sensing"), None, "sensing"))
    task = tasks.task_from_dict(static)
    assert task.arm.planar and len(task.obstacles) == len(data["obstacle"])
    if family in STATIC:
        path = scenes.write(family, 2, tmp_path, base="planar")
        assert tasks.load_task(path) == tasks.task_from_dict(data)


def test_a_folder_is_a_family(tmp_path):
    for seed in (0, 1):
        scenes.write("clutter", seed, tmp_path)
    folder = scenes.family_from_folder(tmp_path)
    assert [f.name for f in folder.files] == ["clutter-fixed-0.toml", "clutter-fixed-1.toml"]
    assert scenes.draw(folder, 3) == scenes.draw("clutter", 1)
    bad = scenes.draw("plate", 0)
    bad["obstacle"][0]["position"] = [0.0, 0.0, 0.3]           # through the straight start configuration
    (tmp_path / "z_bad.toml").write_text(scenes.to_toml(bad))
    with pytest.raises(MjsoftError, match="z_bad.toml: key 'goal.position': no contact-free"):
        scenes.draw(scenes.family_from_folder(tmp_path), 2)
    (tmp_path / "empty").mkdir()
    with pytest.raises(MjsoftError, match="holds no .toml"):
        scenes.family_from_folder(tmp_path / "empty")
    with pytest.raises(MjsoftError, match="not a folder"):
        scenes.family_from_folder(tmp_path / "z_bad.toml")


def test_check_feasible_finds_a_goal_configuration_by_ik_alone():
    """Without the generator's witness, IK from the mid-range start finds a contact-free goal
    configuration for a draw, and reports none where an obstacle sits on the goal."""
    data = scenes.draw("plate", 1)
    found = scenes.check_feasible(data)
    assert found is not None and found.goal_gap >= scenes.GAP
    blocked = copy.deepcopy(data)
    blocked["obstacle"].append({"shape": "sphere", "position": data["goal"]["position"], "size": [0.02]})
    assert scenes.check_feasible(blocked) is None


def test_unknown_family_and_base_are_errors():
    with pytest.raises(MjsoftError, match="key 'family'"):
        scenes.draw("maze", 0)
    with pytest.raises(MjsoftError, match="key 'base'"):
        scenes.draw("plate", 0, base="wheeled")


@pytest.mark.parametrize("family", STATIC)
def test_a_short_closed_loop_episode_runs_on_every_static_family(family):
    data = scenes.draw(family, 0)
    data["duration"] = 3.0
    m, _ = run_episode(tasks.task_from_dict(data), "mfi", seed=0, plant="kinematic", out_dir=None, log="none")
    assert m["steps"] == 300 and m["status"] in ("timeout", "reached")
    assert m["collisions"] == 0 and m["min_clearance_m"] > 0
    assert m["path_length_m"] > 0.01                          # the tip moved toward or round the obstacles
