"""Cameras framed on a run's scene: a free camera per named view that looks at the bounds of what matters
(the arm's logged reach, the goal, the obstacles) and stands just far enough back to see all of it.

The models' own cameras (:func:`mjsoft.model._cameras`) sit at fixed multiples of the arm length, which
shows a scene of nearby obstacles tiny from above and cuts a wide plate off obliquely; these are set from
the record at render time instead, so a video frames the scene that was actually run.
"""

from __future__ import annotations

import mujoco
import numpy as np

from mjsoft import names

# view name -> (azimuth, elevation), degrees, MuJoCo's free-camera convention: forward =
# (cos el cos az, cos el sin az, sin el). The same directions as the models' cameras, tilted down a little
# (the floor recedes: a depth cue) except "top", which looks straight down with +y up the image.
VIEWS = {"front": (90.0, -12.0), "side": (180.0, -12.0), "top": (90.0, -90.0), "oblique": (135.0, -30.0)}
MARGIN = 1.08            # distance beyond the tightest fit, so nothing touches the image edge
OBSTACLE_REACH = 0.5     # obstacles count up to this many arm-bound extents beyond the arm's bounds


def _axes(azimuth: float, elevation: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(forward, up, right) unit vectors of a free camera."""
    a, e = np.radians(azimuth), np.radians(elevation)
    forward = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    up = np.array([-np.sin(e) * np.cos(a), -np.sin(e) * np.sin(a), np.cos(e)])
    return forward, up, np.cross(forward, up)


def _geom_boxes(model: mujoco.MjModel, data: mujoco.MjData, ids) -> np.ndarray:
    """The eight world corners of each geom's bounding box, (8·len(ids), 3)."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    out = []
    for g in ids:
        centre, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        rot = data.geom_xmat[g].reshape(3, 3)
        out.append(data.geom_xpos[g] + (centre + signs * half) @ rot.T)
    return np.concatenate(out) if out else np.zeros((0, 3))


def scene_points(model: mujoco.MjModel, qpos_rows, tip, goal) -> np.ndarray:
    """Points the framing must contain, (P, 3): the arm's geoms at the given qpos rows (first and last
    state), the logged tip path, the base, the goal, and the obstacles clipped to a region around the arm
    (a wall much wider than the arm's reach would otherwise shrink the arm to a few pixels)."""
    data = mujoco.MjData(model)
    arm = [g for g in range(model.ngeom) if model.geom_bodyid[g] != 0]
    obstacles = [g for g in range(model.ngeom) if (model.geom(g).name or "").startswith(names.obstacle(""))]
    pts = [np.zeros((1, 3)), np.asarray(tip, float).reshape(-1, 3)]
    for q in qpos_rows:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        pts.append(data.geom_xpos[[g for g in arm if g not in obstacles]])
    if np.all(np.isfinite(goal)):
        pts.append(np.asarray(goal, float)[None])
    arm_pts = np.concatenate(pts)
    arm_pts = arm_pts[np.all(np.isfinite(arm_pts), axis=1)]
    lo, hi = arm_pts.min(axis=0), arm_pts.max(axis=0)
    pad = OBSTACLE_REACH * float(np.max(hi - lo))
    obs = np.clip(_geom_boxes(model, data, obstacles), lo - pad, hi + pad)
    return np.concatenate([arm_pts, obs])


def framed_camera(points, view: str, aspect: float, fovy: float) -> mujoco.MjvCamera:
    """A free camera looking along ``view`` (a key of VIEWS) whose image (``aspect`` = width/height,
    vertical field of view ``fovy`` degrees) holds every point of ``points`` (the corners of their box)."""
    azimuth, elevation = VIEWS[view]
    forward, up, right = _axes(azimuth, elevation)
    pts = np.asarray(points, float)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = (lo + hi) / 2
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    q = corners - centre
    tan_v = np.tan(np.radians(fovy) / 2)
    tan_h = tan_v * aspect
    # A corner at depth (d + q·forward) is in the image when |q·right| <= depth·tan_h and |q·up| <= depth·tan_v.
    need = np.maximum(np.abs(q @ right) / tan_h, np.abs(q @ up) / tan_v) - q @ forward
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = centre
    cam.distance = MARGIN * max(float(need.max()), 1e-3)
    cam.azimuth, cam.elevation = azimuth, elevation
    return cam
