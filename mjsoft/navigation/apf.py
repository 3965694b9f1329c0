"""The artificial-potential-field (APF) baseline policy, as the paper compares against it
(Ataka et al., ICRA 2016, "Real-time planner for multi-segment continuum manipulator in dynamic
environments"). numpy only.

Tip: attraction -K_att (p - p_g) - K_damp p_dot plus a Khatib repulsion
eta (1/rho - 1/rho0) / rho^2 away from the sensed point inside rho0; active point: the same
repulsion with damping. Both go through the same limit-aware task priority as the MFI policy
(Eqs. (22)-(25)), with the same sensing (closest points inside r_l2 only).
"""

from __future__ import annotations

from mjsoft.navigation import fields
from mjsoft.navigation.params import APFParams
from mjsoft.navigation.policy import ReactivePolicy


class APFPolicy(ReactivePolicy):
    """APF navigation with the interface of :class:`~mjsoft.navigation.mfi.MFIPolicy`."""

    params_type = APFParams

    def tip_field(self, p, v, p_g, r_o):
        return fields.apf_tip_field(p, v, p_g, r_o, self.params)

    def body_field(self, p_a, v_b, r_o, p, p_g):
        return fields.apf_body_field(p_a, v_b, r_o, p, p_g, self.params)
