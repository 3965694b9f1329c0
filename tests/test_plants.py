"""The plants behind one interface: the registry, their defaults, the pressure input, the kinematic update."""

import mujoco
import numpy as np
import pytest

from mjsoft import load_arm, plants, tasks
from mjsoft.physics import SoftArmPhysics
from mjsoft.pressure_map import get_map


def test_one_registry_of_plants():
    assert tuple(plants.PLANTS) == ("kinematic", "length", "pressure")
    assert all(cls.name == name for name, cls in plants.PLANTS.items())
    assert tasks.PLANTS == tuple(plants.PLANTS)
    with pytest.raises(ValueError, match="kinematic"):
        plants.get("hydraulic")
    with pytest.raises(ValueError, match="plant must be one of"):
        SoftArmPhysics.build(load_arm("sim3"), plant="hydraulic")


@pytest.mark.parametrize("name", list(plants.PLANTS))
def test_each_plant_brings_its_timestep_links_and_actuators(name):
    arm = load_arm("proto2")
    ph = SoftArmPhysics.build(arm, plant=name)
    cls = plants.PLANTS[name]
    assert ph.plant.name == name and isinstance(ph.plant, cls)
    assert ph.timestep() == cls.timestep and ph.links_per_segment == cls.links
    pressure = name == "pressure"
    assert ph.model.nu == arm.n_chambers + (2 * arm.n_segments if pressure else 0)
    # ctrl of a chamber: a pressure (Pa, from 0) in the pressure plant, a tendon length (m) otherwise.
    low = ph.model.actuator_ctrlrange[ph.plant.act_chambers, 0]
    shortest = np.repeat([0.5 * (seg.length + seg.l_min) for seg in arm.segments], 3)
    np.testing.assert_allclose(low, 0.0 if pressure else shortest)


def test_a_length_action_is_the_pressure_map_in_front_of_the_pressure_input():
    arm = load_arm("proto2")
    a = SoftArmPhysics.build(arm, plant="pressure", pressure_map="paper")
    b = a.copy()
    q = np.random.default_rng(0).uniform(arm.q_min, arm.q_max)
    a.set_command(q)
    b.set_pressures(get_map(arm, "paper").pressure(q))
    np.testing.assert_array_equal(a.data.ctrl, b.data.ctrl)
    a.step(20)
    b.step(20)
    np.testing.assert_array_equal(a.data.qpos, b.data.qpos)


def test_pressures_are_clipped_to_what_a_chamber_can_do_and_checked():
    arm = load_arm("proto2")
    ph = SoftArmPhysics.build(arm, plant="pressure")
    ph.set_pressures(np.linspace(-1e4, 2 * arm.pressure_max, arm.n_chambers))
    p = ph.data.ctrl[ph.plant.act_chambers]
    assert p.min() == 0.0 and p.max() == arm.pressure_max
    # The spine and axial tendons carry each segment's summed end-cap load.
    total = p.reshape(arm.n_segments, 3).sum(axis=1)
    np.testing.assert_array_equal(ph.data.ctrl[ph.plant.act_spine], total)
    np.testing.assert_array_equal(ph.data.ctrl[ph.plant.act_axial], total)
    for bad in (np.full(arm.n_chambers, np.nan), np.zeros(arm.n_chambers + 1)):
        with pytest.raises(ValueError):
            ph.set_pressures(bad)
    with pytest.raises(ValueError, match="pressure plant"):
        SoftArmPhysics.build(arm, plant="length").set_pressures(np.zeros(arm.n_chambers))


def test_the_kinematic_update_takes_its_velocity_from_the_shape_change():
    arm = load_arm("sim3")
    ph = SoftArmPhysics.build(arm, plant="kinematic")
    ph.reset_to(np.full(arm.n_chambers, 0.01))
    before = ph.data.qpos.copy()
    q = np.full(arm.n_chambers, 0.01) + np.tile([0.0, 1e-4, 2e-4], 3)
    ph.set_command(q)
    np.testing.assert_array_equal(ph.data.qpos, before)          # the shape is written by step()
    tip0 = ph.tip_position()
    ph.step()
    vel = np.zeros(ph.model.nv)
    mujoco.mj_differentiatePos(ph.model.ptr, vel, ph.timestep(), before, ph.data.qpos)
    np.testing.assert_array_equal(ph.data.qvel, vel)
    v, fd = ph.tip_velocity(), (ph.tip_position() - tip0) / ph.timestep()
    assert np.linalg.norm(v - fd) < 0.03 * np.linalg.norm(v)         # the step's chord vs its start tangent
    # A copy carries the command: both step to the same shape.
    twin = ph.copy()
    ph.set_command(arm.q_max)
    twin.set_command(arm.q_max)
    ph.step()
    twin.step()
    np.testing.assert_array_equal(twin.data.qpos, ph.data.qpos)
