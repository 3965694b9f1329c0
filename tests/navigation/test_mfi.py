"""The MFI policy: interface, state, modes, and pure-kinematic closed loops (the paper's scene (a))."""

import collections

import numpy as np
import pytest

from mjsoft import kinematics
from mjsoft.arm import load_arm
from mjsoft.errors import MjsoftError
from mjsoft.navigation import MFIParams, MFIPolicy, Sensing
from mjsoft.navigation import kinematic_sim as ks

SIM3 = load_arm("sim3")
TimeStep = collections.namedtuple("TimeStep", "step_type reward discount observation")

GOAL_A, SCENE_A = ks.scene_a()


def observation(arm, q=None, goal=(0.2, 0.0, 0.3), base=(0.0, 0.0), sensed=None):
    q = arm.q_min if q is None else np.asarray(q, float)
    pol_pts = [(arm.n_segments, 1.0)] + kinematics.active_points(arm)
    pos = kinematics.points_and_jacobians(arm, q, pol_pts, np.asarray(base) if arm.planar else None)[0]
    m = len(pol_pts)
    obs = {"tip_position": pos[0], "tip_velocity": np.zeros(3), "chamber_lengths": q,
           "base_position": np.asarray(base, float), "goal": np.asarray(goal, float), "body_points": pos[1:],
           "sensed_points": np.zeros((m, 3)), "sensed_valid": np.zeros(m)}
    if sensed is not None:
        for row, point in sensed.items():
            obs["sensed_points"][row] = point
            obs["sensed_valid"][row] = 1.0
    return obs


def test_action_shape_bounds_and_timestep():
    pol = MFIPolicy(SIM3)
    obs = observation(SIM3)
    a = pol(obs)
    assert a.shape == (SIM3.n_action,) and np.all(np.isfinite(a))
    assert np.all(a >= SIM3.q_min) and np.all(a <= SIM3.q_max)
    pol.reset()
    b = pol(TimeStep(0, None, None, obs))
    np.testing.assert_array_equal(a, b)                        # reset -> same first step
    info = pol.last_info
    for key in ("F_t", "F", "F_a", "F_gc", "F_v", "lambda_b", "active_index", "limits_bound",
                "n_saturated", "tip_residual", "v_tip", "tip_only"):
        assert key in info


def test_state_integrates_from_own_command():
    pol = MFIPolicy(SIM3)
    obs = observation(SIM3)
    a1 = pol(obs)
    a2 = pol(obs)                                               # same measurement: keeps integrating
    assert np.linalg.norm(a2 - SIM3.q_min) > np.linalg.norm(a1 - SIM3.q_min)
    assert pol.last_info["limits_bound"]                        # sim3 starts on l_min


def test_params_from_dict_and_errors():
    pol = MFIPolicy(SIM3, params={"v_d": 0.01, "c": 0.045})
    assert pol.params.v_d == 0.01 and pol.params.c == 0.045
    with pytest.raises(MjsoftError) as e:
        MFIPolicy(SIM3, params={"v_desired": 0.01})
    assert e.value.key == "v_desired" and "unknown" in str(e.value)
    with pytest.raises(MjsoftError) as e:                       # Eq. (25) needs r_l1 < r_l2
        MFIPolicy(SIM3, params={"r_l1": 0.07})
    assert e.value.key == "r_l1" and "sensing range" in str(e.value)
    MFIPolicy(SIM3, sensing={"range": 0.08}, params={"r_l1": 0.07})
    with pytest.raises(MjsoftError) as e:
        MFIParams(mode="both")
    assert e.value.key == "mode"
    with pytest.raises(MjsoftError) as e:
        MFIPolicy(SIM3, dt=0.0)
    assert e.value.key == "dt"
    obs = observation(SIM3)
    del obs["goal"]
    with pytest.raises(MjsoftError) as e:
        MFIPolicy(SIM3)(obs)
    assert e.value.key == "goal"
    np.testing.assert_allclose(MFIParams(r_ref=(0, 0, -2)).r_ref, (0, 0, -1))
    for bad in ({"active_points_per_segment": 0}, {"active_points_per_segment": 2.0}, {"range": 0.0},
                {"margin": -0.001}, {"range": float("nan")}):
        with pytest.raises(MjsoftError) as e:
            MFIPolicy(SIM3, sensing=bad)
        assert e.value.key == next(iter(bad))
    with pytest.raises(MjsoftError) as e:                       # sensing is the sensor's, not a parameter
        MFIPolicy(SIM3, params={"active_points_per_segment": 4})
    assert e.value.key == "active_points_per_segment" and "unknown" in str(e.value)


def test_defaults_are_the_values_that_worked():
    p = MFIParams()
    assert (Sensing().range, p.r_l1, p.v_d, p.K_v, p.K_omega, p.r_ref, p.r_gl, p.K_P, p.K_D, p.c, p.r_l, p.c_perp,
            p.r_b, p.damping, p.K_pz_norm, p.K_Dz, p.F_max, p.z_max) == (
        0.06, 0.02, 0.02, 2.0, 1.0, (0.0, 0.0, -1.0), 0.03, 1.0, 2.0, 0.09, 0.05, 3e-6, 0.03, 0.02, 0.25,
        1.0, 0.5, 0.02)


def test_sensing_beyond_r_l2_is_ignored_and_active_point_chosen():
    pol = MFIPolicy(SIM3)
    obs = observation(SIM3)
    bp = obs["body_points"]
    far = {0: obs["tip_position"] + [0.07, 0, 0]}
    pol(observation(SIM3, sensed=far))
    assert pol.last_info["r_tip"] == np.inf and pol.last_info["active_index"] == -1
    # The range is the sensing's: 4 cm is seen inside 6 cm (lambda_b of Eq. (25) between 0 and 1),
    # not inside 3 cm.
    seen = {0: obs["tip_position"] + [0.04, 0, 0], 4: bp[3] + [0.04, 0, 0]}
    for r_l2, inside in ((0.06, True), (0.03, False)):
        pol = MFIPolicy(SIM3, sensing=Sensing(range=r_l2), params={"r_l1": 0.02})
        pol(observation(SIM3, sensed=seen))
        assert (pol.last_info["active_index"] == 3) == inside and np.isfinite(pol.last_info["r_tip"]) == inside
        assert (0.0 < pol.last_info["lambda_b"] < 1.0) == inside
    # Denser active points: the policy's points are the sensor's.
    assert MFIPolicy(SIM3, sensing={"active_points_per_segment": 5}).points == kinematics.active_points(SIM3, 5)
    pol.reset()
    near = {3: bp[2] + [0.04, 0, 0], 5: bp[4] + [0.015, 0, 0]}
    pol(observation(SIM3, sensed=near))
    assert pol.last_info["active_index"] == 4 and pol.last_info["lambda_b"] == 1.0


def test_planar_base_and_tip_only_modes():
    arm = SIM3.with_base("planar")
    pol = MFIPolicy(arm)
    a = pol(observation(arm, base=(0.05, -0.02)))
    assert a.shape == (arm.n_action,) and abs(a[0] - 0.05) < 1e-3 and abs(a[1] + 0.02) < 1e-3
    res = ks.run(MFIPolicy(arm), [0.25, 0.1, 0.48], steps=1600)     # base under the tip, arm extends
    assert res["first_reached"] is not None
    proto = load_arm("proto2")
    pol = MFIPolicy(proto)
    assert pol.tip_only                                        # N < 3: the paper's q_dot = q_dot_t
    assert not MFIPolicy(proto, params={"mode": "full"}).tip_only
    assert MFIPolicy(SIM3, params={"mode": "tip_only"}).tip_only
    a = pol(observation(proto, goal=(0.03, 0.0, 0.08)))
    assert a.shape == (6,) and np.all(a >= proto.q_min) and np.all(a <= proto.q_max)


def test_limit_aware_vs_clip_only_from_l_min():
    # sim3 starts with every chamber on l_min; the goal is below: clip-only never moves.
    goal = [0.2, 0.0, 0.3]
    aware = ks.run(MFIPolicy(SIM3), goal, steps=300)
    clip = ks.run(MFIPolicy(SIM3, params={"limits": "clip"}), goal, steps=300)
    assert np.linalg.norm(aware["tip"][-1] - aware["tip"][0]) > 0.004
    assert np.linalg.norm(clip["tip"][-1] - clip["tip"][0]) < 1e-6


def test_scene_a_mfi_reaches_goal_behind_plate():
    res = ks.run(MFIPolicy(SIM3), GOAL_A, SCENE_A, steps=2400)
    assert res["first_reached"] is not None and res["final_error"] < 0.005
    assert res["min_clearance"] > 0.005
    straight = np.linalg.norm(GOAL_A - res["tip"][0])
    assert np.sum(np.linalg.norm(np.diff(res["tip"], axis=0), axis=1)) > 1.2 * straight   # went around


def test_whole_body_term_keeps_body_off_a_plane():
    # The S-shaped reach toward (0.1, 0, 0.25) swings the middle section to x ~ -0.08 m; a wall
    # at x = -0.06 is hit unless the active points sense it.
    goal = [0.1, 0.0, 0.25]
    wall = ks.plate([-0.06, 0.0, 0.2], [1.0, 0.0, 0.0], 0.2, 0.2)
    seen = ks.run(MFIPolicy(SIM3), goal, [wall], steps=2400)
    blind = ks.run(MFIPolicy(SIM3), goal, [wall], steps=2400, sense_body=False)
    assert blind["min_clearance"] < 0.002
    assert seen["min_clearance"] > 0.015
    assert seen["first_reached"] is not None


@pytest.mark.parametrize("cls_name", ["MFIPolicy", "APFPolicy"])
def test_actions_stay_finite_and_in_bounds_on_random_and_degenerate_input(cls_name):
    import mjsoft.navigation as nav

    rng = np.random.default_rng(5)
    for arm in (SIM3, SIM3.with_base("planar"), load_arm("proto2")):
        pol = getattr(nav, cls_name)(arm)
        m = len(pol.points)
        for i in range(60):
            q = rng.uniform(arm.q_min, arm.q_max)
            obs = observation(arm, q=q, goal=rng.uniform(-0.3, 0.5, 3))
            pts = np.vstack([obs["tip_position"], obs["body_points"]])
            kind = i % 4
            if kind == 0:                                      # obstacle touching every point (r = 0)
                obs["sensed_points"], obs["sensed_valid"] = pts.copy(), np.ones(m + 1)
            elif kind == 1:                                    # random nearby points
                obs["sensed_points"] = pts + rng.normal(scale=0.02, size=pts.shape)
                obs["sensed_valid"] = (rng.uniform(size=m + 1) > 0.5).astype(float)
            elif kind == 2:                                    # goal at the tip, head-on velocity
                obs["goal"] = obs["tip_position"].copy()
                obs["sensed_points"][0] = obs["tip_position"] + [0.0, 0.0, 0.01]
                obs["sensed_valid"][0] = 1.0
                obs["tip_velocity"] = np.array([0.0, 0.0, 0.02])
            a = pol(obs)
            lo = np.concatenate([np.full(arm.n_action - arm.n_chambers, -np.inf), arm.q_min])
            hi = np.concatenate([np.full(arm.n_action - arm.n_chambers, np.inf), arm.q_max])
            assert a.shape == (arm.n_action,) and np.all(np.isfinite(a))
            assert np.all(a >= lo) and np.all(a <= hi)
            if i % 10 == 9:
                pol.reset()


def _guard_case(rng, pol, rows, radii):
    """A random mid-range configuration with body points ``rows`` sensed at distances ``radii``, each
    in a random direction; returns (observation, q, [(point, n)])."""
    span = SIM3.q_max - SIM3.q_min
    q = rng.uniform(SIM3.q_min + 0.3 * span, SIM3.q_max - 0.3 * span)
    obs = observation(SIM3, q, goal=(0.15, -0.1, 0.3))
    sensed, pts = {}, []
    for i, r in zip(rows, radii):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        sensed[1 + i] = obs["body_points"][i] + r * n
        pts.append((pol.points[i], n))
    return observation(SIM3, q, goal=(0.15, -0.1, 0.3), sensed=sensed), q, pts


@pytest.mark.parametrize("guard_mode", ["task", "project"])
@pytest.mark.parametrize("guard_points,rows", [("closest", (4,)), ("all", (4, 3))])
def test_body_guard_is_a_barrier_inside_the_box(guard_points, rows, guard_mode):
    # The active point satisfies dr/dt >= -K_guard (r - r_guard) whenever the rate box allows it,
    # also below r_guard, where that means moving away (the guard pushes it back out); with
    # guard_points = "all" every other sensed point inside r_guard_on keeps dr/dt >= -K_guard r.
    from scipy.optimize import linprog

    prm = {"K_guard": 2.0, "r_guard": 0.012, "r_guard_on": 0.03, "guard_points": guard_points,
           "guard_mode": guard_mode}
    rng = np.random.default_rng(3)
    checked = 0
    for trial in range(40):
        r = (0.006, 0.02)[trial % 2]                        # below r_guard: a retreat is demanded
        radii = (r, r + 0.004)[:len(rows)]                  # rows[0] is the active point
        pol = MFIPolicy(SIM3, params=prm)
        obs, q, pts = _guard_case(rng, pol, rows, radii)
        a = pol(obs)
        assert pol.last_info["active_index"] == rows[0]
        assert [i for i, _ in pol.last_info["guarded"]] == list(rows)
        qdot = (a - q) / pol.dt
        J = kinematics.points_and_jacobians(SIM3, q, [p for p, _ in pts])[1]
        G = np.array([Ji.T @ n for Ji, (_, n) in zip(J, pts)])
        bound = prm["K_guard"] * (np.array(radii) - np.r_[prm["r_guard"], np.zeros(len(rows) - 1)])
        lo = np.maximum((SIM3.q_min - q) / pol.dt, -pol.params.qdot_max)
        hi = np.minimum((SIM3.q_max - q) / pol.dt, pol.params.qdot_max)
        feas = linprog(np.zeros(SIM3.n_action), A_ub=G, b_ub=bound - 1e-6, bounds=list(zip(lo, hi)))
        if feas.status != 0:
            continue
        checked += 1
        assert np.all(G @ qdot <= bound + 1e-9), (trial, G @ qdot, bound)
        if r < prm["r_guard"]:
            assert G[0] @ qdot < 0.0                        # the active point moves away
    assert checked >= 30


def _best_tip_error(Jt, v, G, bound, lo, hi):
    """min |Jt q_dot - v| subject to G q_dot <= bound and lo <= q_dot <= hi (SLSQP reference)."""
    from scipy.optimize import minimize

    best = minimize(lambda x: np.sum((Jt @ x - v) ** 2), np.clip(np.zeros(Jt.shape[1]), lo, hi),
                    jac=lambda x: 2 * Jt.T @ (Jt @ x - v), bounds=list(zip(lo, hi)), method="SLSQP",
                    constraints=[{"type": "ineq", "fun": lambda x: bound - G @ x, "jac": lambda x: -G}],
                    options={"ftol": 1e-14, "maxiter": 500})
    return float(np.sqrt(best.fun))


def test_guard_task_mode_keeps_the_tip_task_where_the_barriers_allow_it():
    # guard_mode = "task" holds the violated barriers above the tip task in one box problem, so the tip
    # keeps its commanded velocity whenever some rates in the box satisfy both (the reference: the
    # smallest tip error under the barriers and the box, by SLSQP); "project" only moves the resolved
    # rates to the nearest ones that satisfy the barriers, which can throw the tip task away.
    rows, worse = (4, 3), 0
    for trial in range(20):
        r = (0.006, 0.02)[trial % 2]
        radii = (r, r + 0.004)
        out = {}
        for mode in ("project", "task"):
            rng = np.random.default_rng(100 + trial)
            prm = {"K_guard": 2.0, "r_guard": 0.012, "r_guard_on": 0.03, "guard_points": "all", "guard_mode": mode}
            pol = MFIPolicy(SIM3, params=prm)
            obs, q, pts = _guard_case(rng, pol, rows, radii)
            v0 = rng.normal(size=3)
            obs["tip_velocity"] = 0.02 * v0 / np.linalg.norm(v0)
            qdot = (pol(obs) - q) / pol.dt
            J = kinematics.points_and_jacobians(SIM3, q, [(SIM3.n_segments, 1.0)] + [p for p, _ in pts])[1]
            G = np.array([Ji.T @ n for Ji, (_, n) in zip(J[1:], pts)])
            bound = prm["K_guard"] * (np.array(radii) - np.r_[prm["r_guard"], 0.0])
            v = pol.last_info["v_tip"]
            assert np.all(G @ qdot <= bound + 1e-9)
            out[mode] = np.linalg.norm(J[0] @ qdot - v)
        lo = np.maximum((SIM3.q_min - q) / pol.dt, -pol.params.qdot_max)
        hi = np.minimum((SIM3.q_max - q) / pol.dt, pol.params.qdot_max)
        best = _best_tip_error(J[0], v, G, bound, lo, hi)
        assert out["task"] <= best + 1e-5, (trial, out, best)
        worse += out["project"] > out["task"] + 1e-3
    assert worse >= 5                        # the projection gave the tip task away in these cases


def test_stall_rule_realigns_an_undeliverable_tip_velocity():
    # Straight arm on l_min, commanded tip velocity almost straight down: the box can deliver only its
    # small sideways part. With tip_sync the integrated velocity takes the delivered direction at its
    # own speed; with tip_sync = 0 (the paper's pure integration) it keeps pointing down.
    obs = observation(SIM3, goal=(0.05, 0.0, 0.2))
    obs["tip_velocity"] = np.array([0.002, 0.0, -0.02])
    out = {}
    for sync in (0.0, 0.8):
        pol = MFIPolicy(SIM3, params={"tip_sync": sync})
        q = pol(obs)
        qdot = (q - SIM3.q_min) / pol.dt
        u = kinematics.points_and_jacobians(SIM3, SIM3.q_min, [(SIM3.n_segments, 1.0)])[1][0] @ qdot
        out[sync] = (pol.last_info["v_tip"], u)
    v_off, u = out[0.0]
    assert np.linalg.norm(u - v_off) > 0.8 * np.linalg.norm(v_off)        # most of the command is lost
    assert v_off[2] < -0.9 * np.linalg.norm(v_off)                         # ... and the state still points down
    v_on, u = out[0.8]
    np.testing.assert_allclose(np.linalg.norm(v_on), np.linalg.norm(v_off), rtol=1e-12)   # same speed
    np.testing.assert_allclose(v_on / np.linalg.norm(v_on), u / np.linalg.norm(u), atol=1e-12)  # delivered direction


def test_stall_rule_frees_a_straight_arm_held_by_the_fields():
    # A block in front of the straight arm at the tip's height, the goal below the start: the fields
    # settle on a downward tip velocity that a straight arm on l_min cannot deliver (docs/navigation.md, note 9).
    # The paper's pure integration never leaves the start; the stall rule goes round and reaches the goal.
    goal = np.array([0.1642, 0.0507, 0.3793])
    block = [ks.Box((0.06, 0.0234, 0.4344), (0.055, 0.055, 0.055))]
    stuck = ks.run(MFIPolicy(SIM3, params={"tip_sync": 0.0, "follow_rule": False}), goal, block, steps=3000)
    freed = ks.run(MFIPolicy(SIM3), goal, block, steps=3000)
    assert stuck["first_reached"] is None and stuck["final_error"] > 0.05
    assert freed["first_reached"] is not None and freed["min_clearance"] > 0.0


def test_slow_turning_rule_lets_the_tip_settle_beside_an_obstacle():
    """docs/scenes/sweep/sphere_above_aside, seed 4: the goal lies 35 mm from a sphere, so the avoidance
    field still acts in the PD region. With the paper's field the slowing tip is turned ever faster
    and circles 11 mm from the goal; with the slow-turning rule it settles on the goal."""
    import dataclasses
    import pathlib

    from mjsoft import tasks
    from mjsoft.episode import run_episode

    path = pathlib.Path(__file__).resolve().parents[2] / "docs" / "scenes" / "sweep" / "sphere_above_aside.toml"
    task = dataclasses.replace(tasks.load_task(path), duration=35.0)
    ends = {}
    for cap in (True, False):
        # goal relaxation off: it frees this goal too (the fields stop inside the goal's clearance)
        t = dataclasses.replace(task, controller={"mfi": {"avoid_turn_cap": cap, "goal_relax": False}})
        m, _ = run_episode(t, "mfi", seed=4, plant="kinematic", out_dir=None)
        ends[cap] = m
    assert ends[True]["status"] == "reached" and ends[True]["collisions"] == 0
    assert ends[False]["status"] == "timeout" and ends[False]["final_error_m"] > 2 * task.tolerance
