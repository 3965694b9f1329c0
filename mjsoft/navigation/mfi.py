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

    def tip_field(self, p, v, p_g, r_o):
        prm = self.params
        heading = 1.0
        if prm.follow_rule:
            # Follow rule (docs/navigation.md, "Concave traps"): (14)-(16) turn p_dot toward the goal at
            # K_omega rad/s per rad wherever the tip is, so in a cup whose closed end faces the goal they
            # turn it back into the closed end after every reflection. While an obstacle blocks the way
            # the heading is weakened and the tip follows the boundary with (8)-(11).
            r_g = (p_g[0] - p[0], p_g[1] - p[1], p_g[2] - p[2])
            d_g = math.sqrt(r_g[0] * r_g[0] + r_g[1] * r_g[1] + r_g[2] * r_g[2])
            r = math.inf if r_o is None else math.sqrt(float(r_o @ r_o))
            d = self._d_blocked
            if r < prm.r_l and r_o[0] * r_g[0] + r_o[1] * r_g[1] + r_o[2] * r_g[2] > 0.0:
                self._d_blocked = d_g if d is None else min(d, d_g)
            elif d is not None and (r >= prm.r_b or d_g < d - prm.follow_exit):
                self._d_blocked = None
            if self._d_blocked is not None:
                heading = prm.follow_heading
        F, terms = fields.mfi_tip_field(p, v, p_g, r_o, prm, heading)
        terms["following"] = heading < 1.0
        return F, terms

    def body_field(self, p_a, v_b, r_o, p, p_g):
        return fields.mfi_body_field(p_a, v_b, r_o, p, p_g, self.params)
