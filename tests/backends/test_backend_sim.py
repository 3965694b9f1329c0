"""SimBackend: the same pipeline as the rig, one control period per command."""

import numpy as np
import pytest

from mjsoft.backends.base import DeviceFault, log_arrays
from mjsoft.backends.pipeline import LinearMap
from mjsoft.backends.sim import SimBackend


class StubPhysics:
    """The SoftArmPhysics surface the backend uses, with the chambers following the command."""

    def __init__(self, arm, h=0.002):
        self.h, self.n = h, arm.n_chambers
        self.pressure_map = LinearMap(np.asarray(arm.pressure_gain), np.zeros(self.n))
        self.commands, self.steps, self.q = [], 0, np.zeros(self.n)
        self.status = "ok"

    def timestep(self):
        return self.h

    def set_command(self, q):
        self.commands.append(np.array(q))
        self.q = np.array(q)

    def step(self, n=1):
        self.steps += n

    def chamber_lengths(self):
        return self.q.copy()

    def tip_position(self):
        return np.zeros(3)


def _commands(arm, T=30, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-0.01, 0.03, (T, arm.n_chambers))


def test_sim_steps_one_period_and_vents(arm):
    phys = StubPhysics(arm)
    with SimBackend(arm, phys, dt=0.02) as sim:
        r = sim.command(arm.q_max)
        assert phys.steps == 10 and r.t == pytest.approx(0.02)
        np.testing.assert_allclose(phys.commands[-1], phys.pressure_map.length(r.p_guarded))
        np.testing.assert_allclose(r.p_measured, r.p_guarded)
        assert sim.read().tip.shape == (3,)
    np.testing.assert_array_equal(phys.commands[-1], np.zeros(arm.n_chambers))   # vented on exit


def test_sim_and_rig_get_the_same_command_stream(arm, board, rig_on):
    cmds = _commands(arm)
    with SimBackend(arm, StubPhysics(arm), dt=0.02) as sim:
        for q in cmds:
            sim.command(q)
    with rig_on(board, dt=0.02) as rig:
        for q in cmds:
            rig.command(q)
    a, b = log_arrays(sim.log()), log_arrays(rig.log())
    for key in ("q_command", "q_clipped", "p_target", "p_guarded", "slew", "ceiling"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_sim_diverged_plant_is_a_fault(arm):
    phys = StubPhysics(arm)
    with pytest.raises(DeviceFault, match="diverged"):
        with SimBackend(arm, phys) as sim:
            sim.command(arm.l_mid)
            phys.status = "diverged"
            sim.command(arm.l_mid)


def test_sim_on_the_mujoco_pressure_plant(arm):
    physics = pytest.importorskip("mjsoft.physics")
    try:
        phys = physics.SoftArmPhysics.build(arm, plant="pressure", pressure_map="paper")
    except Exception as err:  # the model module is still moving: skip, don't mask our own bugs
        pytest.skip(f"SoftArmPhysics.build(proto2, plant='pressure') failed: {err}")
    with SimBackend(arm, phys, dt=0.02) as sim:
        for _ in range(25):
            r = sim.command(arm.l_mid)
        assert np.all(np.isfinite(r.p_measured)) and np.all(r.p_guarded <= arm.pressure_max)
        assert np.all(sim.read().q_measured > 0)
