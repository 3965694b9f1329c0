"""A pure-kinematic closed loop for the navigation policies: the paper's own simulation (Sec. V-A).

The plant follows the command exactly (the modal kinematics at the commanded q gives every
measured position); box obstacles are sensed analytically (closest point, cut off at r_l2).
numpy only: it runs the policies without MuJoCo, for tests and quick parameter studies.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mjsoft import kinematics


@dataclasses.dataclass(frozen=True)
class Box:
    """An oriented box: centre (3,), rotation whose columns are the box axes (3, 3), half sizes (3,), m."""

    center: tuple
    half: tuple
    rotation: tuple = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

    def closest(self, x: np.ndarray) -> np.ndarray:
        """Closest points of the box to the points x (K, 3) (the point itself when inside)."""
        R = np.asarray(self.rotation, float)
        c = np.asarray(self.center, float)
        local = (x - c) @ R
        return c + np.clip(local, -np.asarray(self.half), np.asarray(self.half)) @ R.T


def plate(center, normal, size_u: float, size_v: float, thickness: float = 0.004, up=(0.0, 0.0, 1.0)) -> Box:
    """A thin rectangular plate: centre, unit normal, full sizes along two in-plane axes, m.

    The first in-plane axis is ``up`` made orthogonal to the normal (or x when they are parallel).
    """
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    u = np.asarray(up, float) - np.dot(up, n) * n
    if np.linalg.norm(u) < 1e-9:
        u = np.array([1.0, 0.0, 0.0]) - n[0] * n
    u = u / np.linalg.norm(u)
    v = np.cross(n, u)
    R = np.stack([u, v, n], axis=1)
    return Box(tuple(center), (size_u / 2, size_v / 2, thickness / 2), tuple(map(tuple, R)))


def sense(points: np.ndarray, obstacles, cutoff: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest obstacle point to each point (K, 3): (closest (K, 3), valid (K,), distance (K,)).

    ``valid`` is 1.0 where the distance is below ``cutoff`` (the sensor's r_l2), else 0 with zeros.
    """
    best = np.zeros_like(points)
    dist = np.full(len(points), np.inf)
    for ob in obstacles:
        c = ob.closest(points)
        d = np.linalg.norm(c - points, axis=1)
        better = d < dist
        best[better], dist[better] = c[better], d[better]
    valid = (dist < cutoff).astype(float)
    return np.where(valid[:, None] > 0, best, 0.0), valid, dist


def run(policy, goal, obstacles=(), steps: int = 3000, q0=None, base0=None, cutoff: float | None = None,
        goal_tol: float = 0.005, sense_body: bool = True) -> dict:
    """Close the loop for ``steps`` control steps and report.

    Args:
        policy: an MFI/APF policy (its ``arm``, ``dt``, ``points``, ``sensing``).  goal: (3,), m.
        obstacles: sequence of :class:`Box`.  q0: initial chambers (default l_min, the arm's start).
        base0: initial planar-base position (default 0).  cutoff: sensing range (default the policy's r_l2).
        goal_tol: tip error counted as "reached", m.
        sense_body: False blinds the body points (only the tip senses): the whole-body term is off.
    Returns:
        dict with tip (steps+1, 3), error (steps+1,), clearance (steps+1,) (smallest distance of
        tip and active points to any obstacle), reached (bool), first_reached (step or None),
        final_error, min_clearance, q (final command).
    """
    arm = policy.arm
    cutoff = policy.sensing.range if cutoff is None else cutoff
    q = np.array(arm.q_min if q0 is None else q0, float)
    base = np.zeros(2) if base0 is None else np.asarray(base0, float)
    pts = [(arm.n_segments, 1.0)] + list(policy.points)
    goal = np.asarray(goal, float)
    policy.reset()

    def measure(q, base):
        pos = kinematics.points_and_jacobians(arm, q, pts, base if arm.planar else None)[0]
        return pos

    pos = measure(q, base)
    tips, clear = [pos[0]], []
    v = np.zeros(3)
    first = None
    for i in range(steps):
        s, valid, dist = sense(pos, obstacles, cutoff)
        if not sense_body:
            valid[1:], s[1:] = 0.0, 0.0
        clear.append(dist.min() if len(obstacles) else math.inf)
        obs = {"tip_position": pos[0], "tip_velocity": v, "chamber_lengths": q,
               "base_position": base, "goal": goal, "body_points": pos[1:],
               "sensed_points": s, "sensed_valid": valid}
        a = policy(obs)
        if arm.planar:
            base, q = a[:2], a[2:]
        else:
            q = a
        new = measure(q, base)
        v = (new[0] - pos[0]) / policy.dt
        pos = new
        tips.append(pos[0])
        if first is None and np.linalg.norm(pos[0] - goal) < goal_tol:
            first = i + 1
    clear.append(sense(pos, obstacles, cutoff)[2].min() if len(obstacles) else math.inf)
    tips = np.array(tips)
    err = np.linalg.norm(tips - goal, axis=1)
    return {"tip": tips, "error": err, "clearance": np.array(clear), "reached": bool(err[-1] < goal_tol),
            "first_reached": first, "final_error": float(err[-1]), "min_clearance": float(np.min(clear)),
            "q": q}


def scene_a() -> tuple[np.ndarray, list[Box]]:
    """The paper's scene (a) for sim3 (Fig. 3): a plate between the straight start and the goal,
    across the way to it, so that APF's attraction and repulsion cancel on its face.

    Returns (goal (3,), [plate]): goal (0.2, 0, 0.40) m; a 0.2 x 0.2 m plate centred at
    (0.1, 0, 0.44) m, its normal horizontal and 20 degrees off the x axis.
    """
    a = math.radians(20.0)
    return np.array([0.2, 0.0, 0.40]), [plate([0.1, 0.0, 0.44], [math.cos(a), math.sin(a), 0.0], 0.2, 0.2)]


def perturbed_scene_a(random) -> tuple[np.ndarray, list[Box]]:
    """A random variant of :func:`scene_a`: goal +-2 cm, plate centre +-1 cm (uniform), normal
    horizontal at 10-30 degrees either side of x. ``random``: a numpy Generator or a seed."""
    rng = np.random.default_rng(random)
    goal = np.array([0.2, 0.0, 0.40]) + rng.uniform(-0.02, 0.02, 3)
    a = math.radians(rng.uniform(10, 30)) * rng.choice([-1, 1])
    c = np.array([0.1, 0.0, 0.44]) + rng.uniform(-0.01, 0.01, 3)
    return goal, [plate(c, [math.cos(a), math.sin(a), 0.0], 0.2, 0.2)]


def benchmark(policy, steps: int = 2000, scene=None) -> float:
    """Mean wall time of one policy call in a closed loop of ``scene`` (default :func:`scene_a`), s.

    Only the policy call is timed (not the plant or the sensing).
    """
    import time

    goal, obstacles = scene_a() if scene is None else scene
    total = [0.0]
    call = policy.__call__

    class Timed:
        arm, dt, params, points, sensing = policy.arm, policy.dt, policy.params, policy.points, policy.sensing

        def reset(self):
            policy.reset()

        def __call__(self, obs):
            t0 = time.perf_counter()
            a = call(obs)
            total[0] += time.perf_counter() - t0
            return a

    run(Timed(), goal, obstacles, steps=steps)
    return total[0] / steps

