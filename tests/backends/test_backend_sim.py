"""SimBackend: the same pipeline as the rig, one control period per command, pressures straight to the plant."""

import numpy as np
import pytest

from mjsoft.backends.base import DeviceFault, log_arrays
from mjsoft.backends.sim import SimBackend
from mjsoft.physics import SoftArmPhysics


@pytest.fixture
def plant(arm):
    return SoftArmPhysics.build(arm, plant="pressure", pressure_map="paper")


def _chamber_ctrl(physics):
    return physics.data.ctrl[physics.plant.act_chambers].copy()


def _commands(arm, T=30, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-0.01, 0.03, (T, arm.n_chambers))


def test_sim_steps_one_period_and_vents(arm, plant):
    with SimBackend(arm, plant, dt=0.02) as sim:
        r = sim.command(arm.q_max)
        assert plant.data.time == pytest.approx(0.02) and r.t == pytest.approx(0.02)
        # The guarded pressures reach the plant's actuators as they are: no Pa -> m -> Pa round trip.
        np.testing.assert_array_equal(_chamber_ctrl(plant), r.p_guarded)
        np.testing.assert_allclose(r.p_measured, sim.pipeline.map.pressure(plant.chamber_lengths()))
        assert sim.read().tip.shape == (3,)
    np.testing.assert_array_equal(_chamber_ctrl(plant), np.zeros(arm.n_chambers))   # vented on exit


def test_sim_and_rig_get_the_same_command_stream(arm, plant, board, rig_on):
    cmds = _commands(arm)
    with SimBackend(arm, plant, dt=0.02) as sim:
        for q in cmds:
            sim.command(q)
    with rig_on(board, dt=0.02, pressure_map=plant.pressure_map.name) as rig:
        for q in cmds:
            rig.command(q)
    a, b = log_arrays(sim.log()), log_arrays(rig.log())
    for key in ("q_command", "q_clipped", "p_target", "p_guarded", "slew", "ceiling"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_sim_diverged_plant_is_a_fault(arm, plant):
    with pytest.raises(DeviceFault, match="diverged"):
        with SimBackend(arm, plant) as sim:
            sim.command(arm.l_mid)
            plant.data.qvel[3] = np.nan            # what a blow-up looks like from inside
            sim.command(arm.l_mid)
    assert plant.status == "diverged" and np.isfinite(plant.data.qpos).all()


def test_sim_needs_the_pressure_plant(arm):
    with pytest.raises(ValueError, match="pressure plant, got the length plant"):
        SimBackend(arm, SoftArmPhysics.build(arm, plant="length")).open()


def test_sim_on_the_mujoco_pressure_plant(arm):
    with SimBackend(arm, dt=0.02) as sim:
        for _ in range(25):
            r = sim.command(arm.l_mid)
        assert np.all(np.isfinite(r.p_measured)) and np.all(r.p_guarded <= arm.pressure_max)
        assert np.all(sim.read().q_measured > 0)
