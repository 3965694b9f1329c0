"""Filter of noisy, late and missing sensed points (not in the paper; docs/navigation.md "Sensing filter").

The task declares what its sensor gets wrong ([sensing] noise, latency, dropout). With all three 0 the
policy never builds a filter, so noise-free episodes are untouched. Otherwise, per sensed point (the
tip's and each active point's closest obstacle point, world frame):

* a dropped point is held at its last estimate for up to ``hold`` steps, then counts as not sensed;
* a valid point within ``gate`` of the estimate is low-passed, s <- s + alpha (z - s); a point farther
  away (another obstacle, or the closest point jumped) restarts the estimate there;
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
        self.reset()

    def reset(self) -> None:
        self._est = None
        self._age = None

    def __call__(self, points: np.ndarray, valid: np.ndarray):
        """(K, 3) sensed points and (K,) bool valid flags -> the filtered (points, valid)."""
        if self._est is None:
            self._est = np.array(points, float)
            self._age = np.where(valid, 0, self.hold + 1)
            return self._est.copy(), valid.copy()
        jump = np.linalg.norm(points - self._est, axis=1)
        smooth = valid & (self._age <= self.hold) & (jump < self.gate)
        restart = valid & ~smooth
        self._est[smooth] += self.alpha * (points[smooth] - self._est[smooth])
        self._est[restart] = points[restart]
        self._age = np.where(valid, 0, self._age + 1)
        return self._est.copy(), self._age <= self.hold
