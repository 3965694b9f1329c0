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


def dls_pinv(J: np.ndarray, damping: float) -> np.ndarray:
    """Damped pseudo-inverse J^T (J J^T + mu^2 I)^-1 of a (k, n) matrix, shape (n, k); ||.|| <= 1/(2 mu)."""
    k = J.shape[0]
    A = J @ J.T
    A.flat[:: k + 1] += damping * damping
    return np.linalg.solve(A, J).T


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


def task_priority(J_t, pdot_t, J_b=None, pdot_b=None, lam_b=0.0, z=None, damping=0.02, _tip_terms=None):
    """Eqs. (22)-(24) with the smooth blending of Eq. (25), unconstrained.

    q_dot = J_t^+ p_t + lam_b Jt~^+ (p_b - J_b J_t^+ p_t) + lam_b N_t (I - Jt~^+ Jt~) z + (1 - lam_b) N_t z,
    N_t = I - J_t^+ J_t, Jt~ = J_b N_t. The pseudo-inverses that map task velocities are damped
    (bounded); the tip's projector N_t is exact (from the SVD), so the lower-priority terms never
    disturb the tip task; I - Jt~^+ Jt~ (which only guards the body task from z) uses the damped one.
    Shapes: J_t, J_b (3, n); pdot (3,); z (n,) or None.
    Returns (q_dot_t, q_dot_low): the tip term and the sum of the lower-priority terms, each (n,).
    """
    if (J_b is None or lam_b == 0.0) and z is None:
        return dls_pinv(J_t, damping) @ pdot_t, np.zeros(J_t.shape[1])
    Jt_pinv, N_t = _svd_terms(J_t, damping) if _tip_terms is None else _tip_terms
    qt = Jt_pinv @ pdot_t                                     # (22) q_dot_t
    low = np.zeros_like(qt)
    if J_b is not None and lam_b > 0.0:
        Jtil = J_b @ N_t
        Jtil_pinv = dls_pinv(Jtil, damping)
        low += lam_b * (Jtil_pinv @ (pdot_b - J_b @ qt))      # (22) q_dot_b
        if z is not None:
            Nz = z - Jtil_pinv @ (Jtil @ z)                   # (I - Jt~^+ Jt~) z, damped (lowest task)
            low += N_t @ (lam_b * Nz + (1.0 - lam_b) * z)     # (22) q_dot_c1 + (23) q_dot_c2
    elif z is not None:
        low += N_t @ z                                        # (23) q_dot_c2, lam_c2 = 1
    return qt, low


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
    x = np.clip(np.zeros(n), lo, hi)
    if warm is None:
        at_lo = np.zeros(n, bool)
        at_hi = np.zeros(n, bool)
    else:
        at_lo = warm[0] & np.isfinite(lo)
        at_hi = warm[1] & np.isfinite(hi) & ~at_lo
        x[at_lo], x[at_hi] = lo[at_lo], hi[at_hi]
    tol = 1e-12 * (1.0 + float(np.abs(b).max(initial=0.0)))
    mu2 = damping * damping
    for _ in range(max_iter or 4 * n + 4):
        fixed = at_lo | at_hi
        free = ~fixed
        cand = x.copy()
        if free.any():
            Af = A[:, free]
            M = Af @ Af.T
            M.flat[:: k + 1] += mu2
            r = b - A[:, fixed] @ x[fixed]
            cand[free] = Af.T @ np.linalg.solve(M, r)
        step = cand - x
        over = free & ((cand > hi + tol) | (cand < lo - tol))
        if over.any():
            # Step toward cand until the first bound (x stays feasible), then fix that column.
            with np.errstate(divide="ignore", invalid="ignore"):
                lim = np.where(step > 0, (hi - x) / step, (lo - x) / step)
            lim = np.where(over, lim, np.inf)
            j = int(np.argmin(lim))
            alpha = min(max(float(lim[j]), 0.0), 1.0)
            x = np.clip(x + alpha * step, lo, hi)
            if step[j] > 0:
                at_hi[j], x[j] = True, hi[j]
            else:
                at_lo[j], x[j] = True, lo[j]
            continue
        x = np.clip(cand, lo, hi)
        g = A.T @ (A @ x - b) + mu2 * x            # gradient; KKT: g >= 0 at lo, g <= 0 at hi
        bad = np.where(at_lo, -g, 0.0) + np.where(at_hi, g, 0.0)
        j = int(np.argmax(bad))
        if bad[j] <= tol:
            break
        at_lo[j] = at_hi[j] = False
    return x, at_lo | at_hi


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
    terms = _svd_terms(J_t, damping) if has_low else None
    qt = (dls_pinv(J_t, damping) if terms is None else terms[0]) @ pdot_t
    tip_ok = bool(np.all(qt >= lo) and np.all(qt <= hi))
    n_sat, scale, bound, ws = 0, 1.0, not tip_ok, None
    low = None
    if tip_ok and has_low:
        qt, low = task_priority(J_t, pdot_t, J_b, pdot_b, lam_b, z, damping, _tip_terms=terms)
        q = qt + low
        bound = not bool(np.all(q >= lo) and np.all(q <= hi))
    else:
        q = qt
    if bound:
        if limits == "clip":
            if has_low and not tip_ok:
                q = np.add(*task_priority(J_t, pdot_t, J_b, pdot_b, lam_b, z, damping, _tip_terms=terms))
            q = np.clip(q, lo, hi)
        else:
            sat = np.zeros(q.shape, bool)
            if not tip_ok:
                qt, sat = box_dls(J_t, pdot_t, lo, hi, damping, warm=warm)
                tol = 1e-12 * (1.0 + np.abs(qt))
                ws = (sat & (qt <= lo + tol), sat & (qt >= hi - tol))
            q, n_sat, scale = _lower_tasks(J_t, qt, sat, lo, hi, J_b, pdot_b, lam_b, z, damping, has_low,
                                           low if tip_ok else None)
    return q, {"limits_bound": bound, "n_saturated": n_sat, "lower_scale": scale,
               "tip_residual": float(np.linalg.norm(J_t @ q - pdot_t)), "warm": ws}


def _lower_tasks(J_t, qt, sat, lo, hi, J_b, pdot_b, lam_b, z, damping, has_low, low_all=None):
    """Steps 2-3 of :func:`resolve`: body and z terms over the free chambers, scaled into the box.
    ``low_all``: the terms already computed over all chambers (when none is saturated)."""
    n = qt.size
    if not has_low:
        return np.clip(qt, lo, hi), int(sat.sum()), 1.0
    use = ~sat
    pb = None if J_b is None else pdot_b - J_b @ qt
    scale = 1.0
    low = np.zeros(n)
    for i in range(n):
        if i == 0 and low_all is not None:
            low = low_all
        else:
            low = np.zeros(n)
        if low is not low_all and use.any():
            _, low[use] = task_priority(J_t[:, use], np.zeros(3), None if J_b is None else J_b[:, use], pb,
                                        lam_b, None if z is None else z[use], damping)
        scale, blocked = _scale_limit(qt, low, lo, hi)
        if scale >= 1.0 or not (blocked & use).any():
            break
        use &= ~blocked
    q = np.clip(qt + scale * low, lo, hi)
    return q, int((~use).sum()), scale


_BLOCK_RATIO = 0.25   # a chamber that lets the lower terms act at less than this fraction is left out


def _scale_limit(qt, low, lo, hi):
    """Largest s in [0, 1] with lo <= qt + s low <= hi (qt feasible), and the mask of the chambers
    that would cut s below 0.25 (on or next to a bound and pushed out): the next pass leaves them
    where the tip task puts them."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(low > 0, (hi - qt) / low, np.where(low < 0, (lo - qt) / low, np.inf))
    s = float(min(1.0, max(ratio.min(), 0.0)))
    return s, ratio < _BLOCK_RATIO
