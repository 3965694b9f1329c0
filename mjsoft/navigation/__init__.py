"""Reactive navigation of soft continuum arms: the magnetic-field-inspired policy of Ataka et al.
and its artificial-potential-field baseline. numpy only (runs next to the hardware).

Modules: :mod:`.fields` (tip and body vector fields, Eqs. (7)-(20)), :mod:`.so3` (the rotations of
Eqs. (14)-(15)), :mod:`.redundancy` (task priority (22)-(25), actuator limits, the body guard) on
the kernels of :mod:`._small_linalg`, :mod:`.params` (parameters and the sensing settings),
:mod:`.policy` (the shared control loop), :mod:`.mfi` and :mod:`.apf` (the two policies).
Documentation: docs/navigation.md.
"""

from mjsoft.navigation.apf import APFPolicy
from mjsoft.navigation.mfi import MFIPolicy
from mjsoft.navigation.params import APFParams, MFIParams, Sensing

__all__ = ["APFParams", "APFPolicy", "MFIParams", "MFIPolicy", "Sensing"]
