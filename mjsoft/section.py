"""The cross-section of a segment: the tube less its chamber holes, shared by the MuJoCo rod's stiffness and
mass, the pressure map and the Cosserat reference. Pure numbers."""

from __future__ import annotations

import dataclasses
import math


def cowper_shear_coefficient(outer: float, inner: float, nu: float) -> float:
    """Timoshenko shear coefficient of a hollow circular tube (Cowper, J. Appl. Mech. 33:335, 1966, Table 1)."""
    m2 = (inner / outer) ** 2
    return 6 * (1 + nu) * (1 + m2) ** 2 / ((7 + 6 * nu) * (1 + m2) ** 2 + (20 + 12 * nu) * m2)


@dataclasses.dataclass(frozen=True)
class Section:
    """The voided section of a segment."""

    area: float                # A, m^2
    second_moment: float       # I about any diameter, m^4 (the holes' three-fold pattern keeps it isotropic)
    shear_coefficient: float   # Cowper's κ of the annulus


def voided_section(seg, n_holes: int, poisson_ratio: float) -> Section:
    """The annulus (D, d) of :class:`mjsoft.arm.Segment` ``seg`` less ``n_holes`` chamber holes (diameter d_c)
    on radius r: A = π/4 (D² − d²) − n A_c, I = π/64 (D⁴ − d⁴) − n (π d_c⁴/64 + A_c r²/2) (parallel axes,
    averaged over the three-fold pattern)."""
    a_c = seg.chamber_area
    hole = math.pi / 64 * seg.chamber_diameter**4 + a_c * seg.actuator_radius**2 / 2
    return Section(seg.wall_area - n_holes * a_c, seg.second_moment - n_holes * hole,
                   cowper_shear_coefficient(seg.outer_diameter, seg.inner_diameter, poisson_ratio))
