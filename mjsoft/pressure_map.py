"""Chamber length change <-> chamber pressure maps. numpy only (the hardware backend uses them).

Two maps, one block (3 channels) per segment:

* ``paper`` -- the paper's linear map p_ij = E·A_w/(A·L0)·l_ij (Sec. IV): each chamber is its own spring of
  the whole wall area (the annulus A_w); it ignores the bending stiffness and the coupling of the three
  chambers of a segment.
* ``calibrated`` -- the mechanics of the MuJoCo rod (:mod:`mjsoft.model`) and the Cosserat reference
  (:mod:`mjsoft.cosserat`). A channel pressure p_j pushes the segment's sections with F_j = p_j·A at radius r
  and angle ψ_j, which stretches the voided section (E·A, :attr:`mjsoft.arm.Arm.sections`) and bends it
  (E·I). Small strain, for a constant-curvature segment:

      l_j = L0·A/E · Σ_k [ 1/A_s + r²/I · cos(ψ_j − ψ_k) ] · p_k       (A: one channel's holes, A_s: the section)

  whose inverse splits into the mean (extension) mode and the differential (bending) mode:

      p_j = a · l̄  +  b / g(λ) · (l_j − l̄),    a = E·A_s/(3·L0·A),  b = 2·E·I/(3·L0·A·r²),  l̄ = mean l

  Large strain (``material.strain_law``): the segment stretches by λ = 1 + l̄/L0, linear in the pressures,
  and an incompressible wall bends g(λ) = λ^(3/2) times more per unit pressure (the hole's push p·A/λ at
  r/√λ against the thinned section; :func:`mjsoft.rod.prb_rest_shape` gives the rod the same law), so the
  bending mode needs g(λ) times less pressure; g = 1 for the ``linear`` law. The inverse is closed-form:
  l̄ = mean(p)/a, l − l̄ = g(λ)/b · (p − mean p).

  The paper's map over-pressurises pure extension by 3 (three chambers share one wall) and bending by
  3·r²·A_w/(2·I). Where 2·I > r²·A_s a corner of the box (one chamber short, the others long) asks for a
  negative pressure; the plant clips it at 0. The map is a formula of the arm's parameters, valid for any arm
  file, not a fit to the shipped ones.

Units: q in m (chamber length changes, shape (3N,)), p in Pa (one pressure per channel, (3N,)).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mjsoft.errors import MjsoftError

MAPS = ("paper", "calibrated")     # the names an arm file's actuation.pressure_map and --pressure-map take


@dataclasses.dataclass(frozen=True)
class PressureMap:
    """``p = K q + offset`` with the bending modes of every segment scaled by 1/g(λ) (module docstring); ``gain``
    is diag(K), the small-strain gain, and ``offset`` the per-channel offset."""

    name: str
    matrix: np.ndarray    # (3N, 3N), Pa/m: the map at small strain
    offset: np.ndarray    # (3N,), Pa
    L0: np.ndarray | None = None     # (N,), m: rest lengths, where the bending modes take the large-strain law
    thinning: float = 0.0            # exponent n of g(λ) = λ^n

    @property
    def gain(self) -> np.ndarray:
        """Per-channel direct gain ∂p_j/∂l_j, Pa/m, (3N,)."""
        return np.diag(self.matrix).copy()

    @property
    def coupling(self) -> np.ndarray:
        """Cross gain ∂p_j/∂l_k (k ≠ j, same segment) per channel, Pa/m, (3N,)."""
        n = self.matrix.shape[0]
        return np.array([self.matrix[j, 3 * (j // 3) + (j + 1) % 3] for j in range(n)])

    def _bend_gain(self, mean_l) -> np.ndarray:
        """g(λ) per channel for the segments' mean length changes (N,)."""
        if not self.thinning:
            return np.ones(3 * len(mean_l))
        return np.repeat(np.maximum(1.0 + mean_l / self.L0, 0.1) ** self.thinning, 3)

    @staticmethod
    def _split(x) -> tuple[np.ndarray, np.ndarray]:
        """(segment means (N,), per-channel means (3N,)) of x (3N,)."""
        m = np.asarray(x, dtype=float).reshape(-1, 3).mean(axis=1)
        return m, np.repeat(m, 3)

    def pressure(self, q) -> np.ndarray:
        """Channel pressures (Pa, (3N,)) for chamber length changes q (m, (3N,)). Not clipped."""
        q = np.asarray(q, dtype=float)
        if self.L0 is None:
            return self.matrix @ q + self.offset
        mean, mean3 = self._split(q)
        # Mean and differential modes are K's eigenspaces: K (l − l̄) only holds the bending part.
        return self.matrix @ mean3 + (self.matrix @ (q - mean3)) / self._bend_gain(mean) + self.offset

    def length(self, p) -> np.ndarray:
        """Chamber length changes (m, (3N,)) that pressures p (Pa, (3N,)) produce: the inverse map."""
        p = np.asarray(p, dtype=float) - self.offset
        if self.L0 is None:
            return np.linalg.solve(self.matrix, p)
        _, pm3 = self._split(p)
        mean3 = np.linalg.solve(self.matrix, pm3)
        return mean3 + np.linalg.solve(self.matrix, p - pm3) * self._bend_gain(mean3[::3])


def paper_map(arm) -> PressureMap:
    """The paper's diagonal map p_ij = E·A_w/(A·L0)·l_ij (Sec. IV), gain ``arm.pressure_gain``."""
    n = arm.n_chambers
    return PressureMap("paper", np.diag(arm.pressure_gain), np.zeros(n))


def segment_compliance(arm) -> np.ndarray:
    """Small-strain compliance ∂l/∂p of every segment at p = 0, m/Pa, shape (N, 3, 3) (module docstring)."""
    E = arm.material.young_modulus
    psi = np.deg2rad([0.0, 120.0, 240.0])
    cos = np.cos(psi[:, None] - psi[None, :])
    out = []
    for seg, sec, A in zip(arm.segments, arm.sections, arm.actuator_area):
        out.append(seg.length * A / E * (1.0 / sec.area + seg.actuator_radius**2 / sec.second_moment * cos))
    return np.array(out)


def calibrated_map(arm) -> PressureMap:
    """The rod's map: the inverse of :func:`segment_compliance` (block-diagonal (3N, 3N)) at small strain, its
    bending modes under the arm's large-strain law (module docstring)."""
    E = arm.material.young_modulus
    n = arm.n_chambers
    K = np.zeros((n, n))
    mean = np.full((3, 3), 1.0 / 3.0)
    for i, (seg, sec, A) in enumerate(zip(arm.segments, arm.sections, arm.actuator_area)):
        a = E * sec.area / (3.0 * seg.length * A)                                       # extension mode
        b = 2.0 * E * sec.second_moment / (3.0 * seg.length * A * seg.actuator_radius**2)  # bending modes
        K[3 * i:3 * i + 3, 3 * i:3 * i + 3] = a * mean + b * (np.eye(3) - mean)
    return PressureMap("calibrated", K, np.zeros(n), arm.L0, arm.material.thinning_exponent)


def box_ceiling(arm, which=None) -> float:
    """The largest pressure (Pa) the map asks anywhere in the actuator box (its corners, segment by segment)."""
    m = get_map(arm, which)
    corners = np.array(np.meshgrid(*[[0, 1]] * 3)).reshape(3, -1).T
    lo, hi = arm.q_min, arm.q_max
    return float(max(m.pressure(lo + c * (hi - lo)).max() for c in np.tile(corners, arm.n_segments)))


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
