"""The magnetic-field-inspired (MFI) navigation policy (Ataka et al., Secs. III-IV). numpy only.

Tip: Eq. (18) (boundary following (8)-(9), avoidance (10)-(11), geometric heading control
(14)-(16), speed control (17), PD (13) near the goal). Body: Eq. (20) on the active point closest
to a sensed obstacle. Both go through the limit-aware task priority of Eqs. (22)-(25).

    policy = MFIPolicy(arm, dt=0.01, sensing=task.sensing, params=None)   # params: MFIParams or a dict
    policy.reset()
    action = policy(observation)                    # or a dm_control TimeStep
"""

from __future__ import annotations

from mjsoft.navigation import fields
from mjsoft.navigation.params import MFIParams
from mjsoft.navigation.policy import ReactivePolicy


class MFIPolicy(ReactivePolicy):
    """MFI navigation: the observation -> commanded chamber lengths (base first for a planar base)."""

    params_type = MFIParams

    def tip_field(self, p, v, p_g, r_o):
        return fields.mfi_tip_field(p, v, p_g, r_o, self.params)

    def body_field(self, p_a, v_b, r_o, p, p_g):
        return fields.mfi_body_field(p_a, v_b, r_o, p, p_g, self.params)
