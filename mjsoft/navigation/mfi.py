"""The magnetic-field-inspired (MFI) navigation policy (Ataka et al., Secs. III-IV). numpy only.

Tip: Eq. (18) (boundary following (8)-(9), avoidance (10)-(11), geometric heading control
(14)-(16), speed control (17), PD (13) near the goal). Body: Eq. (20) on the active point closest
to a sensed obstacle. Both go through the limit-aware task priority of Eqs. (22)-(25).

    policy = MFIPolicy(arm, dt=0.01, sensing=task.sensing, params=None)   # params: MFIParams or a dict
    policy.reset()
    action = policy(observation)                    # or a dm_control TimeStep
"""

from __future__ import annotations

import math

from mjsoft.navigation import fields
from mjsoft.navigation.params import MFIParams
from mjsoft.navigation.policy import ReactivePolicy


class MFIPolicy(ReactivePolicy):
    """MFI navigation: the observation -> commanded chamber lengths (base first for a planar base)."""

    params_type = MFIParams

    def reset(self) -> None:
        super().reset()
        self._d_blocked = None         # follow rule: the closest the tip came to the goal while blocked
        self._t = 0.0                  # s since reset (the stuck gate's and the cap's clock)
        self._d_ref = math.inf         # stuck gate: the goal distance of the last progress ...
        self._t_ref = 0.0              # ... and when it was made
        self._t_follow = 0.0           # when following began

    def tip_field(self, p, v, p_g, r_o):
        prm = self.params
        heading = 1.0
        if prm.follow_rule:
            heading = self._follow(p, p_g, r_o)
        F, terms = fields.mfi_tip_field(p, v, p_g, r_o, prm, heading)
        terms["following"] = heading < 1.0
        return F, terms

    def _follow(self, p, p_g, r_o) -> float:
        """The follow rule's heading scale (docs/navigation.md, "Concave traps"): (14)-(16) turn p_dot
        toward the goal at K_omega rad/s per rad wherever the tip is, so in a cup whose closed end faces
        the goal they turn it back into the closed end after every reflection. While an obstacle blocks
        the way the heading is weakened and the tip follows the boundary with (8)-(11). The stuck gate
        (follow_stuck) lets it start only after the tip has stopped gaining on the goal, outside the PD
        region of (18) (there the tip is arriving, not trapped); the cap
        (follow_max) ends it after a while."""
        prm = self.params
        t = self._t = self._t + self.dt
        r_g = (p_g[0] - p[0], p_g[1] - p[1], p_g[2] - p[2])
        d_g = math.sqrt(r_g[0] * r_g[0] + r_g[1] * r_g[1] + r_g[2] * r_g[2])
        if d_g < self._d_ref - prm.follow_exit:
            self._d_ref, self._t_ref = d_g, t
        stuck = prm.follow_stuck <= 0.0 or (t - self._t_ref >= prm.follow_stuck and d_g >= prm.r_gl)
        r = math.inf if r_o is None else math.sqrt(float(r_o @ r_o))
        d = self._d_blocked
        blocks = False
        if r < prm.r_l:
            ahead = r_o[0] * r_g[0] + r_o[1] * r_g[1] + r_o[2] * r_g[2]      # r (r_g . n)
            # blocking: the obstacle lies toward the goal and (follow_between) the goal lies beyond it
            blocks = ahead > r * r if prm.follow_between else ahead > 0.0
        if blocks and (d is not None or stuck):
            if d is None:
                self._t_follow = t
            self._d_blocked = d_g if d is None else min(d, d_g)
        elif d is not None and (r >= prm.r_b or d_g < d - prm.follow_exit):
            self._d_blocked = None
        if self._d_blocked is not None and prm.follow_max > 0.0 and t - self._t_follow >= prm.follow_max:
            self._d_blocked = None                     # the cap: the heading returns, the stuck clock restarts
            self._d_ref, self._t_ref = d_g, t
        return prm.follow_heading if self._d_blocked is not None else 1.0

    def body_field(self, p_a, v_b, r_o, p, p_g):
        return fields.mfi_body_field(p_a, v_b, r_o, p, p_g, self.params)
