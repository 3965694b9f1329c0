"""Goal relaxation: near the goal the obstacle fields act only inside the goal's own clearance."""

import dataclasses

import numpy as np

from mjsoft import scenes, tasks
from mjsoft.episode import run_episode
from mjsoft.navigation import MFIParams, fields


def test_inside_r_gl_the_fields_stop_where_the_goal_is_closer_to_the_obstacle():
    """Tip 18 mm from the sensed point, goal 5 mm away and 12 mm from that point (clutter seed 1000):
    the paper's fields push (inside r_b), the relaxed ones do not; outside r_gl both are the paper's."""
    p, v = np.zeros(3), np.array([0.0005, 0.0, 0.0])
    r_o = np.array([0.018, 0.0, 0.0])
    goal = np.array([0.004, 0.0, 0.003])                 # |goal - (p + r_o)| = 14.3 mm < 18 mm
    paper, relaxed = MFIParams(goal_relax=False), MFIParams(goal_relax=True)
    _, t_paper = fields.mfi_tip_field(p, v, goal, r_o, paper)
    _, t_relax = fields.mfi_tip_field(p, v, goal, r_o, relaxed)
    assert t_paper["pd"] and np.linalg.norm(t_paper["F_a"]) > 0.0
    assert t_relax["pd"] and t_relax["F_a"] is None and t_relax["F"] is None
    np.testing.assert_allclose(fields.mfi_tip_field(p, v, goal, r_o, relaxed)[0], t_relax["F_pd"])
    # the tip closer to the obstacle (2 mm) than the goal is (3.6 mm): the fields act again
    _, near = fields.mfi_tip_field(p, v, goal, np.array([0.002, 0.0, 0.0]), relaxed)
    assert np.linalg.norm(near["F_a"]) > 0.0
    far_goal = np.array([0.1, 0.0, 0.0])
    np.testing.assert_array_equal(fields.mfi_tip_field(p, v, far_goal, r_o, paper)[0],
                                  fields.mfi_tip_field(p, v, far_goal, r_o, relaxed)[0])


def test_goal_relaxation_reaches_a_clutter_goal_the_paper_field_stops_short_of():
    """clutter seed 1000: a goal 12 mm from an obstacle's inflated surface; the paper's fields hold the
    tip 5 mm short until the time runs out, the relaxed ones let it arrive."""
    task = tasks.task_from_dict(scenes.draw("clutter", 1000)).with_plant("kinematic")
    ends = {}
    for relax in (True, False):
        t = dataclasses.replace(task, controller={"mfi": {"goal_relax": relax}})
        ends[relax], _ = run_episode(t, "mfi", seed=1000, out_dir=None, log="none")
    assert ends[True]["status"] == "reached" and ends[True]["collisions"] == 0
    assert ends[False]["status"] == "timeout" and ends[False]["final_error_m"] > 0.005
