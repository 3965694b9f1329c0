"""Redundancy resolution of the navigation policies (Sec. IV, Eqs. (22)-(25)), limit-aware. numpy only.

Tasks in priority order: 1) tip velocity, 2) active-point (body) velocity, 3) constraint avoidance z.
Pseudo-inverses are damped least squares, J^+ = J^T (J J^T + mu^2 I)^-1: each singular value sigma
maps to sigma / (sigma^2 + mu^2), so ||J^+|| <= 1 / (2 mu) everywhere (25 for mu = 0.02) and
directions with sigma << mu (the threshold) are suppressed instead of amplified. The paper's
undamped J^T (J J^T)^-1 is singular for J_b N_t near the base or when the tip task fixes the point.

Actuator limits: the rates must keep q + q_dot dt inside [q_min, q_max]. Clipping the solution of
(22)-(24) stalls the tip on a bound (sim3 starts with every chamber at l_min). :func:`resolve`
instead solves the tip task as a box-constrained damped least-squares problem (an exact active-set
method: saturated chambers are removed and the task is re-solved over the free ones, and a
saturated chamber is released when the optimality conditions ask for it), then resolves the body
and z tasks in the null space of the tip task over the free chambers, scaled down if needed so
the box still holds. When nothing binds the result is exactly (22)-(24).
"""

from __future__ import annotations

import math

import numpy as np


def blend_weight(r: float, r_l1: float, r_l2: float) -> float:
    """Eq. (25): lambda_b = 1 below r_l1, cos^2(pi/2 (r - r_l1)/(r_l2 - r_l1)) between, 0 from r_l2."""
    if r >= r_l2:
        return 0.0
    if r < r_l1:
        return 1.0
    return math.cos(0.5 * math.pi * (r - r_l1) / (r_l2 - r_l1)) ** 2


# --- 3x3 helpers in plain floats (a numpy call costs ~1 us; LAPACK's solve ~5 us at this size) ------
def _chol3(a00, a01, a02, a11, a12, a22):
    """Cholesky factor (l00, l10, l20, l11, l21, l22) of the symmetric 3x3 matrix
    [[a00, a01, a02], [., a11, a12], [., ., a22]] = L L^T, or None when it is not positive definite.
    (Cholesky, not cofactors: the damped matrices here are often nearly rank deficient plus mu^2 I,
    where the cofactors cancel.)"""
    if not a00 > 0.0:
        return None
    l00 = math.sqrt(a00)
    l10 = a01 / l00
    l20 = a02 / l00
    d1 = a11 - l10 * l10
    if not d1 > 0.0:
        return None
    l11 = math.sqrt(d1)
    l21 = (a12 - l20 * l10) / l11
    d2 = a22 - l20 * l20 - l21 * l21
    if not d2 > 0.0:
        return None
    return l00, l10, l20, l11, l21, math.sqrt(d2)


def _chol_solve3(L, r0, r1, r2):
    """y with L L^T y = r (forward and back substitution)."""
    l00, l10, l20, l11, l21, l22 = L
    x0 = r0 / l00
    x1 = (r1 - l10 * x0) / l11
    x2 = (r2 - l20 * x0 - l21 * x1) / l22
    y2 = x2 / l22
    y1 = (x1 - l21 * y2) / l11
    return [(x0 - l10 * y1 - l20 * y2) / l00, y1, y2]


def _tri_inv3(L):
    """L^-1 (nested list) of the lower-triangular factor of :func:`_chol3`."""
    l00, l10, l20, l11, l21, l22 = L
    i00, i11, i22 = 1.0 / l00, 1.0 / l11, 1.0 / l22
    return [[i00, 0.0, 0.0], [-l10 * i00 * i11, i11, 0.0],
            [(l10 * l21 - l11 * l20) * i00 * i11 * i22, -l21 * i11 * i22, i22]]


def _damped_chol(G, mu2):
    """:func:`_chol3` of G + mu^2 I for a 3x3 numpy G."""
    (a00, a01, a02), (_, a11, a12), (_, _, a22) = G.tolist()
    return _chol3(a00 + mu2, a01, a02, a11 + mu2, a12, a22 + mu2)


def _chol_inv3(g, tol):
    """(L^-1, det(G) / tr(G)^3) of the Cholesky factor G = L L^T of a symmetric 3x3 G (nested list),
    or None when G is not positive definite with det(G) > tol tr(G)^3 (then lambda_min / lambda_max
    >= det(G) / tr(G)^3 > tol)."""
    L = _chol3(g[0][0], g[0][1], g[0][2], g[1][1], g[1][2], g[2][2])
    if L is None:
        return None
    tr = g[0][0] + g[1][1] + g[2][2]
    ratio = (L[0] * L[3] * L[5]) ** 2 / (tr * tr * tr)
    if not ratio > tol:
        return None
    return _tri_inv3(L), ratio


def dls_pinv(J: np.ndarray, damping: float, _JJt=None) -> np.ndarray:
    """Damped pseudo-inverse J^T (J J^T + mu^2 I)^-1 of a (k, n) matrix, shape (n, k); ||.|| <= 1/(2 mu)."""
    k = J.shape[0]
    A = J @ J.T if _JJt is None else _JJt
    mu2 = damping * damping
    if k == 3:
        L = _damped_chol(A, mu2)
        if L is not None:
            Li = np.array(_tri_inv3(L))
            return (Li.T @ (Li @ J)).T            # (L^-T L^-1 J)^T
    A = A.copy()
    A.flat[:: k + 1] += mu2
    return np.linalg.solve(A, J).T


_RANK_TOL = 1e-10     # fast projector only when lambda_min/lambda_max of the Gram matrix exceeds this
_ONE_PASS_TOL = 1e-3  # and one Cholesky-QR pass when it exceeds this (orthogonality error ~ 1e3 eps)


def _svd_terms(J: np.ndarray, damping: float) -> tuple[np.ndarray, np.ndarray]:
    """From one SVD of J (k, n): its damped pseudo-inverse (n, k) and the exact null-space projector
    I - V_r V_r^T (n, n), rank r counting singular values above 1e-10 of the largest."""
    n = J.shape[1]
    if n == 0:
        return np.zeros((0, J.shape[0])), np.zeros((0, 0))
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    pinv = (Vt.T * (s / (s * s + damping * damping))) @ U.T
    r = int(np.count_nonzero(s > 1e-10 * s[0])) if s.size and s[0] > 0 else 0
    V = Vt[:r]
    N = -V.T @ V
    N.flat[:: n + 1] += 1.0
    return pinv, N


def _svd_projector(J: np.ndarray) -> np.ndarray:
    """I - V_r V_r^T (n, n) from the SVD of J, rank r counting singular values above 1e-10 of the largest."""
    n = J.shape[1]
    if n == 0:
        return np.zeros((0, 0))
    _, s, Vt = np.linalg.svd(J, full_matrices=False)
    r = int(np.count_nonzero(s > 1e-10 * s[0])) if s.size and s[0] > 0 else 0
    V = Vt[:r]
    N = -V.T @ V
    N.flat[:: n + 1] += 1.0
    return N


def null_projector(J: np.ndarray, _JJt=None, _zero=None) -> np.ndarray:
    """The exact null-space projector I - V_r V_r^T of J (k, n) (V_r: the right singular vectors of
    the r singular values above 1e-10 of the largest), shape (n, n).

    For a 3-row J of full rank r = min(3, n) with a well-conditioned Gram matrix (lambda_min /
    lambda_max > 1e-10, so rank r by the SVD's count too) it is computed without an SVD: zero when
    r = n; for n > 3, I - Q^T Q with Q the orthonormal rows from Cholesky-QR of J (Q = L^-1 J,
    the same row space; a second pass Q <- L2^-1 Q restores the orthogonality the first loses to the
    condition number, unless lambda_min/lambda_max > 1e-3 where that loss is below ~1e-13).
    Otherwise from the SVD (:func:`_svd_projector`).
    ``_zero``: what to return instead of that exact zero (n, n) matrix (a caller's shortcut).
    """
    k, n = J.shape
    if k == 3 and n > 0:
        if n >= 3:
            G = (J @ J.T if _JJt is None else _JJt).tolist()
            ch = _chol_inv3(G, _RANK_TOL)
            if ch is not None:
                if n == 3:
                    return np.zeros((3, 3)) if _zero is None else _zero
                Q = np.array(ch[0]) @ J
                if ch[1] <= _ONE_PASS_TOL:                        # not well conditioned: second pass
                    ch = _chol_inv3((Q @ Q.T).tolist(), _RANK_TOL)
                    Q = None if ch is None else np.array(ch[0]) @ Q
                if Q is not None:
                    N = Q.T @ Q
                    np.negative(N, out=N)
                    N.flat[:: n + 1] += 1.0
                    return N
        elif n == 1:
            c0, c1, c2 = J[:, 0].tolist()
            if c0 * c0 + c1 * c1 + c2 * c2 > 0.0:
                return np.zeros((1, 1)) if _zero is None else _zero
        else:
            (h00, h01), (_, h11) = (J.T @ J).tolist()
            tr = h00 + h11
            if h00 > 0.0 and h11 > 0.0 and h00 * h11 - h01 * h01 > _RANK_TOL * tr * tr:
                return np.zeros((2, 2)) if _zero is None else _zero
    return _svd_projector(J)


def _pinv_and_projector(J: np.ndarray, damping: float) -> tuple[np.ndarray, np.ndarray]:
    """(damped pseudo-inverse (n, k), exact null-space projector (n, n)) of J, the values of
    :func:`_svd_terms` (the damped form J^T (J J^T + mu^2 I)^-1 = V diag(s / (s^2 + mu^2)) U^T)."""
    if J.shape[1] == 0:
        return _svd_terms(J, damping)
    G = J @ J.T
    return dls_pinv(J, damping, G), null_projector(J, G)


def _low_terms(N_t, J_b, pb, lam_b, z, damping):
    """The lower-priority terms of (22)-(23) given the tip's projector N_t and the body target
    pb = pdot_b - J_b q_dot_t (J_b None or lam_b = 0: the body term is off; z None: no z term)."""
    n = N_t.shape[0]
    if J_b is not None and lam_b > 0.0:
        Jtil = J_b @ N_t
        # Jt~^+ x = Jt~^T (Jt~ Jt~^T + mu^2 I)^-1 x (dls_pinv), applied to pb and to Jt~ z at once.
        G = Jtil @ Jtil.T
        L = _damped_chol(G, damping * damping) if G.shape == (3, 3) else None
        if L is None:
            Jtil_pinv = dls_pinv(Jtil, damping)
            low = lam_b * (Jtil_pinv @ pb)                        # (22) q_dot_b
            if z is not None:
                Nz = z - Jtil_pinv @ (Jtil @ z)                   # (I - Jt~^+ Jt~) z, damped (lowest task)
                low += N_t @ (lam_b * Nz + (1.0 - lam_b) * z)     # (22) q_dot_c1 + (23) q_dot_c2
            return low
        y = _chol_solve3(L, *pb.tolist())
        if z is None:
            return lam_b * (Jtil.T @ np.array(y))                 # (22) q_dot_b
        c = _chol_solve3(L, *(Jtil @ z).tolist())
        Y = np.array([[y[0], c[0]], [y[1], c[1]], [y[2], c[2]]])
        T = Jtil.T @ Y                                            # [Jt~^+ pb, Jt~^+ Jt~ z]
        low = lam_b * T[:, 0]                                     # (22) q_dot_b
        Nz = z - T[:, 1]                                          # (I - Jt~^+ Jt~) z, damped (lowest task)
        low += N_t @ (lam_b * Nz + (1.0 - lam_b) * z)             # (22) q_dot_c1 + (23) q_dot_c2
        return low
    if z is not None:
        return N_t @ z                                            # (23) q_dot_c2, lam_c2 = 1
    return np.zeros(n)


def task_priority(J_t, pdot_t, J_b=None, pdot_b=None, lam_b=0.0, z=None, damping=0.02, _tip_terms=None):
    """Eqs. (22)-(24) with the smooth blending of Eq. (25), unconstrained.

    q_dot = J_t^+ p_t + lam_b Jt~^+ (p_b - J_b J_t^+ p_t) + lam_b N_t (I - Jt~^+ Jt~) z + (1 - lam_b) N_t z,
    N_t = I - J_t^+ J_t, Jt~ = J_b N_t. The pseudo-inverses that map task velocities are damped
    (bounded); the tip's projector N_t is exact (:func:`null_projector`), so the lower-priority terms
    never disturb the tip task; I - Jt~^+ Jt~ (which only guards the body task from z) uses the damped one.
    Shapes: J_t, J_b (3, n); pdot (3,); z (n,) or None.
    Returns (q_dot_t, q_dot_low): the tip term and the sum of the lower-priority terms, each (n,).
    """
    if (J_b is None or lam_b == 0.0) and z is None:
        return dls_pinv(J_t, damping) @ pdot_t, np.zeros(J_t.shape[1])
    Jt_pinv, N_t = _pinv_and_projector(J_t, damping) if _tip_terms is None else _tip_terms
    qt = Jt_pinv @ pdot_t                                     # (22) q_dot_t
    use_b = J_b is not None and lam_b > 0.0
    low = _low_terms(N_t, J_b if use_b else None, pdot_b - J_b @ qt if use_b else None, lam_b, z, damping)
    return qt, low


def _solve_dls3(Af: np.ndarray, r: np.ndarray, mu2: float) -> np.ndarray:
    """Af^T (Af Af^T + mu^2 I)^-1 r for a 3-row Af (the damped least-squares solution over its columns)."""
    L = _damped_chol(Af @ Af.T, mu2)
    if L is None:
        M = Af @ Af.T
        M.flat[::4] += mu2
        return Af.T @ np.linalg.solve(M, r)
    return Af.T @ np.array(_chol_solve3(L, *r.tolist()))


def _box_dls3(A, b, lo, hi, mu2, max_iter, warm):
    """:func:`box_dls` for a 3-row A in plain floats (the same steps; ~2x faster at n = 9)."""
    out = _box_dls3_lists(A.tolist(), b.tolist(), lo.tolist(), hi.tolist(), mu2, max_iter, warm)
    return None if out is None else (np.array(out[0]), np.array([s_i != 0 for s_i in out[1]]))


def _box_dls3_lists(A, b, lo_l, hi_l, mu2, max_iter, warm):
    """The float loop of :func:`_box_dls3` on lists: (x, state: -1 at lo, 1 at hi, 0 free) or None."""
    a0, a1, a2 = A
    b0, b1, b2 = b
    n = len(a0)
    x = [min(max(0.0, lo_i), hi_i) for lo_i, hi_i in zip(lo_l, hi_l)]
    st = [0] * n                      # -1: held at lo, 1: held at hi, 0: free
    if warm is not None:
        for i, (wl, wh) in enumerate(zip(warm[0].tolist(), warm[1].tolist())):
            if wl and math.isfinite(lo_l[i]):
                st[i], x[i] = -1, lo_l[i]
            elif wh and math.isfinite(hi_l[i]):
                st[i], x[i] = 1, hi_l[i]
    tol = 1e-12 * (1.0 + max(abs(b0), abs(b1), abs(b2)))
    for _ in range(max_iter or 4 * n + 4):
        free = [i for i in range(n) if not st[i]]
        cand = x[:]
        if free:
            # Damped solve over the free columns, the saturated ones at their bounds.
            r0, r1, r2 = b0, b1, b2
            m00 = m01 = m02 = m11 = m12 = m22 = 0.0
            for i in range(n):
                c0, c1, c2 = a0[i], a1[i], a2[i]
                if st[i]:
                    xi = x[i]
                    r0 -= c0 * xi
                    r1 -= c1 * xi
                    r2 -= c2 * xi
                else:
                    m00 += c0 * c0
                    m01 += c0 * c1
                    m02 += c0 * c2
                    m11 += c1 * c1
                    m12 += c1 * c2
                    m22 += c2 * c2
            L = _chol3(m00 + mu2, m01, m02, m11 + mu2, m12, m22 + mu2)
            if L is None:
                return None
            y0, y1, y2 = _chol_solve3(L, r0, r1, r2)
            for i in free:
                cand[i] = a0[i] * y0 + a1[i] * y1 + a2[i] * y2
        j, first = -1, math.inf          # the first bound met on the way to cand
        for i in free:
            c = cand[i]
            if c > hi_l[i] + tol:
                lim = (hi_l[i] - x[i]) / (c - x[i])
            elif c < lo_l[i] - tol:
                lim = (lo_l[i] - x[i]) / (c - x[i])
            else:
                continue
            if lim < first:
                j, first = i, lim
        if j >= 0:
            alpha = min(max(first, 0.0), 1.0)
            up = cand[j] - x[j] > 0
            x = [min(max(xi + alpha * (ci - xi), lo_i), hi_i) for xi, ci, lo_i, hi_i in zip(x, cand, lo_l, hi_l)]
            if up:
                st[j], x[j] = 1, hi_l[j]
            else:
                st[j], x[j] = -1, lo_l[j]
            continue
        x = [min(max(c, lo_i), hi_i) for c, lo_i, hi_i in zip(cand, lo_l, hi_l)]
        if len(free) == n:
            break                         # no multiplier to check
        e0, e1, e2 = -b0, -b1, -b2        # A x - b
        for i in range(n):
            xi = x[i]
            e0 += a0[i] * xi
            e1 += a1[i] * xi
            e2 += a2[i] * xi
        j, worst = -1, -math.inf          # KKT: gradient >= 0 at lo, <= 0 at hi
        for i in range(n):
            s_i = st[i]
            if s_i:
                g = a0[i] * e0 + a1[i] * e1 + a2[i] * e2 + mu2 * x[i]
                bad = -g if s_i < 0 else g
                if bad > worst:
                    j, worst = i, bad
        if worst <= tol:
            break
        st[j] = 0
    return x, st


def box_dls(A: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray, damping: float,
            max_iter: int | None = None, warm: tuple | None = None) -> tuple[np.ndarray, np.ndarray]:
    """min |A x - b|^2 + mu^2 |x|^2 subject to lo <= x <= hi (primal active-set method).

    Starts from the feasible x = clip(0); each iteration re-solves the damped problem over the free
    columns with the saturated ones fixed at their bounds, steps to the first bound it meets, or
    releases the saturated column whose multiplier has the wrong sign. Strictly convex, so it ends
    at the optimum in finitely many steps (bounded by max_iter, default 4n + 4).
    Args: A (k, n), b (k,), lo/hi (n,) with lo <= hi (infinite entries allowed); warm: optional
    (at_lo, at_hi) masks of a previous solution to start from (the same optimum, fewer iterations).
    Returns (x (n,), saturated (n,) bool: columns held at a bound).
    """
    k, n = A.shape
    if k == 3 and n:
        out = _box_dls3(A, b, lo, hi, damping * damping, max_iter, warm)
        if out is not None:
            return out
    x = np.minimum(np.maximum(0.0, lo), hi)                 # clip(0, lo, hi)
    if warm is None:
        at_lo = np.zeros(n, bool)
        at_hi = np.zeros(n, bool)
    else:
        at_lo = warm[0] & np.isfinite(lo)
        at_hi = warm[1] & np.isfinite(hi) & ~at_lo
        x[at_lo], x[at_hi] = lo[at_lo], hi[at_hi]
    tol = 1e-12 * (1.0 + max(map(abs, b.tolist()), default=0.0))
    hi_tol, lo_tol = hi + tol, lo - tol
    mu2 = damping * damping
    for _ in range(max_iter or 4 * n + 4):
        fixed = at_lo | at_hi
        any_fixed = fixed.any()
        if not any_fixed:
            free = ~fixed
            cand = (_solve_dls3(A, b, mu2) if k == 3 else _solve_dls(A, b, mu2)) if n else x.copy()
        else:
            free = ~fixed
            cand = x.copy()
            if free.any():
                Af = A[:, free]
                r = b - A[:, fixed] @ x[fixed]
                cand[free] = _solve_dls3(Af, r, mu2) if k == 3 else _solve_dls(Af, r, mu2)
        over = (cand > hi_tol) | (cand < lo_tol)
        over &= free
        if over.any():
            # Step toward cand until the first bound (x stays feasible), then fix that column.
            step = cand - x
            idx = np.flatnonzero(over)
            so = step[idx]
            lim = np.where(so > 0, hi[idx] - x[idx], lo[idx] - x[idx]) / so
            m = int(np.argmin(lim))
            j = int(idx[m])
            alpha = min(max(float(lim[m]), 0.0), 1.0)
            x = np.minimum(np.maximum(x + alpha * step, lo), hi)
            if step[j] > 0:
                at_hi[j], x[j] = True, hi[j]
            else:
                at_lo[j], x[j] = True, lo[j]
            continue
        x = np.minimum(np.maximum(cand, lo), hi)
        if not any_fixed:
            break                                           # no multiplier to check
        g = A.T @ (A @ x - b) + mu2 * x            # gradient; KKT: g >= 0 at lo, g <= 0 at hi
        bad = np.where(at_lo, -g, 0.0) + np.where(at_hi, g, 0.0)
        j = int(np.argmax(bad))
        if bad[j] <= tol:
            break
        at_lo[j] = at_hi[j] = False
    return x, at_lo | at_hi


def _solve_dls(Af, r, mu2):
    k = Af.shape[0]
    M = Af @ Af.T
    M.flat[:: k + 1] += mu2
    return Af.T @ np.linalg.solve(M, r)


def resolve(J_t, pdot_t, lo, hi, *, J_b=None, pdot_b=None, lam_b=0.0, z=None, damping=0.02,
            limits="active_set", tip_only=False, warm=None):
    """Actuator rates for the task hierarchy of Eqs. (22)-(24) inside the rate box [lo, hi].

    Args:
        J_t (3, n), pdot_t (3,): tip Jacobian and commanded tip velocity.
        lo, hi (n,): rate bounds, e.g. max((q_min - q)/dt, -qdot_max) and min((q_max - q)/dt, qdot_max).
        J_b (3, n), pdot_b (3,), lam_b: active-point task and its weight of Eq. (25), or None.
        z (n,): constraint-avoidance vector, or None.  damping: mu of :func:`dls_pinv`.
        limits: "active_set" (limit-aware) or "clip" (clip-only, the baseline that stalls on a bound).
        tip_only: q_dot = q_dot_t only (the paper's two-segment prototype).
        warm: info["warm"] of the previous step (speeds the box problem up; same result).
    Returns:
        (q_dot (n,), info) with info keys limits_bound (bool), n_saturated, lower_scale (the
        factor applied to the body and z terms), tip_residual |J_t q_dot - pdot_t|, warm.

    Limit-aware resolution (``limits="active_set"``), used only when the plain result leaves the box:
    1. the tip task alone as the box problem :func:`box_dls` (exact; the unconstrained J_t^+ p_t
       when that is feasible), which removes the saturated chambers and re-solves over the free ones;
    2. the body and z terms of (22)-(23) over the chambers left free, in the exact null space of the
       tip task restricted to them; chambers on (or next to) a bound that these terms push further
       out (they would allow less than a quarter of the terms) are removed and the terms re-solved;
    3. what still leaves the box scales the lower-priority terms down (never the tip term).
    """
    if tip_only:
        J_b, z = None, None
    has_low = (J_b is not None and lam_b > 0.0) or z is not None
    use_b = J_b is not None and lam_b > 0.0
    G = J_t @ J_t.T
    L = _damped_chol(G, damping * damping) if G.shape == (3, 3) else None
    if L is None:
        qt = dls_pinv(J_t, damping, G) @ pdot_t
    else:                                     # J_t^+ p_t = J_t^T ((J_t J_t^T + mu^2 I)^-1 p_t)
        qt = J_t.T @ np.array(_chol_solve3(L, *pdot_t.tolist()))
    tip_ok = bool((qt >= lo).all() and (qt <= hi).all())
    n_sat, scale, bound, ws = 0, 1.0, not tip_ok, None
    low = None

    def lower_all():                          # (22)-(23) over all chambers: task_priority's low
        return _low_terms(null_projector(J_t, G), J_b if use_b else None,
                          pdot_b - J_b @ qt if use_b else None, lam_b, z, damping)

    if tip_ok and has_low:
        low = lower_all()
        q = qt + low
        bound = not bool((q >= lo).all() and (q <= hi).all())
    else:
        q = qt
    if bound:
        if limits == "clip":
            if has_low and not tip_ok:
                q = qt + lower_all()
            q = np.minimum(np.maximum(q, lo), hi)
        else:
            sat = np.zeros(q.shape, bool)
            if not tip_ok:
                out = None
                if J_t.shape[0] == 3:
                    lo_l, hi_l = lo.tolist(), hi.tolist()
                    out = _box_dls3_lists(J_t.tolist(), pdot_t.tolist(), lo_l, hi_l, damping * damping,
                                          None, warm)
                if out is None:
                    qt, sat = box_dls(J_t, pdot_t, lo, hi, damping, warm=warm)
                    tol = 1e-12 * (1.0 + np.abs(qt))
                    ws = (sat & (qt <= lo + tol), sat & (qt >= hi - tol))
                else:                         # the same, on the float lists
                    x, st = out
                    qt, sat = np.array(x), np.array([s_i != 0 for s_i in st])
                    tol = [1e-12 * (1.0 + abs(x_i)) for x_i in x]
                    ws = (np.array([s_i != 0 and x_i <= lo_i + t for s_i, x_i, lo_i, t in zip(st, x, lo_l, tol)]),
                          np.array([s_i != 0 and x_i >= hi_i - t for s_i, x_i, hi_i, t in zip(st, x, hi_l, tol)]))
            q, n_sat, scale = _lower_tasks(J_t, qt, sat, lo, hi, J_b, pdot_b, lam_b, z, damping, has_low,
                                           low if tip_ok else None)
    res = J_t @ q - pdot_t
    return q, {"limits_bound": bound, "n_saturated": n_sat, "lower_scale": scale,
               "tip_residual": math.sqrt(float(res @ res)), "warm": ws}


def _lower_tasks(J_t, qt, sat, lo, hi, J_b, pdot_b, lam_b, z, damping, has_low, low_all=None):
    """Steps 2-3 of :func:`resolve`: body and z terms over the free chambers, scaled into the box.
    ``low_all``: the terms already computed over all chambers (when none is saturated)."""
    n = qt.size
    if not has_low:
        return np.minimum(np.maximum(qt, lo), hi), int(sat.sum()), 1.0
    use = ~sat
    use_b = J_b is not None and lam_b > 0.0
    pb = pdot_b - J_b @ qt if use_b else None
    scale = 1.0
    low = np.zeros(n)
    for i in range(n):
        if i == 0 and low_all is not None:
            low = low_all
        else:
            low = np.zeros(n)
            if use.any():
                # task_priority over the free chambers with a zero tip target: q_dot_t = 0 and
                # p_b - J_b q_dot_t = pb, so only the projector of the restricted J_t is needed.
                # A zero projector (as many free chambers as the tip task has rows, or fewer) leaves
                # these terms exactly zero.
                N = null_projector(J_t[:, use], _zero=False)
                if N is False:                # low = 0: scale 1, q = clip(qt + 0)
                    return np.minimum(np.maximum(qt, lo), hi), int(n - np.count_nonzero(use)), 1.0
                low[use] = _low_terms(N, J_b[:, use] if use_b else None, pb, lam_b,
                                      None if z is None else z[use], damping)
        scale, ratio = _scale_limit(qt, low, lo, hi)
        if scale >= 1.0:
            break
        blocked = np.array([x < _BLOCK_RATIO for x in ratio], bool)
        if not (blocked & use).any():
            break
        use &= ~blocked
    q = np.minimum(np.maximum(qt + scale * low, lo), hi)
    return q, int(n - np.count_nonzero(use)), scale


_BLOCK_RATIO = 0.25   # a chamber that lets the lower terms act at less than this fraction is left out


def _scale_limit(qt, low, lo, hi):
    """Largest s in [0, 1] with lo <= qt + s low <= hi (qt feasible), and each chamber's ratio (the
    s it allows): those below 0.25 (on or next to a bound and pushed out) are the ones the next pass
    leaves where the tip task puts them."""
    ratio = [(h - q) / d if d > 0 else ((lo_i - q) / d if d < 0 else math.inf)
             for q, d, lo_i, h in zip(qt.tolist(), low.tolist(), lo.tolist(), hi.tolist())]
    return float(min(1.0, max(min(ratio, default=math.inf), 0.0))), ratio


def halfspace_box(q0: np.ndarray, g: np.ndarray, b: float, lo: np.ndarray, hi: np.ndarray,
                  max_iter: int | None = None) -> tuple[np.ndarray, float]:
    """The point of the box [lo, hi] with g.q <= b closest to q0 (q0 inside the box).

    min |q - q0|^2 subject to g.q <= b, lo <= q <= hi: by the optimality conditions
    q(nu) = clip(q0 - nu g, lo, hi) for the multiplier nu >= 0 with g.q(nu) = b. h(nu) = g.q(nu) - b is
    convex, piecewise linear and non-increasing, so Newton's steps from nu = 0 never overshoot the
    root and end on it after at most one step per chamber that reaches a bound (the first step is
    the unconstrained correction q0 - (h(0)/|g|^2) g). When even the whole box leaves g.q > b
    (infeasible), the result is the box corner that minimises g.q. Returns (q, nu).
    """
    q0l, gl, lol, hil = q0.tolist(), g.tolist(), lo.tolist(), hi.tolist()
    nu = 0.0
    q = q0l
    for _ in range(max_iter or len(q0l) + 1):
        q = [min(max(x - nu * gi, a), c) for x, gi, a, c in zip(q0l, gl, lol, hil)]
        h = sum(gi * x for gi, x in zip(gl, q)) - b
        if h <= 1e-15 * (1.0 + abs(b)):
            break
        # slope of h: -|g|^2 over the chambers still free to move against g
        slope = sum(gi * gi for gi, x, a, c in zip(gl, q, lol, hil)
                    if (gi > 0.0 and x > a) or (gi < 0.0 and x < c))
        if slope <= 0.0:
            break                           # every chamber that could reduce g.q is on its bound
        nu += h / slope
    return np.array(q), nu


def guard_project(q0: np.ndarray, G: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                  max_sweeps: int = 100, tol: float = 1e-12) -> np.ndarray:
    """The point of the box [lo, hi] with G q <= b (row-wise) closest to q0 (q0 inside the box).

    One row: :func:`halfspace_box`, exact. Several: Dykstra's alternating projections onto the sets
    {g_i.q <= b_i} within the box (each by :func:`halfspace_box`), which converge to the projection
    onto their intersection; stopped when no row is violated by more than ``tol`` (1 + |b_i|) and a
    sweep moves q by less than that, or after ``max_sweeps``. When the rows cannot all hold inside
    the box the result stays in the box (the last row projected holds). G (k, n), b (k,).
    """
    k = G.shape[0]
    if k == 1:
        return halfspace_box(q0, G[0], float(b[0]), lo, hi)[0]
    x = q0.copy()
    incr = np.zeros((k, q0.size))
    for _ in range(max_sweeps):
        moved = 0.0
        for i in range(k):
            y = x + incr[i]
            z = halfspace_box(y, G[i], float(b[i]), lo, hi)[0]
            incr[i] = y - z
            moved = max(moved, float(np.max(np.abs(z - x))))
            x = z
        viol = G @ x - b
        if moved <= tol and float(np.max(viol - tol * (1.0 + np.abs(b)))) <= 0.0:
            break
    return x
