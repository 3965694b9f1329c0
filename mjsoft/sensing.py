"""Reactive sensing: the closest obstacle point to the tip and to each active point, within a cutoff.

This is all the navigation policy ever learns about obstacles (paper Sec. V: the manipulator only
detects an obstacle closer than r_l2). Distances come from ``mujoco.mj_geomDistance`` between a
tiny, non-colliding probe sphere (geom ``probe``, moved to each query point) and every obstacle
geom: exact for box, sphere, capsule and cylinder, about 1 µs a pair, and it needs only the geoms'
world poses — no extra kinematics pass per query.

``margin`` inflates every obstacle by a fixed distance (the closest point of the inflated convex
obstacle is the true one moved ``margin`` toward the query point). The backbone points sit an arm
radius inside the surface, and three active points per segment are centimetres apart, so the
policy needs a buffer (../shared/design/mfi_notes.md, item 15).
"""

from __future__ import annotations

import mujoco
import numpy as np


class ClosestPointSensor:
    """Closest obstacle points to a list of query points, reported only inside ``cutoff``.

    Args:
        model: the compiled MjModel; must hold a geom named ``probe`` and the obstacle geoms.
        obstacle_ids: geom ids of the obstacles.
        cutoff: sensing range r_l2, m (measured from the inflated surface).
        margin: obstacle inflation, m.
    """

    def __init__(self, model: mujoco.MjModel, obstacle_ids, cutoff: float, margin: float = 0.0):
        self.probe = model.geom("probe").id
        self.probe_radius = float(model.geom_size[self.probe, 0])
        self.obstacles = [int(i) for i in obstacle_ids]
        self.cutoff = float(cutoff)
        self.margin = float(margin)
        self._fromto = np.zeros(6)

    def sense(self, data: mujoco.MjData, points: np.ndarray):
        """Closest points for query points (K, 3) -> (closest (K, 3), valid (K,), distance (K,)).

        ``distance`` is the distance to the inflated surface (negative inside), ``inf`` where no
        obstacle lies within the cutoff; rows of ``closest`` that are not valid are zero.
        """
        points = np.asarray(points, dtype=float)
        K = len(points)
        closest = np.zeros((K, 3))
        dist = np.full(K, np.inf)
        if not self.obstacles:
            return closest, np.zeros(K), dist
        m, d = data.model, data
        xpos = d.geom_xpos[self.probe]
        saved = xpos.copy()
        reach = self.cutoff + self.margin + self.probe_radius
        fromto = self._fromto
        for k in range(K):
            xpos[:] = points[k]
            best = np.inf
            for g in self.obstacles:
                r = mujoco.mj_geomDistance(m, d, self.probe, g, reach, fromto)
                if r < best and r < reach:
                    best = r
                    closest[k] = fromto[3:]
            if np.isfinite(best):
                dist[k] = best + self.probe_radius - self.margin
        xpos[:] = saved
        valid = dist < self.cutoff
        if self.margin:
            # The closest point of the inflated obstacle: margin closer, along the surface normal.
            v = points - closest
            n = np.linalg.norm(v, axis=1, keepdims=True)
            ok = valid & (n[:, 0] > 1e-12)
            closest[ok] += self.margin * v[ok] / n[ok]
        closest[~valid] = 0.0
        return closest, valid.astype(float), np.where(valid, dist, np.inf)
