"""numpy forms of the modal kinematics, kept as test oracles for :mod:`mjsoft.kinematics`.

Written independently of the package's float path: the exact section transform uses numpy's sinc
(no series switch), the paper's modal model is its truncated Taylor polynomial of a given total
degree (the paper uses 11), and the Jacobians are central differences of these transforms. Each is
checked against the 60-digit vectors in tests/data/modal_vectors.json.
"""

from __future__ import annotations

import math

import numpy as np

_EYE = np.eye(3)


def _bend_arrays(l: np.ndarray, r: np.ndarray):
    """(u, v, mean length change) per section, l (B, 3)."""
    u = (l[:, 1] + l[:, 2] - 2.0 * l[:, 0]) / (3.0 * r)
    v = (l[:, 2] - l[:, 1]) / (math.sqrt(3.0) * r)
    return u, v, l.sum(axis=1) / 3.0


def _hat_uv(xu: np.ndarray, xv: np.ndarray) -> np.ndarray:
    """W = hat(omega), omega = (-xv, xu, 0) (Eq. (6)), shape (B, 3, 3)."""
    W = np.zeros((len(xu), 3, 3))
    W[:, 0, 2], W[:, 1, 2] = xu, xv
    W[:, 2, 0], W[:, 2, 1] = -xu, -xv
    return W


def _exact_terms(l, xi, L0, r):
    """Exact section terms (Rodrigues with numpy's sinc): R (B, 3, 3), p (B, 3)."""
    u, v, m = _bend_arrays(l, r)
    xu, xv = xi * u, xi * v
    a = np.hypot(xu, xv)
    S = np.sinc(a / np.pi)                       # sin(a)/a
    C = 0.5 * np.sinc(a / (2.0 * np.pi)) ** 2    # (1 - cos a)/a²
    W = _hat_uv(xu, xv)
    R = _EYE + S[:, None, None] * W + C[:, None, None] * (W @ W)
    sx = (L0 + m) * xi
    return R, np.stack([sx * xu * C, sx * xv * C, sx * S], axis=1)


def _series_terms(l, xi, L0, r, order: int):
    """The paper's modal polynomial: total-degree-≤order Taylor series in l. Batched."""
    u, v, m = _bend_arrays(l, r)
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
    W = _hat_uv(xi * u, xi * v)
    R = _EYE + s_w[:, None, None] * W + c_w2[:, None, None] * (W @ W)
    x2 = xi * xi
    cx = L0 * c_L0 + m * c_w2
    return R, np.stack([x2 * u * cx, x2 * v * cx, xi * (L0 * s_L0 + m * s_w)], axis=1)


def _terms(l, xi, L0, r, order):
    args = (np.asarray(l, float).reshape(-1, 3), np.asarray(xi, float), np.asarray(L0, float),
            np.asarray(r, float))
    return _exact_terms(*args) if order is None else _series_terms(*args, int(order))


def section_transform(l, xi: float, L0: float, r: float, order: int | None = None) -> np.ndarray:
    """(4, 4) transform of one section from its base to xi: exact (order None) or the series of that order."""
    R, p = _terms(l, [xi], [L0], [r], order)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R[0], p[0]
    return T


def point_transform(arm, q, section: int, xi: float, base_xy=None, order: int | None = None) -> np.ndarray:
    """Eq. (21): the chained (4, 4) pose of the point (section, xi), exact or the series of that order."""
    ql = np.asarray(q, dtype=float).reshape(arm.n_segments, 3)[:section]
    xis = np.ones(section)
    xis[-1] = xi
    R, p = _terms(ql, xis, arm.L0[:section], arm.r[:section], order)
    T = np.eye(4)
    if base_xy is not None:
        T[0, 3], T[1, 3] = base_xy
    for Ri, pi in zip(R, p):
        T[:3, 3] = T[:3, 3] + T[:3, :3] @ pi
        T[:3, :3] = T[:3, :3] @ Ri
    return T


def central_jacobians(arm, q, section: int, xi: float, base_xy=None, h: float = 1e-6):
    """Central-difference position and spatial angular Jacobians of the point, each (3, 3N) (or
    (3, 3N+2) with the base columns first); angular columns vee(∂R/∂q_l Rᵀ)."""
    q = np.asarray(q, dtype=float)
    R0 = point_transform(arm, q, section, xi, base_xy)[:3, :3]
    Jp, Ja = [], []
    if base_xy is not None:
        Jp += [np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])]
        Ja += [np.zeros(3), np.zeros(3)]
    for j in range(q.size):
        dq = np.zeros_like(q)
        dq[j] = h
        Tp = point_transform(arm, q + dq, section, xi, base_xy)
        Tm = point_transform(arm, q - dq, section, xi, base_xy)
        Jp.append((Tp[:3, 3] - Tm[:3, 3]) / (2 * h))
        M = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ R0.T
        Ja.append(0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]]))
    return np.stack(Jp, axis=1), np.stack(Ja, axis=1)
