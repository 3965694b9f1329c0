"""Procedural benchmark scenes: task files drawn from (family, seed), each one checked feasible.

Families (docs/benchmark.md): ``plate`` (one plate across the way, tilted 5–40°), ``shelves`` (that plate
and one or two shelves where the bending body sweeps), ``clutter`` (4–12 spheres, capsules and boxes
around the straight path), ``trap`` (a U channel, a dead-end corridor, a cup or a closed-end tube of 3–5
boxes, its mouth toward the start), ``moving`` (1–3 obstacles crossing the path or coming head-on at
0.25–1× the tip's speed), ``noisy`` (clutter seen with 2 mm noise and 50 ms latency), ``moving_slow``
(``moving`` with every obstacle at 0.25–0.5× the tip's speed: the speeds the target is set at); a folder of
task files is a family too (:func:`family_from_folder`).

Feasibility (:mod:`mjsoft.scenes.feasibility`): the goal is the tip of a witness configuration drawn
inside the actuator box (mid-range chambers), and every obstacle is kept only if the straight start
configuration and the witness clear it by GAP over the whole episode; the finished dict is checked
again by :func:`check_feasible` (the witness first, then IK from several starts). A draw that fails
is redrawn; a family that finds none in :data:`MAX_TRIES` raises, so no infeasible draw is emitted.
numpy only.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

import numpy as np
import tomli_w

from mjsoft import kinematics, resources
from mjsoft.arm import load_arm
from mjsoft.config import read_toml
from mjsoft.errors import MjsoftError
from mjsoft.navigation.params import MFIParams
from mjsoft.scenes.feasibility import GAP, Witness, body_points, check_feasible, clearance, euler_of, frame, rotation
from mjsoft.tasks import plain

FAMILIES = ("plate", "shelves", "clutter", "trap", "moving", "noisy", "moving_slow")
ARM = "sim3"
DURATION = 60.0            # s
TIP_SPEED = MFIParams.v_d  # m/s, MFI's default desired tip speed: the moving obstacles' speeds are fractions of it
MAX_TRIES = 200            # draws (goal + obstacles) before a family gives up
THIN = 0.002               # m, half-thickness of plates and trap walls
TRAP_KINDS = ("u", "corridor", "cup", "tube")


# --- the families -----------------------------------------------------------------------------------
def _box(centre, R, half) -> dict:
    return {"shape": "box", "position": [float(x) for x in centre], "size": [float(h) for h in half],
            "euler": euler_of(R)}


def _plate(rng, s0, d, L, e1, e2) -> list[dict]:
    """One plate on the straight path, its normal ``tilt`` (5–40°) off the start–goal line."""
    tilt, psi = math.radians(rng.uniform(5, 40)), rng.uniform(0, 2 * math.pi)
    n = math.cos(tilt) * d + math.sin(tilt) * (math.cos(psi) * e1 + math.sin(psi) * e2)
    centre = s0 + rng.uniform(0.4, 0.6) * L * d
    return [_box(centre, frame(n, rng.uniform(0, math.pi)), (*rng.uniform(0.06, 0.11, 2), THIN))]


def _shelves(rng, s0, d, L, e1, e2) -> list[dict]:
    """The plate, and 1–2 near-horizontal shelves between the base and the goal's height."""
    out = _plate(rng, s0, d, L, e1, e2)
    goal = s0 + L * d
    h = np.array([goal[0], goal[1], 0.0])
    h = h / np.linalg.norm(h) if np.linalg.norm(h) > 1e-6 else e1
    for _ in range(rng.integers(1, 3)):
        half = rng.uniform(0.05, 0.10, 2)
        height = rng.uniform(0.12, max(goal[2] - 0.06, 0.13))
        centre = (rng.uniform(0.04, 0.08) + half[0]) * h + np.array([0.0, 0.0, height])
        level = np.column_stack([h, np.cross((0.0, 0.0, 1.0), h), (0.0, 0.0, 1.0)])
        R = rotation((*rng.uniform(-0.17, 0.17, 2), 0.0)) @ level      # up to ~10 degrees off horizontal
        out.append(_box(centre, R, (half[0], half[1], THIN)))
    return out


def _convex(rng, centre) -> dict:
    shape = ("sphere", "capsule", "box")[rng.integers(3)]
    size = {"sphere": lambda: [rng.uniform(0.012, 0.03)],
            "capsule": lambda: [rng.uniform(0.008, 0.02), rng.uniform(0.015, 0.04)],
            "box": lambda: list(rng.uniform(0.008, 0.03, 3))}[shape]()
    return {"shape": shape, "position": [float(x) for x in centre], "size": [float(s) for s in size],
            "euler": [float(a) for a in rng.uniform(-math.pi, math.pi, 3) * (shape != "sphere")]}


def _around_path(rng, s0, d, L, e1, e2, u=(0.15, 0.9), rho=0.06) -> np.ndarray:
    psi, r = rng.uniform(0, 2 * math.pi), rng.uniform(0, rho)
    return s0 + rng.uniform(*u) * L * d + r * (math.cos(psi) * e1 + math.sin(psi) * e2)


def _clutter(rng, s0, d, L, e1, e2):
    """4–12 convex obstacles, one at a time (a generator: the caller keeps those that clear)."""
    for _ in range(rng.integers(4, 13)):
        yield lambda: _convex(rng, _around_path(rng, s0, d, L, e1, e2))


def _trap(rng, s0, d, L, e1, e2) -> list[dict]:
    """3–5 boxes round the path: a back wall across it (the goal behind) and side walls toward the start."""
    kind = TRAP_KINDS[rng.integers(len(TRAP_KINDS))]
    w = rng.uniform(0.025, 0.035) if kind == "tube" else rng.uniform(0.03, 0.06)       # inner half-width
    depth = rng.uniform(0.08, 0.12) if kind == "tube" else rng.uniform(0.05, 0.10)
    height = w if kind in ("cup", "tube") else rng.uniform(0.04, 0.08)                 # half-extent along b2
    back = s0 + rng.uniform(0.55, 0.75) * L * d
    if np.dot(back - s0, d) - depth < 0.05:
        return []
    R = frame(d, rng.uniform(0, 2 * math.pi))
    b1, b2 = R[:, 0], R[:, 1]
    mid = back - 0.5 * depth * d
    walls = [_box(back + THIN * d, R, (w + 2 * THIN, height + 2 * THIN, THIN))]
    for s in (1, -1):
        walls.append(_box(mid + s * (w + THIN) * b1, np.column_stack([d, b2, b1]), (depth / 2, height, THIN)))
    sides = {"u": (), "corridor": (-1,), "cup": (1, -1), "tube": (1, -1)}[kind]
    for s in sides:
        walls.append(_box(mid + s * (height + THIN) * b2, np.column_stack([d, b1, b2]), (depth / 2, w, THIN)))
    return walls


def _moving(rng, s0, d, L, e1, e2, speeds=(0.25, 1.0)):
    """1–3 obstacles: crossing the path (linear) where a straight tip would meet them, or head-on
    (waypoints down the path toward the start, held where they stop), each at ``speeds`` × the tip's."""
    for _ in range(rng.integers(1, 4)):
        def one():
            ob = _convex(rng, s0)
            speed = rng.uniform(*speeds) * TIP_SPEED
            u = rng.uniform(0.3, 0.8)
            meet = s0 + u * L * d
            if rng.random() < 0.5:
                psi = rng.uniform(0, 2 * math.pi)
                v = speed * (math.cos(psi) * e1 + math.sin(psi) * e2)
                ob["position"] = [float(x) for x in meet - v * (u * L / TIP_SPEED)]
                ob["motion"] = {"kind": "linear", "velocity": [float(x) for x in v]}
            else:
                u1 = rng.uniform(0.6, 0.85)
                u2 = rng.uniform(0.2, 0.35)
                p1, p2 = s0 + u1 * L * d, s0 + u2 * L * d
                ob["position"] = [float(x) for x in p1]
                t2 = (u1 - u2) * L / speed
                path = [[0.0, *map(float, p1)], [float(t2), *map(float, p2)]]
                ob["motion"] = {"kind": "waypoints", "waypoints": path}
            return ob
        yield one


_BUILDERS = {"plate": _plate, "shelves": _shelves, "clutter": _clutter, "trap": _trap, "moving": _moving,
             "noisy": _clutter,
             "moving_slow": lambda rng, s0, d, L, e1, e2: _moving(rng, s0, d, L, e1, e2, speeds=(0.25, 0.5))}
_MIN_COUNT = {"clutter": 4, "noisy": 4}
_THIN_WALLS = ("plate", "shelves", "trap")    # denser active points: a plate's edge must not pass between two


def _goal(rng, arm):
    """A goal 0.15–0.30 m from the start tip, above 0.2 m: the tip of a mid-range witness configuration."""
    s0 = body_points(arm, arm.q_min, (0.0, 0.0) if arm.planar else None)[-1]
    while True:
        q = arm.q_min + rng.uniform(0.05, 0.6, arm.n_chambers) * (arm.q_max - arm.q_min)
        base = rng.uniform(-0.15, 0.15, 2) if arm.planar else None
        g = kinematics.point_transform(arm, q, base_xy=base)[:3, 3]
        if 0.15 <= np.linalg.norm(g - s0) <= 0.30 and g[2] >= 0.2:
            return s0, g, Witness(tuple(q), None if base is None else tuple(base), 0.0, 0.0)


def draw(family, seed: int, *, base: str = "fixed", with_witness: bool = False):
    """One feasible task dict (the tasks.py schema) of ``family`` (a name of FAMILIES or a :class:`Folder`).

    Deterministic per (family, seed, base). ``with_witness``: return (dict, :class:`Witness`), the
    contact-free goal configuration that proves it feasible. Raises MjsoftError for an unknown family
    or base, or a family that finds no feasible draw in MAX_TRIES.
    """
    if isinstance(family, Folder):
        data = family.draw(seed)
        return (data, check_feasible(data)) if with_witness else data
    if family not in FAMILIES:
        raise MjsoftError(f"must be one of {', '.join(FAMILIES)} or a folder of task files; got {family!r}",
                          key="family")
    if base not in ("fixed", "planar"):
        raise MjsoftError(f"must be fixed or planar; got {base!r}", key="base")
    arm = load_arm(resources.find(ARM, resources.models_dir(), "arm")).with_base(base)
    rng = np.random.default_rng([int(seed), FAMILIES.index(family), base == "planar"])
    for _ in range(MAX_TRIES):
        s0, goal, witness = _goal(rng, arm)
        L = float(np.linalg.norm(goal - s0))
        d = (goal - s0) / L
        R = frame(d)
        obstacles = _place(arm, _BUILDERS[family](rng, s0, d, L, R[:, 0], R[:, 1]), witness)
        if len(obstacles) < _MIN_COUNT.get(family, 1):
            continue
        data = _task_dict(family, seed, base, goal, obstacles)
        found = check_feasible(data, witness)
        if found is not None:
            return (data, found) if with_witness else data
    raise MjsoftError(f"no feasible draw in {MAX_TRIES} tries for seed {seed}", key=f"family {family}")


def _place(arm, built, witness: Witness) -> list[dict]:
    """Obstacles that clear the start and the witness: a list is kept whole or not at all; from a
    generator each obstacle gets up to 30 draws and those that never clear are left out."""
    start = (arm.q_min, (0.0, 0.0) if arm.planar else None)

    def clear(obs):
        return all(clearance(arm, obs, q, b, DURATION) >= GAP for q, b in (start, (witness.q, witness.base)))

    if isinstance(built, list):
        return built if built and clear(built) else []
    out = []
    for make in built:
        for _ in range(30):
            ob = make()
            if clear([ob]):
                out.append(ob)
                break
    return out


def _rounded(x):
    """Floats to 10 µm / 10 µrad: short files, and the check runs on what is written."""
    if isinstance(x, dict):
        return {k: _rounded(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_rounded(v) for v in x]
    return round(float(x), 5) if isinstance(x, (float, np.floating)) else x


def _task_dict(family, seed, base, goal, obstacles) -> dict:
    data = {"name": f"{family}-{base}-{seed}", "arm": ARM, "base": base, "plant": "kinematic",
            "duration": DURATION, "control_dt": 0.01, "goal": {"position": [float(x) for x in goal],
                                                               "tolerance": 0.005},
            "obstacle": obstacles}
    if family == "noisy":
        data["sensing"] = {"noise": 0.002, "latency": 0.05}
    if family in _THIN_WALLS:
        data.setdefault("sensing", {})["active_points_per_segment"] = 5
    return _rounded(data)


# --- folders and files ------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Folder:
    """A folder of the user's task files as a family: seed i is file i mod n (sorted by name)."""

    path: pathlib.Path
    files: tuple[pathlib.Path, ...]

    @property
    def name(self) -> str:
        return self.path.name

    def draw(self, seed: int) -> dict:
        """The parsed file (arm paths made absolute); MjsoftError if it is not feasible."""
        file = self.files[int(seed) % len(self.files)]
        data = read_toml(file)
        arm = data.get("arm")
        if isinstance(arm, str) and resources.is_path(arm):
            data["arm"] = str((file.parent / arm).resolve())
        from mjsoft.tasks import task_from_dict  # validates every key before the geometry is trusted

        task_from_dict(data, source=str(file), base_dir=file.parent)
        if check_feasible(data) is None:
            raise MjsoftError("no contact-free configuration found at the goal (IK from several starts), or the "
                              f"start configuration is within {1000 * GAP:.0f} mm of an obstacle",
                              file=str(file), key="goal.position")
        return data


def family_from_folder(path) -> Folder:
    """The ``*.toml`` files of a folder as a family. MjsoftError if it is not a folder or holds none."""
    p = pathlib.Path(path)
    if not p.is_dir():
        raise MjsoftError("not a folder of task files", file=str(p))
    files = tuple(sorted(p.glob("*.toml")))
    if not files:
        raise MjsoftError("holds no .toml task files", file=str(p))
    return Folder(p, files)


def to_toml(data: dict, comment: str = "") -> str:
    """A task dict (with ``[obstacle.motion]`` sub-tables) as TOML text that parses back to it."""
    return "".join(f"# {c}\n" for c in comment.splitlines()) + tomli_w.dumps(plain(data))


def write(family, seed: int, path, *, base: str = "fixed") -> pathlib.Path:
    """Draw and write one task file; returns its path (a folder gets ``<name>.toml`` inside it)."""
    data, w = draw(family, seed, base=base, with_witness=True)
    path = pathlib.Path(path)
    if path.is_dir():
        path = path / f"{data['name']}.toml"
    name = family.name if isinstance(family, Folder) else family
    q = ", ".join(f"{x:.5f}" for x in w.q)
    at = "" if w.base is None else f", base at [{w.base[0]:.5f}, {w.base[1]:.5f}]"
    path.write_text(to_toml(data, f"mjsoft.scenes: family {name}, seed {seed}, {base} base\n"
                                  f"feasible: the tip reaches the goal at q = [{q}]{at}, clearing every obstacle "
                                  f"by {1000 * w.goal_gap:.1f} mm (the start by {1000 * w.start_gap:.1f} mm)"))
    return path


def motion_summary(data: dict) -> dict:
    """What a runner reports a moving draw by: the fastest obstacle's speed over the tip's (MFI's v_d)
    and whether any comes head-on (a waypoint path down the start-goal line)."""
    ratios, head_on = [0.0], False
    for ob in data.get("obstacle", []):
        m = ob.get("motion")
        if m is None:
            continue
        if m["kind"] == "linear":
            ratios.append(float(np.linalg.norm(m["velocity"])) / TIP_SPEED)
        elif m["kind"] == "waypoints":
            w = np.asarray(m["waypoints"], float)
            speeds = np.linalg.norm(np.diff(w[:, 1:], axis=0), axis=1) / np.diff(w[:, 0])
            ratios.append(float(speeds.max()) / TIP_SPEED)
            head_on = True
    return {"speed_ratio": max(ratios), "head_on": head_on}
