"""Reactive navigation of soft continuum arms: the magnetic-field-inspired policy of Ataka et al.
and its artificial-potential-field baseline. numpy only (runs next to the hardware).

Modules: :mod:`.fields` (tip and body vector fields, Eqs. (7)-(20)), :mod:`.redundancy` (task
priority (22)-(25), damped pseudo-inverses, actuator limits), :mod:`.params` (parameters),
:mod:`.policy` (the shared control loop), :mod:`.mfi` and :mod:`.apf` (the two policies).
Documentation: docs/navigation.md.
"""

from mjsoft.navigation.apf import APFPolicy
from mjsoft.navigation.mfi import MFIPolicy
from mjsoft.navigation.params import APFParams, MFIParams

__all__ = ["APFParams", "APFPolicy", "MFIParams", "MFIPolicy"]
