"""The MuJoCo model: every shipped arm compiles and steps cleanly in every plant; names; contacts."""

import dataclasses

import mujoco
import numpy as np
import pytest

from mjsoft import available_arms, load_arm, names
from mjsoft.model import build_model, build_spec
from mjsoft.physics import SoftArmPhysics
from mjsoft.plants import PLANTS, LengthPlant
from mjsoft.scene import Obstacle, Scene

ARMS = available_arms()


def _scene(arm):
    L = arm.total_length
    return Scene(obstacles=(Obstacle("sphere", (0.6 * L, 0.0, 0.5 * L), (0.03,)),
                            Obstacle("box", (-0.6 * L, 0.2 * L, 0.4 * L), (0.02, 0.05, 0.1), (0.0, 0.0, 0.3))),
                 goal=(0.2 * L, 0.1 * L, 0.8 * L))


@pytest.mark.parametrize("base", ["fixed", "planar"])
@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("name", ARMS)
def test_steps_one_second_without_warnings(name, plant, base):
    arm = load_arm(name).with_base(base)
    ph = SoftArmPhysics.build(arm, _scene(arm), plant=plant)
    rng = np.random.default_rng(0)
    lo, hi = ph.control_limits()
    if base == "planar":     # keep the base near the origin (the obstacles are not the point here)
        lo[:2], hi[:2] = -0.05, 0.05
    n = max(1, round(0.05 / ph.timestep()))
    while ph.data.time < 1.0 - 1e-9:
        ph.set_command(rng.uniform(lo, hi))
        ph.step(n)
    assert ph.status == "ok"
    assert ph.data.ptr.warning.number.sum() == 0
    assert np.isfinite(ph.data.qpos).all() and np.isfinite(ph.tip_position()).all()


def test_the_naming_scheme_is_the_documented_one():
    """Records, renders and user code read these names: the scheme is part of the interface."""
    assert [names.link(2, 3), names.bend(2, 3), names.slide(2, 3), names.disc(1, 0), names.chamber_site(3, 4, 2),
            names.chamber(1, 3), names.spine(2), names.axial(2), names.obstacle(0)] == [
        "seg2_link3", "seg2_link3_bend", "seg2_link3_ax", "seg1_disc0", "seg3_disc4_ch2", "seg1_ch3", "seg2_spine",
        "seg2_axial", "obstacle0"]


@pytest.mark.parametrize("name", ARMS)
def test_names_follow_the_scheme(name):
    arm = load_arm(name).with_base("planar")
    scene = _scene(arm)
    m = build_model(arm, scene, plant="pressure")
    n = LengthPlant.links
    for i in range(1, arm.n_segments + 1):
        for k in range(1, n + 1):
            m.body(names.link(i, k))
            m.geom(names.link(i, k))
            m.joint(names.bend(i, k))
            m.joint(names.slide(i, k))
            if arm.has_shear:               # the pressure plant's
                m.joint(names.shear(i, k, "x"))
                m.joint(names.shear(i, k, "y"))
        for k in range(0, n + 1):
            m.site(names.disc(i, k))
            for j in names.CHAMBERS:
                m.site(names.chamber_site(i, k, j))
        for j in names.CHAMBERS:
            m.tendon(names.chamber(i, j))
            m.actuator(names.chamber(i, j))
        m.tendon(names.spine(i))
        m.tendon(names.axial(i))
    for name_ in names.BASE_JOINTS:
        m.joint(name_)
        m.actuator(name_)
    m.site(names.TIP)
    m.site(names.GOAL)
    m.geom(names.FLOOR)
    m.geom(names.BASE_GEOM)
    for k in range(len(scene.obstacles)):
        m.geom(names.obstacle(k))
    for cam in names.CAMERAS:
        m.camera(cam)
    # Every element of these kinds carries a name (the world body aside).
    for kind, count in (("body", m.nbody), ("joint", m.njnt), ("geom", m.ngeom), ("site", m.nsite),
                        ("tendon", m.ntendon), ("actuator", m.nu), ("camera", m.ncam)):
        given = [getattr(m, kind)(i).name for i in range(1 if kind == "body" else 0, count)]
        assert all(given), kind
        assert len(set(given)) == len(given), kind
    assert m.vis.global_.offwidth >= 1280 and m.vis.global_.offheight >= 720


def test_chamber_sites_at_0_120_240_on_radius_r():
    arm = load_arm("sim3")
    m = build_model(arm)
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    r = arm.segments[0].actuator_radius
    for j, ang in zip((1, 2, 3), (0.0, 120.0, 240.0)):
        p = d.site(names.chamber_site(1, 2, j)).xpos - d.site(names.disc(1, 2)).xpos
        np.testing.assert_allclose(p[:2], r * np.array([np.cos(np.radians(ang)), np.sin(np.radians(ang))]),
                                   atol=1e-12)
    np.testing.assert_allclose(d.site("tip").xpos, [0, 0, arm.total_length], atol=1e-12)
    np.testing.assert_allclose(m.tendon_length0[m.tendon(names.chamber(2, 3)).id], arm.segments[1].length, rtol=1e-12)


def test_collision_filter_obstacles_touch_links_only():
    arm = load_arm("proto2")
    m = build_model(arm, _scene(arm))
    links = {m.geom(names.link(i, k)).id for i in (1, 2) for k in range(1, LengthPlant.links + 1)}

    def collides(a, b):
        return bool(m.geom_contype[a] & m.geom_conaffinity[b]) or bool(m.geom_contype[b] & m.geom_conaffinity[a])

    obstacles = [m.geom("obstacle0").id, m.geom("obstacle1").id]
    base = m.geom("base_geom").id
    assert m.geom_contype[base] == 0 and m.geom_conaffinity[base] == 0
    for o in obstacles:
        assert all(collides(g, o) for g in links)
        assert not collides(base, o)
        np.testing.assert_allclose(m.geom_solref[o], [-1e5, -300])
    assert not collides(obstacles[0], obstacles[1])
    assert not any(collides(a, b) for a in links for b in links)
    # The standing arm touches nothing, the floor included.
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert d.ncon == 0


def test_spec_options_and_links():
    arm = load_arm("sim3")
    spec = build_spec(arm, links_per_segment=3, plant="length", gravity=False, timestep=0.001)
    m = spec.compile()
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_DISCRETE
    assert m.opt.timestep == 0.001
    np.testing.assert_allclose(m.opt.gravity, 0.0)
    assert m.nbody == 1 + 3 * 3
    with pytest.raises(ValueError):
        build_spec(arm, plant="teleport")
    with pytest.raises(ValueError):
        build_spec(arm, links_per_segment=1)


def test_mass_from_density_and_tube_area():
    arm = load_arm("sim3")
    m = build_model(arm)
    seg = arm.segments[0]
    area = seg.wall_area - 3 * arm.actuation.chambers_per_actuator * seg.chamber_area
    # The first half link of segment 1 belongs to the (massless, fixed) world.
    expected = arm.material.density * area * (arm.total_length - 0.5 * seg.length / LengthPlant.links)
    assert m.body_mass[1:].sum() == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("name", ["sim3", "proto2"])
def test_joints_from_the_voided_section_shear_and_loss_factor(name):
    """Stiffness of the voided section (the mass's), shear slides where shear matters (proto2), damping
    η/ω1 × stiffness, joints mid-way between the discs with the slide order alternating."""
    from mjsoft.model import damping_time

    arm = load_arm(name)
    n = LengthPlant.links
    m = build_model(arm, plant="pressure")
    sec, seg, E = arm.sections[0], arm.segments[0], arm.material.young_modulus
    ds = seg.length / n
    holes = 3 * arm.actuation.chambers_per_actuator
    I_void = seg.second_moment - holes * (np.pi / 64 * seg.chamber_diameter**4
                                          + seg.chamber_area * seg.actuator_radius**2 / 2)
    beta = arm.material.loss_factor / arm.first_mode
    assert damping_time(arm) == pytest.approx(beta)
    for k in range(1, n + 1):
        ball, ax = m.joint(names.bend(1, k)), m.joint(names.slide(1, k))
        assert ball.stiffness[0] == pytest.approx(E * I_void / ds)
        assert ax.stiffness[0] == pytest.approx(E * (seg.wall_area - holes * seg.chamber_area) / ds)
        assert m.dof_damping[ball.dofadr[0]] == pytest.approx(beta * ball.stiffness[0])
        assert (ax.id < ball.id) == (k % 2 == 1)            # slide first on links 1, 3, 5 (0-based 0, 2, 4)
        assert m.body(names.link(1, k)).pos[2] == pytest.approx(ds if k > 1 else ds / 2)
    has = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, names.shear(1, 1, "x")) >= 0
    assert has == (name == "proto2") == arm.has_shear
    if has:
        k_shear = sec.shear_coefficient * arm.material.shear_modulus * sec.area / ds
        assert m.joint(names.shear(1, 1, "y")).stiffness[0] == pytest.approx(k_shear)
        # Not in the length plant: its servos set the modal shape through the chamber lengths.
        assert mujoco.mj_name2id(build_model(arm, plant="length"), mujoco.mjtObj.mjOBJ_JOINT,
                                 names.shear(1, 1, "x")) < 0


def test_straight_sim3_stands_under_gravity():
    """0.45 m at E = 5 MPa must stand: a tiny nudge rings down (ζ1 = η/2 = 10 %) instead of toppling."""
    arm = load_arm("sim3")
    ph = SoftArmPhysics.build(arm, plant="pressure", gravity=True)
    ph.data.qvel[ph.model.jnt_dofadr[ph.model.joint(names.bend(1, 1)).id]] = 0.2
    swing = []
    for _ in range(40):                                   # 4 s, about three decay times 1/(ζ1 ω1)
        ph.step(int(0.1 / ph.timestep()))
        swing.append(np.linalg.norm(ph.tip_position()[:2]))
    assert ph.status == "ok"
    assert ph.tip_position()[2] > 0.99 * arm.total_length
    assert max(swing[-10:]) < 0.5 * max(swing[:10])


def test_single_segment_arm_builds():
    arm = load_arm("proto2")
    one = dataclasses.replace(arm, segments=arm.segments[:1])
    m = build_model(one, plant="length")
    assert m.ntendon == 5 and m.nu == 3
