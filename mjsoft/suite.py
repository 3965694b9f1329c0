"""The mjsoft dm_control task suite: reactive navigation of a soft arm among obstacles.

Three objects, as in dm_control's suite: :class:`mjsoft.physics.SoftArmPhysics` (named read-outs
and the plant), :class:`Navigate` (episode set-up, observation, reward, termination) and factory
functions registered once in :data:`SUITE`, one per shipped task file. The policy is not part of
the task: it maps a ``TimeStep`` to an action (see :mod:`mjsoft.navigation`).

    env = mjsoft.suite.load("sim3", "plane", task_kwargs={"random": 0, "plant": "length"})

Observation (all float64, world frame, SI):
    tip_position (3,), tip_velocity (3,), chamber_lengths (3N,), base_position (2,), goal (3,),
    body_points (M, 3) the active points, sensed_points (1+M, 3) the closest obstacle point to the
    tip (row 0) and to each active point, sensed_valid (1+M,) 1 where that point is within range
    (M and the range from the task's ``sensing``, the settings every policy is built with; the
    task's ``sensing_noise`` adds noise, latency and dropouts to the sensed points, seeded per episode).
Action: commanded chamber length changes (3N,), m, with the two base coordinates first for a
planar base; bounds from the arm (``Arm.q_min``/``q_max``).
"""

from __future__ import annotations

import collections
import functools
import math
import pathlib

from mjsoft.gl import choose_backend  # noqa: I001 - must precede the first mujoco import

choose_backend()

import numpy as np  # noqa: E402
from dm_control.rl import control  # noqa: E402
from dm_env import specs  # noqa: E402

from mjsoft import kinematics, tasks  # noqa: E402
from mjsoft.motion import SensingDelay  # noqa: E402
from mjsoft.physics import SoftArmPhysics  # noqa: E402
from mjsoft.sensing import ClosestPointSensor  # noqa: E402

# Obstacle inflation for sensing: the backbone points sit an arm radius inside the surface, and a
# plate edge can pass between two active points (docs/navigation.md, implementation note 15).
SENSING_EXTRA_MARGIN = 0.008   # m, on top of the arm's outer radius
REWARD_MARGIN = 0.1            # m beyond the goal tolerance where the reward has fallen to ...
REWARD_VALUE_AT_MARGIN = 0.1   # ... this value (dm_control's rewards.tolerance, linear sigmoid)


class Navigate(control.Task):
    """Bring the arm tip to the goal without touching obstacles; obstacles are sensed, never given.

    ``random``: the task's ``numpy.random.RandomState`` (or its integer seed, None: a fresh one), as in
    dm_control's suite tasks (``dm_control.suite.base.Task``, not imported: ``dm_control.suite`` loads
    every domain of dm_control's own suite, a second of start-up for each sweep worker).
    """

    def __init__(self, task: tasks.TaskSpec, random=None):
        self.random = random if isinstance(random, np.random.RandomState) else np.random.RandomState(random)
        self.spec = task
        arm, sensing = task.arm, task.sensing
        self.points = tuple((int(a), float(b))
                            for a, b in kinematics.active_points(arm, sensing.active_points_per_segment))
        self.cutoff = sensing.range
        self.margin = sensing.margin if sensing.margin is not None \
            else max(s.outer_radius for s in arm.segments) + SENSING_EXTRA_MARGIN
        self._sensor = None
        # Imperfect sensing ([sensing] noise, latency, dropout): what the policy sees of the sensor.
        self._delay = SensingDelay(task.sensing_noise, task.control_dt)
        self._noise_rng = None
        self.sampled = task
        self._reached_since = None
        self.reached_time = None
        self._distance = None

    # --- episode -------------------------------------------------------------------------------
    def initialize_episode(self, physics: SoftArmPhysics):
        """Draw this episode's scene from ``self.random`` and start from the task's configuration."""
        task = self.spec
        seed = int(self.random.randint(0, 2**31 - 1))
        self.sampled = task.sample(seed) if (any(task.randomize_goal) or any(task.randomize_obstacle_position)) \
            else task
        _move_scene(physics, self.sampled)
        start = np.asarray(self.sampled.start_q)
        if task.arm.planar:
            start = np.concatenate([self.sampled.start_base, start])
        physics.reset_to(start)
        self._delay.reset()
        self._noise_rng = np.random.default_rng((seed, 1))     # the episode's noise: one sequence per seed
        self._reached_since = None
        self.reached_time = None
        self._distance = None
        self.after_step(physics)

    def before_step(self, action, physics: SoftArmPhysics):
        physics.set_command(action)

    def after_step(self, physics: SoftArmPhysics):
        d = self._distance = self.goal_distance(physics)
        t = physics.data.time
        if d < self.sampled.tolerance:
            if self._reached_since is None:
                self._reached_since = t
            if self.reached_time is None and t - self._reached_since >= self.sampled.settle_time:
                self.reached_time = float(self._reached_since)
        else:
            self._reached_since = None

    # --- specs ---------------------------------------------------------------------------------
    def action_spec(self, physics: SoftArmPhysics):
        lo, hi = physics.control_limits()
        return specs.BoundedArray(shape=lo.shape, dtype=np.float64, minimum=lo, maximum=hi, name="chamber_lengths")

    # --- observation, reward, termination --------------------------------------------------------
    def sense(self, physics: SoftArmPhysics, measure=None):
        """(query points (1+M, 3), closest obstacle points (1+M, 3), valid (1+M,), distances (1+M,));
        ``measure``: the sensor's noise and dropouts on the surface points (ClosestPointSensor.sense)."""
        if self._sensor is None:
            self._sensor = ClosestPointSensor(physics.model.ptr, physics.obstacle_geom_ids(), self.cutoff,
                                              self.margin)
        query = physics.tip_and_body_points(self.points)
        closest, valid, dist = self._sensor.sense(physics.data.ptr, query, measure)
        return query, closest, valid, dist

    def get_observation(self, physics: SoftArmPhysics):
        delay = self._delay
        if not delay.settings.active:
            query, closest, valid, _ = self.sense(physics)
        else:
            # noise and dropouts on the measured surface points, then the margin, then the latency
            rng, s = self._noise_rng, delay.settings
            measure = (lambda pts, ok: delay.measure(pts, ok, rng)) if s.noise or s.dropout else None
            query, closest, valid, _ = self.sense(physics, measure)
            closest, seen = delay.deliver(closest, valid > 0.5)
            closest, valid = closest.copy(), seen.astype(float)     # the queue keeps its own
        obs = collections.OrderedDict()
        obs["tip_position"] = query[0]
        obs["tip_velocity"] = physics.tip_velocity()
        obs["chamber_lengths"] = physics.chamber_lengths()
        obs["base_position"] = physics.base_position()
        obs["goal"] = np.array(self.sampled.goal, dtype=float)
        obs["body_points"] = query[1:]
        obs["sensed_points"] = closest
        obs["sensed_valid"] = valid
        return obs

    def goal_distance(self, physics: SoftArmPhysics) -> float:
        return math.dist(physics.tip_position().tolist(), self.sampled.goal)

    def get_reward(self, physics: SoftArmPhysics):
        """1 inside the goal tolerance, falling linearly to 0.1 at 0.1 m beyond it and to 0 at 0.111 m:
        ``dm_control.utils.rewards.tolerance(d, bounds=(0, tol), margin=0.1, sigmoid="linear")``, in floats."""
        d = self._distance if self._distance is not None else self.goal_distance(physics)
        excess = d - self.sampled.tolerance
        if excess <= 0.0:
            return 1.0
        scaled = (1.0 - REWARD_VALUE_AT_MARGIN) * excess / REWARD_MARGIN
        return 1.0 - scaled if scaled < 1.0 else 0.0

    def get_termination(self, physics: SoftArmPhysics):
        if physics.status != "ok":
            return 0.0          # diverged: end now, no further commands
        if self.reached_time is not None:
            return 0.0          # goal reached (and held for settle_time)
        return None


def _move_scene(physics: SoftArmPhysics, task: tasks.TaskSpec) -> None:
    """Put this episode's goal and obstacles in place (static world geoms: their model poses; moving
    ones: their paths, followed by the physics every step)."""
    physics.named.model.site_pos["goal"] = task.goal
    for k, ob in enumerate(task.obstacles):
        if ob.motion is None:
            physics.named.model.geom_pos[f"obstacle{k}"] = ob.position
        else:
            physics.motions.place(k, ob.position, ob.motion)


def make_environment(task: tasks.TaskSpec, random=None, plant: str | None = None, time_limit: float | None = None,
                     links_per_segment: int | None = None, gravity: bool = True,
                     environment_kwargs: dict | None = None) -> control.Environment:
    """A dm_control Environment for a :class:`mjsoft.tasks.TaskSpec`."""
    task = task.with_plant(plant)
    physics = SoftArmPhysics.build(task.arm, task.scene, plant=task.plant, links_per_segment=links_per_segment,
                                   gravity=gravity)
    if not physics.plant.dynamic:
        n_sub = 1                                      # one geometric update per control step
    else:
        # A whole number of physics steps per control period, none longer than the plant's default.
        n_sub = max(1, math.ceil(task.control_dt / physics.timestep() - 1e-9))
    physics.model.opt.timestep = task.control_dt / n_sub
    kwargs = dict(environment_kwargs or {})
    kwargs.setdefault("time_limit", task.duration if time_limit is None else time_limit)
    kwargs.setdefault("n_sub_steps", n_sub)
    return control.Environment(physics, Navigate(task, random=random), **kwargs)


def _factory(task_name: str, time_limit: float | None = None, random=None, plant: str | None = None,
             environment_kwargs: dict | None = None, **kwargs):
    return make_environment(tasks.load_task(task_name), random=random, plant=plant, time_limit=time_limit,
                            environment_kwargs=environment_kwargs, **kwargs)


def _build_suite() -> dict:
    """domain (arm name) -> {task name: factory}, one entry per shipped task file."""
    suite: dict = {}
    for name in tasks.available_tasks():
        t = tasks.load_task(name)
        suite.setdefault(t.arm.name, {})[name] = functools.partial(_factory, name)
    return suite


SUITE = _build_suite()
ALL_TASKS = tuple(sorted((domain, task) for domain, ts in SUITE.items() for task in ts))


def load(domain_name: str, task_name: str, task_kwargs: dict | None = None,
         environment_kwargs: dict | None = None) -> control.Environment:
    """Load a task of the suite, dm_control style. ``task_kwargs`` may hold ``random``, ``plant``,
    ``time_limit``, ``links_per_segment``, ``gravity``. ``domain_name="file"`` loads ``task_name``
    as a path to a task TOML file."""
    task_kwargs = dict(task_kwargs or {})
    if domain_name == "file" or pathlib.Path(task_name).suffix == ".toml":
        return make_environment(tasks.load_task(task_name), environment_kwargs=environment_kwargs, **task_kwargs)
    if domain_name not in SUITE or task_name not in SUITE[domain_name]:
        from mjsoft.errors import MjsoftError
        raise MjsoftError(f"no task ({domain_name!r}, {task_name!r}); known: {ALL_TASKS}")
    return SUITE[domain_name][task_name](environment_kwargs=environment_kwargs, **task_kwargs)
