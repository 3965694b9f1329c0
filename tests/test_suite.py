"""dm_control-style invariants over every task of the suite (cf. dm_control's suite_test.py)."""

import pathlib

import numpy as np
import pytest
from dm_env import specs

from mjsoft import suite

TASKS = suite.ALL_TASKS
PLANTS = ("kinematic", "length")


def _env(domain, task, plant, seed=0, time_limit=0.3):
    return suite.load(domain, task, task_kwargs={"random": seed, "plant": plant, "time_limit": time_limit})


def _random_actions(env, rng, n):
    spec = env.action_spec()
    return [rng.uniform(spec.minimum, spec.maximum) for _ in range(n)]


def test_suite_has_every_task_file_once():
    from mjsoft.tasks import available_tasks

    names = [t for _, t in TASKS]
    assert sorted(names) == sorted(available_tasks()) and len(set(names)) == len(names)


@pytest.mark.parametrize("domain,task", TASKS)
def test_observations_match_spec_and_are_finite(domain, task):
    env = _env(domain, task, "kinematic")
    obs_spec = env.observation_spec()
    ts = env.reset()
    assert set(ts.observation) == set(obs_spec)
    rng = np.random.default_rng(0)
    for action in _random_actions(env, rng, 5):
        for name, value in ts.observation.items():
            obs_spec[name].validate(value)
            assert np.all(np.isfinite(value)), name
        ts = env.step(action)
    arm = env.task.spec.arm
    M = len(env.task.points)
    assert ts.observation["sensed_points"].shape == (1 + M, 3)
    assert ts.observation["chamber_lengths"].shape == (arm.n_chambers,)


@pytest.mark.parametrize("domain,task", TASKS)
def test_the_environment_and_every_policy_sense_alike(domain, task):
    # One Sensing object, the task's: the environment's active points and range are the policies'.
    from mjsoft.episode import make_policy

    env = _env(domain, task, "kinematic")
    spec = env.task.spec
    assert env.task.cutoff == spec.sensing.range
    for controller in ("mfi", "apf"):
        pol = make_policy(controller, spec)
        assert pol.sensing == spec.sensing and tuple(pol.points) == env.task.points


@pytest.mark.parametrize("domain,task", TASKS)
def test_action_spec_from_the_arm(domain, task):
    env = _env(domain, task, "kinematic")
    spec = env.action_spec()
    arm = env.task.spec.arm
    assert isinstance(spec, specs.BoundedArray) and spec.shape == (arm.n_action,)
    np.testing.assert_allclose(spec.minimum[-arm.n_chambers:], arm.q_min)
    np.testing.assert_allclose(spec.maximum[-arm.n_chambers:], arm.q_max)


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("domain,task", TASKS)
def test_deterministic_under_a_seed(domain, task, plant):
    def rollout(seed):
        env = _env(domain, task, plant, seed=seed)
        rng = np.random.default_rng(1)
        ts = env.reset()
        out = [ts.observation["goal"].copy()]
        for a in _random_actions(env, rng, 5):
            ts = env.step(a)
            out.append(np.concatenate([ts.observation["tip_position"], ts.observation["chamber_lengths"]]))
        return np.concatenate(out)

    np.testing.assert_array_equal(rollout(3), rollout(3))
    env = _env(domain, task, plant, seed=3)
    if any(env.task.spec.randomize_goal):
        assert not np.array_equal(rollout(3)[:3], rollout(4)[:3])  # the seed moves the goal


@pytest.mark.parametrize("domain,task", TASKS)
def test_every_model_element_is_named(domain, task):
    physics = _env(domain, task, "length").physics
    m = physics.model
    for kind, count in (("body", m.nbody), ("geom", m.ngeom), ("joint", m.njnt), ("tendon", m.ntendon),
                        ("actuator", m.nu), ("site", m.nsite), ("camera", m.ncam)):
        for i in range(1 if kind == "body" else 0, count):
            assert getattr(m.ptr, kind)(i).name, f"unnamed {kind} {i}"
    assert m.ncam >= 2


def test_policy_sees_only_sensed_points_within_range():
    env = _env("sim3", "plane", "kinematic")
    ts = env.reset()
    obs = ts.observation
    valid = obs["sensed_valid"] > 0.5
    assert np.all(obs["sensed_points"][~valid] == 0.0)
    cutoff = env.task.cutoff
    query = np.vstack([obs["tip_position"], obs["body_points"]])
    d = np.linalg.norm(obs["sensed_points"] - query, axis=1)
    assert np.all(d[valid] < cutoff + 1e-9)
    # Nothing about the scene beyond the sensed points reaches the policy.
    assert set(obs) == {"tip_position", "tip_velocity", "chamber_lengths", "base_position", "goal",
                        "body_points", "sensed_points", "sensed_valid"}


def test_sensor_matches_geometry_of_a_plate():
    """Closest point to an axis-aligned plate, against the analytic answer (and the margin rule)."""
    import mujoco

    from mjsoft.arm import load_arm
    from mjsoft.physics import SoftArmPhysics
    from mjsoft.scene import Obstacle, Scene
    from mjsoft.sensing import ClosestPointSensor

    scene = Scene(obstacles=(Obstacle("box", (0.1, 0.0, 0.3), (0.02, 0.05, 0.002)),), goal=(0.2, 0, 0.3))
    ph = SoftArmPhysics.build(load_arm("sim3"), scene, plant="kinematic")
    mujoco.mj_kinematics(ph.model.ptr, ph.data.ptr)
    sensor = ClosestPointSensor(ph.model.ptr, ph.obstacle_geom_ids(), cutoff=0.06, margin=0.01)
    pts = np.array([[0.1, 0.0, 0.33], [0.1, 0.0, 0.5], [0.13, 0.0, 0.3]])
    closest, valid, dist = sensor.sense(ph.data.ptr, pts)
    np.testing.assert_array_equal(valid, [1.0, 0.0, 1.0])
    np.testing.assert_allclose(closest[0], [0.1, 0.0, 0.302 + 0.01], atol=1e-6)
    np.testing.assert_allclose(dist[0], 0.33 - 0.302 - 0.01, atol=1e-6)
    np.testing.assert_allclose(closest[2], [0.12 + 0.01, 0.0, 0.3], atol=1e-6)


def test_obstacle_euler_is_mujoco_convention_in_radians():
    """A task's euler (rad, MuJoCo's "xyz" rotating axes) orients the geom exactly as MJCF would."""
    import mujoco

    from mjsoft.arm import load_arm
    from mjsoft.physics import SoftArmPhysics
    from mjsoft.scene import Obstacle, Scene

    euler = (-1.2, 0.7, 0.4)
    ph = SoftArmPhysics.build(load_arm("sim3"), Scene(obstacles=(Obstacle("box", (0.2, 0, 0.2), (0.1, 0.05, 0.01),
                                                                              euler),)), plant="kinematic")
    mujoco.mj_kinematics(ph.model.ptr, ph.data.ptr)
    xml = ('<mujoco><compiler angle="radian"/><worldbody><geom type="box" size=".1 .05 .01" euler="'
           + " ".join(map(str, euler)) + '"/></worldbody></mujoco>')
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    np.testing.assert_allclose(ph.named.data.geom_xmat["obstacle0"], d.geom_xmat[0], atol=1e-12)


def test_reward_is_dm_control_linear_tolerance():
    from dm_control.utils import rewards

    env = suite.load("sim3", "plane", task_kwargs={"plant": "kinematic", "random": 0})
    env.reset()
    task = env.task
    tol = task.sampled.tolerance
    for d in np.concatenate([[0.0, tol, tol + 1e-12], np.linspace(0.0, 0.2, 201)]):
        task._distance = float(d)
        ref = rewards.tolerance(float(d), bounds=(0.0, tol), margin=0.1, sigmoid="linear")
        assert task.get_reward(env.physics) == pytest.approx(float(ref), abs=1e-12)


def test_readme_python_example_runs_and_reaches_the_goal():
    """The README's "From Python" block, as printed, drives the suite's task to its goal."""
    readme = (pathlib.Path(__file__).resolve().parent.parent / "README.md").read_text()
    block = readme.split("From Python:", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    scope: dict = {}
    exec(compile(block, "README.md", "exec"), scope)
    ts, env = scope["ts"], scope["env"]
    assert ts.last()
    assert env.task.reached_time is not None
    assert env.task.goal_distance(env.physics) < env.task.sampled.tolerance


@pytest.mark.parametrize("controller", ["mfi", "apf"])
def test_a_policy_refuses_a_non_finite_start(controller):
    """The first command starts from the measured lengths: a NaN there is an error, never a NaN action."""
    from mjsoft import MjsoftError, tasks
    from mjsoft.episode import make_policy

    task = tasks.load_task("prototype")
    env = suite.make_environment(task, random=0, plant="kinematic")
    ts = env.reset()
    obs = dict(ts.observation, chamber_lengths=np.full(task.arm.n_chambers, np.nan))
    with pytest.raises(MjsoftError, match="chamber_lengths"):
        make_policy(controller, task)(ts._replace(observation=obs))
    obs = dict(ts.observation, chamber_lengths=np.zeros(3))
    with pytest.raises(MjsoftError, match="shape"):
        make_policy(controller, task)(ts._replace(observation=obs))
