"""Modal (constant-curvature) kinematics of multi-segment, three-chamber soft arms. numpy only.

Godage et al.'s modal model (the model of the paper's Sec. IV) in its exact, singularity-free form:

* :func:`curvatures` -- chamber length changes to the bend coordinates (u, v) of every section.
* :func:`point_transform` -- the chained transform of Eq. (21) to any backbone point (section, xi).
* :func:`points_and_jacobians` -- positions and analytic Jacobians of a list of points in one pass
  (what the controller needs each step); ``angular=True`` adds orientations and angular Jacobians.
* :func:`point_jacobian_fd` -- the paper's forward difference, kept only as a comparison.
* :func:`active_points` -- the paper's body points.

The arithmetic runs on plain floats: at this size (3x3 blocks, a few sections) CPython arithmetic
beats numpy's per-call overhead by an order of magnitude. The numpy forms (the paper's Taylor
polynomial of the modal model among them) are the test oracles in ``tests/kinematics_reference.py``.

Conventions: chamber j of each section sits at angle (0°, 120°, 240°) on radius r, chamber 1 on
+x; ``q`` is ordered (l_11, l_12, l_13, l_21, ...); sections are 1-based as in the paper; the arm
grows along +z of the base frame; a planar mobile base is ``Trans(x0, y0, 0)`` in front of the chain.
"""

from __future__ import annotations

import math

import numpy as np

_SQRT3 = math.sqrt(3.0)
_SERIES_SWITCH = 0.5
_IDENTITY = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


def _bend(l1, l2, l3, r):
    """(u, v) of one section from its chamber length changes; floats or numpy arrays alike."""
    return (l2 + l3 - 2.0 * l1) / (3.0 * r), (l3 - l2) / (_SQRT3 * r)


def curvatures(arm_or_r, q) -> tuple[np.ndarray, np.ndarray]:
    """Bend coordinates of every section: u = (l2 + l3 − 2 l1)/(3 r), v = (l3 − l2)/(√3 r).

    (u, v) is the section's curvature vector times its arc length: the bending angle is
    phi = |(u, v)| (rad) and the bending plane is at atan2(v, u) from chamber 1.

    Args:
        arm_or_r: :class:`mjsoft.arm.Arm` (its per-section radii) or the chamber radius r, m
            (a float or one value per section).
        q: chamber length changes, m, shape (3N,) (or (N, 3)).
    Returns:
        (u (N,), v (N,)), rad.
    """
    r = arm_or_r.r if hasattr(arm_or_r, "segments") else np.asarray(arm_or_r, dtype=float)
    ql = np.asarray(q, dtype=float).reshape(-1, 3)
    return _bend(ql[:, 0], ql[:, 1], ql[:, 2], r)


# Series in sigma = alpha² used below alpha = 0.5 (sigma < 0.25; 8 terms reach 1e-17):
# S = Σ (-1)^k σ^k/(2k+1)!,  C = Σ (-1)^k σ^k/(2k+2)!,  D = (1 - S)/σ = Σ (-1)^k σ^k/(2k+3)!,
# S' = dS/dσ = Σ (-1)^(k+1) (k+1) σ^k/(2k+3)!,  C' = dC/dσ = Σ (-1)^(k+1) (k+1) σ^k/(2k+4)!.
_SS = tuple((-1) ** k / math.factorial(2 * k + 1) for k in range(8))
_SC = tuple((-1) ** k / math.factorial(2 * k + 2) for k in range(8))
_SD = tuple((-1) ** k / math.factorial(2 * k + 3) for k in range(8))
_SDS = tuple((-1) ** (k + 1) * (k + 1) / math.factorial(2 * k + 3) for k in range(8))
_SDC = tuple((-1) ** (k + 1) * (k + 1) / math.factorial(2 * k + 4) for k in range(8))


def _horner(c: tuple, x: float) -> float:
    """c[0] + x (c[1] + x (c[2] + ...)) for the 8-term series above."""
    return c[0] + x * (c[1] + x * (c[2] + x * (c[3] + x * (c[4] + x * (c[5] + x * (c[6] + x * c[7]))))))


def _local_terms(l1: float, l2: float, l3: float, xi: float, L0: float, r: float, derivs: bool = True,
                 angular: bool = True) -> tuple:
    """One section's exact transform at xi and, with ``derivs``, its l-derivatives: 12, 21 (``angular``
    False: no w) or 30 floats.

    Layout: R (9, row-major), p (3), then dp (9: dp[row, j] = ∂p_row/∂l_j) and w (9: w[row, j] is
    the local spatial angular velocity per unit l_j, vee(∂R/∂l_j Rᵀ)).
    """
    u, v = _bend(l1, l2, l3, r)
    s = L0 + (l1 + l2 + l3) / 3.0
    xu, xv = xi * u, xi * v
    sg = xu * xu + xv * xv            # sigma = alpha², alpha = xi·phi
    a = math.sqrt(sg)
    series = a < _SERIES_SWITCH       # series: exact at 0, no cancellation (Horner, 8 terms)
    if series:
        S = _horner(_SS, sg)
        C = _horner(_SC, sg)
    else:
        sa, ca = math.sin(a), math.cos(a)
        S = sa / a
        C = (1.0 - ca) / sg
    # R = I + S W + C W² (Rodrigues), W = hat(omega), omega = xi (-v, u, 0), W² = omega omega^T - sigma I.
    cs = 1.0 - C * sg
    sx = s * xi
    p0, p1, p2 = sx * xu * C, sx * xv * C, sx * S
    pose = (cs + C * xv * xv, -C * xv * xu, S * xu,
            -C * xu * xv, cs + C * xu * xu, S * xv,
            -S * xu, -S * xv, cs,
            p0, p1, p2)
    if not derivs:
        return pose
    if series:
        dS = _horner(_SDS, sg)
        dC = _horner(_SDC, sg)
    else:
        dS = (a * ca - sa) / (2.0 * sg * a)
        dC = (a * sa - 2.0 * (1.0 - ca)) / (2.0 * sg * sg)
    # ∂p/∂(u, v, s), then the linear map M = ∂(u, v, s)/∂l.
    x2 = xi * xi
    su, sv = 2.0 * x2 * u, 2.0 * x2 * v
    du0, du1, du2 = sx * xi * (C + u * dC * su), sx * xv * dC * su, sx * dS * su
    dv0, dv1, dv2 = sx * xu * dC * sv, sx * xi * (C + v * dC * sv), sx * dS * sv
    m0, m1, mv = -2.0 / (3.0 * r), 1.0 / (3.0 * r), 1.0 / (_SQRT3 * r)
    t0, t1, t2 = p0 / (3.0 * s), p1 / (3.0 * s), p2 / (3.0 * s)
    dp = (du0 * m0 + t0, du0 * m1 - dv0 * mv + t0, du0 * m1 + dv0 * mv + t0,
          du1 * m0 + t1, du1 * m1 - dv1 * mv + t1, du1 * m1 + dv1 * mv + t1,
          du2 * m0 + t2, du2 * m1 - dv2 * mv + t2, du2 * m1 + dv2 * mv + t2)
    if not angular:
        return pose + dp
    D = _horner(_SD, sg) if series else (a - sa) / (sg * a)
    # Angular: ∂R/∂y Rᵀ = hat(J_l ∂omega/∂y), left Jacobian J_l = I + C W + D W² (W of Eq. (6)).
    wu0, wu1, wu2 = -xi * D * xv * xu, xi * (1.0 + D * (xu * xu - sg)), -xi * C * xv
    wv0, wv1, wv2 = -xi * (1.0 + D * (xv * xv - sg)), xi * D * xu * xv, xi * C * xu
    return pose + dp + (
        wu0 * m0, wu0 * m1 - wv0 * mv, wu0 * m1 + wv0 * mv,
        wu1 * m0, wu1 * m1 - wv1 * mv, wu1 * m1 + wv1 * mv,
        wu2 * m0, wu2 * m1 - wv2 * mv, wu2 * m1 + wv2 * mv)


def _mat3(a: tuple, b: tuple) -> tuple:
    """Row-major 3x3 product of two 9-tuples (plain floats: no numpy call overhead)."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    return (a0 * b0 + a1 * b3 + a2 * b6, a0 * b1 + a1 * b4 + a2 * b7, a0 * b2 + a1 * b5 + a2 * b8,
            a3 * b0 + a4 * b3 + a5 * b6, a3 * b1 + a4 * b4 + a5 * b7, a3 * b2 + a4 * b5 + a5 * b8,
            a6 * b0 + a7 * b3 + a8 * b6, a6 * b1 + a7 * b4 + a8 * b7, a6 * b2 + a7 * b5 + a8 * b8)


def _offset(frame: tuple, t: tuple) -> tuple:
    """World position of the local point t[9:12] of a section whose base frame is (R, ox, oy, oz)."""
    R, ox, oy, oz = frame
    p0, p1, p2 = t[9], t[10], t[11]
    return (ox + R[0] * p0 + R[1] * p1 + R[2] * p2,
            oy + R[3] * p0 + R[4] * p1 + R[5] * p2,
            oz + R[6] * p0 + R[7] * p1 + R[8] * p2)


def _lengths(arm, q) -> list:
    """q as a list of 3N floats, shape checked."""
    q = np.asarray(q, dtype=float)
    if q.shape != (arm.n_chambers,):
        raise ValueError(f"q must have shape ({arm.n_chambers},), got {q.shape}")
    return q.tolist()


def _point(n_sections: int, section, xi) -> tuple[int, float]:
    """(0-based section, xi) of a 1-based point, range checked."""
    i, xi = int(section) - 1, float(xi)
    if not (0 <= i < n_sections and 0.0 <= xi <= 1.0):
        raise ValueError(f"points must be (section in 1..{n_sections}, xi in [0, 1]), got ({section}, {xi})")
    return i, xi


def _section_chain(arm, ql: list, base_xy, n: int, derivs: bool, last_rates: bool = True):
    """Eq. (21) over the first n whole sections, in plain floats: (frames, sections).

    frames[i] = (R 9-tuple, ox, oy, oz), the world frame at the base of section i+1 (frames[n]: the
    tip of section n); with ``derivs``, sections[i] = (A, W): world ∂p_i/∂l_i and angular rates of
    section i+1 (row-major 9-tuples), else an empty list. ``last_rates`` False: W of section n is None
    (a position Jacobian takes the rates of the sections before a point's own only).
    """
    L0, r = arm.kinematic_constants
    frame = (_IDENTITY, *((float(base_xy[0]), float(base_xy[1]), 0.0) if base_xy is not None else (0.0, 0.0, 0.0)))
    frames = [frame]
    sections = []
    for i in range(n):
        rates = derivs and (last_rates or i < n - 1)
        t = _local_terms(ql[3 * i], ql[3 * i + 1], ql[3 * i + 2], 1.0, L0[i], r[i], derivs, rates)
        R = frame[0]
        if derivs:
            sections.append((_mat3(R, t[12:21]), _mat3(R, t[21:30]) if rates else None))
        _, ox, oy, oz = frame
        p0, p1, p2 = t[9], t[10], t[11]   # o + (R p): keep the grouping, the suite's results depend on it
        frame = (_mat3(R, t[0:9]), ox + (R[0] * p0 + R[1] * p1 + R[2] * p2),
                 oy + (R[3] * p0 + R[4] * p1 + R[5] * p2), oz + (R[6] * p0 + R[7] * p1 + R[8] * p2))
        frames.append(frame)
    return frames, sections


def point_transform(arm, q, section: int | None = None, xi: float = 1.0, base_xy=None) -> np.ndarray:
    """Eq. (21): pose of the backbone point (section, xi) in the world frame; default the tip.

    Args:
        arm: :class:`mjsoft.arm.Arm`.  q: chamber length changes, shape (3N,), m.
        section: 1-based section index (default the last).  xi: position along it in [0, 1].
        base_xy: planar-base position (x0, y0), m, or None for a base at the origin.
    Returns:
        (4, 4) homogeneous matrix.
    """
    ql = _lengths(arm, q)
    i, xi = _point(arm.n_segments, arm.n_segments if section is None else section, xi)
    whole = xi == 1.0
    frames, _ = _section_chain(arm, ql, base_xy, i + whole, False)
    if whole:
        R, ox, oy, oz = frames[i + 1]
    else:
        L0, r = arm.kinematic_constants
        t = _local_terms(ql[3 * i], ql[3 * i + 1], ql[3 * i + 2], xi, L0[i], r[i], False)
        R = _mat3(frames[i][0], t[0:9])
        ox, oy, oz = _offset(frames[i], t)
    return np.array(((R[0], R[1], R[2], ox), (R[3], R[4], R[5], oy), (R[6], R[7], R[8], oz), (0.0, 0.0, 0.0, 1.0)))


def _jacobian_rows(out: list, frames, sections, i: int, p: tuple, own: tuple, planar: bool) -> None:
    """Append to ``out`` the rows of the position Jacobian of a point p of section i+1 (0-based i):
    A_j + ω_j × (p − o_j) for the sections j before it (o_j the tip of section j), ``own`` (its own
    section's ∂p/∂l) and zeros beyond."""
    px, py, pz = p
    r0, r1, r2 = ([1.0, 0.0], [0.0, 1.0], [0.0, 0.0]) if planar else ([], [], [])
    for j in range(i):
        A, (w0, w1, w2, w3, w4, w5, w6, w7, w8) = sections[j]
        _, cx, cy, cz = frames[j + 1]
        dx, dy, dz = px - cx, py - cy, pz - cz
        r0 += (A[0] + w3 * dz - w6 * dy, A[1] + w4 * dz - w7 * dy, A[2] + w5 * dz - w8 * dy)
        r1 += (A[3] + w6 * dx - w0 * dz, A[4] + w7 * dx - w1 * dz, A[5] + w8 * dx - w2 * dz)
        r2 += (A[6] + w0 * dy - w3 * dx, A[7] + w1 * dy - w4 * dx, A[8] + w2 * dy - w5 * dx)
    zeros = (0.0,) * (3 * (len(sections) - 1 - i))
    out += r0
    out += own[0:3]
    out += zeros
    out += r1
    out += own[3:6]
    out += zeros
    out += r2
    out += own[6:9]
    out += zeros


def _angular_rows(out: list, sections, i: int, own: tuple, planar: bool) -> None:
    """Append to ``out`` the rows of the spatial angular Jacobian of a point of section i+1: ω_j of
    the sections before it, ``own`` (its own section's rates at xi), zeros beyond and for the base."""
    lead = (0.0, 0.0) if planar else ()
    zeros = (0.0,) * (3 * (len(sections) - 1 - i))
    for k in range(0, 9, 3):
        out += lead
        for j in range(i):
            out += sections[j][1][k:k + 3]
        out += own[k:k + 3]
        out += zeros


def points_and_jacobians(arm, q, points, base_xy=None, *, angular: bool = False):
    """Positions and analytic Jacobians of a few backbone points, in one float pass.

    The sections' frames are chained once (Eq. (21)); a point (i, xi) then takes
    A_jk + ω_jk × (p − o_j) from the sections j before its own, R_i ∂p(xi)/∂l_ik from its own and
    zero beyond, where A_jk and ω_jk are section j's world position and angular rates per unit l_jk.

    Args:
        arm: the arm.  q: (3N,) chamber length changes, m.
        points: sequence of (section, xi) with 1-based sections.
        base_xy: planar-base position or None. When given, two base columns come first.
        angular: also return the orientations and the spatial angular Jacobians.
    Returns:
        (pos (K, 3), J_pos (K, 3, n)), and with ``angular`` also (J_ang (K, 3, n), R (K, 3, 3)),
        n = 3N, or 3N+2 with a base.
    """
    ql = _lengths(arm, q)
    L0, r = arm.kinematic_constants
    N = len(L0)
    frames, sections = _section_chain(arm, ql, base_xy, N, True, angular)
    planar = base_xy is not None
    pos, jac, jang, rot = [], [], [], []
    for section, xi in points:
        i, xi = _point(N, section, xi)
        if xi == 1.0:
            p = frames[i + 1][1:]
            own, own_w, R = sections[i][0], sections[i][1], frames[i + 1][0]
        else:
            Rb = frames[i][0]
            t = _local_terms(ql[3 * i], ql[3 * i + 1], ql[3 * i + 2], xi, L0[i], r[i], True, angular)
            p = _offset(frames[i], t)
            own = _mat3(Rb, t[12:21])
            if angular:
                own_w, R = _mat3(Rb, t[21:30]), _mat3(Rb, t[0:9])
        pos += p
        _jacobian_rows(jac, frames, sections, i, p, own, planar)
        if angular:
            _angular_rows(jang, sections, i, own_w, planar)
            rot += R
    K = len(pos) // 3
    n = 3 * N + 2 * planar
    out = np.array(pos).reshape(K, 3), np.array(jac).reshape(K, 3, n)
    if not angular:
        return out
    return out + (np.array(jang).reshape(K, 3, n), np.array(rot).reshape(K, 3, 3))


def point_jacobian_fd(arm, q, section: int | None = None, xi: float = 1.0, base_xy=None,
                      delta: float = 1e-6) -> np.ndarray:
    """The paper's forward-difference Jacobian [J]_kl = (p_k(q + δ e_l) − p_k(q))/δ (Sec. IV).

    Kept for comparison only: its error is about (δ/2)·L0/r²; use :func:`points_and_jacobians`.
    Returns (3, 3N), or (3, 3N+2) with the two base columns first when ``base_xy`` is given.
    """
    q = np.asarray(q, dtype=float)
    p0 = point_transform(arm, q, section, xi, base_xy)[:3, 3]
    cols = [np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])] if base_xy is not None else []
    for j in range(q.size):
        dq = q.copy()
        dq[j] += delta
        cols.append((point_transform(arm, dq, section, xi, base_xy)[:3, 3] - p0) / delta)
    return np.stack(cols, axis=1)


def active_points(arm, per_segment: int = 3) -> list[tuple[int, float]]:
    """The paper's body "active points": ``per_segment`` points spread uniformly on every section
    (xi = k/m, k = 1..m), without the tip itself (Sec. V-A; a tip that is also a body point would
    make a spurious second tip task).

    Returns a list of (section, xi), 1-based sections, base to tip.
    """
    if per_segment < 1:
        raise ValueError(f"per_segment must be >= 1, got {per_segment}")
    pts = [(i, k / per_segment) for i in range(1, arm.n_segments + 1) for k in range(1, per_segment + 1)]
    return pts[:-1]
