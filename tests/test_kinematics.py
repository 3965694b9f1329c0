"""Modal kinematics against the spec's 60-digit vectors, central differences and invariants."""

import json
import pathlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mjsoft import kinematics as K
from mjsoft.arm import load_arm

VECTORS = pathlib.Path(__file__).resolve().parents[2] / "shared" / "spec" / "modal_vectors.json"
_local = pathlib.Path(__file__).parent / "data" / "modal_vectors.json"
DATA = json.loads((VECTORS if VECTORS.exists() else _local).read_text())
L0, R = DATA["params"]["L0"], DATA["params"]["r"]
SIM3 = load_arm("sim3")
assert SIM3.L0[0] == L0 and SIM3.r[0] == R  # the vectors use sim3's section


@pytest.mark.parametrize("case", DATA["single_section"], ids=lambda c: f"{c['note']}-xi{c['xi']}")
def test_single_section_exact(case):
    T = K.section_transform(case["l"], case["xi"], L0, R)
    np.testing.assert_allclose(T, case["T_exact"], rtol=0, atol=1e-12)


@pytest.mark.parametrize("case", DATA["single_section"], ids=lambda c: f"{c['note']}-xi{c['xi']}")
def test_single_section_series11(case):
    T = K.section_transform(case["l"], case["xi"], L0, R, order=11)
    np.testing.assert_allclose(T, case["T_series11"], rtol=0, atol=1e-12)


@pytest.mark.parametrize("case", DATA["three_section"], ids=lambda c: f"{c['note']}-s{c['section']}")
def test_three_sections(case):
    T = K.point_transform(SIM3, case["q"], case["section"], case["xi"])
    np.testing.assert_allclose(T, case["T_exact"], rtol=0, atol=1e-12)
    Ts = K.point_transform(SIM3, case["q"], case["section"], case["xi"], order=11)
    np.testing.assert_allclose(Ts, case["T_series11"], rtol=0, atol=1e-12)


@pytest.mark.parametrize("case", DATA["jacobians"], ids=lambda c: f"{c['note']}-s{c['section']}")
def test_jacobian_vectors(case):
    Jp, Ja = K.point_jacobians(SIM3, case["q"], case["section"], case["xi"])
    np.testing.assert_allclose(Jp, case["J_pos"], rtol=0, atol=1e-10)
    np.testing.assert_allclose(Ja, case["J_ang_spatial"], rtol=0, atol=1e-10)
    np.testing.assert_allclose(K.point_jacobian(SIM3, case["q"], case["section"], case["xi"]), Jp)


def _central(arm, q, section, xi, base_xy=None, h=1e-6):
    cols = []
    for j in range(q.size):
        dq = np.zeros_like(q)
        dq[j] = h
        cols.append((K.point_transform(arm, q + dq, section, xi, base_xy)[:3, 3]
                     - K.point_transform(arm, q - dq, section, xi, base_xy)[:3, 3]) / (2 * h))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("arm_name", ["sim3", "proto2"])
def test_jacobian_vs_central_difference(arm_name):
    arm = load_arm(arm_name)
    rng = np.random.default_rng(0)
    for _ in range(10):
        q = rng.uniform(arm.q_min, arm.q_max)
        section = int(rng.integers(1, arm.n_segments + 1))
        xi = float(rng.uniform(0, 1))
        J = K.point_jacobian(arm, q, section, xi)
        np.testing.assert_allclose(J, _central(arm, q, section, xi), atol=2e-7 * np.abs(J).max())


def test_planar_base_columns_and_translation():
    rng = np.random.default_rng(1)
    q = rng.uniform(SIM3.q_min, SIM3.q_max)
    base = (0.1, -0.2)
    T0 = K.point_transform(SIM3, q, 3, 1.0)
    T = K.point_transform(SIM3, q, 3, 1.0, base_xy=base)
    np.testing.assert_allclose(T[:3, 3], T0[:3, 3] + [0.1, -0.2, 0.0], atol=1e-15)
    J = K.point_jacobian(SIM3, q, 3, 1.0, base_xy=base)
    assert J.shape == (3, 11)
    np.testing.assert_allclose(J[:, :2], [[1, 0], [0, 1], [0, 0]])
    np.testing.assert_allclose(J[:, 2:], K.point_jacobian(SIM3, q, 3, 1.0), atol=1e-14)


def test_straight_and_near_straight():
    q = np.zeros(9)
    T = K.point_transform(SIM3, q, 3, 1.0)
    np.testing.assert_allclose(T[:3, 3], [0, 0, 0.45], atol=1e-15)
    J = K.point_jacobian(SIM3, q, 3, 1.0)
    # Spec §6.3: straight tip, row 1 starts -(2/(3r))(L0/2 + 2 L0), row 3 all 1/3.
    assert J[0, 0] == pytest.approx(-(2 / (3 * R)) * (L0 / 2 + 2 * L0))
    np.testing.assert_allclose(J[2], np.full(9, 1 / 3), atol=1e-14)
    # 1e-9 m perturbations: smooth, no branch at the straight pose.
    qn = np.full(9, 1e-9) * np.arange(9)
    np.testing.assert_allclose(K.point_jacobian(SIM3, qn, 3, 1.0), J, atol=1e-4)  # O(|dq| L0/r^2)
    np.testing.assert_allclose(_central(SIM3, qn, 3, 1.0), K.point_jacobian(SIM3, qn, 3, 1.0), atol=1e-6)


def test_forward_difference_is_only_approximate():
    q = np.array(DATA["jacobians"][2]["q"])
    J = K.point_jacobian(SIM3, q, 3, 1.0)
    err = np.abs(K.point_jacobian_fd(SIM3, q, 3, 1.0) - J).max()
    assert 1e-6 < err < 5e-3  # spec §5.3: ~7.6e-4 for delta = 1e-6


def test_points_and_jacobians_matches_single_calls():
    rng = np.random.default_rng(2)
    q = rng.uniform(SIM3.q_min, SIM3.q_max)
    pts = [(3, 1.0)] + K.active_points(SIM3, 3)
    pos, Jp, Ja, Rm = K.points_and_jacobians(SIM3, q, pts, base_xy=(0.05, 0.02))
    for k, (s, xi) in enumerate(pts):
        T = K.point_transform(SIM3, q, s, xi, base_xy=(0.05, 0.02))
        np.testing.assert_allclose(pos[k], T[:3, 3], atol=1e-15)
        np.testing.assert_allclose(Rm[k], T[:3, :3], atol=1e-15)
        np.testing.assert_allclose(Jp[k], K.point_jacobian(SIM3, q, s, xi, base_xy=(0.05, 0.02)), atol=1e-13)


def test_active_points_exclude_tip():
    pts = K.active_points(SIM3, 3)
    assert len(pts) == 8 and (3, 1.0) not in pts and pts[0] == (1, 1 / 3)


def test_pressure_map_round_trip():
    arm = load_arm("proto2")
    q = np.linspace(0, 0.015, 6)
    p = K.pressure_from_length(arm, q)
    seg = arm.segments[0]
    gain = arm.material.young_modulus * seg.wall_area / (2 * seg.chamber_area * seg.length)
    np.testing.assert_allclose(p, gain * q)
    np.testing.assert_allclose(K.length_from_pressure(arm, p), q)


def test_input_checks():
    with pytest.raises(ValueError):
        K.point_transform(SIM3, np.zeros(6), 1, 0.5)
    with pytest.raises(ValueError):
        K.point_transform(SIM3, np.zeros(9), 4, 0.5)
    with pytest.raises(ValueError):
        K.point_jacobian(SIM3, np.zeros(9), 1, 1.5)


_box = st.lists(st.floats(0.0, 0.044, allow_nan=False), min_size=9, max_size=9)


@settings(max_examples=200, deadline=None)
@given(q=_box, section=st.integers(1, 3), xi=st.floats(0.0, 1.0))
def test_exact_transforms_finite_and_orthonormal(q, section, xi):
    T = K.point_transform(SIM3, np.array(q), section, xi)
    assert np.all(np.isfinite(T))
    Rm = T[:3, :3]
    np.testing.assert_allclose(Rm.T @ Rm, np.eye(3), atol=1e-12)
    assert np.linalg.det(Rm) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])


@settings(max_examples=100, deadline=None)
@given(l=st.lists(st.floats(0.0, 0.044, allow_nan=False), min_size=3, max_size=3), xi=st.floats(0.0, 1.0))
def test_series_close_to_exact_in_its_range(l, xi):
    T = K.section_transform(l, xi, L0, R)
    Ts = K.section_transform(l, xi, L0, R, order=11)
    assert np.all(np.isfinite(Ts))
    # Spec §3.4: < 3e-3 anywhere in the ROBIO box (phi <= 3.26 rad).
    assert np.abs(Ts - T).max() < 3e-3


@pytest.mark.parametrize("arm_name", ["sim3", "proto2"])
@pytest.mark.parametrize("base", [None, (0.07, -0.03)])
def test_tip_fast_path_equals_general_chain(arm_name, base):
    arm = load_arm(arm_name)
    rng = np.random.default_rng(4)
    for q in [np.zeros(arm.n_chambers), np.full(arm.n_chambers, 1e-9)] + list(
            rng.uniform(arm.q_min, arm.q_max, size=(10, arm.n_chambers))):
        T, J = K.tip_pose_jacobian(arm, q, base_xy=base)
        np.testing.assert_allclose(T, K.point_transform(arm, q, arm.n_segments, 1.0, base), atol=1e-14)
        np.testing.assert_allclose(J, K.point_jacobian(arm, q, arm.n_segments, 1.0, base), atol=1e-12)


def test_tip_fast_path_against_spec_jacobian():
    case = next(c for c in DATA["jacobians"] if c["section"] == 3 and c["xi"] == 1.0 and c["note"] == "general")
    _, J = K.tip_pose_jacobian(SIM3, case["q"])
    np.testing.assert_allclose(J, case["J_pos"], rtol=0, atol=1e-10)


@pytest.mark.parametrize("case", DATA["jacobians"], ids=lambda c: f"{c['note']}-s{c['section']}")
def test_position_jacobians_fast_path_against_spec_vectors(case):
    pos, J = K.position_jacobians(SIM3, case["q"], [(case["section"], case["xi"])])
    np.testing.assert_allclose(J[0], case["J_pos"], rtol=0, atol=1e-10)
    np.testing.assert_allclose(pos[0], K.point_transform(SIM3, case["q"], case["section"], case["xi"])[:3, 3],
                               atol=1e-14)


@pytest.mark.parametrize("arm_name", ["sim3", "proto2"])
@pytest.mark.parametrize("base", [None, (0.07, -0.03)])
def test_position_jacobians_equal_general_chain_and_central_difference(arm_name, base):
    arm = load_arm(arm_name)
    rng = np.random.default_rng(5)
    pts = [(arm.n_segments, 1.0), (1, 0.0), (1, 0.35), (2, 1.0), (2, 0.8), (arm.n_segments, 0.5)]
    for q in [np.zeros(arm.n_chambers)] + list(rng.uniform(arm.q_min, arm.q_max, size=(6, arm.n_chambers))):
        pos, J = K.position_jacobians(arm, q, pts, base)
        ref_pos, ref_J, _, _ = K.points_and_jacobians(arm, q, pts, base)
        np.testing.assert_allclose(pos, ref_pos, atol=1e-14)
        np.testing.assert_allclose(J, ref_J, atol=1e-12)
    s, xi = pts[-1]
    off = 2 if base is not None else 0
    np.testing.assert_allclose(J[-1][:, off:], _central(arm, q, s, xi, base), atol=1e-6)
    with pytest.raises(ValueError, match="section in 1.."):
        K.position_jacobians(arm, q, [(arm.n_segments + 1, 0.5)], base)
