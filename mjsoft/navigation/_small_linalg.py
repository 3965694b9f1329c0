"""Small dense linear algebra of the redundancy resolution, in plain Python floats.

Each kernel replaces a numpy/LAPACK call whose fixed cost dominates at these sizes (3 task rows,
6-11 columns). Figures: ``timeit`` on sim3's tip Jacobian (3 x 9) on the project's 2-core x86-64
under load, so only the ratios carry over; the numpy forms they were checked against are the
oracles in tests/navigation/reference.py.
"""

from __future__ import annotations

import math

import numpy as np


def chol3(a00, a01, a02, a11, a12, a22):
    """Cholesky factor (l00, l10, l20, l11, l21, l22) of the symmetric 3x3 matrix
    [[a00, a01, a02], [., a11, a12], [., ., a22]] = L L^T, or None when it is not positive definite.
    (Cholesky, not cofactors: the damped matrices here are often nearly rank deficient plus mu^2 I,
    where the cofactors cancel.) With :func:`chol_solve3`: 4.5 us against 32 us for
    ``np.linalg.solve`` of the same damped 3 x 3 system."""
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


def chol_solve3(L, r0, r1, r2):
    """y with L L^T y = r (forward and back substitution)."""
    l00, l10, l20, l11, l21, l22 = L
    x0 = r0 / l00
    x1 = (r1 - l10 * x0) / l11
    x2 = (r2 - l20 * x0 - l21 * x1) / l22
    y2 = x2 / l22
    y1 = (x1 - l21 * y2) / l11
    return [(x0 - l10 * y1 - l20 * y2) / l00, y1, y2]


def tri_inv3(L):
    """L^-1 (nested list) of the lower-triangular factor of :func:`chol3`."""
    l00, l10, l20, l11, l21, l22 = L
    i00, i11, i22 = 1.0 / l00, 1.0 / l11, 1.0 / l22
    return [[i00, 0.0, 0.0], [-l10 * i00 * i11, i11, 0.0],
            [(l10 * l21 - l11 * l20) * i00 * i11 * i22, -l21 * i11 * i22, i22]]


def damped_chol3(G, mu2):
    """:func:`chol3` of G + mu^2 I for a 3x3 numpy G."""
    (a00, a01, a02), (_, a11, a12), (_, _, a22) = G.tolist()
    return chol3(a00 + mu2, a01, a02, a11 + mu2, a12, a22 + mu2)


def chol_inv3(g, tol):
    """(L^-1, det(G) / tr(G)^3) of the Cholesky factor G = L L^T of a symmetric 3x3 G (nested list),
    or None when G is not positive definite with det(G) > tol tr(G)^3 (then lambda_min / lambda_max
    >= det(G) / tr(G)^3 > tol)."""
    L = chol3(g[0][0], g[0][1], g[0][2], g[1][1], g[1][2], g[2][2])
    if L is None:
        return None
    tr = g[0][0] + g[1][1] + g[2][2]
    ratio = (L[0] * L[3] * L[5]) ** 2 / (tr * tr * tr)
    if not ratio > tol:
        return None
    return tri_inv3(L), ratio


def dls_pinv(J: np.ndarray, damping: float, JJt=None) -> np.ndarray:
    """Damped pseudo-inverse J^T (J J^T + mu^2 I)^-1 of a (k, n) matrix, shape (n, k); ||.|| <= 1/(2 mu).

    For k = 3 from the float Cholesky factor (34 us at 3 x 9, against 94 us for the SVD form
    V diag(s / (s^2 + mu^2)) U^T); else ``np.linalg.solve``. ``JJt``: J J^T when the caller has it.
    """
    k = J.shape[0]
    A = J @ J.T if JJt is None else JJt
    mu2 = damping * damping
    if k == 3:
        L = damped_chol3(A, mu2)
        if L is not None:
            Li = np.array(tri_inv3(L))
            return (Li.T @ (Li @ J)).T            # (L^-T L^-1 J)^T
    A = A.copy()
    A.flat[:: k + 1] += mu2
    return np.linalg.solve(A, J).T


_RANK_TOL = 1e-10     # fast projector only when lambda_min/lambda_max of the Gram matrix exceeds this
_ONE_PASS_TOL = 1e-3  # and one Cholesky-QR pass when it exceeds this (orthogonality error ~ 1e3 eps)


def svd_projector(J: np.ndarray) -> np.ndarray:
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


def null_projector(J: np.ndarray, JJt=None, zero=None) -> np.ndarray:
    """The exact null-space projector I - V_r V_r^T of J (k, n) (V_r: the right singular vectors of
    the r singular values above 1e-10 of the largest), shape (n, n).

    For a 3-row J of full rank r = min(3, n) with a well-conditioned Gram matrix (lambda_min /
    lambda_max > 1e-10, so rank r by the SVD's count too) it is computed without an SVD: zero when
    r = n; for n > 3, I - Q^T Q with Q the orthonormal rows from Cholesky-QR of J (Q = L^-1 J,
    the same row space; a second pass Q <- L2^-1 Q restores the orthogonality the first loses to the
    condition number, unless lambda_min/lambda_max > 1e-3 where that loss is below ~1e-13).
    Otherwise from the SVD (:func:`svd_projector`).
    ``zero``: what to return instead of that exact zero (n, n) matrix (a caller's shortcut).
    51 us at 3 x 9 by Cholesky-QR, against 105 us from the SVD.
    """
    k, n = J.shape
    if k == 3 and n > 0:
        if n >= 3:
            G = (J @ J.T if JJt is None else JJt).tolist()
            ch = chol_inv3(G, _RANK_TOL)
            if ch is not None:
                if n == 3:
                    return np.zeros((3, 3)) if zero is None else zero
                Q = np.array(ch[0]) @ J
                if ch[1] <= _ONE_PASS_TOL:                        # not well conditioned: second pass
                    ch = chol_inv3((Q @ Q.T).tolist(), _RANK_TOL)
                    Q = None if ch is None else np.array(ch[0]) @ Q
                if Q is not None:
                    N = Q.T @ Q
                    np.negative(N, out=N)
                    N.flat[:: n + 1] += 1.0
                    return N
        elif n == 1:
            c0, c1, c2 = J[:, 0].tolist()
            if c0 * c0 + c1 * c1 + c2 * c2 > 0.0:
                return np.zeros((1, 1)) if zero is None else zero
        else:
            (h00, h01), (_, h11) = (J.T @ J).tolist()
            tr = h00 + h11
            if h00 > 0.0 and h11 > 0.0 and h00 * h11 - h01 * h01 > _RANK_TOL * tr * tr:
                return np.zeros((2, 2)) if zero is None else zero
    return svd_projector(J)


def box_dls3(A, b, lo_l, hi_l, mu2, max_iter=None, warm=None):
    """The primal active-set method of :func:`mjsoft.navigation.redundancy.box_dls` for a 3-row A,
    on nested lists (A as 3 rows, b, lo_l, hi_l; warm: numpy masks (at_lo, at_hi) or None).

    Returns (x, state) with state -1 at lo, 1 at hi, 0 free; None when a damped 3 x 3 system is
    not positive definite (only with non-finite input). 287 us against 835 us for the numpy loop,
    from l_min with a goal below the start (three saturated chambers).
    """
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
            L = chol3(m00 + mu2, m01, m02, m11 + mu2, m12, m22 + mu2)
            if L is None:
                return None
            y0, y1, y2 = chol_solve3(L, r0, r1, r2)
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
