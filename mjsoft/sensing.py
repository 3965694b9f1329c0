"""Geometry queries against the obstacles: the reactive sensor, the arm's clearance and its contacts.

Reactive sensing: the closest obstacle point to the tip and to each active point, within a cutoff.

This is all the navigation policy ever learns about obstacles (paper Sec. V: the manipulator only
detects an obstacle closer than r_l2). Distances come from ``mujoco.mj_geomDistance`` between a
tiny, non-colliding probe sphere (geom ``probe``, moved to each query point) and every obstacle
geom: exact for box, sphere, capsule and cylinder, about 1 µs a pair, and it needs only the geoms'
world poses — no extra kinematics pass per query.

``margin`` inflates every obstacle by a fixed distance (the closest point of the inflated convex
obstacle is the true one moved ``margin`` toward the query point). The backbone points sit an arm
radius inside the surface, and three active points per segment are centimetres apart, so the
policy needs a buffer.

:class:`ArmObstacles` measures the arm itself against the obstacles (episode metrics): the smallest
link-to-obstacle distance and the number of link-obstacle contacts.
"""

from __future__ import annotations

import math

import numpy as np

from mjsoft import names
from mjsoft._mujoco import mujoco

INSIDE_DISTANCE = 1e-6   # m, where an obstacle is reported to a query point inside its inflated surface
DISTMAX = 1.0            # m, search radius of mj_geomDistance in ArmObstacles.min_clearance()
_min = np.minimum.reduce


def _rows(ids: np.ndarray):
    """Consecutive ids as a slice (reads through it are views, not gathers), else the ids."""
    return slice(int(ids[0]), int(ids[-1]) + 1) if len(ids) and (np.diff(ids) == 1).all() else ids


class BoxBounds:
    """Distances from points to the bounding boxes ``geom_aabb`` of some geoms, each in its geom's frame.

    The distance to a geom's bounding box is a lower bound of the distance to the geom, exact for a
    box; 0 inside the box. Needs the geoms' world poses (mj_kinematics).
    """

    def __init__(self, model: mujoco.MjModel, geoms):
        self.geoms = np.asarray(geoms, dtype=int).reshape(-1)
        g = self.geoms
        self._rows = _rows(g)
        aabb = model.geom_aabb[g]
        self.centre = aabb[:, None, :3].copy()               # (G, 1, 3)
        self.half = aabb[:, None, 3:].copy()

    def squared(self, data: mujoco.MjData, points: np.ndarray) -> np.ndarray:
        """(K, 3) world points -> (G, K) squared distances, m²."""
        rows = self._rows
        local = (points - data.geom_xpos[rows][:, None, :]) @ data.geom_xmat[rows].reshape(-1, 3, 3)
        local -= self.centre                                   # (G, K, 3), geom frame
        np.abs(local, out=local)
        local -= self.half
        np.maximum(local, 0.0, out=local)
        local *= local
        return local.sum(axis=2)

    def __call__(self, data: mujoco.MjData, points: np.ndarray) -> np.ndarray:
        """(K, 3) world points -> (K, G) distances, m."""
        return np.sqrt(self.squared(data, points)).T


class ClosestPointSensor:
    """Closest obstacle points to a list of query points, reported only inside ``cutoff``.

    Args:
        model: the compiled MjModel; must hold a geom named ``probe`` and the obstacle geoms.
        obstacle_ids: geom ids of the obstacles.
        cutoff: sensing range r_l2, m (measured from the inflated surface).
        margin: obstacle inflation, m.
    """

    def __init__(self, model: mujoco.MjModel, obstacle_ids, cutoff: float, margin: float = 0.0):
        self.probe = model.geom(names.PROBE).id
        self.probe_radius = float(model.geom_size[self.probe, 0])
        self.obstacles = [int(i) for i in obstacle_ids]
        self.cutoff = float(cutoff)
        self.margin = float(margin)
        self._fromto = np.zeros(6)
        self._bounds = BoxBounds(model, self.obstacles)

    def sense(self, data: mujoco.MjData, points: np.ndarray, measure=None):
        """Closest points for query points (K, 3) -> (closest (K, 3), valid (K,), distance (K,)).

        ``distance`` is the distance to the inflated surface (negative inside), ``inf`` where no
        obstacle lies within the cutoff; rows of ``closest`` that are not valid are zero.
        ``measure``: what the sensor gets wrong, ``(true points (K, 3), found (K,) bool) -> (points,
        found)`` (:meth:`mjsoft.motion.SensingDelay.measure`), applied to the true surface points before
        the inflation: a noisy sensor measures the surface, the margin is added to what it measured.
        """
        points = np.asarray(points, dtype=float)
        K = len(points)
        if not self.obstacles:
            return np.zeros((K, 3)), np.zeros(K), np.full(K, np.inf)
        m, d = data.model, data
        probe_radius = self.probe_radius
        reach = self.cutoff + self.margin + probe_radius
        # Only pairs that can be within reach go to mj_geomDistance (bounding-box lower bound).
        lim = reach + probe_radius
        ks, js = (self._bounds.squared(d, points) < lim * lim).T.nonzero()   # (point, obstacle), point-major
        if not len(ks):
            return np.zeros((K, 3)), np.zeros(K), np.full(K, np.inf)
        found: dict = {}                                   # point -> (its smallest distance, that closest point)
        xpos = d.geom_xpos[self.probe]
        saved = xpos.copy()
        fromto, obstacles, probe, distance = self._fromto, self.obstacles, self.probe, mujoco.mj_geomDistance
        at = -1
        for k, j in zip(ks.tolist(), js.tolist()):
            if k != at:
                xpos[:] = points[k]
                at = k
            r = distance(m, d, probe, obstacles[j], reach, fromto)
            if r < reach and (k not in found or r < found[k][0]):
                found[k] = (r, fromto[3:].tolist())
        xpos[:] = saved
        if measure is not None:
            found = self._measured(found, points, measure)
        closest, valid, dist = [0.0] * (3 * K), [0.0] * K, [math.inf] * K     # filled as lists, one array each
        margin, cutoff, offset = self.margin, self.cutoff, probe_radius - self.margin
        pl = points.tolist()
        for k, (best, point) in found.items():
            if best + offset >= cutoff:
                continue
            dist[k] = best + offset
            valid[k] = 1.0
            if margin:
                # The closest point of the inflated obstacle: margin closer, along the surface normal.
                # Inside the inflated obstacle (true distance below margin) that point would lie past
                # the query point and flip the direction: the obstacle is then reported a hair
                # (INSIDE_DISTANCE) from the query point, in the true direction.
                px, py, pz = pl[k]
                ox, oy, oz = point[0] - px, point[1] - py, point[2] - pz     # toward the true surface
                n = math.sqrt(ox * ox + oy * oy + oz * oz)
                if n > 1e-12:
                    true = best + probe_radius                               # signed, < 0 inside
                    sign = 1.0 if true >= 0.0 else -1.0                      # inside: the interior is away from it
                    gap = max(true - margin, INSIDE_DISTANCE) * sign / n
                    point = [px + gap * ox, py + gap * oy, pz + gap * oz]
            closest[3 * k:3 * k + 3] = point
        return np.array(closest).reshape(K, 3), np.array(valid), np.array(dist)

    def _measured(self, found: dict, points: np.ndarray, measure) -> dict:
        """``found`` {point: (distance, surface point)} as ``measure`` reports it: the distance from the
        measured surface point, with the true side (inside a true obstacle it stays negative)."""
        K = len(points)
        true, seen = np.zeros((K, 3)), np.zeros(K, dtype=bool)
        for k, (_, point) in found.items():
            true[k], seen[k] = point, True
        true, seen = measure(true, seen)
        out = {}
        for k, (best, point) in found.items():
            if not seen[k]:
                continue
            got = true[k].tolist()
            if got == point:                     # measured exactly (dropouts only): the exact distance
                out[k] = (best, point)
                continue
            sign = 1.0 if best + self.probe_radius >= 0.0 else -1.0
            out[k] = (sign * math.dist(got, points[k]) - self.probe_radius, got)
        return out


class ArmObstacles:
    """Distances and contacts between the arm's link geoms and the obstacle geoms.

    Args:
        model: the compiled MjModel.  links, obstacles: geom ids. Both queries need the geoms' world
            poses (mj_kinematics) of the data they are given.
    """

    def __init__(self, model: mujoco.MjModel, links, obstacles):
        self.links = np.asarray(links, dtype=int).reshape(-1)
        self.obstacles = np.asarray(obstacles, dtype=int).reshape(-1)
        self._link_set, self._obstacle_set = set(self.links.tolist()), set(self.obstacles.tolist())
        self._bounds = BoxBounds(model, self.obstacles)
        self._links, self._obstacles = self.links.tolist(), self.obstacles.tolist()
        self._link_rows = _rows(self.links)
        self._link_rbound = model.geom_rbound[self.links][None, :].copy()      # (1, L)
        self._fromto = np.zeros(6)

    def contacts(self, data: mujoco.MjData) -> int:
        """Number of arm–obstacle contacts in the current configuration (runs mj_collision)."""
        if not len(self.obstacles):
            return 0
        mujoco.mj_collision(data.model, data)
        links, obst = self._link_set, self._obstacle_set
        return int(sum((a in links and b in obst) or (b in links and a in obst)
                       for a, b in zip(data.contact.geom1.tolist(), data.contact.geom2.tolist())))

    def min_clearance(self, data: mujoco.MjData, bound: float = math.inf) -> float:
        """Smallest signed distance between any arm link and any obstacle, m (inf without obstacles).

        ``bound``: only a distance below it is wanted (an episode's smallest so far): where no pair can
        come below it, a lower bound at or above ``bound`` is returned instead, no distance computed."""
        if not len(self.obstacles):
            return math.inf
        # Pairs in the order of a lower bound (link bounding sphere to obstacle bounding box); stop once
        # the bound passes the best distance found: the exact minimum at a few mj_geomDistance calls.
        lower = np.sqrt(self._bounds.squared(data, data.geom_xpos[self._link_rows]))      # (G, L)
        lower -= self._link_rbound
        lower = lower.ravel()
        first = float(_min(lower))
        if first >= bound:
            return first
        order = lower.argsort(kind="stable")
        m, links, obstacles, n_links, fromto = data.model, self._links, self._obstacles, len(self._links), self._fromto
        best = math.inf
        for idx, low in zip(order.tolist(), lower[order].tolist()):
            if low >= best:
                break
            o, g = divmod(idx, n_links)
            r = mujoco.mj_geomDistance(m, data, links[g], obstacles[o], DISTMAX, fromto)
            if r < best:
                best = r
        return best
