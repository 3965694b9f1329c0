"""Task definitions: tasks/*.toml (schema in tasks/README.md) → a validated, frozen :class:`TaskSpec`.

A task names an arm, a base, a plant, a start configuration, a goal, obstacles, optional per-seed
randomisation and optional controller overrides. Any mistake in a file is one MjsoftError naming
the file, the key and the reason, raised before anything runs.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

import numpy as np
import tomli_w

from mjsoft import resources
from mjsoft.arm import BASES, Arm, load_arm
from mjsoft.config import Table, read_toml
from mjsoft.errors import MjsoftError
from mjsoft.motion import SENSING_KEYS, SensingNoise, motion_from_table, sensing_noise_from_table
from mjsoft.navigation.params import APFParams, CommonParams, MFIParams, Sensing
from mjsoft.scene import SHAPES, SIZE_LEN, Obstacle, Scene

PLANTS = ("kinematic", "length", "pressure")   # a task names its plant; mjsoft.plants.PLANTS holds their classes
CONTROLLERS = ("mfi", "apf")
MIN_CONTROL_DT = 0.001   # s: the physics runs whole steps of at most the plant's timestep per control period


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    """One navigation task. Positions in the world frame, arm base at the origin pointing +z."""

    name: str
    arm: Arm                      # with the task's base applied
    arm_ref: str                  # the arm as named in the file (shipped name or path)
    plant: str
    duration: float               # s
    control_dt: float             # s, controller period
    start_q: tuple[float, ...]    # (3N,) chamber length changes at t = 0
    start_base: tuple[float, float]
    goal: tuple[float, float, float]
    tolerance: float              # m, goal reached when |p_tip - p_goal| < tolerance
    obstacles: tuple[Obstacle, ...]
    randomize_goal: tuple[float, float, float] = (0.0, 0.0, 0.0)
    randomize_obstacle_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    controller: dict = dataclasses.field(default_factory=dict, compare=False)  # {"mfi": {...}, "apf": {...}}
    settle_time: float = 0.0      # s the tip must stay inside the tolerance to count as reached
    sensing: Sensing = Sensing()  # what the environment senses, for every policy ([sensing])
    sensing_noise: SensingNoise = SensingNoise()   # [sensing] noise, latency, dropout (off by default)
    source: str | None = dataclasses.field(default=None, compare=False)

    @property
    def scene(self) -> Scene:
        """The nominal scene (no randomisation)."""
        return Scene(obstacles=self.obstacles, goal=self.goal, goal_tolerance=self.tolerance)

    def sample(self, random) -> TaskSpec:
        """This task with the ``[randomize]`` half-ranges drawn once from ``random`` (seed or Generator)."""
        rng = random if isinstance(random, np.random.Generator) else np.random.default_rng(random)
        goal = np.asarray(self.goal) + rng.uniform(-1, 1, 3) * np.asarray(self.randomize_goal)
        obstacles = tuple(_shifted(o, rng.uniform(-1, 1, 3) * np.asarray(self.randomize_obstacle_position))
                          for o in self.obstacles)
        return dataclasses.replace(self, goal=tuple(float(x) for x in goal), obstacles=obstacles,
                                   randomize_goal=(0.0, 0.0, 0.0), randomize_obstacle_position=(0.0, 0.0, 0.0))

    def with_plant(self, plant: str | None) -> TaskSpec:
        if plant is None:
            return self
        if plant not in PLANTS:
            raise MjsoftError(f"plant must be one of {', '.join(PLANTS)}; got {plant!r}", key="plant")
        return dataclasses.replace(self, plant=plant)

    def controller_overrides(self, controller: str) -> dict:
        """Parameter overrides for ``controller``. The settings MFI and APF share (``CommonParams``:
        redundancy, limits, guard) given in ``[controller]`` apply to APF too, unless
        ``[controller.apf]`` sets them."""
        out = dict(self.controller.get(controller, {}))
        if controller != "mfi":
            out = {k: v for k, v in self.controller.get("mfi", {}).items() if k in _COMMON} | out
        return out

    def to_toml(self) -> str:
        """The task as a TOML file (loads back to an equal task)."""
        d = {"name": self.name, "arm": self.arm_ref, "base": self.arm.base, "plant": self.plant,
             "duration": self.duration, "control_dt": self.control_dt, "settle_time": self.settle_time,
             "start_q": self.start_q}
        if self.arm.planar:
            d["start_base"] = self.start_base
        d["goal"] = {"position": self.goal, "tolerance": self.tolerance}
        d["obstacle"] = [{"shape": o.shape, "position": o.position, "size": o.size, "euler": o.euler}
                         | ({} if o.motion is None else {"motion": o.motion.to_dict()}) for o in self.obstacles]
        sensing = {k: v for k, v in self.sensing.to_dict().items() if v is not None and self.sensing != Sensing()}
        sensing |= {k: v for k, v in dataclasses.asdict(self.sensing_noise).items() if v}
        if sensing:
            d["sensing"] = sensing
        if any(self.randomize_goal) or any(self.randomize_obstacle_position):
            d["randomize"] = {"goal": self.randomize_goal, "obstacle_position": self.randomize_obstacle_position}
        if self.controller:
            d["controller"] = dict(self.controller.get("mfi", {}))
            if self.controller.get("apf"):
                d["controller"]["apf"] = dict(self.controller["apf"])
        return tomli_w.dumps(plain(d))


def _shifted(o: Obstacle, delta) -> Obstacle:
    """``o`` moved by ``delta`` (3,) m: its start position, and a waypoint path with it."""
    motion = None if o.motion is None else o.motion.shifted(delta)
    return dataclasses.replace(o, position=tuple(float(x) for x in np.asarray(o.position) + delta), motion=motion)


def plain(value):
    """``value`` with numpy scalars and arrays, and tuples, as the plain Python types a TOML writer takes."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items() if not (isinstance(v, list) and not v)}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


_COMMON = frozenset(f.name for f in dataclasses.fields(CommonParams))


def _checked(cls, values: dict, t: Table, prefix: str):
    """``cls.from_dict(values)``, its errors naming the file and the dotted key."""
    try:
        return cls.from_dict(values)
    except MjsoftError as err:
        raise MjsoftError(err.reason, file=t.file, key=f"{prefix}.{err.key}" if err.key else prefix) from None


def _controller_overrides(t: Table, sensing: Sensing) -> dict:
    """[controller] (MFI overrides) and [controller.apf]; checked against the policies' parameters
    and the sensing range (r_l1 < r_l2 of Eq. (25))."""
    mfi = {k: v for k, v in t.data.items() if k != "apf"}
    apf = t.data.get("apf", {})
    t.used.update(t.data)
    if not isinstance(apf, dict):
        raise t.error("apf", "must be a table")
    for params, values, prefix in ((MFIParams, mfi, t.prefix), (APFParams, apf, f"{t.prefix}.apf")):
        r_l1 = _checked(params, values, t, prefix).r_l1
        if not r_l1 < sensing.range:
            raise MjsoftError(f"must be below the sensing range ({sensing.range}), got {r_l1}", file=t.file,
                              key=f"{prefix}.r_l1")
    return {"mfi": mfi, "apf": apf} if (mfi or apf) else {}


def _check_reach(arm: Arm, goal, rand_goal, tolerance: float, goal_t: Table) -> None:
    """Reject a goal that no configuration can reach, wherever ``[randomize]`` moves it.

    No backbone point lies farther from the base than the sum of the segments' longest arcs
    (each segment straight at its l_max); a planar base adds its travel, ±``arm.base_range`` on x and y.
    """
    reach = float(sum(s.length + s.l_max for s in arm.segments))
    slack = tolerance + math.sqrt(sum(r * r for r in rand_goal))
    if arm.planar:
        # Distance from the goal to the square of base positions, in the xy plane.
        dx, dy = (max(abs(g) - arm.base_range, 0.0) for g in goal[:2])
        far = math.sqrt(dx * dx + dy * dy + goal[2] ** 2)
        where = f"{far:.3f} m from the nearest base position (travel ±{arm.base_range} m)"
    else:
        far = math.dist(goal, (0.0, 0.0, 0.0))
        where = f"{far:.3f} m from the base"
    if far > reach + slack:
        raise goal_t.error("position", f"{list(goal)} is {where}, beyond the reach of arm {arm.name} "
                           f"({reach:.3f} m: every segment straight at l_max)")


def task_from_dict(data: dict, source: str | None = None, base_dir: pathlib.Path | None = None) -> TaskSpec:
    """Validate the parsed TOML of a task file (schema: tasks/README.md)."""
    top = Table(data, source)
    name = top.string("name")
    arm_ref = top.string("arm")
    # A path is relative to the task file (tasks/README.md); a bare name is a shipped arm.
    arm_path = resources.resolve(arm_ref, resources.models_dir(),
                                 base_dir if resources.is_path(arm_ref) else None)
    if arm_path is None:
        raise top.error("arm", f"no such arm '{arm_ref}' (shipped: "
                        f"{', '.join(resources.available(resources.models_dir()))}; or a path to a .toml)")
    arm = load_arm(arm_path)
    base = top.string("base", arm.base, choices=BASES)
    arm = arm.with_base(base)
    plant = top.string("plant", "kinematic", choices=PLANTS)
    duration = top.number("duration", positive=True)
    control_dt = top.number("control_dt", 0.01, positive=True)
    if control_dt > duration:
        raise top.error("control_dt", f"must not exceed duration ({duration})")
    if control_dt < MIN_CONTROL_DT:
        raise top.error("control_dt", f"must be at least {MIN_CONTROL_DT} s (one physics step), got {control_dt}")
    settle_time = top.number("settle_time", 0.0, nonnegative=True)
    if settle_time >= duration:
        raise top.error("settle_time", f"must be shorter than duration ({duration}): the goal could never count "
                        "as reached")
    start_q = top.vector("start_q", None, length=arm.n_chambers)
    if start_q is None:
        start_q = tuple(float(x) for x in arm.q_min)
    else:
        lo, hi = arm.q_min, arm.q_max
        bad = [i for i, x in enumerate(start_q) if not lo[i] - 1e-12 <= x <= hi[i] + 1e-12]
        if bad:
            i = bad[0]
            raise top.error("start_q", f"entry {i} = {start_q[i]} is outside [{lo[i]}, {hi[i]}] of arm {arm.name}")
    start_base = top.vector("start_base", (0.0, 0.0), length=2)
    if start_base != (0.0, 0.0) and not arm.planar:
        raise top.error("start_base", "only a planar base can start away from the origin")
    if max(abs(x) for x in start_base) > arm.base_range:
        raise top.error("start_base", f"{list(start_base)} is outside the base's travel of "
                        f"±{arm.base_range} m on x and y")
    goal_t = top.table("goal", required=True)
    goal = goal_t.vector("position", length=3)
    tolerance = goal_t.number("tolerance", 0.005, positive=True)
    goal_t.done()
    obstacles = []
    for t in top.tables("obstacle"):
        shape = t.string("shape", choices=SHAPES)
        position = t.vector("position", length=3)
        size = t.vector("size", length=SIZE_LEN[shape])
        if any(not s > 0 for s in size):
            raise t.error("size", f"half-sizes must be positive, got {list(size)}")
        euler = t.vector("euler", (0.0, 0.0, 0.0), length=3)
        motion = motion_from_table(t.table("motion")) if t.has("motion") else None
        t.done()
        obstacles.append(Obstacle(shape=shape, position=position, size=size, euler=euler, motion=motion))
    rand_t = top.table("randomize")
    rand_goal = rand_t.vector("goal", (0.0, 0.0, 0.0), length=3, nonnegative=True)
    rand_obs = rand_t.vector("obstacle_position", (0.0, 0.0, 0.0), length=3, nonnegative=True)
    rand_t.done()
    sense_t = top.table("sensing")
    sense_t.used.update(sense_t.data)
    sensing_noise = sensing_noise_from_table(sense_t)
    sensing = _checked(Sensing, {k: v for k, v in sense_t.data.items() if k not in SENSING_KEYS}
                       | dataclasses.asdict(sensing_noise), sense_t, sense_t.prefix)
    controller = _controller_overrides(top.table("controller"), sensing)
    top.done()
    _check_reach(arm, goal, rand_goal, tolerance, goal_t)
    return TaskSpec(name=name, arm=arm, arm_ref=str(arm_ref if arm_path.parent == resources.models_dir()
                                                    else arm_path.resolve()),
                plant=plant, duration=duration, control_dt=control_dt, start_q=tuple(start_q),
                start_base=tuple(start_base), goal=tuple(goal), tolerance=tolerance, obstacles=tuple(obstacles),
                randomize_goal=rand_goal, randomize_obstacle_position=rand_obs, controller=controller,
                settle_time=settle_time, sensing=sensing, sensing_noise=sensing_noise, source=source)


def load_task(name_or_path: str | pathlib.Path) -> TaskSpec:
    """A shipped task by name (``plane``, ...) or any task TOML by path.

    Raises:
        MjsoftError: unknown name, unreadable file, or any invalid key (file, key and reason).
    """
    if isinstance(name_or_path, TaskSpec):
        return name_or_path
    path = resources.find(name_or_path, resources.tasks_dir(), "task")
    return task_from_dict(read_toml(path), source=str(path), base_dir=path.parent)


def available_tasks() -> list[str]:
    """Names of the tasks in tasks/."""
    return resources.available(resources.tasks_dir())
