"""Filter of noisy, late and missing sensed points (not in the paper; docs/navigation.md "Sensing filter").

The task declares what its sensor gets wrong ([sensing] noise, latency, dropout). With all three 0 the
policy never builds a filter, so noise-free episodes are untouched. Otherwise, per sensed point (the
tip's and each active point's closest obstacle point, world frame):

* a dropped point is held at its last estimate for up to ``hold`` steps, then counts as not sensed;
* a valid point within ``gate`` of the estimate is low-passed, s <- s + alpha (z - s); a point farther
  away (another obstacle, or the closest point jumped) restarts the estimate there;
* where the estimate lies closer to its query point than ``r_trust`` (2 noise norms), its direction is
  noise: the sensor reports a point inside an inflated obstacle a hair from the query point, so the
  noise alone would set the guard's normal. There the point keeps the last direction seen beyond
  r_trust, at the distance less one noise norm (conservative);
* ``margin`` is what the guard adds to its clearance: 3 standard deviations of the filtered noise
  along the normal plus the distance an active point moves in one latency at v_body_max.
numpy only.
"""

from __future__ import annotations

import math

import numpy as np

ALPHA = 0.3          # low-pass weight: the filtered noise std is sqrt(alpha / (2 - alpha)) = 0.42 of the raw
HOLD = 5             # steps a dropped point is held


class SenseFilter:
    """Per-point estimates of the sensed points for one episode (``reset`` at each)."""

    def __init__(self, sensing, v_body_max: float):
        self.alpha = ALPHA
        self.hold = HOLD
        sigma = sensing.noise * math.sqrt(ALPHA / (2.0 - ALPHA))
        self.gate = 4.0 * math.sqrt(3.0) * sensing.noise + 0.005           # m
        self.margin = 3.0 * sigma + sensing.latency * v_body_max           # m
        self.r_trust = 2.0 * math.sqrt(3.0) * sensing.noise                 # m
        self.reset()

    def reset(self) -> None:
        self._est = None
        self._age = None
        self._normal = None

    def __call__(self, points: np.ndarray, valid: np.ndarray, query: np.ndarray):
        """(K, 3) sensed points, (K,) bool valid flags and the (K, 3) query points (tip, body points)
        -> the filtered (points, valid)."""
        if self._est is None:
            self._est = np.array(points, float)
            self._age = np.where(valid, 0, self.hold + 1)
            self._normal = np.full((len(points), 3), np.nan)
            return self._trusted(query), valid.copy()
        jump = np.linalg.norm(points - self._est, axis=1)
        smooth = valid & (self._age <= self.hold) & (jump < self.gate)
        restart = valid & ~smooth
        self._est[smooth] += self.alpha * (points[smooth] - self._est[smooth])
        self._est[restart] = points[restart]
        self._age = np.where(valid, 0, self._age + 1)
        return self._trusted(query), self._age <= self.hold

    def _trusted(self, query):
        out = self._est.copy()
        if not self.r_trust > 0.0:
            return out
        d = out - query
        r = np.linalg.norm(d, axis=1)
        far = r > self.r_trust
        self._normal[far] = d[far] / r[far, None]
        near = ~far & np.isfinite(self._normal[:, 0])
        rep = np.maximum(r[near] - 0.5 * self.r_trust, 1e-6)
        out[near] = query[near] + rep[:, None] * self._normal[near]
        return out
