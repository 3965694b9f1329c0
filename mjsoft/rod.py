"""Geometry of the pseudo-rigid-body rod against the modal kinematics. numpy only.

The PRB rod (:mod:`mjsoft.model`) cuts segment i into N rigid links joined by a ball joint and an axial
slide. This module maps chamber length changes q (m, (3N,)) to the rod's joint values, to the lengths of
its chamber tendons (polylines through the disc sites) and back, and gives the rest shapes of the PRB
correction of the pressure plant. Everything here is a pure function of the arm's parameters.
"""

from __future__ import annotations

import math

import numpy as np

_SQRT3 = math.sqrt(3.0)


def curvature(l1, l2, l3, r, n=1):
    """Curvature coordinates (u, v) of a section (rad) from its chamber length changes, shared by n links.

    Eq. (3) of the paper: u = (l2 + l3 − 2 l1)/(3 r), v = (l3 − l2)/(√3 r); divided by n, the bend of one
    of n equal links. Floats or arrays alike.
    """
    return (l2 + l3 - 2.0 * l1) / (3.0 * r * n), (l3 - l2) / (_SQRT3 * r * n)


def segment_curvatures(arm, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-segment curvature coordinates (u, v) (rad) and arc length s (m) of q (3N,), each (N,)."""
    ql = np.asarray(q, dtype=float).reshape(arm.n_segments, 3)
    u, v = curvature(ql[:, 0], ql[:, 1], ql[:, 2], arm.r)
    return u, v, arm.L0 + ql.mean(axis=1)


def _sinc(x):
    """sin(x)/x, exact at 0."""
    return np.sinc(np.asarray(x) / np.pi)


def tendon_targets(arm, q, n_links: int) -> np.ndarray:
    """Polyline length of each chamber tendon when segment i is the modal arc of q, m, (3N,).

    A perfect arc of chamber length L0 + l measures (L0 + l)·sinc(φ/2N) through N + 1 discs (chords of
    the arc; φ the segment's bending angle).
    """
    return np.array(tendon_target_list(arm, np.asarray(q, dtype=float).tolist(), n_links))


def tendon_target_list(arm, ql: list, n_links: int) -> list:
    """:func:`tendon_targets` of q given as a list of 3N floats, as a list (the length plant's every step:
    plain floats, no numpy call on three-element arrays)."""
    out = []
    two_n = 2 * n_links
    for i, (L0, r) in enumerate(zip(*arm.kinematic_constants)):
        l1, l2, l3 = ql[3 * i], ql[3 * i + 1], ql[3 * i + 2]
        # Eq. (3) (as :func:`curvature`), then sinc(φ/2N) = sin(x)/x (its series near 0), written out.
        x = math.hypot((l2 + l3 - 2.0 * l1) / (3.0 * r), (l3 - l2) / (_SQRT3 * r)) / two_n
        c = math.sin(x) / x if abs(x) > 1e-8 else 1.0 - x * x / 6.0
        out += ((L0 + l1) * c, (L0 + l2) * c, (L0 + l3) * c)
    return out


def lengths_from_tendons(arm, lengths, n_links: int) -> np.ndarray:
    """Inverse of :func:`tendon_targets`: chamber length changes (3N,) from measured tendon lengths."""
    out = []
    two_n = 2 * n_links
    tl = np.asarray(lengths, dtype=float).tolist()
    for i, (L0, r) in enumerate(zip(*arm.kinematic_constants)):
        t1, t2, t3 = tl[3 * i], tl[3 * i + 1], tl[3 * i + 2]
        # = phi·sinc(phi/2N) (Eq. (3) on the tendon lengths); a few fixed-point steps solve for phi
        phi_p = math.hypot((t2 + t3 - 2.0 * t1) / (3.0 * r), (t3 - t2) / (_SQRT3 * r))
        phi = phi_p
        for _ in range(6):
            x = phi / two_n
            nxt = phi_p / (math.sin(x) / x if abs(x) > 1e-8 else 1.0 - x * x / 6.0)
            if nxt == phi:      # a fixed point: the remaining steps would return it unchanged
                break
            phi = nxt
        x = phi / two_n
        c = math.sin(x) / x if abs(x) > 1e-8 else 1.0 - x * x / 6.0
        out += (t1 / c - L0, t2 / c - L0, t3 / c - L0)
    return np.array(out)


def slide_first(link: int) -> bool:
    """Whether link ``link`` (0-based over the whole chain) has its slide before its ball joint.

    A slide extension e lengthens the side of its ball joint it comes first on, which puts the ball e/2 off the
    middle of the disc spacing and turns the chord off the arc by about (β/2)·e/(ds + e). Alternating the
    order link by link makes those turns cancel in pairs, so the chain's bias is second order in ds for
    stretched slides, and none for unstretched ones (the ball sits mid-way between the discs).
    """
    return link % 2 == 0


class Geometry:
    """Per-segment constants of the kinematic map, computed once (arrays (n_segments,))."""

    def __init__(self, arm, n_links: int):
        self.n = n_links
        self.r = arm.r
        self.L0 = arm.L0
        self.half = self.L0 / (2 * n_links)


def joint_configuration(arm, q, n_links: int, geometry: Geometry | None = None):
    """PRB joint values that lay the rod's discs on the modal arcs of q.

    Every ball joint of segment i turns by the arc's zero-twist rotation over ds,
    exp(hat((−v, u, 0)/N)); the slide makes the disc spacing the arc's chord (s/N)·sinc(β/2), β = φ/N.
    Returns (quat (n_segments, 4) as w, x, y, z; e (n_segments,), m).
    """
    g = Geometry(arm, n_links) if geometry is None else geometry
    ql = np.asarray(q, dtype=float).reshape(-1, 3)
    un, vn = curvature(ql[:, 0], ql[:, 1], ql[:, 2], g.r, g.n)
    s = g.L0 + ql.mean(axis=1)
    beta = np.hypot(un, vn)
    sh = np.sinc(beta / (2 * np.pi))            # sinc(β/2)
    h = 0.5 * sh                                # sin(β/2)/β
    quat = np.empty((len(un), 4))
    quat[:, 0] = np.cos(beta / 2)
    quat[:, 1] = -vn * h
    quat[:, 2] = un * h
    quat[:, 3] = 0.0
    # Disc k -> k+1 is (0, 0, ds/2 + e) + R (0, 0, ds/2), or (0, 0, ds/2) + R (0, 0, ds/2 + e) with the ball
    # first: the same length either way. Pick e so that it is the arc's chord.
    chord = s / g.n * sh
    bs = g.half * np.sin(beta)
    a = -g.half * np.cos(beta) + np.sqrt(np.maximum(chord * chord - bs * bs, 0.0))
    return quat, a - g.half


def prb_rest_shape(quat, e, two_h, thinning: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Rest shapes of the joints that make the discrete rod's statics those of the continuous tube.

    Two O(β²) effects of rigid links with a joint between two discs, β the joint's bend: the chamber
    tendons' moment about the joint is F·d·cos(β/2) instead of F·d, and the disc-to-disc distance is
    the chord (2h + e)·cos(β/2) while the tube's backbone between the discs is an arc of the same
    length. So the ball's spring reference becomes w·(1 − cos(β/2)) (k·β = F·d at rest) and the slide's
    reference (2h + e)·(1 − cos(β/2)/sinc(β/2)) (the arc through the discs keeps the tube's length).
    Without them the pressure plant of sim3 misses beam theory by 3.7 % of the arm length (p95) at 5 links.

    Large strain: an incompressible wall stretched by λ = 1 + σ (σ the slide's elastic strain) thins
    laterally by λ^(−1/2), so the chamber's push p·A/λ acts at r/√λ while the section's E·I falls as λ^(−2)
    per current length: per rest length the segment bends λ^(3/2) times more than the linear rod
    (:func:`mjsoft.arm.Material.thinning_exponent`). The ball's reference takes that gain g = λ^thinning too:
    k (β − β_ref) = F·d·cos(β/2) with β = g·F·d/k gives β_ref = β (1 − cos(β/2)/g).

    Args:
        quat: current ball joint quaternions (w, x, y, z), (M, 4).  e: current slides, m, (M,).
        two_h: link length between the two joints of each of them, m, (M,).
        thinning: the exponent of the bend gain λ^thinning (1.5: incompressible wall; 0: linear rod).
    Returns:
        (reference quaternions (M, 4), reference slides (M,), m).
    """
    vec = quat[:, 1:]
    sin_half = np.linalg.norm(vec, axis=1)
    half = np.arctan2(sin_half, quat[:, 0])
    cos_half = np.cos(half)
    ref_e = (two_h + e) * (1.0 - cos_half / _sinc(half))
    gain = np.maximum(1.0 + (e - ref_e) / two_h, 0.1) ** thinning if thinning else 1.0
    ref_half = half * (1.0 - cos_half / gain)    # same axis, angle β(1 − cos(β/2)/g)
    scale = np.where(sin_half > 1e-12, np.sin(ref_half) / np.maximum(sin_half, 1e-300), 0.0)
    ref = np.empty_like(quat)
    ref[:, 0] = np.cos(ref_half)
    ref[:, 1:] = vec * scale[:, None]
    return ref, ref_e


def hermite_plan(points, n_segments: int, n_links: int):
    """Where backbone points [(section, xi), ...] (1-based sections, xi in [0, 1]) lie between the discs.

    Returns (segment index (K,), 0-based; first disc k (K,), the point between discs k and k + 1; the
    Hermite weights (h00, h10, h01, h11) of each point, (K, 4)).
    """
    seg, ks, h = [], [], []
    for section, xi in points:
        section, xi = int(section), float(xi)
        if not 1 <= section <= n_segments or not 0.0 <= xi <= 1.0:
            raise ValueError(f"point ({section}, {xi}) is not (section in 1..{n_segments}, xi in [0, 1])")
        x = xi * n_links
        k = min(int(x), n_links - 1)
        t = x - k
        seg.append(section - 1)
        ks.append(k)
        h.append((2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t, -2 * t**3 + 3 * t**2, t**3 - t**2))
    return np.array(seg, dtype=int), np.array(ks, dtype=int), np.array(h, dtype=float).reshape(-1, 4)


def hermite(p0, t0, p1, t1, h) -> np.ndarray:
    """Points of the cubic Hermite curves from p0 (unit tangent t0) to p1 (t1), tangents scaled by the
    chord; weights h from :func:`hermite_plan`. All (K, 3) but h (K, 4); m."""
    c = np.sqrt(((p1 - p0) ** 2).sum(axis=1))[:, None]
    return h[:, 0:1] * p0 + h[:, 1:2] * c * t0 + h[:, 2:3] * p1 + h[:, 3:4] * c * t1


class HermiteSites:
    """:func:`hermite` of backbone points straight from the disc sites' world poses, for the points of one
    :func:`hermite_plan` (the read-out of every control step).

    The same arithmetic as :func:`hermite` on the same values (bit for bit), laid out for few numpy calls:
    the two discs of every point gathered as one (2, K, 3) block each for the centres and the tangents,
    every product between arrays of one shape (no broadcasting).

    Args:
        first, second: site ids of the discs before and after each point (K,).  h: the weights (K, 4).
    """

    def __init__(self, first, second, h):
        first, second = np.asarray(first, dtype=int), np.asarray(second, dtype=int)
        self._n = k = len(first)
        self._sites = np.stack([first, second])                         # (2, K): p0 | p1
        col = np.array([2, 5, 8])                                         # a disc's z axis: xmat's third column
        self._z = 9 * self._sites[:, :, None] + col                       # (2, K, 3): t0 | t1 in the flat xmat
        self._rows = np.broadcast_to(np.repeat(np.arange(k), 3).reshape(k, 3), (2, k, 3)).copy()
        h = np.asarray(h, dtype=float)
        wide = [np.repeat(h[:, i:i + 1], 3, axis=1) for i in range(4)]
        self._hp, self._ht = np.stack([wide[0], wide[2]]), np.stack([wide[1], wide[3]])   # (h00 | h01), (h10 | h11)

    def __len__(self) -> int:
        return self._n

    def __call__(self, site_xpos, site_xmat) -> np.ndarray:
        """The points (K, 3), m, from ``site_xpos`` (nsite, 3) and ``site_xmat`` (nsite, 9)."""
        p = site_xpos.take(self._sites, 0)                  # (2, K, 3)
        t = site_xmat.reshape(-1).take(self._z)             # (2, K, 3)
        d = p[1] - p[0]
        d *= d
        c = d[:, 0] + d[:, 1]                               # the order of numpy's sum over the last axis
        c += d[:, 2]
        w = self._ht * np.sqrt(c).take(self._rows)          # h10·c | h11·c, the chord c
        w *= t
        p *= self._hp                                       # h00·p0 | h01·p1
        out = p[0] + w[0]
        out += p[1]
        out += w[1]
        return out
