"""Rod geometry (numpy only): the PRB joints against the modal kinematics, the tendon polylines, the PRB
rest shapes and the backbone curve between discs, against closed forms."""

import math

import numpy as np
import pytest

from mjsoft import kinematics, load_arm, rod


def _rotation(quat):
    w, x, y, z = quat
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def test_curvature_of_planar_bends_and_its_share_per_link():
    r, a = 0.009, 0.004
    assert rod.curvature(0.0, a, a, r) == pytest.approx((2 * a / (3 * r), 0.0))       # towards +x
    assert rod.curvature(a, a, a, r) == (0.0, 0.0)                                     # pure extension
    u, v = rod.curvature(0.0, -a, a, r)
    assert u == pytest.approx(0.0, abs=1e-15) and v == pytest.approx(2 * a / (math.sqrt(3) * r))
    l = np.random.default_rng(0).uniform(-0.01, 0.02, (3, 7))
    np.testing.assert_allclose(rod.curvature(*l, r, 5), np.array(rod.curvature(*l, r)) / 5, rtol=1e-15)


@pytest.mark.parametrize("name", ["sim3", "proto2"])
@pytest.mark.parametrize("n", [2, 5, 10])
def test_joint_configuration_follows_the_modal_arc(name, n):
    """Disc k -> k+1 is (0, 0, a) + R (0, 0, b): a = ds/2 + e, b = ds/2 with the slide first, swapped with the
    ball first (alternating link by link). Chained: every disc has the arc's frame (zero twist) and every disc
    spacing is the arc's chord, exactly; the chords turn off the arc by ±(β/2)·e/(ds + e), which cancel in
    pairs: the error shrinks as 1/N²."""
    arm = load_arm(name)
    g = rod.Geometry(arm, n)
    worst = 0.0
    for q in np.random.default_rng(1).uniform(arm.q_min, arm.q_max, (5, arm.n_chambers)):
        quat, e = rod.joint_configuration(arm, q, n, g)
        p, R, prev, link = np.zeros(3), np.eye(3), np.zeros(3), 0
        for i in range(arm.n_segments):
            for k in range(1, n + 1):
                a, b = (g.half[i] + e[i], g.half[i]) if rod.slide_first(link) else (g.half[i], g.half[i] + e[i])
                link += 1
                p = p + R @ (0.0, 0.0, a)
                R = R @ _rotation(quat[i])
                p = p + R @ (0.0, 0.0, b)
                ref = kinematics.point_transform(arm, q, i + 1, k / n)
                ref0 = kinematics.point_transform(arm, q, i + 1, (k - 1) / n)
                np.testing.assert_allclose(R, ref[:3, :3], atol=1e-11)
                assert np.linalg.norm(p - prev) == pytest.approx(np.linalg.norm(ref[:3, 3] - ref0[:3, 3]), abs=1e-12)
                worst = max(worst, np.linalg.norm(p - ref[:3, 3]) / arm.total_length)
                prev = p
    assert worst < 0.2 / n**2           # of the arm length


def test_tendon_targets_are_arc_chords_and_invert():
    arm = load_arm("sim3")
    straight = np.full(arm.n_chambers, 0.01)
    np.testing.assert_allclose(rod.tendon_targets(arm, straight, 5), np.repeat(arm.L0, 3) + 0.01, rtol=1e-15)
    q = np.random.default_rng(0).uniform(arm.q_min, arm.q_max)
    for n in (3, 5, 10):
        t = rod.tendon_targets(arm, q, n)
        u, v, _ = rod.segment_curvatures(arm, q)
        chord = np.repeat(np.sinc(np.hypot(u, v) / (2 * n) / np.pi), 3)     # sinc(φ/2N)
        np.testing.assert_allclose(t, (np.repeat(arm.L0, 3) + q) * chord, rtol=1e-14)
        np.testing.assert_allclose(rod.lengths_from_tendons(arm, t, n), q, atol=1e-12)


def test_prb_rest_shape_closed_form():
    beta = np.array([0.0, 0.3, 1.1])
    axis = np.array([[1.0, 0.0, 0.0], [0.6, 0.8, 0.0], [0.0, -1.0, 0.0]])
    quat = np.column_stack([np.cos(beta / 2), np.sin(beta / 2)[:, None] * axis])
    e, two_h = np.array([0.001, -0.002, 0.003]), np.full(3, 0.03)
    ref_quat, ref_e = rod.prb_rest_shape(quat, e, two_h)
    angle = beta * (1 - np.cos(beta / 2))                        # the same axis, angle β(1 − cos(β/2))
    np.testing.assert_allclose(ref_quat[:, 0], np.cos(angle / 2), atol=1e-15)
    np.testing.assert_allclose(ref_quat[:, 1:], np.sin(angle / 2)[:, None] * axis, atol=1e-15)
    half = beta / 2
    sinc = np.where(half > 0, np.sin(half) / np.where(half > 0, half, 1.0), 1.0)
    np.testing.assert_allclose(ref_e, (two_h + e) * (1 - np.cos(half) / sinc), atol=1e-15)
    assert ref_e[0] == 0.0 and ref_quat[0].tolist() == [1.0, 0.0, 0.0, 0.0]      # no bend, no correction
    # An incompressible wall: the ball's reference makes the bend λ^1.5 that of the linear rod, λ the link's
    # elastic stretch (the slide less the chord correction).
    ref_quat, ref_e2 = rod.prb_rest_shape(quat, e, two_h, thinning=1.5)
    np.testing.assert_allclose(ref_e2, ref_e, atol=1e-15)
    lam = 1.0 + (e - ref_e) / two_h
    angle = beta * (1 - np.cos(beta / 2) / lam**1.5)
    np.testing.assert_allclose(ref_quat[:, 0], np.cos(angle / 2), atol=1e-15)
    np.testing.assert_allclose(ref_quat[:, 1:], np.sin(angle / 2)[:, None] * axis, atol=1e-15)


def test_hermite_backbone_between_two_discs():
    seg, k, h = rod.hermite_plan([(1, 0.0), (2, 0.5), (3, 1.0), (2, 0.33)], 3, 4)
    assert seg.tolist() == [0, 1, 2, 1] and k.tolist() == [0, 2, 3, 1]
    # An arc of a circle (radius 1, 0.4 rad) from its two end frames: the curve starts and ends on them and
    # stays within the Hermite error of the arc in between.
    p0, t0 = np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]])
    p1, t1 = np.array([[1 - math.cos(0.4), 0.0, math.sin(0.4)]]), np.array([[math.sin(0.4), 0.0, math.cos(0.4)]])
    for t in (0.0, 0.25, 0.5, 1.0):
        x = rod.hermite(p0, t0, p1, t1, rod.hermite_plan([(1, t)], 1, 1)[2])[0]
        assert abs(np.linalg.norm(x - [1.0, 0.0, 0.0]) - 1.0) < 2e-4
    np.testing.assert_allclose(rod.hermite(p0, t0, p1, t1, rod.hermite_plan([(1, 1.0)], 1, 1)[2]), p1)
    with pytest.raises(ValueError, match="section in 1..3"):
        rod.hermite_plan([(4, 0.5)], 3, 4)
