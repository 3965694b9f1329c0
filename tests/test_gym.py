"""The Gymnasium environments: the API checker on every registered id, the same episodes as the
suite, the seeding, the spaces that follow the task's sensing, the shaped reward, rendering."""

import math
import re

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from mjsoft import episode, render, resources, suite, tasks  # noqa: E402
from mjsoft import gym as mgym  # noqa: E402
from mjsoft.errors import MjsoftError  # noqa: E402

GL = render.gl_available()
# Positions and velocities are unbounded: the checker's warning about infinite Box bounds is expected.
pytestmark = pytest.mark.filterwarnings("ignore:.*infinity.*:UserWarning")


def test_every_shipped_task_is_registered():
    assert sorted(mgym.ENV_IDS) == sorted(tasks.available_tasks())
    assert mgym.ENV_IDS["plane_planar"] == "mjsoft/PlanePlanar-v0"
    for gym_id in mgym.ENV_IDS.values():
        assert gym_id in gymnasium.registry


@pytest.mark.parametrize("gym_id", sorted(mgym.ENV_IDS.values()))
def test_check_env_passes(gym_id):
    env = gymnasium.make(gym_id)
    check_env(env.unwrapped, skip_render_check=not GL)
    env.close()


def test_mfi_through_gymnasium_is_the_suite_episode():
    """The MFI policy on the gym observations ends exactly where ``run_episode`` does, and the shaped
    rewards add up to the fraction of the way covered less the clearance penalties."""
    task = tasks.load_task("plane")
    metrics, _ = episode.run_episode(task, "mfi", seed=3, plant="kinematic", out_dir=None)
    env = mgym.SoftArmEnv("plane", plant="kinematic", reward="shaped")
    obs, info = env.reset(seed=3)
    d0 = info["goal_distance"]
    policy = episode.make_policy("mfi", env.task)
    total, penalties, steps = 0.0, 0.0, 0
    early_signal = None
    terminated = truncated = False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        assert obs in env.observation_space
        total += reward
        c = info["clearance"]
        penalties += mgym.DEFAULT_CLEARANCE_WEIGHT * max(0.0, 1.0 - c / mgym.DEFAULT_SAFE_CLEARANCE)
        steps += 1
        if steps == 100:
            early_signal = (reward, info["tolerance_reward"], info["goal_distance"])
    assert metrics["status"] == "reached" and terminated and not truncated
    assert info["reached_time"] == metrics["time_to_goal_s"]
    assert steps == metrics["steps"]
    assert total == pytest.approx(1.0 - info["goal_distance"] / d0 - penalties, abs=1e-9)
    # 1 s in, far from the goal: the tolerance reward is flat zero, the shaped one is not.
    reward, tolerance, distance = early_signal
    assert distance > task.tolerance + 0.111 and tolerance == 0.0 and reward != 0.0


def test_reset_seed_draws_the_scene_of_that_run_seed():
    env = mgym.SoftArmEnv("plane")
    suite_obs = suite.make_environment(tasks.load_task("plane"), random=5).reset().observation
    obs, _ = env.reset(seed=5)
    for key, value in suite_obs.items():
        np.testing.assert_array_equal(obs[key], value, err_msg=key)
    following = env.reset()[0]["goal"]
    assert not np.array_equal(following, obs["goal"])          # the next scene of seed 5's stream
    assert np.array_equal(env.reset(seed=5)[0]["goal"], obs["goal"])
    assert np.array_equal(env.reset()[0]["goal"], following)
    assert not np.array_equal(env.reset(seed=6)[0]["goal"], obs["goal"])


def test_spaces_follow_the_task_file(tmp_path):
    text = resources.find("plane", resources.tasks_dir(), "task").read_text()
    text, n = re.subn(r"active_points_per_segment\s*=\s*\d+", "active_points_per_segment = 2", text)
    assert n == 1
    path = tmp_path / "sparse.toml"
    path.write_text(text.replace('name = "plane"', 'name = "sparse"'))
    env = mgym.make(str(path))
    assert env.spec.id == "mjsoft/TaskFile-v0"
    dense = mgym.make("plane")
    m_sparse = env.observation_space["body_points"].shape[0]
    m_dense = dense.observation_space["body_points"].shape[0]
    assert m_sparse < m_dense
    obs, _ = env.reset(seed=0)
    spec = env.unwrapped.dm_env.observation_spec()
    assert set(obs) == set(spec) == set(env.observation_space.spaces)
    for key, s in spec.items():
        assert obs[key].shape == s.shape == env.observation_space[key].shape, key
    assert obs["sensed_points"].shape == (1 + m_sparse, 3)
    assert env.action_space.shape == (env.unwrapped.task.arm.n_action,)
    np.testing.assert_array_equal(env.action_space.high, env.unwrapped.task.arm.q_max)


def test_shaped_reward_formula():
    assert mgym.shaped_reward(0.20, 0.19, 0.2, math.inf) == pytest.approx(0.05)
    assert mgym.shaped_reward(0.20, 0.19, 0.2, 0.03) == pytest.approx(0.05)            # beyond c_s: no penalty
    assert mgym.shaped_reward(0.20, 0.19, 0.2, 0.01) == pytest.approx(0.05 - 0.005)     # half-way into c_s
    assert mgym.shaped_reward(0.20, 0.21, 0.2, -0.002) == pytest.approx(-0.05 - 0.011)  # away, in contact
    assert mgym.shaped_reward(0.1, 0.1, 0.2, 0.0, clearance_weight=0.5, safe_clearance=0.01) == pytest.approx(-0.5)


@pytest.mark.parametrize("kwargs, key", [({"reward": "dense"}, "reward"), ({"render_mode": "human"}, "render_mode"),
                                         ({"safe_clearance": 0.0}, "safe_clearance"),
                                         ({"clearance_weight": math.nan}, "clearance_weight")])
def test_bad_arguments_name_the_key(kwargs, key):
    with pytest.raises(MjsoftError, match=key):
        mgym.SoftArmEnv("plane", **kwargs)


def test_step_outside_an_episode_is_refused():
    env = mgym.SoftArmEnv("plane", time_limit=0.05)
    with pytest.raises(MjsoftError, match="reset"):
        env.step(np.zeros(9))
    obs, _ = env.reset(seed=0)
    ends = [env.step(obs["chamber_lengths"])[2:4] for _ in range(5)]
    assert ends == [(False, False)] * 4 + [(False, True)]       # the time limit truncates, it does not terminate
    with pytest.raises(MjsoftError, match="reset"):
        env.step(obs["chamber_lengths"])
    env.reset()
    assert env.step(obs["chamber_lengths"])[2:4] == (False, False)


def _magenta(frame):
    """Pixels of the sensed-point markers' colour (render.SENSED_RGBA)."""
    r, g, b = (frame[..., k].astype(int) for k in range(3))
    return int(np.count_nonzero((r > 150) & (b > 150) & (g < 110)))


@pytest.mark.skipif(not GL, reason="no offscreen OpenGL (MUJOCO_GL)")
def test_render_rgb_array_draws_the_sensed_points():
    env = mgym.SoftArmEnv("plane", plant="kinematic", render_mode="rgb_array", width=320, height=240)
    obs, _ = env.reset(seed=0)
    first = env.render()
    assert first.shape == (240, 320, 3) and first.dtype == np.uint8 and first.std() > 10
    assert _magenta(first) == 0 and not obs["sensed_valid"].any()
    policy = episode.make_policy("mfi", env.task)
    for _ in range(3000):
        obs, *_ = env.step(policy(obs))
        if obs["sensed_valid"].any():
            break
    assert obs["sensed_valid"].any()
    assert _magenta(env.render()) > 0
    assert mgym.SoftArmEnv("plane").render() is None   # no render_mode: nothing to render
