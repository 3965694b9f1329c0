"""Gymnasium environments for the task suite (optional extra: ``pip install 'mjsoft[gym]'``).

Importing this module registers ``mjsoft/<Task>-v0`` for every shipped task (``plane`` ->
``mjsoft/Plane-v0``, ``plane_planar`` -> ``mjsoft/PlanePlanar-v0``, see :data:`ENV_IDS`);
:func:`make` opens any task file the same way::

    import gymnasium
    import mjsoft.gym

    env = gymnasium.make("mjsoft/Plane-v0", reward="shaped")
    env = mjsoft.gym.make("my_scene.toml", plant="kinematic", render_mode="rgb_array")

Each environment wraps the dm_control environment of :func:`mjsoft.suite.make_environment`:

- observation: a ``Dict`` space with one float64 ``Box`` per entry of ``observation_spec()``, so its
  keys and shapes follow the task's sensing settings (``body_points`` (M, 3), ``sensed_points``
  (1+M, 3), ...; see :mod:`mjsoft.suite`);
- action: the commanded chamber lengths (3N,), m (planar base: the two base coordinates first), a
  ``Box`` with the arm's bounds from ``action_spec()``; the physics clips and refuses NaN or inf;
- ``reset(seed=s)`` reseeds the task, so it draws the same scene as ``mjsoft run --seed s``; a
  reset without a seed draws the next scene of that stream;
- ``terminated`` when the goal is reached and held for the task's settle time, or the physics
  diverged; ``truncated`` at the task's duration; ``step()`` outside an episode raises (call ``reset()``);
- ``render_mode="rgb_array"``: ``render()`` returns a (height, width, 3) uint8 frame from a model
  camera (offscreen OpenGL, ``MUJOCO_GL``), the sensed points drawn in green.

Rewards (``reward=``):

- ``"tolerance"`` (default): the suite's dm_control reward, 1 inside the goal tolerance, falling
  linearly to 0.1 at 0.1 m beyond it and to 0 at 0.111 m (:meth:`mjsoft.suite.Navigate.get_reward`);
- ``"shaped"``: progress towards the goal plus a clearance penalty, per control step t,

      r_t = (d_{t-1} - d_t) / d_0 - w * max(0, 1 - c_t / c_s)

  with d_t the tip-goal distance after the step (m), d_0 the distance after the reset, c_t the
  smallest signed distance between the arm and any obstacle (m, negative in contact, inf without
  obstacles), c_s = ``safe_clearance`` (default 0.02 m) and w = ``clearance_weight`` (default
  0.01). The progress terms of an episode add up to 1 - d_T / d_0, the fraction of the way
  covered, so the agent gets a signal at any distance; a step inside c_s costs up to w, a step in
  contact more. ``info`` always holds ``goal_distance`` and ``tolerance_reward``, and with
  ``"shaped"`` also ``clearance``.
"""

from __future__ import annotations

import math

import gymnasium
import numpy as np
from gymnasium import spaces

from mjsoft import suite, tasks
from mjsoft.errors import MjsoftError

REWARDS = ("tolerance", "shaped")
RENDER_MODES = ("rgb_array",)
DEFAULT_SAFE_CLEARANCE = 0.02    # m: c_s, the clearance below which the shaped reward's penalty starts
DEFAULT_CLEARANCE_WEIGHT = 0.01  # w: the penalty per step at zero clearance


def env_id(task_name: str) -> str:
    """The Gymnasium id of a shipped task: ``plane_planar`` -> ``mjsoft/PlanePlanar-v0``."""
    return "mjsoft/" + "".join(part.capitalize() for part in task_name.split("_")) + "-v0"


def shaped_reward(d_prev: float, d: float, d0: float, clearance: float, *,
                  clearance_weight: float = DEFAULT_CLEARANCE_WEIGHT,
                  safe_clearance: float = DEFAULT_SAFE_CLEARANCE) -> float:
    """The shaped reward of one step (module doc): ``(d_prev - d) / d0 - w * max(0, 1 - c / c_s)``.

    Args:
        d_prev, d: tip-goal distance before and after the step, m. d0: after the reset, m (> 0).
        clearance: smallest arm-obstacle signed distance, m (inf without obstacles).
        clearance_weight: w. safe_clearance: c_s, m (> 0).
    """
    penalty = clearance_weight * max(0.0, 1.0 - clearance / safe_clearance)
    return (d_prev - d) / d0 - penalty


def _box(spec) -> spaces.Box:
    low = getattr(spec, "minimum", -np.inf)
    high = getattr(spec, "maximum", np.inf)
    return spaces.Box(low=np.broadcast_to(low, spec.shape).astype(np.float64),
                      high=np.broadcast_to(high, spec.shape).astype(np.float64), shape=spec.shape,
                      dtype=np.float64)


class SoftArmEnv(gymnasium.Env):
    """One task of the suite as a Gymnasium environment (module doc).

    Args:
        task: a shipped task name, a task TOML path or a :class:`mjsoft.tasks.TaskSpec`.
        plant: override the task's plant (``kinematic`` | ``length`` | ``pressure``).
        reward: ``"tolerance"`` | ``"shaped"``.
        render_mode: None | ``"rgb_array"``. camera: a model camera (``front``, ``side``, ``top``,
            ``oblique``). width, height: frame size, pixels.
        clearance_weight, safe_clearance: w and c_s of the shaped reward.
        **env_kwargs: more arguments of :func:`mjsoft.suite.make_environment` (``time_limit``,
            ``links_per_segment``, ``gravity``).
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 100}

    def __init__(self, task="plane", *, plant: str | None = None, reward: str = "tolerance",
                 render_mode: str | None = None, camera: str = "front", width: int = 480, height: int = 360,
                 clearance_weight: float = DEFAULT_CLEARANCE_WEIGHT,
                 safe_clearance: float = DEFAULT_SAFE_CLEARANCE, **env_kwargs):
        if reward not in REWARDS:
            raise MjsoftError(f"must be one of {', '.join(REWARDS)}, got {reward!r}", key="reward")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise MjsoftError(f"must be None or one of {', '.join(RENDER_MODES)}, got {render_mode!r}",
                              key="render_mode")
        if not (isinstance(safe_clearance, (int, float)) and safe_clearance > 0):
            raise MjsoftError(f"must be a positive number of metres, got {safe_clearance!r}", key="safe_clearance")
        if not (isinstance(clearance_weight, (int, float)) and math.isfinite(clearance_weight)
                and clearance_weight >= 0):
            raise MjsoftError(f"must be a finite number >= 0, got {clearance_weight!r}", key="clearance_weight")
        self.task = tasks.load_task(task).with_plant(plant)
        self.reward_mode, self.render_mode, self.camera = reward, render_mode, camera
        self.size = (int(width), int(height))
        self.clearance_weight, self.safe_clearance = float(clearance_weight), float(safe_clearance)
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.task.control_dt}
        self.dm_env = suite.make_environment(self.task, **env_kwargs)
        self.observation_space = spaces.Dict({k: _box(s) for k, s in self.dm_env.observation_spec().items()})
        self.action_space = _box(self.dm_env.action_spec())
        self._obs = None
        self._d0 = self._d_prev = None

    @property
    def physics(self):
        """The :class:`mjsoft.physics.SoftArmPhysics` underneath."""
        return self.dm_env.physics

    def _observation(self, ts) -> dict:
        self._obs = {k: np.array(ts.observation[k], dtype=np.float64).reshape(space.shape)
                     for k, space in self.observation_space.spaces.items()}
        return {k: v.copy() for k, v in self._obs.items()}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.dm_env.task.random.seed(seed)
        ts = self.dm_env.reset()
        self._d0 = self._d_prev = self.dm_env.task.goal_distance(self.physics)
        return self._observation(ts), {"goal_distance": self._d0}

    def step(self, action):
        if self._d0 is None:
            raise MjsoftError("no episode running (not started, or ended): call reset() first", key="step")
        ts = self.dm_env.step(np.asarray(action, dtype=np.float64))
        task, physics = self.dm_env.task, self.physics
        d = task.goal_distance(physics)
        info = {"goal_distance": d, "tolerance_reward": float(ts.reward), "reached_time": task.reached_time,
                "status": physics.status}
        reward = float(ts.reward)
        if self.reward_mode == "shaped":
            info["clearance"] = physics.min_clearance()
            reward = shaped_reward(self._d_prev, d, max(self._d0, 1e-6), info["clearance"],
                                   clearance_weight=self.clearance_weight, safe_clearance=self.safe_clearance)
        self._d_prev = d
        terminated = bool(ts.last() and ts.discount == 0.0)
        truncated = bool(ts.last() and not terminated)
        if ts.last():
            self._d0 = None     # dm_control would start a new episode on the next step: reset() does that
        return self._observation(ts), reward, terminated, truncated, info

    def render(self):
        """The current frame, (height, width, 3) uint8, with ``render_mode="rgb_array"``; else None."""
        if self.render_mode is None:
            return None
        from mjsoft.viewer import add_markers

        obs = self._obs
        draw = None if obs is None else (
            lambda _physics, scene: add_markers(scene, obs["goal"], obs["sensed_points"], obs["sensed_valid"],
                                                np.vstack([obs["tip_position"][None], obs["body_points"]])))
        width, height = self.size
        try:
            return self.physics.render(height=height, width=width, camera_id=self.camera, scene_callback=draw)
        except Exception as err:  # noqa: BLE001 - GL failures come as many types
            raise MjsoftError(f"cannot render ({str(err).splitlines()[0][:120]}); an offscreen OpenGL is needed "
                              "(MUJOCO_GL=egl or osmesa)", key="render_mode") from None

    def close(self):
        self.physics.free()   # the GL contexts of render(); safe to call twice


ENV_IDS = {name: env_id(name) for name in tasks.available_tasks()}


def _register() -> None:
    for name, gym_id in ENV_IDS.items():
        if gym_id not in gymnasium.registry:
            gymnasium.register(id=gym_id, entry_point="mjsoft.gym:SoftArmEnv", kwargs={"task": name})


def make(task, **kwargs) -> gymnasium.Env:
    """A Gymnasium environment for a shipped task name or any task file (``kwargs`` as :class:`SoftArmEnv`),
    made by ``gymnasium.make`` (so with its API checks and ``env.spec``)."""
    if isinstance(task, str) and task in ENV_IDS:
        return gymnasium.make(ENV_IDS[task], **kwargs)
    spec = gymnasium.envs.registration.EnvSpec(id="mjsoft/TaskFile-v0", entry_point=SoftArmEnv,
                                               kwargs={"task": task})
    return gymnasium.make(spec, **kwargs)


_register()
