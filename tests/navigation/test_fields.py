"""Vector fields of the MFI navigation (Eqs. (7)-(20)) and the APF baseline: properties and rules of
the production kernels, and the kernels against the numpy definitions (reference.py)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mjsoft.navigation import fields as fl
from mjsoft.navigation import so3
from mjsoft.navigation.params import APFParams, MFIParams

from . import reference as ref

PRM = MFIParams()
unit3 = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 3).map(np.array).filter(
    lambda v: np.linalg.norm(v) > 0.1).map(lambda v: v / np.linalg.norm(v))


def rodrigues(w):
    th = np.linalg.norm(w)
    if th == 0:
        return np.eye(3)
    K = so3.hat(w / th)
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


@settings(max_examples=200, deadline=None, derandomize=True)
@given(unit3, unit3, st.sampled_from(["up", "always", "never"]))
def test_boundary_and_avoidance_fields_do_no_work(l_a, n, proj):
    # Zero work: l_a^T F = 0 and l_a^T F_a = 0 for any current, projected or not (Eqs. (8), (10)).
    l_o = np.array(fl.artificial_current(l_a, n, PRM.head_on_sin, np.array([1.0, 0.2, -0.3])))
    l_ob = l_o if proj == "never" else ref.project_xy(l_o, proj == "up")
    F = np.array(fl.boundary_field(l_a, l_ob, PRM.c * 0.7))
    F_a = np.array(fl.avoidance_field(l_a, n, l_o, 2.0))
    assert abs(F @ l_a) < 1e-12
    assert abs(F_a @ l_a) < 1e-12


@settings(max_examples=200, deadline=None, derandomize=True)
@given(unit3, unit3)
def test_boundary_field_follows_the_current_and_avoidance_repels(l_a, n):
    c = l_a @ n
    if abs(c) > 0.995 or abs(c) < 0.01:
        return                                     # head-on / tangential: see the rule tests
    l_o = np.array(fl.artificial_current(l_a, n))
    assert abs(l_o @ n) < 1e-12                    # Eq. (7): tangent to the obstacle
    F = np.array(fl.boundary_field(l_a, l_o, 1.0))
    assert F @ l_o > 0                             # component along l_o
    np.testing.assert_allclose(F, -c * (n - c * l_a), atol=1e-12)        # closed form (note 3)
    F_a = np.array(fl.avoidance_field(l_a, n, l_o, 1.0))
    np.testing.assert_allclose(F_a, -(n - c * l_a), atol=1e-12)          # sign fix of Eq. (10)
    assert F_a @ n < 0                             # away from the obstacle


def test_printed_lo_identity_is_false_but_la_identity_holds():
    l_a = np.array([0.6, 0.0, 0.8])
    n = np.array([1.0, 0.0, 0.0])
    l_o = np.array(fl.artificial_current(l_a, n))
    F_a = np.array(fl.avoidance_field(l_a, n, l_o, 1.0))
    c = l_a @ n
    assert l_o @ F_a == pytest.approx(c * (1 - c * c))   # "l_o^T F_a = 0" of Sec. III-A does not hold
    assert l_a @ F_a == pytest.approx(0.0, abs=1e-15)


def test_gains_vanish_beyond_their_limits():
    assert fl.boundary_gain(PRM.r_l, 0.02, PRM.r_l) == 0.0
    assert fl.boundary_gain(0.9 * PRM.r_l, 0.02, PRM.r_l) == pytest.approx(0.02 / (0.9 * PRM.r_l))
    assert fl.repulsion_gain(PRM.r_b, PRM.c_perp, PRM.r_b) == 0.0
    assert fl.repulsion_gain(0.5 * PRM.r_b, PRM.c_perp, PRM.r_b) > 0.0
    p, v, g = np.zeros(3), np.array([0.02, 0.0, 0.0]), np.array([0.3, 0.0, 0.0])
    for r, has_F, has_Fa in [(0.055, False, False), (0.04, True, False), (0.02, True, True)]:
        r_o = np.array([r * 0.8, r * 0.6, 0.0])
        _, t = fl.mfi_tip_field(p, v, g, r_o, PRM)
        if not has_F:
            assert t["F"] is None or np.allclose(t["F"], 0)
        else:
            assert np.linalg.norm(t["F"]) > 0
            assert np.allclose(t["F_a"], 0) != has_Fa


def test_head_on_rule_turns_sideways_toward_the_goal():
    n = np.array([1.0, 0.0, 0.0])
    goal_dir = np.array([1.0, 0.3, 0.0])                  # goal behind the obstacle, a bit to +y
    l_o = np.array(fl.artificial_current(n, n, 0.1, goal_dir))
    np.testing.assert_allclose(l_o, [0.0, 0.1, 0.0], atol=1e-12)
    # Exactly behind: a fixed perpendicular, deterministic and orthogonal to n.
    l_o2 = np.array(fl.artificial_current(n, n, 0.1, n))
    assert abs(l_o2 @ n) < 1e-12 and np.linalg.norm(l_o2) == pytest.approx(0.1)
    np.testing.assert_allclose(l_o2, fl.artificial_current(n, n, 0.1, n))
    # Continuity at the threshold: a current of norm >= head_on_sin is left as Eq. (7) gives it.
    l_a = np.array([math.cos(0.2), math.sin(0.2), 0.0])
    np.testing.assert_allclose(fl.artificial_current(l_a, n, 0.1), l_a - (l_a @ n) * n)
    # The tip field acts on a head-on approach: sideways, still without work.
    p = np.zeros(3)
    F_t, t = fl.mfi_tip_field(p, 0.02 * n, p + 0.3 * goal_dir, 0.025 * n, PRM)
    assert t["F"][1] > 0 and abs(t["F"] @ n) < 1e-15 and abs(t["F_a"] @ n) < 1e-15


def test_zero_velocity_rule_uses_the_goal_direction():
    F_t, t = fl.mfi_tip_field(np.zeros(3), np.zeros(3), np.zeros(3), None, PRM)     # no heading at all
    np.testing.assert_allclose(F_t, 0.0)
    F_t, t = fl.mfi_tip_field(np.zeros(3), np.zeros(3), np.array([0.0, 0.3, 0.4]), None, PRM)
    np.testing.assert_allclose(t["F_gc"], 0.0)
    np.testing.assert_allclose(F_t, PRM.K_v * PRM.v_d * np.array([0.0, 0.6, 0.8]))   # Eq. (17)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(unit3, unit3)
def test_rotation_to_maps_r_ref_to_u(r_ref, u):
    R = so3.rotation_to(r_ref, u, hint=np.array([0.3, -0.2, 0.9]))
    np.testing.assert_allclose(R @ r_ref, u, atol=1e-12)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    for u2 in (-r_ref + 6e-8 * so3.perpendicular(r_ref), -r_ref):          # at and next to the antipode
        u2 = u2 / np.linalg.norm(u2)
        R = so3.rotation_to(r_ref, u2, hint=u)
        np.testing.assert_allclose(R @ r_ref, u2, atol=1e-12)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


@pytest.mark.parametrize("eps", [0.0, 1e-13, 1e-12, 1e-9, 6e-8, 1e-6])
def test_rotation_to_antiparallel_rule(eps):
    r_ref = np.array([0.0, 0.0, -1.0])
    u = np.array([eps, 0.0, 1.0])
    u /= np.linalg.norm(u)
    hint = np.array([1.0, 0.0, 0.2])
    R = so3.rotation_to(r_ref, u, hint)
    np.testing.assert_allclose(R @ r_ref, u, atol=1e-12)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    if eps == 0.0:
        # pi about the axis of r_ref x hint (the plane of r_ref and the goal): here y.
        np.testing.assert_allclose(R, np.diag([-1.0, 1.0, -1.0]), atol=1e-12)


@pytest.mark.parametrize("beta", [0.0, 1e-12, 1e-8, 1e-5, 0.3, 2.0, math.pi - 1e-2, math.pi - 1e-4,
                                  math.pi - 1e-7, math.pi])
def test_so3_log_at_all_angles(beta):
    rng = np.random.default_rng(3)
    for _ in range(20):
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        w = so3.log(rodrigues(beta * a))
        if beta == math.pi:
            assert np.linalg.norm(w) == pytest.approx(math.pi)
            assert abs(abs(w @ a) - math.pi) < 1e-6              # axis up to its sign
            np.testing.assert_allclose(rodrigues(w), rodrigues(beta * a), atol=1e-9)
        else:
            np.testing.assert_allclose(w, beta * a, atol=1e-9 + 1e-6 * (beta > 3.0))


def test_so3_log_sign_at_pi_is_deterministic():
    R = rodrigues(math.pi * np.array([0.0, -1.0, 0.0]))
    w = so3.log(R)
    np.testing.assert_allclose(w, [0.0, math.pi, 0.0], atol=1e-12)   # largest component positive


@settings(max_examples=300, deadline=None, derandomize=True)
@given(unit3, unit3)
def test_geometric_control_turns_v_toward_goal_without_work(v_hat, g_hat):
    v = 0.02 * v_hat
    F = np.array(fl.geometric_control(v, 0.2 * g_hat, PRM.r_ref, 1.0))
    assert abs(F @ v) < 1e-14
    tang = g_hat - (g_hat @ v_hat) * v_hat
    if np.linalg.norm(tang) > 1e-3:
        assert F @ tang > 0                        # the heading angle to the goal decreases


def test_geometric_control_with_v_antiparallel_to_r_ref():
    v = np.array([0.0, 0.0, 0.02])                 # moving straight up, r_ref = -z
    F = np.array(fl.geometric_control(v, np.array([0.2, 0.0, 0.0]), PRM.r_ref, 1.0))
    assert np.all(np.isfinite(F)) and F[0] > 0 and abs(F @ v) < 1e-15


def test_integration_keeps_speed_under_zero_work_fields():
    v = np.array([0.02, 0.0, 0.0])
    F = np.array([0.0, 0.4, 0.0])
    for _ in range(100):
        v = fl.integrate_velocity(v, F - (F @ v) / (v @ v) * v, 0.01, 0.5, 0.1)
    assert np.linalg.norm(v) == pytest.approx(0.02, rel=1e-12)
    # Plain Euler (preserve_speed False) grows it; caps hold.
    v2 = fl.integrate_velocity(np.array([0.02, 0, 0]), np.array([0, 5.0, 0]), 0.01, 0.5, 0.1, False)
    assert np.linalg.norm(v2) == pytest.approx(math.hypot(0.02, 0.005))
    assert np.linalg.norm(fl.integrate_velocity(np.zeros(3), np.array([50.0, 0, 0]), 1.0, 0.5, 0.1)) <= 0.1


def test_body_weights_two_of_three_rule():
    p_a, p_g = np.zeros(3), np.array([0.3, 0.0, 0.0])
    r_o = np.array([0.02, 0.0, 0.0])                          # occluded: w_a = 1
    far = np.linalg.norm(np.array([0.0, 0.0, 0.4]) - p_g)     # the tip far from the goal: w_c = 1
    assert fl.body_weights(p_g - p_a, r_o, (0.0, 1.0, 0.0), far, 0.05)[3] == 1
    assert fl.body_weights(p_g - p_a, -r_o, (-1.0, 0.0, 0.0), far, 0.05)[3] == 0
    # l_o = 0: cos(gamma) undefined -> w_b = 0; with the tip at the goal only w_a is left.
    assert fl.body_weights(p_g - p_a, r_o, (0.0, 0.0, 0.0), 0.0, 0.05) == (1, 0, 0, 0)


def test_body_field_repels_and_is_gated():
    p_a = np.zeros(3)
    r_o = np.array([0.01, 0.0, 0.0])
    F, t = fl.mfi_body_field(p_a, np.zeros(3), r_o, np.array([0, 0, 0.4]), np.array([0.3, 0, 0]), PRM)
    assert F[0] < 0 and np.allclose(F[1:], 0)               # Eq. (20) sign fixed: away
    F2, t2 = fl.mfi_body_field(p_a, np.array([0.01, 0.01, 0.0]), r_o, np.array([0, 0, 0.4]),
                               np.array([0.3, 0, 0]), PRM)
    assert t2["w_tot"] == 1 and t2["F_body"][1] > 0          # boundary following along +y
    F3, t3 = fl.mfi_body_field(p_a, np.array([0.0, 0.01, 0.01]), r_o, np.array([0, 0, 0.4]),
                               np.array([0.3, 0, 0]), PRM)
    u = np.array([0.0, 1.0, 1.0]) / math.sqrt(2)            # body current projected into xy always
    l_o = ref.project_xy(ref.artificial_current(u, np.array([1.0, 0, 0])), False)
    np.testing.assert_allclose(t3["F_body"], ref.boundary_field(u, l_o, PRM.c, 0.01 * math.sqrt(2) / 0.01),
                               atol=1e-15)


def test_apf_fields():
    prm = APFParams()
    p, g = np.zeros(3), np.array([0.2, 0.0, 0.0])
    F, t = fl.apf_tip_field(p, np.zeros(3), g, None, prm)
    np.testing.assert_allclose(F, prm.K_att * g)
    r_o = np.array([0.01, 0.0, 0.0])
    F, t = fl.apf_tip_field(p, np.zeros(3), g, r_o, prm)
    gain = prm.eta * (1 / 0.01 - 1 / prm.rho0) / 0.01**2
    np.testing.assert_allclose(t["F_rep"], [-gain, 0, 0])
    _, t = fl.apf_tip_field(p, np.zeros(3), g, np.array([prm.rho0, 0, 0]), prm)
    np.testing.assert_allclose(t["F_rep"], 0.0)
    Fb, _ = fl.apf_body_field(p, np.array([0.0, 0.01, 0.0]), r_o, p, g, prm)
    assert Fb[0] < 0 and Fb[1] == pytest.approx(-prm.K_damp * 0.01)


def test_slow_turning_rule_bounds_the_avoidance_turn_rate():
    """Below v_d the avoidance field (10) scales with the speed: it turns p_dot at no more than the
    rate it has at v_d (f / v_d), where the paper's field turns it at f / |p_dot| (unbounded as the
    tip slows down near the goal). At and above v_d, and with the rule off, it is the paper's (10)."""
    paper = MFIParams(avoid_turn_cap=False)
    p, g = np.zeros(3), np.array([0.02, 0.0, 0.0])       # inside r_gl: the PD region, where the tip slows
    r_o = np.array([0.0, 0.015, 0.0])                    # an obstacle inside r_b
    f = fl.repulsion_gain(0.015, PRM.c_perp, PRM.r_b)
    for speed in (1e-4, 1e-3, 0.01, PRM.v_d, 0.05):
        v = speed * np.array([0.6, 0.0, 0.8])
        _, capped = fl.mfi_tip_field(p, v, g, r_o, PRM)
        _, original = fl.mfi_tip_field(p, v, g, r_o, paper)
        turn = np.linalg.norm(capped["F_a"]) / speed      # rad/s (F_a is orthogonal to p_dot)
        assert capped["F_a"] @ v == pytest.approx(0.0, abs=1e-15)
        assert turn <= f / PRM.v_d * (1 + 1e-12)
        if speed >= PRM.v_d:
            np.testing.assert_allclose(capped["F_a"], original["F_a"])
        else:
            np.testing.assert_allclose(capped["F_a"], original["F_a"] * speed / PRM.v_d)


def test_one_inverse_square_gain_for_the_avoidance_and_the_apf_repulsion():
    # Eq. (11) and Khatib's repulsion are the same function of (r, gain, limit).
    for r in (1e-9, 0.005, 0.02, 0.029, 0.03, 0.05):
        assert fl.repulsion_gain(r, 3e-6, 0.03) == pytest.approx(ref.inverse_square_gain(r, 3e-6, 0.03), rel=1e-15)
    p, g, r_o = np.zeros(3), np.array([0.2, 0.0, 0.0]), np.array([0.012, 0.0, 0.0])
    F_b = fl.mfi_body_field(p, np.zeros(3), r_o, g, g, MFIParams(c_perp=1e-5, r_b=0.03))[1]["F_b"]
    np.testing.assert_array_equal(F_b, fl.apf_body_field(p, np.zeros(3), r_o, g, g, APFParams())[1]["F_b"])


@pytest.mark.parametrize("xy", ["up", "always", "never"])
def test_kernels_match_the_numpy_definitions(xy):
    rng = np.random.default_rng(5)
    prm, apf = MFIParams(tip_current_xy=xy, goal_relax=False), APFParams()   # the paper's fields
    for i in range(300):
        p = rng.uniform(-0.3, 0.3, 3)
        p_g = p + rng.normal(size=3) * (0.01 if i % 4 == 0 else 0.2)     # some inside r_gl (PD)
        v = rng.normal(size=3) * 0.05 if i % 7 else np.zeros(3)
        if i % 11 == 0:
            v = -0.05 * np.asarray(prm.r_ref)                              # antiparallel to r_ref
        r_o = rng.normal(size=3) * 0.02 if i % 5 else None
        if i % 13 == 0 and r_o is not None:
            r_o = -v * 0.3 if np.linalg.norm(v) > 0 else r_o               # head on
        F, _ = fl.mfi_tip_field(p, v, p_g, r_o, prm)
        np.testing.assert_allclose(F, ref.mfi_tip_field(p, v, p_g, r_o, prm), rtol=0, atol=1e-13)
        np.testing.assert_allclose(fl.apf_tip_field(p, v, p_g, r_o, apf)[0], ref.apf_tip_field(p, v, p_g, r_o, apf),
                                   rtol=0, atol=1e-13)
        F = rng.normal(size=3) * (0.1 if i % 2 else 2.0)
        np.testing.assert_allclose(fl.integrate_velocity(v, F, 0.01, 0.5, 0.1),
                                   ref.integrate_velocity(v, F, 0.01, 0.5, 0.1), rtol=0, atol=1e-15)
        if r_o is not None:
            Fb, terms = fl.mfi_body_field(p, v, r_o, p_g + 0.1, p_g, prm)
            Fb0, w = ref.mfi_body_field(p, v, r_o, p_g + 0.1, p_g, prm)
            assert terms["w"] == w[:3] and terms["w_tot"] == w[3]
            np.testing.assert_allclose(Fb, Fb0, rtol=0, atol=1e-15)


@pytest.mark.parametrize("angle", [0.3, 2.0, math.pi - 2e-3, math.pi - 5e-4, math.pi])
def test_float_heading_control_matches_the_numpy_rotations(angle):
    # Eqs. (14)-(16) in floats against the numpy rotations, up to the rotations near pi (where the
    # kernel hands over to them) and with v antiparallel to r_ref.
    rng = np.random.default_rng(8)
    r_ref = np.array([0.0, 0.0, -1.0])
    for _ in range(40):
        v = rng.normal(size=3)
        v *= 0.02 / np.linalg.norm(v)
        axis = np.cross(v, rng.normal(size=3))
        r_g = 0.2 * rodrigues(angle * axis / np.linalg.norm(axis)) @ (v / 0.02)
        for vv in (v, -0.02 * r_ref):
            np.testing.assert_allclose(fl.geometric_control(vv, r_g, r_ref, 1.0),
                                       ref.geometric_control(vv, r_g, r_ref, 1.0), rtol=0, atol=1e-12)
