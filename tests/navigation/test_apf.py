"""The APF baseline policy: same interface as MFI, trapped in the paper's scene (a)."""

import numpy as np

from mjsoft import kinematics
from mjsoft.arm import load_arm
from mjsoft.errors import MjsoftError
from mjsoft.navigation import APFParams, APFPolicy
from mjsoft.navigation import kinematic_sim as ks

SIM3 = load_arm("sim3")


def _obs(arm):
    pts = [(arm.n_segments, 1.0)] + kinematics.active_points(arm)
    pos = kinematics.points_and_jacobians(arm, arm.q_min, pts)[0]
    return {"tip_position": pos[0], "tip_velocity": np.zeros(3), "chamber_lengths": arm.q_min,
            "base_position": np.zeros(2), "goal": np.array([0.2, 0.0, 0.3]), "body_points": pos[1:],
            "sensed_points": np.zeros((len(pts), 3)), "sensed_valid": np.zeros(len(pts))}


def test_interface_and_params():
    pol = APFPolicy(SIM3, params={"eta": 2e-5})
    assert pol.params.eta == 2e-5 and APFParams().K_att == 0.25 and APFParams().rho0 == 0.03
    a = pol(_obs(SIM3))
    assert a.shape == (SIM3.n_action,) and np.all(a >= SIM3.q_min) and np.all(a <= SIM3.q_max)
    assert "F_att" in pol.last_info and "lambda_b" in pol.last_info
    try:
        APFParams.from_dict({"K_P": 1.0})
    except MjsoftError as e:
        assert e.key == "K_P"
    else:
        raise AssertionError("unknown key accepted")


def test_apf_reaches_a_free_goal():
    res = ks.run(APFPolicy(SIM3), [0.2, 0.0, 0.3], steps=1500)
    assert res["first_reached"] is not None


def test_scene_a_apf_is_trapped():
    goal, scene = ks.scene_a()
    res = ks.run(APFPolicy(SIM3), goal, scene, steps=2400)
    assert res["final_error"] > 0.1
    assert res["error"][-1000] - res["error"][-1] < 0.005     # no progress: a local minimum
    assert res["min_clearance"] > 0.005
