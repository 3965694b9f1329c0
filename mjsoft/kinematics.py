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
# Series coefficients for S'(sigma), C'(sigma) below |alpha| = 0.5 (spec §3.1), 11 terms.
_K = np.arange(1, 12)
_DS_COEF = np.array([(-1) ** k * k / math.factorial(2 * k + 1) for k in _K])
_DC_COEF = np.array([(-1) ** k * k / math.factorial(2 * k + 2) for k in _K])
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


def _exact_terms(l: np.ndarray, xi: np.ndarray, L0: np.ndarray, r: np.ndarray, derivs: bool):
    """Batched exact section transform (spec §2.3) and, optionally, its l-derivatives (spec §5.1).

    Args: l (B, 3), xi (B,), L0 (B,), r (B,).
    Returns: R (B,3,3), p (B,3) and, with ``derivs``, dp (B,3,3) with dp[:, :, j] = ∂p/∂l_j and
    w (B,3,3) with w[:, :, j] the local spatial angular velocity per unit l_j, vee(∂R/∂l_j Rᵀ).
    """
    u = (l[:, 1] + l[:, 2] - 2.0 * l[:, 0]) / (3.0 * r)
    v = (l[:, 2] - l[:, 1]) / (_SQRT3 * r)
    s = L0 + l.sum(axis=1) / 3.0
    sigma = xi * xi * (u * u + v * v)
    alpha = np.sqrt(sigma)
    S = np.sinc(alpha / np.pi)
    C = 0.5 * np.sinc(alpha / (2.0 * np.pi)) ** 2
    W = np.zeros((len(u), 3, 3))
    W[:, 0, 2], W[:, 1, 2] = xi * u, xi * v
    W[:, 2, 0], W[:, 2, 1] = -xi * u, -xi * v
    W2 = W @ W
    R = _EYE + S[:, None, None] * W + C[:, None, None] * W2
    p = (s * xi)[:, None] * np.stack([xi * u * C, xi * v * C, S], axis=1)
    if not derivs:
        return R, p
    # S'(sigma), C'(sigma): closed form away from 0, series near 0 (both cancellation-free).
    small = alpha < _SERIES_SWITCH
    powers = sigma[:, None] ** (_K - 1)
    dS = np.where(small, powers @ _DS_COEF, 0.0)
    dC = np.where(small, powers @ _DC_COEF, 0.0)
    big = ~small
    if big.any():
        a = alpha[big]
        ca, sa = np.cos(a), np.sin(a)
        dS[big] = (a * ca - sa) / (2.0 * a**3)
        dC[big] = (a * sa - 2.0 * (1.0 - ca)) / (2.0 * a**4)
    Wu = np.zeros_like(W)
    Wu[:, 0, 2], Wu[:, 2, 0] = xi, -xi
    Wv = np.zeros_like(W)
    Wv[:, 1, 2], Wv[:, 2, 1] = xi, -xi
    x2 = xi * xi
    su, sv = 2.0 * x2 * u, 2.0 * x2 * v          # ∂sigma/∂u, ∂sigma/∂v
    b = lambda a: a[:, None, None]  # noqa: E731  (broadcast a (B,) over 3x3)
    dRu = b(dS * su) * W + b(S) * Wu + b(dC * su) * W2 + b(C) * (Wu @ W + W @ Wu)
    dRv = b(dS * sv) * W + b(S) * Wv + b(dC * sv) * W2 + b(C) * (Wv @ W + W @ Wv)
    sx = s * xi
    dpu = sx[:, None] * np.stack([xi * (C + u * dC * su), xi * v * dC * su, dS * su], axis=1)
    dpv = sx[:, None] * np.stack([xi * u * dC * sv, xi * (C + v * dC * sv), dS * sv], axis=1)
    dps = xi[:, None] * np.stack([xi * u * C, xi * v * C, S], axis=1)
    M = _lengths_to_y_matrix(r)
    dp_dy = np.stack([dpu, dpv, dps], axis=2)                     # (B, 3, 3): columns u, v, s
    dp = dp_dy @ M
    Rt = np.swapaxes(R, 1, 2)
    w_dy = np.stack([_vee(dRu @ Rt), _vee(dRv @ Rt)], axis=2)     # (B, 3, 2): columns u, v
    w = w_dy @ M[:, :2, :]
    return R, p, dp, w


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


def points_and_jacobians(arm, q, points, base_xy=None):
    """Positions and analytic Jacobians of many backbone points in one pass (spec §5.2).

    Args:
        arm: the arm.  q: (3N,) chamber length changes, m.
        points: sequence of (section, xi) with 1-based sections.
        base_xy: planar-base position or None. When given, two base columns come first.
    Returns:
        (pos (K, 3), J_pos (K, 3, n), J_ang (K, 3, n), R (K, 3, 3)) with n = 3N (+2 with a base).
    """
    ql = _split(arm, q)
    N = arm.n_segments
    L0, r = arm.L0, arm.r
    sec = np.array([int(s) for s, _ in points])
    xi = np.array([float(x) for _, x in points])
    if np.any(sec < 1) or np.any(sec > N) or np.any(xi < 0) or np.any(xi > 1):
        raise ValueError(f"points must be (section in 1..{N}, xi in [0, 1])")
    # One batched evaluation: every full section (xi = 1), then each point's own section at xi.
    lb = np.concatenate([ql, ql[sec - 1]])
    xb = np.concatenate([np.ones(N), xi])
    R, p, dp, w = _exact_terms(lb, xb, np.concatenate([L0, L0[sec - 1]]),
                               np.concatenate([r, r[sec - 1]]), True)
    # Section base frames in the world: Rb[i], ob[i] = frame of P_{i} (P_0 = base).
    Rb = np.empty((N + 1, 3, 3))
    ob = np.empty((N + 1, 3))
    Rb[0] = _EYE
    ob[0] = (base_xy[0], base_xy[1], 0.0) if base_xy is not None else 0.0
    for i in range(N):
        ob[i + 1] = ob[i] + Rb[i] @ p[i]
        Rb[i + 1] = Rb[i] @ R[i]
    A = Rb[:N] @ dp[:N]          # world-frame ∂p_i/∂l at each section's own tip, (N, 3, 3)
    Om = Rb[:N] @ w[:N]          # world-frame angular velocity per unit l, (N, 3, 3)
    K = len(points)
    off = 2 if base_xy is not None else 0
    n = 3 * N + off
    Jp = np.zeros((K, 3, n))
    Ja = np.zeros((K, 3, n))
    pos = np.empty((K, 3))
    Rout = np.empty((K, 3, 3))
    for k in range(K):
        s = sec[k] - 1
        Rs = Rb[s]
        pt = ob[s] + Rs @ p[N + k]
        pos[k] = pt
        Rout[k] = Rs @ R[N + k]
        if s:
            # Earlier sections: ∂p_t/∂l_ij = A_ij + ω_ij × (p_t − o_i), Ja columns ω_ij.
            d = pt - ob[1 : s + 1]                               # (s, 3)
            cols = A[:s] + np.cross(Om[:s], d[:, :, None], axisa=1, axisb=1, axisc=1)
            Jp[k, :, off : off + 3 * s] = np.moveaxis(cols, 0, 1).reshape(3, 3 * s)
            Ja[k, :, off : off + 3 * s] = np.moveaxis(Om[:s], 0, 1).reshape(3, 3 * s)
        Jp[k, :, off + 3 * s : off + 3 * s + 3] = Rs @ dp[N + k]
        Ja[k, :, off + 3 * s : off + 3 * s + 3] = Rs @ w[N + k]
    if off:
        Jp[:, 0, 0] = 1.0
        Jp[:, 1, 1] = 1.0
    return pos, Jp, Ja, Rout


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
