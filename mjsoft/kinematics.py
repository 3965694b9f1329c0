"""Modal (constant-curvature) kinematics of multi-segment, three-chamber soft arms. numpy only.

Implements ../shared/spec/modal_kinematics.md (Godage et al.'s modal model, the model of the
paper's Sec. IV):

* :func:`section_transform` -- one section, exact singularity-free form (spec §2.3) or the paper's
  truncated Taylor series of a given total degree (spec §3.3; the paper uses 11).
* :func:`point_transform` -- the chained transform of Eq. (21) to any point (section, xi).
* :func:`point_jacobian` -- analytic position Jacobian (spec §5); :func:`point_jacobians` gives
  the angular Jacobian too, and :func:`points_and_jacobians` many points in one pass (what the
  controller needs each step). :func:`point_jacobian_fd` is the paper's forward difference,
  kept only as a comparison.
* :func:`pressure_from_length` / :func:`length_from_pressure` -- the paper's linear pressure map
  p_ij = E·A_w/(A·L0)·l_ij (Sec. IV) and its inverse.

Conventions: chamber j of each section sits at angle (0°, 120°, 240°) on radius r, chamber 1 on
+x; ``q`` is ordered (l_11, l_12, l_13, l_21, ...); sections are 1-based as in the paper; the arm
grows along +z of the base frame; a planar mobile base is ``Trans(x0, y0, 0)`` in front of the chain.
"""

from __future__ import annotations

import math

import numpy as np

_SQRT3 = math.sqrt(3.0)
_EYE = np.eye(3)
_SERIES_SWITCH = 0.5


def _hat(w: np.ndarray) -> np.ndarray:
    """Skew matrices of vectors w (..., 3) -> (..., 3, 3), Eq. (6)."""
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


def _vee(m: np.ndarray) -> np.ndarray:
    """Axial vector of the skew part of m (..., 3, 3) -> (..., 3)."""
    return 0.5 * np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                           m[..., 1, 0] - m[..., 0, 1]], axis=-1)


def _lengths_to_y_matrix(r: np.ndarray) -> np.ndarray:
    """M = ∂(u, v, s)/∂(l1, l2, l3) per section (spec §5.1), shape (B, 3, 3)."""
    r = np.asarray(r, dtype=float)
    M = np.zeros(r.shape + (3, 3))
    M[..., 0, 0] = -2.0 / (3.0 * r)
    M[..., 0, 1] = M[..., 0, 2] = 1.0 / (3.0 * r)
    M[..., 1, 1] = -1.0 / (_SQRT3 * r)
    M[..., 1, 2] = 1.0 / (_SQRT3 * r)
    M[..., 2, :] = 1.0 / 3.0
    return M


def curve_parameters(l, L0: float, r: float) -> dict:
    """Display values of one section: bending angle phi, plane angle theta, arc length, radius."""
    l = np.asarray(l, dtype=float)
    u = (l[1] + l[2] - 2.0 * l[0]) / (3.0 * r)
    v = (l[2] - l[1]) / (_SQRT3 * r)
    s = L0 + l.sum() / 3.0
    phi = math.hypot(u, v)
    return {"phi": phi, "theta": math.atan2(v, u), "arc_length": s,
            "radius": s / phi if phi > 0 else math.inf}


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


def _local_terms(l1: float, l2: float, l3: float, xi: float, L0: float, r: float) -> tuple:
    """One section's exact transform and l-derivatives at xi, as 30 floats (spec §2.3, §3.1, §5.1).

    Layout: R (9, row-major), p (3), dp (9: dp[row, j] = ∂p_row/∂l_j), w (9: w[row, j] is the local
    spatial angular velocity per unit l_j, vee(∂R/∂l_j Rᵀ)). Plain floats: at this size CPython
    arithmetic beats numpy's per-call overhead by an order of magnitude.
    """
    u = (l2 + l3 - 2.0 * l1) / (3.0 * r)
    v = (l3 - l2) / (_SQRT3 * r)
    s = L0 + (l1 + l2 + l3) / 3.0
    xu, xv = xi * u, xi * v
    sg = xu * xu + xv * xv            # sigma = alpha²
    a = math.sqrt(sg)
    if a < _SERIES_SWITCH:            # series: exact at 0, no cancellation (Horner, 8 terms)
        S = _horner(_SS, sg)
        C = _horner(_SC, sg)
        dS = _horner(_SDS, sg)
        dC = _horner(_SDC, sg)
        D = _horner(_SD, sg)
    else:
        sa, ca = math.sin(a), math.cos(a)
        S = sa / a
        C = (1.0 - ca) / sg
        dS = (a * ca - sa) / (2.0 * sg * a)
        dC = (a * sa - 2.0 * (1.0 - ca)) / (2.0 * sg * sg)
        D = (a - sa) / (sg * a)
    # R = I + S W + C W², W = hat(omega), omega = xi (-v, u, 0), W² = omega omega^T - sigma I.
    cs = 1.0 - C * sg
    sx = s * xi
    p0, p1, p2 = sx * xu * C, sx * xv * C, sx * S
    # ∂p/∂(u, v, s), then the linear map M = ∂(u, v, s)/∂l.
    x2 = xi * xi
    su, sv = 2.0 * x2 * u, 2.0 * x2 * v
    du0, du1, du2 = sx * xi * (C + u * dC * su), sx * xv * dC * su, sx * dS * su
    dv0, dv1, dv2 = sx * xu * dC * sv, sx * xi * (C + v * dC * sv), sx * dS * sv
    m0, m1, mv = -2.0 / (3.0 * r), 1.0 / (3.0 * r), 1.0 / (_SQRT3 * r)
    t0, t1, t2 = p0 / (3.0 * s), p1 / (3.0 * s), p2 / (3.0 * s)
    # Angular: ∂R/∂y Rᵀ = hat(J_l ∂omega/∂y), left Jacobian J_l = I + C W + D W².
    wu0, wu1, wu2 = -xi * D * xv * xu, xi * (1.0 + D * (xu * xu - sg)), -xi * C * xv
    wv0, wv1, wv2 = -xi * (1.0 + D * (xv * xv - sg)), xi * D * xu * xv, xi * C * xu
    return (cs + C * xv * xv, -C * xv * xu, S * xu,
            -C * xu * xv, cs + C * xu * xu, S * xv,
            -S * xu, -S * xv, cs,
            p0, p1, p2,
            du0 * m0 + t0, du0 * m1 - dv0 * mv + t0, du0 * m1 + dv0 * mv + t0,
            du1 * m0 + t1, du1 * m1 - dv1 * mv + t1, du1 * m1 + dv1 * mv + t1,
            du2 * m0 + t2, du2 * m1 - dv2 * mv + t2, du2 * m1 + dv2 * mv + t2,
            wu0 * m0, wu0 * m1 - wv0 * mv, wu0 * m1 + wv0 * mv,
            wu1 * m0, wu1 * m1 - wv1 * mv, wu1 * m1 + wv1 * mv,
            wu2 * m0, wu2 * m1 - wv2 * mv, wu2 * m1 + wv2 * mv)


def _exact_terms(l: np.ndarray, xi: np.ndarray, L0: np.ndarray, r: np.ndarray, derivs: bool):
    """Batched exact section terms: R (B,3,3), p (B,3) and, with ``derivs``, dp (B,3,3), w (B,3,3)."""
    loc = np.array([_local_terms(*li, x, L, rr) for li, x, L, rr in
                    zip(l.tolist(), np.broadcast_to(xi, len(l)).tolist(), L0.tolist(), r.tolist())])
    B = len(loc)
    R, p = loc[:, :9].reshape(B, 3, 3), loc[:, 9:12]
    if not derivs:
        return R, p
    return R, p, loc[:, 12:21].reshape(B, 3, 3), loc[:, 21:30].reshape(B, 3, 3)


def _series_terms(l: np.ndarray, xi: np.ndarray, L0: np.ndarray, r: np.ndarray, order: int):
    """The paper's modal polynomial: total-degree-≤order Taylor series in l (spec §3.3). Batched."""
    u = (l[:, 1] + l[:, 2] - 2.0 * l[:, 0]) / (3.0 * r)
    v = (l[:, 2] - l[:, 1]) / (_SQRT3 * r)
    m = l.sum(axis=1) / 3.0
    sigma = xi * xi * (u * u + v * v)

    def series(coef_den, kmax_ok):
        out = np.zeros_like(sigma)
        k = 0
        while kmax_ok(k):
            out = out + (-1) ** k / math.factorial(coef_den(k)) * sigma**k
            k += 1
        return out

    s_w = series(lambda k: 2 * k + 1, lambda k: 2 * k + 1 <= order)       # multiplies W
    c_w2 = series(lambda k: 2 * k + 2, lambda k: 2 * k + 2 <= order)      # multiplies W²
    c_L0 = series(lambda k: 2 * k + 2, lambda k: 2 * k + 1 <= order)
    s_L0 = series(lambda k: 2 * k + 1, lambda k: 2 * k <= order)
    W = np.zeros((len(u), 3, 3))
    W[:, 0, 2], W[:, 1, 2] = xi * u, xi * v
    W[:, 2, 0], W[:, 2, 1] = -xi * u, -xi * v
    R = _EYE + s_w[:, None, None] * W + c_w2[:, None, None] * (W @ W)
    x2 = xi * xi
    cx = L0 * c_L0 + m * c_w2
    p = np.stack([x2 * u * cx, x2 * v * cx, xi * (L0 * s_L0 + m * s_w)], axis=1)
    return R, p


def section_transform(l, xi: float, L0: float, r: float, order: int | None = None) -> np.ndarray:
    """Homogeneous transform of one section from its base to the point xi on its backbone.

    Args:
        l: chamber length changes (l1, l2, l3), m, shape (3,).
        xi: normalised backbone position in [0, 1] (0 base, 1 tip).
        L0: rest length of the section, m.  r: chamber radius, m.
        order: None for the exact closed form (default); an int N for the paper's modal Taylor
            polynomial of total degree N in l (the paper uses 11).
    Returns:
        (4, 4) homogeneous matrix.
    """
    l = np.asarray(l, dtype=float).reshape(1, 3)
    args = (l, np.array([float(xi)]), np.array([float(L0)]), np.array([float(r)]))
    R, p = _exact_terms(*args, derivs=False) if order is None else _series_terms(*args, int(order))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R[0], p[0]
    return T


def _split(arm, q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape != (arm.n_chambers,):
        raise ValueError(f"q must have shape ({arm.n_chambers},), got {q.shape}")
    return q.reshape(arm.n_segments, 3)


def _check_point(arm, section: int, xi: float) -> None:
    if not 1 <= int(section) <= arm.n_segments:
        raise ValueError(f"section must be in 1..{arm.n_segments}, got {section}")
    if not 0.0 <= float(xi) <= 1.0:
        raise ValueError(f"xi must be in [0, 1], got {xi}")


def point_transform(arm, q, section: int, xi: float, base_xy=None, order: int | None = None) -> np.ndarray:
    """Eq. (21): pose of the backbone point (section, xi) in the world frame.

    Args:
        arm: :class:`mjsoft.arm.Arm`.  q: chamber length changes, shape (3N,), m.
        section: 1-based section index.  xi: position along that section in [0, 1].
        base_xy: planar-base position (x0, y0), m, or None for a base at the origin.
        order: None (exact) or the series order, as in :func:`section_transform`.
    Returns:
        (4, 4) homogeneous matrix.
    """
    _check_point(arm, section, xi)
    ql = _split(arm, q)[: int(section)]
    xis = np.ones(int(section))
    xis[-1] = float(xi)
    L0, r = arm.L0[: int(section)], arm.r[: int(section)]
    R, p = _exact_terms(ql, xis, L0, r, False) if order is None else _series_terms(ql, xis, L0, r, int(order))
    T = np.eye(4)
    if base_xy is not None:
        T[0, 3], T[1, 3] = base_xy
    for Ri, pi in zip(R, p):
        T[:3, 3] = T[:3, 3] + T[:3, :3] @ pi
        T[:3, :3] = T[:3, :3] @ Ri
    return T


# hat(d).ravel() = d @ _HAT_BASIS: the skew matrix of Eq. (6) as one linear map.
_HAT_BASIS = np.zeros((3, 9))
_HAT_BASIS[2, 1], _HAT_BASIS[1, 2], _HAT_BASIS[2, 3] = -1.0, 1.0, 1.0
_HAT_BASIS[0, 5], _HAT_BASIS[1, 6], _HAT_BASIS[0, 7] = -1.0, -1.0, 1.0
_ARANGE = np.arange(64)


def points_and_jacobians(arm, q, points, base_xy=None):
    """Positions and analytic Jacobians of many backbone points in one pass (spec §5.2).

    Args:
        arm: the arm.  q: (3N,) chamber length changes, m.
        points: sequence of (section, xi) with 1-based sections.
        base_xy: planar-base position or None. When given, two base columns come first.
    Returns:
        (pos (K, 3), J_pos (K, 3, n), J_ang (K, 3, n), R (K, 3, 3)) with n = 3N (+2 with a base).
    """
    ql = _split(arm, q).tolist()
    L0, r = arm.kinematic_constants
    N = len(L0)
    K = len(points)
    sec = np.empty(K, dtype=int)
    own = np.empty(K, dtype=int)          # row of each point's own-section terms in `flat`
    flat = []
    for i in range(N):
        flat.extend(_local_terms(*ql[i], 1.0, L0[i], r[i]))
    B = N
    for k, (s_, x_) in enumerate(points):
        s_, x_ = int(s_), float(x_)
        if not (1 <= s_ <= N and 0.0 <= x_ <= 1.0):
            raise ValueError(f"points must be (section in 1..{N}, xi in [0, 1]), got ({s_}, {x_})")
        sec[k] = s_ - 1
        if x_ == 1.0:
            own[k] = s_ - 1
        else:
            own[k] = B
            B += 1
            flat.extend(_local_terms(*ql[s_ - 1], x_, L0[s_ - 1], r[s_ - 1]))
    loc = np.fromiter(flat, float, 30 * B).reshape(B, 30)
    R = loc[:, :9].reshape(B, 3, 3)
    p = loc[:, 9:12]
    dp = loc[:, 12:21].reshape(B, 3, 3)
    w = loc[:, 21:30].reshape(B, 3, 3)
    # Section base frames in the world, P_0 = base: Rb[i], ob[i].
    Rl, pl = list(R[:N]), list(p[:N])
    Rb_l = [_EYE]
    ob_l = [np.array((base_xy[0], base_xy[1], 0.0)) if base_xy is not None else np.zeros(3)]
    for i in range(N):
        ob_l.append(ob_l[i] + Rb_l[i] @ pl[i])
        Rb_l.append(Rb_l[i] @ Rl[i])
    Rb, ob = np.array(Rb_l), np.array(ob_l)
    Rs = Rb[sec]                                               # base frame of each point's section
    pos = ob[sec] + (Rs @ p[own][:, :, None])[:, :, 0]
    # Section i up to the point: ∂p_t/∂l_ij = A_ij + ω_ij × (p_t − o_i), o_i the tip of section i.
    A = Rb[:N] @ dp[:N]                                        # (N, 3, 3) world ∂p_i/∂l_i
    Om = Rb[:N] @ w[:N]                                        # (N, 3, 3) world angular rates
    d = pos[:, None, :] - ob[None, 1:, :]                      # (K, N, 3)
    blocks_p = A - (d @ _HAT_BASIS).reshape(K, N, 3, 3) @ Om    # ω × d = −hat(d) ω
    blocks_a = Om[None]
    later = _ARANGE[:N] > sec[:, None]                        # sections beyond the point: zero
    inner = own >= N                                           # points inside a section (xi < 1)
    if later.any() or inner.any():
        blocks_a = np.where(later[:, :, None, None], 0.0, blocks_a)
        blocks_p[later] = 0.0
        ki = np.nonzero(inner)[0]
        blocks_p[ki, sec[ki]] = Rs[ki] @ dp[own[ki]]           # own section, evaluated at xi
        blocks_a[ki, sec[ki]] = Rs[ki] @ w[own[ki]]
    off = 2 if base_xy is not None else 0
    Jp = np.zeros((K, 3, 3 * N + off))
    Ja = np.zeros((K, 3, 3 * N + off))
    Jp[:, :, off:] = blocks_p.transpose(0, 2, 1, 3).reshape(K, 3, 3 * N)
    Ja[:, :, off:] = blocks_a.transpose(0, 2, 1, 3).reshape(-1, 3, 3 * N)
    if off:
        Jp[:, 0, 0] = 1.0
        Jp[:, 1, 1] = 1.0
    return pos, Jp, Ja, Rs @ R[own]


def point_jacobians(arm, q, section: int, xi: float, base_xy=None):
    """Analytic position and spatial angular Jacobians of one point, each (3, 3N) or (3, 3N+2)."""
    _check_point(arm, section, xi)
    _, Jp, Ja, _ = points_and_jacobians(arm, q, [(section, xi)], base_xy)
    return Jp[0], Ja[0]


def point_jacobian(arm, q, section: int, xi: float, base_xy=None) -> np.ndarray:
    """Analytic position Jacobian ∂p/∂q of the point (section, xi) (spec §5).

    Returns (3, 3N), or (3, 3N+2) with the two base columns first when ``base_xy`` is given.
    """
    return point_jacobians(arm, q, section, xi, base_xy)[0]


def point_jacobian_fd(arm, q, section: int, xi: float, base_xy=None, delta: float = 1e-6,
                      order: int | None = None) -> np.ndarray:
    """The paper's forward-difference Jacobian [J]_kl = (p_k(q + δ e_l) − p_k(q))/δ (Sec. IV).

    Kept for comparison only: its error is about (δ/2)·L0/r² (spec §5.3); use :func:`point_jacobian`.
    """
    q = np.asarray(q, dtype=float)
    p0 = point_transform(arm, q, section, xi, base_xy, order)[:3, 3]
    cols = []
    if base_xy is not None:
        cols = [np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])]
    for j in range(q.size):
        dq = q.copy()
        dq[j] += delta
        cols.append((point_transform(arm, dq, section, xi, base_xy, order)[:3, 3] - p0) / delta)
    return np.stack(cols, axis=1)


def _mat3(a: tuple, b: tuple) -> tuple:
    """Row-major 3x3 product of two 9-tuples (plain floats: no numpy call overhead)."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    return (a0 * b0 + a1 * b3 + a2 * b6, a0 * b1 + a1 * b4 + a2 * b7, a0 * b2 + a1 * b5 + a2 * b8,
            a3 * b0 + a4 * b3 + a5 * b6, a3 * b1 + a4 * b4 + a5 * b7, a3 * b2 + a4 * b5 + a5 * b8,
            a6 * b0 + a7 * b3 + a8 * b6, a6 * b1 + a7 * b4 + a8 * b7, a6 * b2 + a7 * b5 + a8 * b8)


def _section_chain(arm, q, base_xy):
    """The spec §5.2 chain in plain floats: (q as a list, frames, sections).

    frames[i] = (R 9-tuple, ox, oy, oz), the world frame at the base of section i+1 (frames[N]: the tip);
    sections[i] = (A, W), world ∂p_i/∂l_i and angular rates of section i+1 (row-major 9-tuples).
    """
    L0, r = arm.kinematic_constants
    ql = _split(arm, q).ravel().tolist()
    R = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    ox, oy, oz = (float(base_xy[0]), float(base_xy[1]), 0.0) if base_xy is not None else (0.0, 0.0, 0.0)
    frames = [(R, ox, oy, oz)]
    sections = []
    for i in range(len(L0)):
        t = _local_terms(ql[3 * i], ql[3 * i + 1], ql[3 * i + 2], 1.0, L0[i], r[i])
        sections.append((_mat3(R, t[12:21]), _mat3(R, t[21:30])))
        p0, p1, p2 = t[9], t[10], t[11]
        ox += R[0] * p0 + R[1] * p1 + R[2] * p2
        oy += R[3] * p0 + R[4] * p1 + R[5] * p2
        oz += R[6] * p0 + R[7] * p1 + R[8] * p2
        R = _mat3(R, t[0:9])
        frames.append((R, ox, oy, oz))
    return ql, frames, sections


def _jacobian_rows(frames, sections, i: int, p: tuple, own: tuple, planar: bool) -> tuple:
    """Rows of the position Jacobian of a point p of section i+1 (0-based i): A_j + ω_j × (p − o_j)
    for the sections j before it, ``own`` (its own section's ∂p/∂l) and zeros beyond."""
    px, py, pz = p
    rows = ([1.0, 0.0], [0.0, 1.0], [0.0, 0.0]) if planar else ([], [], [])
    for j in range(i):
        A, W = sections[j]
        _, cx, cy, cz = frames[j + 1]
        dx, dy, dz = px - cx, py - cy, pz - cz
        for c in range(3):
            w0, w1, w2 = W[c], W[3 + c], W[6 + c]
            rows[0].append(A[c] + w1 * dz - w2 * dy)
            rows[1].append(A[3 + c] + w2 * dx - w0 * dz)
            rows[2].append(A[6 + c] + w0 * dy - w1 * dx)
    zeros = [0.0] * (3 * (len(sections) - 1 - i))
    for k in range(3):
        rows[k].extend(own[3 * k:3 * k + 3])
        rows[k].extend(zeros)
    return rows


def tip_pose_jacobian(arm, q, base_xy=None) -> tuple[np.ndarray, np.ndarray]:
    """Tip pose (Eq. 21 with every xi = 1) and its analytic position Jacobian, in one float pass.

    The same spec §5.2 chain as :func:`points_and_jacobians`, specialised to the tip, whose own
    section needs no extra evaluation: column (i, j) = A_ij + ω_ij × (p_tip − o_i).

    Returns:
        (T (4, 4), J_pos (3, 3N)), or J_pos (3, 3N+2) with the two base columns first.
    """
    _, frames, sections = _section_chain(arm, q, base_xy)
    N = len(sections)
    R, ox, oy, oz = frames[N]
    rows = _jacobian_rows(frames, sections, N - 1, (ox, oy, oz), sections[N - 1][0], base_xy is not None)
    T = np.array([[R[0], R[1], R[2], ox], [R[3], R[4], R[5], oy], [R[6], R[7], R[8], oz], [0.0, 0.0, 0.0, 1.0]])
    return T, np.array(rows)


def position_jacobians(arm, q, points, base_xy=None) -> tuple[np.ndarray, np.ndarray]:
    """Positions and analytic position Jacobians of a few backbone points, in one float pass.

    The spec §5.2 chain of :func:`points_and_jacobians` (same values to rounding) without the
    orientations: the sections' frames are chained once, then a point (i, xi) takes
    A_jk + ω_jk × (p − o_j) from the sections j before its own, R_i ∂p(xi)/∂l_ik from its own and
    zero beyond. The controller's call (tip plus the active and guarded points) at a fraction of the cost.

    Args:
        points: sequence of (section, xi), 1-based sections.
    Returns:
        (pos (K, 3), J_pos (K, 3, n)), n = 3N, or 3N+2 with the two base columns first.
    """
    L0, r = arm.kinematic_constants
    ql, frames, sections = _section_chain(arm, q, base_xy)
    N = len(sections)
    pos, jac = [], []
    for section, xi in points:
        i, xi = int(section) - 1, float(xi)
        if not (0 <= i < N and 0.0 <= xi <= 1.0):
            raise ValueError(f"points must be (section in 1..{N}, xi in [0, 1]), got ({section}, {xi})")
        if xi == 1.0:
            p = frames[i + 1][1:]
            own = sections[i][0]
        else:
            Rb, bx, by, bz = frames[i]
            t = _local_terms(ql[3 * i], ql[3 * i + 1], ql[3 * i + 2], xi, L0[i], r[i])
            p = (bx + Rb[0] * t[9] + Rb[1] * t[10] + Rb[2] * t[11],
                 by + Rb[3] * t[9] + Rb[4] * t[10] + Rb[5] * t[11],
                 bz + Rb[6] * t[9] + Rb[7] * t[10] + Rb[8] * t[11])
            own = _mat3(Rb, t[12:21])
        pos.append(p)
        jac.append(_jacobian_rows(frames, sections, i, p, own, base_xy is not None))
    return np.array(pos).reshape(-1, 3), np.array(jac).reshape(len(pos), 3, -1)


def tip_transform(arm, q, base_xy=None) -> np.ndarray:
    """Pose of the arm tip (last section, xi = 1)."""
    return point_transform(arm, q, arm.n_segments, 1.0, base_xy)


def pressure_from_length(arm, q) -> np.ndarray:
    """The paper's pressure map p_ij = E·A_w/(A·L0)·l_ij (Sec. IV), Pa, shape (3N,)."""
    return arm.pressure_gain * np.asarray(q, dtype=float)


def length_from_pressure(arm, p) -> np.ndarray:
    """Inverse of :func:`pressure_from_length`: l_ij = A·L0/(E·A_w)·p_ij, m, shape (3N,)."""
    return np.asarray(p, dtype=float) / arm.pressure_gain


def active_points(arm, per_segment: int = 3) -> list[tuple[int, float]]:
    """The paper's body "active points": ``per_segment`` points spread uniformly on every section
    (xi = k/m, k = 1..m), without the tip itself (Sec. V-A; a tip that is also a body point makes
    a spurious second tip task, ../shared/design/mfi_notes.md item 11).

    Returns a list of (section, xi), 1-based sections, base to tip.
    """
    if per_segment < 1:
        raise ValueError(f"per_segment must be >= 1, got {per_segment}")
    pts = [(i, k / per_segment) for i in range(1, arm.n_segments + 1) for k in range(1, per_segment + 1)]
    return pts[:-1]
