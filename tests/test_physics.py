"""SoftArmPhysics: plants against the modal kinematics, read-outs, sim health, dm_control, beam theory."""

import dataclasses

import mujoco
import numpy as np
import pytest
from dm_control.rl import control

from mjsoft import MjsoftError, kinematics, load_arm, names
from mjsoft.physics import SoftArmPhysics
from mjsoft.pressure_map import calibrated_map, get_map, paper_map, segment_compliance
from mjsoft.scene import Obstacle, Scene
from mjsoft.validate import settle


@pytest.fixture(scope="module")
def sim3_kinematic():
    return SoftArmPhysics.build(load_arm("sim3"), plant="kinematic")


@pytest.mark.parametrize("name", ["sim3", "proto2"])
def test_kinematic_plant_matches_kinematics(name):
    arm = load_arm(name)
    ph = SoftArmPhysics.build(arm, plant="kinematic", links_per_segment=8)
    rng = np.random.default_rng(1)
    pts = kinematics.active_points(arm, 3) + [(arm.n_segments, 1.0)]
    for _ in range(20):
        q = rng.uniform(arm.q_min, arm.q_max)
        ph.set_command(q)
        t0 = ph.data.time
        ph.step(3)
        assert ph.data.time == pytest.approx(t0 + 3 * ph.timestep())
        ref = kinematics.points_and_jacobians(arm, q, pts)[0]
        err = np.linalg.norm(ph.body_points(pts) - ref, axis=1)
        # Rod discretisation: 8 links per segment, bends up to 3.3 rad per segment.
        assert err.max() < 0.006 * arm.total_length
        np.testing.assert_allclose(ph.tip_position(), ref[-1], atol=0.006 * arm.total_length)
        np.testing.assert_allclose(ph.chamber_lengths(), q, atol=0.03 * arm.segments[0].l_max)
        assert ph.data.ptr.warning.number.sum() == 0


def test_kinematic_plant_is_exact_on_planar_bends():
    arm = load_arm("sim3")
    ph = SoftArmPhysics.build(arm, plant="kinematic", links_per_segment=10)
    for q in (np.tile([0.0, 0.03, 0.03], 3), np.tile([0.02, 0.02, 0.02], 3)):
        ph.set_command(q)
        ph.step()
        assert np.linalg.norm(ph.tip_position() - kinematics.point_transform(arm, q)[:3, 3]) < 2e-3


def test_reset_to_and_readouts(sim3_kinematic):
    ph = sim3_kinematic
    arm = ph.arm
    q = np.full(arm.n_chambers, 0.01)
    ph.reset_to(q)
    np.testing.assert_allclose(ph.command(), q)
    assert ph.tip_position() == pytest.approx([0, 0, arm.total_length + 0.03], abs=1e-9)
    np.testing.assert_allclose(ph.tip_velocity(), 0.0)
    np.testing.assert_allclose(ph.base_position(), 0.0)
    np.testing.assert_allclose(ph.backbone_point(2, 0.5), [0, 0, 0.16 + 0.08], atol=1e-9)
    assert ph.body_points([(1, 0.0), (3, 1.0)]).shape == (2, 3)
    assert len(ph.link_geom_ids()) == 3 * ph.links_per_segment
    lo, hi = ph.control_limits()
    np.testing.assert_allclose(lo, arm.q_min)
    np.testing.assert_allclose(hi, arm.q_max)
    with pytest.raises(ValueError):
        ph.backbone_point(4, 0.5)


def test_bad_actions_are_rejected_and_clipped(sim3_kinematic):
    ph = sim3_kinematic
    n = ph.arm.n_action
    for bad in (np.full(n, np.nan), np.full(n, np.inf), np.zeros(n + 1)):
        with pytest.raises(ValueError):
            ph.set_command(bad)
    ph.set_command(np.full(n, 1.0))
    np.testing.assert_allclose(ph.command(), ph.arm.q_max)


def test_divergence_freezes_with_a_status():
    arm = load_arm("proto2")
    ph = SoftArmPhysics.build(arm, plant="length")
    ph.set_command(np.full(arm.n_chambers, 0.005))
    ph.step(10)
    good = ph.data.qpos.copy()
    t = ph.data.time
    ph.data.qvel[3] = np.nan            # what a blow-up looks like from inside
    ph.step(5)
    assert ph.status == "diverged"
    assert np.isfinite(ph.data.qpos).all() and np.isfinite(ph.data.qvel).all()
    np.testing.assert_allclose(ph.data.qpos, good)
    assert ph.data.time == t
    ph.set_command(np.zeros(arm.n_chambers))   # ignored
    np.testing.assert_allclose(ph.command(), 0.005)
    ph.step(5)
    assert ph.data.time == t and np.isfinite(ph.tip_position()).all()
    ph.reset()
    assert ph.status == "ok"


def test_health_verdict_is_the_largest_velocity_not_the_norm():
    """qvel all at 0.9 QVEL_MAX: healthy (its norm is far above QVEL_MAX, the one-call test falls back to the max);
    one entry above QVEL_MAX, an inf or a NaN: not."""
    from mjsoft.physics import QVEL_MAX

    ph = SoftArmPhysics.build(load_arm("sim3"), plant="length")
    qvel = ph.data.qvel
    qvel[:] = 0.9 * QVEL_MAX
    assert np.linalg.norm(qvel) > QVEL_MAX and ph._healthy()
    for bad in (1.01 * QVEL_MAX, -1.01 * QVEL_MAX, np.inf, np.nan):
        qvel[:] = 0.0
        qvel[7] = bad
        assert not ph._healthy(), bad
    qvel[:] = 0.0
    qvel[7] = -QVEL_MAX
    assert ph._healthy()


def test_tip_and_body_points_are_the_two_read_outs_bit_for_bit():
    arm = load_arm("sim3")
    ph = SoftArmPhysics.build(arm, plant="length")
    ph.set_command(np.random.default_rng(4).uniform(arm.q_min, arm.q_max))
    ph.step(20)
    pts = tuple(kinematics.active_points(arm, 5))
    both = ph.tip_and_body_points(pts)
    assert both.shape == (1 + len(pts), 3)
    assert both[0].tobytes() == ph.tip_position().tobytes()
    assert both[1:].tobytes() == ph.body_points(pts).tobytes()
    assert np.abs(both[1:] - ph.body_points(list(pts)[::-1])[::-1]).max() == 0.0   # a list works, any order


def test_contacts_and_clearance_in_kinematic_mode():
    arm = load_arm("sim3")
    scene = Scene(obstacles=(Obstacle("sphere", (0.0, 0.0, 0.3), (0.02,)),
                             Obstacle("box", (0.3, 0.0, 0.2), (0.02, 0.02, 0.02))))
    ph = SoftArmPhysics.build(arm, scene, plant="kinematic")
    ph.set_command(np.zeros(arm.n_chambers))
    ph.step()
    assert ph.arm_obstacle_contacts() >= 1            # the sphere sits on the straight backbone
    assert ph.min_clearance() < 0
    np.testing.assert_array_equal(ph.obstacle_geom_ids(), [ph.model.name2id(names.obstacle(k), "geom")
                                                           for k in (0, 1)])
    clear = SoftArmPhysics.build(arm, Scene(obstacles=scene.obstacles[1:]), plant="kinematic")
    clear.step()
    assert clear.arm_obstacle_contacts() == 0
    assert clear.min_clearance() == pytest.approx(0.3 - 0.02 - arm.segments[0].outer_diameter / 2, abs=1e-6)


def test_planar_base_moves():
    arm = load_arm("proto2").with_base("planar")
    for plant in ("kinematic", "length"):
        ph = SoftArmPhysics.build(arm, plant=plant)
        a = np.zeros(arm.n_action)
        a[:2] = (0.05, -0.02)
        ph.set_command(a)
        ph.step(int(0.5 / ph.timestep()))
        np.testing.assert_allclose(ph.base_position(), (0.05, -0.02), atol=5e-4)
        np.testing.assert_allclose(ph.tip_position()[:2], (0.05, -0.02), atol=1e-3)


@pytest.mark.parametrize("shear", ["off", "on"])
def test_cantilever_sag_matches_beam_theory(shear):
    """One straight segment, gravity across it: tip deflection w L⁴/(8 E I), plus w L²/(2 κ G A) with shear
    (Timoshenko), within 2 %; the voided section's I and A."""
    arm = load_arm("sim3")
    one = dataclasses.replace(arm, segments=arm.segments[:1], shear=shear)
    ph = SoftArmPhysics.build(one, Scene(floor=False), plant="pressure", gravity=False, links_per_segment=10)
    ph.model.opt.gravity[:] = (-9.81, 0.0, 0.0)
    assert settle(ph)[0]
    seg, sec = one.segments[0], one.sections[0]
    w = one.material.density * sec.area * 9.81
    expected = w * seg.length**4 / (8 * one.material.young_modulus * sec.second_moment)
    if shear == "on":
        expected += w * seg.length**2 / (2 * sec.shear_coefficient * one.material.shear_modulus * sec.area)
    assert -ph.tip_position()[0] == pytest.approx(expected, rel=0.02)


def _one_segment(**kw):
    arm = load_arm("sim3")
    return dataclasses.replace(arm, segments=arm.segments[:1], **kw)


def test_cantilever_tip_load_matches_the_large_deflection_elastica():
    """A dead tip force with F L²/EI = 3 (the tip turns by about 70°), shear off: the inextensible elastica,
    within 0.5 % of L at 10 links (linear beam theory would be off by 70 % of L)."""
    from elastica_reference import elastica_tip

    from mjsoft.validate_cases import _hold_tip_force

    arm = _one_segment(shear="off")
    L, sec = arm.total_length, arm.sections[0]
    EI = arm.material.young_modulus * sec.second_moment
    F = 3.0 * EI / L**2
    ph = SoftArmPhysics.build(arm, Scene(floor=False), plant="pressure", gravity=False, links_per_segment=10)
    assert _hold_tip_force(ph, np.array([F, 0.0, 0.0]))
    x, z = elastica_tip(L, EI, F)
    tip = ph.tip_position()
    assert x > 0.5 * L and np.hypot(tip[0] - x, tip[2] - z) < 0.005 * L


@pytest.mark.parametrize("law", ["incompressible", "linear"])
def test_pressure_bends_a_segment_into_the_arc_of_its_strain_law(law):
    """Chamber 1 at p: the segment stretches by λ = 1 + p·A/(E·A_s) and bends by φ = L0·p·A·r·λⁿ/(E·I) (n = 1.5
    for an incompressible wall, 0 for the linear rod), an arc of length λ L0 away from chamber 1; all three at
    p stretch it by 3 p A/(E A_s), straight. Within 0.3 % of L at 5 links."""
    arm = _one_segment()
    arm = dataclasses.replace(arm, material=dataclasses.replace(arm.material, strain_law=law))
    seg, sec, E = arm.segments[0], arm.sections[0], arm.material.young_modulus
    A, L = arm.actuator_area[0], seg.length
    ph = SoftArmPhysics.build(arm, Scene(floor=False), plant="pressure", gravity=False)
    p = 1.5 * E * sec.second_moment / (L * A * seg.actuator_radius)     # about 1.5 rad
    ph.set_pressures(np.array([p, 0.0, 0.0]))
    assert settle(ph)[0]
    lam = 1.0 + p * A / (E * sec.area)
    phi = L * p * A * seg.actuator_radius * lam ** (1.5 if law == "incompressible" else 0.0) / (E * sec.second_moment)
    rho = lam * L / phi
    arc = np.array([-rho * (1 - np.cos(phi)), 0.0, rho * np.sin(phi)])
    assert phi > 1.0 and np.linalg.norm(ph.tip_position() - arc) < 0.003 * L
    ph.reset()
    ph.set_pressures(np.full(3, p))
    assert settle(ph)[0]
    np.testing.assert_allclose(ph.tip_position(), (0.0, 0.0, L * (1 + 3 * p * A / (E * sec.area))), atol=0.003 * L)


def test_works_inside_a_dm_control_environment():
    class Hold(control.Task):
        def __init__(self, q):
            super().__init__()
            self.q = q

        def initialize_episode(self, physics):
            physics.reset_to(np.zeros(physics.arm.n_chambers))

        def before_step(self, action, physics):
            physics.set_command(action)

        def action_spec(self, physics):
            from dm_env import specs
            lo, hi = physics.control_limits()
            return specs.BoundedArray(lo.shape, float, lo, hi)

        def get_observation(self, physics):
            return {"tip": physics.tip_position(), "l": physics.chamber_lengths()}

        def get_reward(self, physics):
            return 0.0

    arm = load_arm("proto2")
    ph = SoftArmPhysics.build(arm, plant="pressure")
    env = control.Environment(ph, Hold(None), n_sub_steps=10, time_limit=0.4)
    ts = env.reset()
    q = np.array([0.0, 0.01, 0.01, 0.0, 0.0, 0.0])
    while not ts.last():
        ts = env.step(q)
    assert np.isfinite(ts.observation["tip"]).all()
    assert ts.observation["tip"][0] > 0.005            # chambers 2 and 3 long: bends toward +x
    twin = ph.copy()
    assert twin.plant.name == "pressure" and twin.status == "ok"
    np.testing.assert_allclose(twin.tip_position(), ph.tip_position())
    np.testing.assert_allclose(twin.command(), ph.command())


def test_pressure_maps():
    for name in ("sim3", "proto2"):
        arm = load_arm(name)
        paper, cal = paper_map(arm), calibrated_map(arm)
        q = np.random.default_rng(0).uniform(arm.q_min, arm.q_max)
        np.testing.assert_allclose(paper.pressure(q), arm.pressure_gain * q)
        np.testing.assert_allclose(paper.length(paper.pressure(q)), q)
        np.testing.assert_allclose(cal.length(cal.pressure(q)), q, atol=1e-15)
        C = segment_compliance(arm)
        for i in range(arm.n_segments):
            np.testing.assert_allclose(np.linalg.inv(C[i]), cal.matrix[3 * i:3 * i + 3, 3 * i:3 * i + 3],
                                       rtol=1e-10)
        # Pure extension: three chambers share one wall (voided, the paper's is the annulus): a third of the
        # paper's pressure times A_s/A_w.
        ratio = np.repeat([s.area / g.wall_area for s, g in zip(arm.sections, arm.segments)], 3)
        np.testing.assert_allclose(cal.pressure(np.full(arm.n_chambers, 0.01)),
                                   paper.pressure(np.full(arm.n_chambers, 0.01)) / 3 * ratio)
        # Large strain: the bending mode needs λ^1.5 less pressure (λ = 1 + l̄/L0), the mean mode the same.
        lam = 1.0 + q.reshape(-1, 3).mean(axis=1) / arm.L0
        linear = dataclasses.replace(cal, thinning=0.0)
        mean = np.repeat(q.reshape(-1, 3).mean(axis=1), 3)
        np.testing.assert_allclose(cal.pressure(q) - cal.pressure(mean),
                                   (linear.pressure(q) - linear.pressure(mean)) / np.repeat(lam, 3) ** 1.5)
        assert get_map(arm, "paper").name == "paper"
        assert cal.gain.shape == cal.offset.shape == cal.coupling.shape == (arm.n_chambers,)
    with pytest.raises(MjsoftError, match="pressure_map"):
        get_map(arm, "magic")


def test_pressure_plant_follows_beam_theory():
    """Calibrated map, pressure plant: the rod's chamber lengths come back to the command."""
    arm = load_arm("proto2")
    ph = SoftArmPhysics.build(arm, Scene(floor=False), plant="pressure", gravity=False)
    q = np.array([0.004, 0.012, 0.008, 0.010, 0.004, 0.006])
    assert (calibrated_map(arm).pressure(q) > 0).all()        # reachable with pushing chambers
    ph.set_command(q)
    assert settle(ph)[0]
    np.testing.assert_allclose(ph.chamber_lengths(), q, atol=0.01 * arm.segments[0].l_max)
    ref = kinematics.point_transform(arm, q)[:3, 3]
    assert np.linalg.norm(ph.tip_position() - ref) < 0.005 * arm.total_length
    assert mujoco.mj_name2id(ph.model.ptr, mujoco.mjtObj.mjOBJ_ACTUATOR, names.spine(1)) >= 0
