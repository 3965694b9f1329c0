"""Chamber length change <-> chamber pressure maps. numpy only (the hardware backend uses them).

Two maps, both linear, ``p = K·q + offset`` with a block-diagonal ``K`` (one 3×3 block per segment):

* ``paper`` -- the paper's map p_ij = E·A_w/(A·L0)·l_ij (Sec. IV): each chamber is its own spring of the
  whole wall area; it ignores the bending stiffness and the coupling of the three chambers of a segment.
* ``calibrated`` -- beam theory of the same tube. A channel pressure p_j pushes the segment's end cap with
  F_j = p_j·A at radius r and angle ψ_j, which stretches the wall (axial stiffness E·A_w) and bends it
  (bending stiffness E·I); for a constant-curvature segment the chamber length changes are

      l_j = L0·A/E · Σ_k [ 1/A_w + r²/I · cos(ψ_j − ψ_k) ] · p_k

  The inverse splits into the mean (extension) mode and the differential (bending) mode:

      p_j = E·A_w/(3·L0·A) · l̄  +  2·E·I/(3·L0·A·r²) · (l_j − l̄),        l̄ = (l_1 + l_2 + l_3)/3

  The paper's map lets each chamber stretch the whole wall alone: it over-pressurises pure extension by
  3 (three chambers share one wall) and bending by 3·r²·A_w/(2·I) (3.2 for the 23/9 mm tube at
  r = 9 mm). Where 2·I > r²·A_w a corner of the box (one chamber short, the others long) asks for a
  negative pressure; the plant clips it at 0. The map is a formula of the arm's parameters, valid for
  any arm file, not a fit to the shipped ones.

Units: q in m (chamber length changes, shape (3N,)), p in Pa (one pressure per channel, (3N,)).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mjsoft.errors import MjsoftError

MAPS = ("paper", "calibrated")     # the names an arm file's actuation.pressure_map and --pressure-map take


@dataclasses.dataclass(frozen=True)
class PressureMap:
    """A linear map ``p = K q + offset``; ``gain`` is diag(K) and ``offset`` the per-channel offset."""

    name: str
    matrix: np.ndarray    # (3N, 3N), Pa/m
    offset: np.ndarray    # (3N,), Pa

    @property
    def gain(self) -> np.ndarray:
        """Per-channel direct gain ∂p_j/∂l_j, Pa/m, (3N,)."""
        return np.diag(self.matrix).copy()

    @property
    def coupling(self) -> np.ndarray:
        """Cross gain ∂p_j/∂l_k (k ≠ j, same segment) per channel, Pa/m, (3N,)."""
        n = self.matrix.shape[0]
        return np.array([self.matrix[j, 3 * (j // 3) + (j + 1) % 3] for j in range(n)])

    def pressure(self, q) -> np.ndarray:
        """Channel pressures (Pa, (3N,)) for chamber length changes q (m, (3N,)). Not clipped."""
        return self.matrix @ np.asarray(q, dtype=float) + self.offset

    def length(self, p) -> np.ndarray:
        """Chamber length changes (m, (3N,)) that pressures p (Pa, (3N,)) produce: the inverse map."""
        return np.linalg.solve(self.matrix, np.asarray(p, dtype=float) - self.offset)


def paper_map(arm) -> PressureMap:
    """The paper's diagonal map p_ij = E·A_w/(A·L0)·l_ij (Sec. IV), gain ``arm.pressure_gain``."""
    n = arm.n_chambers
    return PressureMap("paper", np.diag(arm.pressure_gain), np.zeros(n))


def segment_compliance(arm) -> np.ndarray:
    """Beam-theory compliance ∂l/∂p of every segment, m/Pa, shape (N, 3, 3) (module docstring)."""
    E = arm.material.young_modulus
    psi = np.deg2rad([0.0, 120.0, 240.0])
    cos = np.cos(psi[:, None] - psi[None, :])
    out = []
    for seg, sec, A in zip(arm.segments, arm.sections, arm.actuator_area):
        out.append(seg.length * A / E * (1.0 / sec.area + seg.actuator_radius**2 / sec.second_moment * cos))
    return np.array(out)


def calibrated_map(arm) -> PressureMap:
    """Beam-theory map: the inverse of :func:`segment_compliance`, block-diagonal (3N, 3N)."""
    E = arm.material.young_modulus
    n = arm.n_chambers
    K = np.zeros((n, n))
    mean = np.full((3, 3), 1.0 / 3.0)
    for i, (seg, sec, A) in enumerate(zip(arm.segments, arm.sections, arm.actuator_area)):
        a = E * sec.area / (3.0 * seg.length * A)                                       # extension mode
        b = 2.0 * E * sec.second_moment / (3.0 * seg.length * A * seg.actuator_radius**2)  # bending modes
        K[3 * i:3 * i + 3, 3 * i:3 * i + 3] = a * mean + b * (np.eye(3) - mean)
    return PressureMap("calibrated", K, np.zeros(n))


def get_map(arm, which=None) -> PressureMap:
    """The arm's pressure map: ``which`` is a name of :data:`MAPS`, a map object (any object with
    ``pressure(q)`` and ``length(p)``, returned as it is) or None for the arm's own
    (``arm.actuation.pressure_map``).

    Raises:
        MjsoftError: an unknown name (key ``pressure_map``).
    """
    if which is None:
        which = arm.actuation.pressure_map
    if hasattr(which, "pressure") and hasattr(which, "length"):
        return which
    if which not in _BUILDERS:
        raise MjsoftError(f"must be one of {', '.join(MAPS)}; got {which!r}", key="pressure_map")
    return _BUILDERS[which](arm)


_BUILDERS = {"paper": paper_map, "calibrated": calibrated_map}
