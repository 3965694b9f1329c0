"""Concave traps: a closed-end tube between the start and the goal, its closed end towards the goal."""

import dataclasses

import pytest

from mjsoft import tasks
from mjsoft.episode import run_episode
from mjsoft.errors import MjsoftError
from mjsoft.navigation import MFIParams

# A square tube of five 4 mm plates (inside 126 x 126 mm, 80 mm deep), open towards the straight start,
# closed towards the goal 90 mm behind it: the arm must back the tip out and go round the rim.
CUP = """
name = "cup"
arm = "sim3"
base = "fixed"
plant = "kinematic"
duration = 80.0
[goal]
position = [0.24, 0.0, 0.40]
[[obstacle]]
shape = "box"
position = [0.15, 0.0, 0.42]
size = [0.002, 0.065, 0.065]
[[obstacle]]
shape = "box"
position = [0.11, 0.065, 0.42]
size = [0.04, 0.002, 0.065]
[[obstacle]]
shape = "box"
position = [0.11, -0.065, 0.42]
size = [0.04, 0.002, 0.065]
[[obstacle]]
shape = "box"
position = [0.11, 0.0, 0.485]
size = [0.04, 0.065, 0.002]
[[obstacle]]
shape = "box"
position = [0.11, 0.0, 0.355]
size = [0.04, 0.065, 0.002]
[sensing]
active_points_per_segment = 5
"""


def test_follow_rule_backs_the_tip_out_of_a_closed_end_tube(tmp_path):
    """With the paper's constant heading gain the tip circles 2 cm off the closed end until the time
    runs out; with the follow rule (behind its default stuck gate: the tip circles first) it backs out of
    the mouth, goes round the rim and reaches the goal."""
    path = tmp_path / "cup.toml"
    path.write_text(CUP)
    task = tasks.load_task(path)
    ends = {}
    for rule in (True, False):
        t = dataclasses.replace(task, controller={"mfi": {"follow_rule": rule}})   # the default stuck gate
        ends[rule], _ = run_episode(t, "mfi", seed=0, plant="kinematic", out_dir=None, log="none")
    assert ends[True]["status"] == "reached" and ends[True]["collisions"] == 0
    assert ends[False]["status"] == "timeout" and ends[False]["final_error_m"] > 0.1


@pytest.mark.parametrize("key, value", [("follow_heading", 1.5), ("follow_heading", -0.1),
                                        ("follow_exit", -0.01), ("follow_rule", 1),
                                        ("follow_stuck", -1.0), ("follow_max", float("nan"))])
def test_follow_rule_parameters_are_checked(key, value):
    with pytest.raises(MjsoftError, match=key):
        MFIParams.from_dict({key: value})


def test_follow_rule_weakens_the_heading_while_blocked_and_until_clear():
    """The rule's states on the tip field alone: a blocking obstacle scales F_gc by follow_heading; an
    obstacle beside the way inside r_b keeps it scaled; clear of it (or closer to the goal) it ends."""
    import numpy as np

    from mjsoft.arm import load_arm
    from mjsoft.navigation import MFIPolicy

    pol = MFIPolicy(load_arm("sim3"), params={"follow_rule": True, "follow_stuck": 0.0, "follow_max": 0.0})
    prm = pol.params
    p, v, goal = np.array([0.0, 0.0, 0.45]), np.array([0.0, 0.02, 0.0]), np.array([0.2, 0.0, 0.45])
    _, free = pol.tip_field(p, v, goal, None)
    assert not free["following"]
    _, blocked = pol.tip_field(p, v, goal, np.array([0.02, 0.0, 0.0]))       # obstacle toward the goal
    assert blocked["following"]
    np.testing.assert_allclose(blocked["F_gc"], prm.follow_heading * free["F_gc"], rtol=1e-12)
    _, beside = pol.tip_field(p, v, goal, np.array([0.0, -0.02, 0.0]))       # beside, inside r_b
    assert beside["following"]
    _, clear = pol.tip_field(p, v, goal, np.array([0.0, -0.04, 0.0]))        # beside, beyond r_b
    assert not clear["following"]
    pol.tip_field(p, v, goal, np.array([0.02, 0.0, 0.0]))
    _, closer = pol.tip_field(p + [0.02, 0.0, 0.0], v, goal, np.array([0.0, -0.02, 0.0]))
    assert not closer["following"]                                            # 20 mm closer than when blocked
    off = MFIPolicy(load_arm("sim3"), params={"follow_rule": False})
    assert not off.tip_field(p, v, goal, np.array([0.02, 0.0, 0.0]))[1]["following"]


def test_stuck_gate_starts_following_only_after_no_progress_and_the_cap_ends_it():
    """With follow_stuck the blocked tip keeps the paper's heading until it has gained less than
    follow_exit on the goal for follow_stuck s; with follow_max the weak heading returns after that
    long, and following may start again only after a new stuck window."""
    import numpy as np

    from mjsoft.arm import load_arm
    from mjsoft.navigation import MFIPolicy

    pol = MFIPolicy(load_arm("sim3"), dt=0.1, params={"follow_rule": True, "follow_stuck": 1.0, "follow_max": 2.0})
    p, v, goal = np.array([0.0, 0.0, 0.45]), np.array([0.0, 0.02, 0.0]), np.array([0.2, 0.0, 0.45])
    blocking = np.array([0.02, 0.0, 0.0])
    states = [pol.tip_field(p, v, goal, blocking)[1]["following"] for _ in range(60)]   # 6 s, no progress
    first = states.index(True)
    assert 9 <= first <= 11                                  # after 1 s without progress
    ends = states.index(False, first)
    assert 19 <= ends - first <= 21                          # the 2 s cap
    assert states[ends:ends + 9] == [False] * 9 and True in states[ends + 9:ends + 12]   # a new 1 s window
    pol.reset()
    moving = [pol.tip_field(p + [0.002 * i, 0.0, 0.0], v, goal, blocking)[1]["following"] for i in range(60)]
    assert not any(moving)                                   # 20 mm/s toward the goal: never stuck


def test_follow_between_needs_the_goal_beyond_the_obstacle():
    """With follow_between an obstacle toward the goal blocks only while the goal lies beyond its sensed
    point: a tip come round to the goal's side of a plate (the goal between it and the plate) heads for
    the goal; without it the same obstacle counts as blocking."""
    import numpy as np

    from mjsoft.arm import load_arm
    from mjsoft.navigation import MFIPolicy

    p, v = np.array([0.0, 0.0, 0.45]), np.array([0.0, 0.02, 0.0])
    plate = np.array([0.04, 0.0, 0.0])                       # 40 mm ahead, inside r_l
    beyond, before = np.array([0.2, 0.0, 0.45]), np.array([0.035, 0.01, 0.45])   # the goal past / short of it
    for between, want_before in ((True, False), (False, True)):
        params = {"follow_stuck": 0.0, "follow_max": 0.0, "follow_between": between}
        pol = MFIPolicy(load_arm("sim3"), params=params)
        assert pol.tip_field(p, v, beyond, plate)[1]["following"]
        pol.reset()
        assert pol.tip_field(p, v, before, plate)[1]["following"] is want_before
