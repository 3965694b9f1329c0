"""Modal kinematics against the 60-digit spec vectors, the numpy oracles, central differences and invariants."""

import json
import math
import pathlib

import kinematics_reference as ref
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mjsoft import kinematics as K
from mjsoft.arm import load_arm

DATA = json.loads((pathlib.Path(__file__).parent / "data" / "modal_vectors.json").read_text())
L0, R = DATA["params"]["L0"], DATA["params"]["r"]
SIM3, PROTO2 = load_arm("sim3"), load_arm("proto2")
assert SIM3.L0[0] == L0 and SIM3.r[0] == R  # the vectors use sim3's section
SINGLE = pytest.mark.parametrize("case", DATA["single_section"], ids=lambda c: f"{c['note']}-xi{c['xi']}")
THREE = pytest.mark.parametrize("case", DATA["three_section"], ids=lambda c: f"{c['note']}-s{c['section']}")
JACOBIANS = pytest.mark.parametrize("case", DATA["jacobians"], ids=lambda c: f"{c['note']}-s{c['section']}")
ARMS_AND_BASES = [pytest.param(a, b, id=f"{a.name}-{'planar' if b else 'fixed'}")
                  for a in (SIM3, PROTO2) for b in (None, (0.07, -0.03))]


# --- the oracles against the spec vectors ---------------------------------------------------------
@SINGLE
def test_reference_single_section(case):
    np.testing.assert_allclose(ref.section_transform(case["l"], case["xi"], L0, R), case["T_exact"], atol=1e-12)
    np.testing.assert_allclose(ref.section_transform(case["l"], case["xi"], L0, R, order=11), case["T_series11"],
                               atol=1e-12)


@THREE
def test_reference_three_sections(case):
    args = (SIM3, case["q"], case["section"], case["xi"])
    np.testing.assert_allclose(ref.point_transform(*args), case["T_exact"], atol=1e-12)
    np.testing.assert_allclose(ref.point_transform(*args, order=11), case["T_series11"], atol=1e-12)


@JACOBIANS
def test_reference_central_jacobians(case):
    Jp, Ja = ref.central_jacobians(SIM3, case["q"], case["section"], case["xi"])
    np.testing.assert_allclose(Jp, case["J_pos"], atol=1e-6)
    np.testing.assert_allclose(Ja, case["J_ang_spatial"], atol=1e-6)


@settings(max_examples=100, deadline=None)
@given(l=st.lists(st.floats(0.0, 0.044, allow_nan=False), min_size=3, max_size=3), xi=st.floats(0.0, 1.0))
def test_paper_series_close_to_exact_in_its_range(l, xi):
    T = ref.section_transform(l, xi, L0, R)
    Ts = ref.section_transform(l, xi, L0, R, order=11)
    assert np.all(np.isfinite(Ts))
    assert np.abs(Ts - T).max() < 3e-3      # the paper's 11th-order series in the ROBIO box (phi <= 3.26 rad)


# --- the package against the spec vectors -----------------------------------------------------------
@SINGLE
def test_single_section(case):
    q = np.concatenate([case["l"], np.zeros(6)])
    np.testing.assert_allclose(K.point_transform(SIM3, q, 1, case["xi"]), case["T_exact"], rtol=0, atol=1e-12)


@THREE
def test_three_sections(case):
    T = K.point_transform(SIM3, case["q"], case["section"], case["xi"])
    np.testing.assert_allclose(T, case["T_exact"], rtol=0, atol=1e-12)


@JACOBIANS
def test_jacobian_vectors(case):
    pt = [(case["section"], case["xi"])]
    pos, Jp, Ja, Rm = K.points_and_jacobians(SIM3, case["q"], pt, angular=True)
    np.testing.assert_allclose(Jp[0], case["J_pos"], rtol=0, atol=1e-10)
    np.testing.assert_allclose(Ja[0], case["J_ang_spatial"], rtol=0, atol=1e-10)
    pos2, Jp2 = K.points_and_jacobians(SIM3, case["q"], pt)
    np.testing.assert_array_equal(pos2, pos)
    np.testing.assert_array_equal(Jp2, Jp)


def test_curvatures_match_the_spec_bend_angle_and_plane():
    for case in DATA["single_section"]:
        u, v = K.curvatures(R, case["l"])
        phi, theta = case["curve"]["phi"], case["curve"]["theta"]
        assert math.hypot(u[0], v[0]) == pytest.approx(phi, rel=1e-13, abs=1e-15)
        if phi > 0:
            assert math.atan2(v[0], u[0]) == pytest.approx(theta, abs=1e-12)
    q = np.random.default_rng(3).uniform(SIM3.q_min, SIM3.q_max)
    np.testing.assert_array_equal(np.stack(K.curvatures(SIM3, q)), np.stack(K.curvatures(R, q)))
    assert K.curvatures(SIM3, q)[0].shape == (3,)


# --- the package against the oracles and central differences ----------------------------------------
@pytest.mark.parametrize("arm,base", ARMS_AND_BASES)
def test_points_and_jacobians_against_reference(arm, base):
    rng = np.random.default_rng(5)
    pts = [(arm.n_segments, 1.0), (1, 0.0), (1, 0.35), (2, 1.0), (2, 0.8), (arm.n_segments, 0.5)]
    off = 0 if base is None else 2
    for q in [np.zeros(arm.n_chambers), np.full(arm.n_chambers, 1e-9)] + list(
            rng.uniform(arm.q_min, arm.q_max, size=(5, arm.n_chambers))):
        pos, Jp, Ja, Rm = K.points_and_jacobians(arm, q, pts, base, angular=True)
        assert Jp.shape == Ja.shape == (len(pts), 3, arm.n_chambers + off)
        for k, (s, xi) in enumerate(pts):
            T = ref.point_transform(arm, q, s, xi, base)
            np.testing.assert_allclose(pos[k], T[:3, 3], atol=1e-14)
            np.testing.assert_allclose(Rm[k], T[:3, :3], atol=1e-14)
            np.testing.assert_allclose(K.point_transform(arm, q, s, xi, base), T, atol=1e-14)
            cp, ca = ref.central_jacobians(arm, q, s, xi, base)
            scale = np.abs(cp).max()
            np.testing.assert_allclose(Jp[k], cp, atol=1e-6 * scale)
            np.testing.assert_allclose(Ja[k], ca, atol=1e-6 * scale)


@settings(max_examples=200, deadline=None)
@given(q=st.lists(st.floats(0.0, 0.044, allow_nan=False), min_size=9, max_size=9), section=st.integers(1, 3),
       xi=st.floats(0.0, 1.0))
def test_exact_transforms_finite_orthonormal_and_equal_to_reference(q, section, xi):
    T = K.point_transform(SIM3, np.array(q), section, xi)
    assert np.all(np.isfinite(T))
    Rm = T[:3, :3]
    np.testing.assert_allclose(Rm.T @ Rm, np.eye(3), atol=1e-12)
    assert np.linalg.det(Rm) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    np.testing.assert_allclose(T, ref.point_transform(SIM3, q, section, xi), atol=1e-14)


def test_default_point_is_the_tip():
    q = np.random.default_rng(6).uniform(SIM3.q_min, SIM3.q_max)
    np.testing.assert_array_equal(K.point_transform(SIM3, q), K.point_transform(SIM3, q, 3, 1.0))
    pos, _ = K.points_and_jacobians(SIM3, q, [(3, 1.0)])
    np.testing.assert_array_equal(pos[0], K.point_transform(SIM3, q)[:3, 3])


def test_planar_base_columns_and_translation():
    q = np.random.default_rng(1).uniform(SIM3.q_min, SIM3.q_max)
    base = (0.1, -0.2)
    np.testing.assert_allclose(K.point_transform(SIM3, q, base_xy=base)[:3, 3],
                               K.point_transform(SIM3, q)[:3, 3] + [0.1, -0.2, 0.0], atol=1e-15)
    _, J, Ja, _ = K.points_and_jacobians(SIM3, q, [(3, 1.0)], base, angular=True)
    assert J.shape == (1, 3, 11)
    np.testing.assert_array_equal(J[0, :, :2], [[1, 0], [0, 1], [0, 0]])
    np.testing.assert_array_equal(Ja[0, :, :2], 0.0)
    np.testing.assert_allclose(J[0, :, 2:], K.points_and_jacobians(SIM3, q, [(3, 1.0)])[1][0], atol=1e-14)


def test_straight_and_near_straight():
    T = K.point_transform(SIM3, np.zeros(9))
    np.testing.assert_allclose(T[:3, 3], [0, 0, 0.45], atol=1e-15)
    J = K.points_and_jacobians(SIM3, np.zeros(9), [(3, 1.0)])[1][0]
    # Straight tip: row 1 starts -(2/(3r))(L0/2 + 2 L0), row 3 all 1/3.
    assert J[0, 0] == pytest.approx(-(2 / (3 * R)) * (L0 / 2 + 2 * L0))
    np.testing.assert_allclose(J[2], np.full(9, 1 / 3), atol=1e-14)
    # 1e-9 m perturbations: smooth, no branch at the straight pose.
    qn = np.full(9, 1e-9) * np.arange(9)
    Jn = K.points_and_jacobians(SIM3, qn, [(3, 1.0)])[1][0]
    np.testing.assert_allclose(Jn, J, atol=1e-4)  # O(|dq| L0/r^2)
    np.testing.assert_allclose(ref.central_jacobians(SIM3, qn, 3, 1.0)[0], Jn, atol=1e-6)


def test_forward_difference_is_only_approximate():
    q = np.array(DATA["jacobians"][2]["q"])
    J = K.points_and_jacobians(SIM3, q, [(3, 1.0)])[1][0]
    err = np.abs(K.point_jacobian_fd(SIM3, q) - J).max()
    assert 1e-6 < err < 5e-3  # about (delta/2) L0/r^2: ~7.6e-4 for delta = 1e-6
    Jb = K.point_jacobian_fd(SIM3, q, 3, 1.0, base_xy=(0.1, 0.0))
    np.testing.assert_array_equal(Jb[:, :2], [[1, 0], [0, 1], [0, 0]])


def test_active_points_exclude_tip():
    pts = K.active_points(SIM3, 3)
    assert len(pts) == 8 and (3, 1.0) not in pts and pts[0] == (1, 1 / 3)
    with pytest.raises(ValueError):
        K.active_points(SIM3, 0)


def test_input_checks():
    with pytest.raises(ValueError, match="shape"):
        K.point_transform(SIM3, np.zeros(6), 1, 0.5)
    with pytest.raises(ValueError, match="section in 1.."):
        K.point_transform(SIM3, np.zeros(9), 4, 0.5)
    with pytest.raises(ValueError, match="xi in"):
        K.points_and_jacobians(SIM3, np.zeros(9), [(1, 1.5)])
    with pytest.raises(ValueError, match="section in 1.."):
        K.points_and_jacobians(PROTO2, np.zeros(6), [(3, 0.5)], (0.0, 0.0))
