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
MARGIN = 1.1             # distance beyond the tightest fit, so nothing touches the image edge
TEXT_BANDS = 0.82        # the part of the image height kept clear of the caption (top) and legend (bottom)
OBSTACLE_REACH = 0.5     # an obstacle counts up to this many arm-bound extents round its centre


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


def scene_points(model: mujoco.MjModel, qpos_rows, tip, goal, mocap_rows=None) -> np.ndarray:
    """Points the framing must contain, (P, 3): the arm's geoms at the given qpos rows (first and last
    state), the logged tip path, the base, the goal, and each obstacle's box clipped to a region round its
    centre (a wall much wider than the arm's reach would otherwise shrink the arm to a few pixels); moving
    obstacles at ``mocap_rows`` (their logged positions, one row per qpos row) too."""
    data = mujoco.MjData(model)
    arm = [g for g in range(model.ngeom) if model.geom_bodyid[g] != 0]
    obstacles = [g for g in range(model.ngeom) if (model.geom(g).name or "").startswith(names.obstacle(""))]
    pts = [np.zeros((1, 3)), np.asarray(tip, float).reshape(-1, 3)]
    moving = [g for g in obstacles if model.body_mocapid[model.geom_bodyid[g]] >= 0] if mocap_rows is not None else []
    moved = []
    for k, q in enumerate(qpos_rows):
        data.qpos[:] = q
        if moving:
            data.mocap_pos[:] = mocap_rows[k]
        mujoco.mj_kinematics(model, data)
        pts.append(data.geom_xpos[[g for g in arm if g not in obstacles]])
        moved += [_geom_boxes(model, data, [g]) for g in moving]
    if np.all(np.isfinite(goal)):
        pts.append(np.asarray(goal, float)[None])
    arm_pts = np.concatenate(pts)
    arm_pts = arm_pts[np.all(np.isfinite(arm_pts), axis=1)]
    extent = OBSTACLE_REACH * max(float(np.max(np.ptp(arm_pts, axis=0))), 1e-2)
    boxes = [_geom_boxes(model, data, [g]) for g in obstacles] + moved
    obs = [np.clip(b, b.mean(axis=0) - extent, b.mean(axis=0) + extent) for b in boxes]
    return np.concatenate([arm_pts, *obs])


def framed_camera(points, view: str, aspect: float, fovy: float) -> mujoco.MjvCamera:
    """A free camera looking along ``view`` (a key of VIEWS) whose image (``aspect`` = width/height,
    vertical field of view ``fovy`` degrees) holds every one of ``points`` (P, 3), roughly centred."""
    azimuth, elevation = VIEWS[view]
    forward, up, right = _axes(azimuth, elevation)
    pts = np.asarray(points, float)
    tan_v = np.tan(np.radians(fovy) / 2)
    tan_h = tan_v * aspect
    tan_v *= TEXT_BANDS
    def fit(centre) -> float:
        # A point at depth d + q·forward is in the image when |q·right| <= depth·tan_h, |q·up| <= depth·tan_v.
        q = pts - centre
        return max(float(np.max(np.maximum(np.abs(q @ right) / tan_h, np.abs(q @ up) / tan_v) - q @ forward)),
                   1e-3)

    centre = (pts.min(axis=0) + pts.max(axis=0)) / 2
    for _ in range(3):  # move the look-at point so that the image bounds sit symmetrically
        q = pts - centre
        distance = fit(centre)
        depth = distance + q @ forward
        x, y = (q @ right) / depth, (q @ up) / depth
        centre = centre + distance * (right * (x.max() + x.min()) / 2 + up * (y.max() + y.min()) / 2)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = centre
    cam.distance = MARGIN * fit(centre)
    cam.azimuth, cam.elevation = azimuth, elevation
    return cam
