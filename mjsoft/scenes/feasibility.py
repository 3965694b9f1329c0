"""Feasibility of a scene: distances from the arm's backbone to obstacles, and a contact-free goal configuration.

The check (docs/benchmark.md): the start configuration and a configuration with its tip on the goal
each keep :data:`GAP` between the arm's surface and every obstacle over the whole episode. The arm is
backbone points sampled densely on the modal kinematics (Eq. 21) with the arm's outer radius; the
signed distance to a convex obstacle is 1-Lipschitz along the backbone, so a sample clearance of
radius + GAP + half the sample spacing bounds the whole arm's. numpy only.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mjsoft import kinematics, resources
from mjsoft.arm import load_arm
from mjsoft.config import Table
from mjsoft.motion import motion_from_table
from mjsoft.scene import rotation

GAP = 0.005                # m, the smallest surface-to-arm gap a feasible configuration keeps
POINTS_PER_SEGMENT = 20    # backbone samples per segment in the distance check
MOTION_DT = 0.1            # s, times at which a moving obstacle is checked


def euler_of(R: np.ndarray) -> list[float]:
    """Inverse of :func:`rotation` (b in [-π/2, π/2])."""
    return [math.atan2(-R[1, 2], R[2, 2]), math.asin(float(np.clip(R[0, 2], -1, 1))), math.atan2(-R[0, 1], R[0, 0])]


def frame(z_axis, roll: float = 0.0) -> np.ndarray:
    """A rotation whose third column is ``z_axis``, turned by ``roll`` about it."""
    z = np.asarray(z_axis, float) / np.linalg.norm(z_axis)
    x = np.cross((0.0, 0.0, 1.0) if abs(z[2]) < 0.9 else (1.0, 0.0, 0.0), z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    x, y = math.cos(roll) * x + math.sin(roll) * y, -math.sin(roll) * x + math.cos(roll) * y
    return np.column_stack([x, y, z])


def distance(obstacle: dict, points: np.ndarray) -> np.ndarray:
    """Signed distances (K,) from points (K, 3) to one obstacle dict (shape, position, size, euler), m."""
    size = obstacle["size"]
    local = (np.asarray(points, float) - obstacle["position"]) @ rotation(obstacle.get("euler", (0, 0, 0)))
    shape = obstacle["shape"]
    if shape == "sphere":
        return np.linalg.norm(local, axis=1) - size[0]
    if shape == "capsule":
        axial = local.copy()
        axial[:, 2] -= np.clip(local[:, 2], -size[1], size[1])
        return np.linalg.norm(axial, axis=1) - size[0]
    if shape == "cylinder":
        q = np.stack([np.hypot(local[:, 0], local[:, 1]) - size[0], np.abs(local[:, 2]) - size[1]], axis=1)
    else:
        q = np.abs(local) - np.asarray(size)
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def body_points(arm, q, base_xy=None, per_segment: int = POINTS_PER_SEGMENT) -> np.ndarray:
    """Backbone points (K, 3), m, base to tip, ``per_segment`` intervals on each section (Eq. 21)."""
    pts = [(1, 0.0)] + [(i, k / per_segment) for i in range(1, arm.n_segments + 1) for k in range(1, per_segment + 1)]
    return kinematics.points_and_jacobians(arm, np.asarray(q, float), pts, base_xy)[0]


def _positions(obstacle: dict, times: np.ndarray) -> np.ndarray:
    """The obstacle's positions (T, 3) at ``times``; one row for a static obstacle."""
    m = obstacle.get("motion")
    if m is None:
        return np.asarray([obstacle["position"]], float)
    return motion_from_table(Table(m, None, "motion")).position(obstacle["position"], times)


def clearance(arm, obstacles, q, base_xy=None, duration: float = 0.0) -> float:
    """Smallest distance from the arm's backbone samples to the obstacles over the episode, m,
    less the arm's outer radius and half the sample spacing (so it bounds the surface gap from below)."""
    pts = body_points(arm, q, base_xy)
    spacing = max(s.length + s.l_max for s in arm.segments) / POINTS_PER_SEGMENT
    radius = max(s.outer_radius for s in arm.segments)
    times = np.arange(0.0, duration + 1e-9, MOTION_DT)
    best = math.inf
    for ob in obstacles:
        shift = _positions(ob, times) - np.asarray(ob["position"], float)         # (T, 3)
        moved = (pts[None, :, :] - shift[:, None, :]).reshape(-1, 3)          # the arm seen from the obstacle
        best = min(best, float(distance(ob, moved).min()))
    return best - radius - 0.5 * spacing


def solve_ik(arm, goal, q0, base0=None, *, tol: float = 1e-4, iters: int = 300, max_step: float = 0.01):
    """Damped least squares on the modal kinematics inside the actuator box.

    A chamber on a limit that the step would push further out is taken out of that step (its
    Jacobian column zeroed) rather than clipped, so the others take up the motion; steps are at most
    ``max_step`` (m, in q). Returns (q (3N,), base_xy (2,) or None) with the tip within ``tol`` of
    ``goal``, or None.
    """
    planar = base0 is not None
    x = np.concatenate([base0, q0]) if planar else np.array(q0, float)
    lo, hi = arm.action_bounds if planar else (arm.q_min, arm.q_max)
    off = 2 if planar else 0
    for _ in range(iters):
        tip, J = kinematics.points_and_jacobians(arm, x[off:], [(arm.n_segments, 1.0)], x[:2] if planar else None)
        tip, J = tip[0], J[0]
        err = np.asarray(goal) - tip
        if np.linalg.norm(err) < tol:
            return x[off:].copy(), (x[:2].copy() if planar else None)
        free = np.ones(len(x), dtype=bool)
        for _ in range(3):
            Jf = J * free
            step = Jf.T @ np.linalg.solve(Jf @ Jf.T + 1e-6 * np.eye(3), err)
            stuck = free & (((x <= lo + 1e-12) & (step < 0)) | ((x >= hi - 1e-12) & (step > 0)))
            if not stuck.any():
                break
            free &= ~stuck
        norm = np.linalg.norm(step)
        x = np.clip(x + step * min(1.0, max_step / max(norm, 1e-300)), lo, hi)
    return None


@dataclasses.dataclass(frozen=True)
class Witness:
    """A contact-free configuration at the goal, and the gaps (m) it and the start keep."""

    q: tuple[float, ...]
    base: tuple[float, float] | None
    goal_gap: float
    start_gap: float


def check_feasible(data: dict, hint: Witness | None = None, *, tries: int = 12) -> Witness | None:
    """A witness that ``data`` (a task dict) is feasible, or None.

    Feasible: the start configuration and some configuration with its tip on the goal both clear
    every obstacle by :data:`GAP` over the whole episode (:func:`clearance`). Tries ``hint`` first,
    then IK from the mid-range configuration and ``tries - 1`` deterministic random starts.
    """
    arm = load_arm(resources.find(data["arm"], resources.models_dir(), "arm")).with_base(data.get("base", "fixed"))
    obstacles = data.get("obstacle", [])
    duration = float(data["duration"])
    base0 = tuple(data.get("start_base", (0.0, 0.0))) if arm.planar else None
    q_start = np.asarray(data.get("start_q", arm.q_min), float)
    start_gap = clearance(arm, obstacles, q_start, base0, duration)
    if start_gap < GAP:
        return None
    goal = np.asarray(data["goal"]["position"], float)
    starts = [] if hint is None else [(np.asarray(hint.q), hint.base)]
    rng = np.random.default_rng(0)
    starts += [(arm.l_mid, base0)] + [(rng.uniform(arm.q_min, arm.q_max), base0) for _ in range(tries - 1)]
    for q0, b0 in starts:
        sol = solve_ik(arm, goal, q0, None if b0 is None else np.asarray(b0, float))
        if sol is None:
            continue
        gap = clearance(arm, obstacles, *sol, duration)
        if gap >= GAP:
            return Witness(tuple(map(float, sol[0])), None if sol[1] is None else tuple(map(float, sol[1])),
                           gap, start_gap)
    return None


