"""``mjsoft export``: the standalone MJCF loads in plain MuJoCo and is the model mjsoft simulates."""

import mujoco
import numpy as np
import pytest

from mjsoft import export, names
from mjsoft.arm import load_arm
from mjsoft.cli import main
from mjsoft.model import build_model
from mjsoft.physics import SoftArmPhysics
from mjsoft.tasks import available_tasks, load_task


def _random_ctrl(m, arm, plant, rng) -> np.ndarray:
    """A fixed in-range ctrl; for the pressure plant each spine and axial tendon carries its segment's sum."""
    lo, hi = m.actuator_ctrlrange.T
    ctrl = rng.uniform(lo, hi)
    if plant == "pressure":
        for i in range(1, arm.n_segments + 1):
            p = [ctrl[m.actuator(names.chamber(i, j)).id] for j in names.CHAMBERS]
            ctrl[m.actuator(names.spine(i)).id] = ctrl[m.actuator(names.axial(i)).id] = sum(p)
    return ctrl


@pytest.mark.parametrize("arm_name", ["sim3", "proto2"])
@pytest.mark.parametrize("plant", ["length", "pressure"])
def test_exported_scene_steps_like_the_in_process_model(tmp_path, arm_name, plant):
    paths = export.export(arm_name, tmp_path, plant=plant)
    assert sorted(p.name for p in paths.values()) == sorted([f"{arm_name}.xml", "scene.xml", "README.md"])
    m1 = mujoco.MjModel.from_xml_path(str(paths["scene"]))
    arm = load_arm(arm_name)
    m0 = build_model(arm, plant=plant)
    assert m1.nq == m0.nq and m1.nu == m0.nu and m1.opt.timestep == m0.opt.timestep
    ctrl = _random_ctrl(m0, arm, plant, np.random.default_rng(7))
    d0, d1 = mujoco.MjData(m0), mujoco.MjData(m1)
    d0.ctrl[:] = d1.ctrl[:] = ctrl
    steps = round(1.0 / m0.opt.timestep)
    mujoco.mj_step(m0, d0, steps)
    mujoco.mj_step(m1, d1, steps)
    assert np.abs(d0.qpos - m0.qpos0).max() > 1e-2            # the arm really moved
    np.testing.assert_allclose(d1.qpos, d0.qpos, rtol=0, atol=1e-9)


def test_numbers_are_written_in_full(tmp_path):
    """Every parameter of the file compiles to the same double as in-process (the default writer rounds to 6
    digits, which changes masses and stiffnesses)."""
    paths = export.export("sim3", tmp_path, plant="pressure")
    m1 = mujoco.MjModel.from_xml_path(str(paths["arm"]))
    m0 = build_model(load_arm("sim3"), plant="pressure")
    for field in ("body_mass", "body_inertia", "body_pos", "body_ipos", "jnt_stiffness", "dof_damping",
                  "actuator_gainprm", "actuator_ctrlrange", "actuator_dynprm", "tendon_lengthspring"):
        assert np.array_equal(getattr(m1, field), getattr(m0, field)), field
    for i in range(m0.nsite):                      # the goal site is the scene's: compare the arm's by name
        if m0.site(i).name != names.GOAL:
            assert np.array_equal(m1.site(m0.site(i).name).pos, m0.site_pos[i]), m0.site(i).name


def test_shortest_text_reads_back_the_same_number():
    for x in (0.1 + 0.2, 1e-17, -3.2447726843874991e07, 2.0, 0.012799999999999999):
        assert float(export.shortest(repr(x))) == x
    assert export.shortest("0.20000000298023224 1", float32=True) == "0.2 1"
    assert export.shortest("seg1_link1 3 2.50") == "seg1_link1 3 2.5"


def test_task_scene_holds_obstacles_goal_and_start_key(tmp_path):
    task = load_task("plane")
    paths = export.export("plane", tmp_path)
    robot = mujoco.MjModel.from_xml_path(str(paths["arm"]))        # the arm file alone: no scene in it
    assert [robot.geom(i).name for i in range(robot.ngeom) if not robot.geom(i).name.startswith("seg")] == \
        [names.BASE_GEOM]
    m = mujoco.MjModel.from_xml_path(str(paths["scene"]))
    np.testing.assert_array_equal(m.site(names.GOAL).pos, task.goal)
    np.testing.assert_array_equal(m.geom(names.obstacle(0)).pos, task.obstacles[0].position)
    assert m.geom(names.FLOOR).id >= 0 and m.ncam == len(names.CAMERAS)
    physics = SoftArmPhysics.build(task.arm, task.scene, plant="length")
    physics.reset_to(task.start_q)
    key = m.key("start")
    np.testing.assert_array_equal(key.qpos, physics.data.qpos)
    np.testing.assert_array_equal(key.ctrl, physics.data.ctrl)


@pytest.mark.parametrize("arm_name", ["sim3", "proto2"])
def test_rest_key_holds_the_arm_still(tmp_path, arm_name):
    """From the ``rest`` keyframe plain MuJoCo keeps the arm standing (the keyframe carries the servos' ctrl;
    a plain ctrl of 0 would pull every chamber to its lower limit)."""
    m = mujoco.MjModel.from_xml_path(str(export.export(arm_name, tmp_path)["scene"]))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("rest").id)
    mujoco.mj_forward(m, d)
    tip = d.site(names.TIP).xpos.copy()
    mujoco.mj_step(m, d, round(0.5 / m.opt.timestep))
    assert np.linalg.norm(d.site(names.TIP).xpos - tip) < 1e-3


def test_kinematic_export_is_the_model_the_plant_compiles(tmp_path):
    paths = export.export("sim3", tmp_path, plant="kinematic")
    m = mujoco.MjModel.from_xml_path(str(paths["scene"]))
    m0 = build_model(load_arm("sim3"), plant="kinematic")
    assert m.nq == m0.nq and m.opt.timestep == m0.opt.timestep == 0.002
    assert np.array_equal(m.actuator_gainprm, m0.actuator_gainprm)
    assert "no dynamics" in paths["readme"].read_text()


def test_readme_names_the_sources(tmp_path):
    text = export.export("proto2", tmp_path, plant="pressure")["readme"].read_text()
    assert "Ecoflex 00-50" in text                  # the source column of models/README.md
    assert "| E, Pa | 83000 |" in text
    assert "pseudo-rigid-body correction" in text   # what plain MuJoCo does not do


def test_planar_task_keeps_its_base_servos(tmp_path):
    m = mujoco.MjModel.from_xml_path(str(export.export("plane_planar", tmp_path)["scene"]))
    assert [m.actuator(i).name for i in range(2)] == list(names.BASE_JOINTS)


def test_cli_export(tmp_path, capsys):
    assert main(["export", "prototype", "--out", str(tmp_path / "p")]) == 0
    printed = capsys.readouterr().out.split()
    assert [p.rsplit("/", 1)[1] for p in printed] == ["proto2.xml", "scene.xml", "README.md"]
    m = mujoco.MjModel.from_xml_path(printed[1])
    assert m.actuator(names.spine(1)).id >= 0           # the prototype task's pressure plant


@pytest.mark.parametrize("argv, words", [
    (["export", "nosuch", "--out", "{tmp}/x"], "no such arm or task"),
    (["export", "sim3", "--out", "{tmp}/file"], "is a file, not a folder"),
])
def test_cli_export_errors_are_one_line(tmp_path, capsys, argv, words):
    (tmp_path / "file").write_text("")
    assert main([a.format(tmp=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1


@pytest.mark.parametrize("task_name", available_tasks())
def test_every_shipped_task_exports_and_steps_without_warnings(tmp_path, task_name):
    """Menagerie's check: the scene compiles and steps 1 s under random in-range controls, no MuJoCo warning."""
    m = mujoco.MjModel.from_xml_path(str(export.export(task_name, tmp_path)["scene"]))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("start").id)
    lo, hi = m.actuator_ctrlrange.T
    d.ctrl[:] = np.random.default_rng(3).uniform(lo, hi)
    mujoco.mj_step(m, d, round(1.0 / m.opt.timestep))
    assert not d.warning.number.any() and np.isfinite(d.qpos).all()


def test_task_file_path_and_arm_file_path(tmp_path):
    from mjsoft import resources

    arm_paths = export.export(resources.models_dir() / "proto2.toml", tmp_path / "a")
    task_paths = export.export(resources.tasks_dir() / "prototype.toml", tmp_path / "t")
    assert arm_paths["arm"].name == task_paths["arm"].name == "proto2.xml"
    assert "obstacle0" in task_paths["scene"].read_text() and "obstacle0" not in arm_paths["scene"].read_text()
