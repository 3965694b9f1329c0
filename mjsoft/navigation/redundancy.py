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
the box still holds. When nothing binds the result is exactly (22)-(24). The guard's barriers
(:func:`guard_project`, docs/navigation.md "Body guard") come after. The small dense kernels
(3 x 3 Cholesky, the projector, the float active-set loop) live in :mod:`._small_linalg`.
"""

from __future__ import annotations

import math

import numpy as np

from mjsoft.navigation._small_linalg import box_dls3, chol_solve3, damped_chol3, dls_pinv, null_projector


def blend_weight(r: float, r_l1: float, r_l2: float) -> float:
    """Eq. (25): lambda_b = 1 below r_l1, cos^2(pi/2 (r - r_l1)/(r_l2 - r_l1)) between, 0 from r_l2."""
    if r >= r_l2:
        return 0.0
    if r < r_l1:
        return 1.0
    return math.cos(0.5 * math.pi * (r - r_l1) / (r_l2 - r_l1)) ** 2


def _low_terms(N_t, J_b, pb, lam_b, z, damping):
    """The lower-priority terms of (22)-(23) given the tip's projector N_t and the body target
    pb = pdot_b - J_b q_dot_t (J_b None or lam_b = 0: the body term is off; z None: no z term)."""
    n = N_t.shape[0]
    if J_b is not None and lam_b > 0.0:
        Jtil = J_b @ N_t
        # Jt~^+ x = Jt~^T (Jt~ Jt~^T + mu^2 I)^-1 x (dls_pinv), applied to pb and to Jt~ z at once.
        G = Jtil @ Jtil.T
        L = damped_chol3(G, damping * damping) if G.shape == (3, 3) else None
        if L is None:
            Jtil_pinv = dls_pinv(Jtil, damping)
            low = lam_b * (Jtil_pinv @ pb)                        # (22) q_dot_b
            if z is not None:
                Nz = z - Jtil_pinv @ (Jtil @ z)                   # (I - Jt~^+ Jt~) z, damped (lowest task)
                low += N_t @ (lam_b * Nz + (1.0 - lam_b) * z)     # (22) q_dot_c1 + (23) q_dot_c2
            return low
        y = chol_solve3(L, *pb.tolist())
        if z is None:
            return lam_b * (Jtil.T @ np.array(y))                 # (22) q_dot_b
        c = chol_solve3(L, *(Jtil @ z).tolist())
        Y = np.array([[y[0], c[0]], [y[1], c[1]], [y[2], c[2]]])
        T = Jtil.T @ Y                                            # [Jt~^+ pb, Jt~^+ Jt~ z]
        low = lam_b * T[:, 0]                                     # (22) q_dot_b
        Nz = z - T[:, 1]                                          # (I - Jt~^+ Jt~) z, damped (lowest task)
        low += N_t @ (lam_b * Nz + (1.0 - lam_b) * z)             # (22) q_dot_c1 + (23) q_dot_c2
        return low
    if z is not None:
        return N_t @ z                                            # (23) q_dot_c2, lam_c2 = 1
    return np.zeros(n)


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
    L = damped_chol3(G, damping * damping) if G.shape == (3, 3) else None
    if L is None:
        qt = dls_pinv(J_t, damping, G) @ pdot_t
    else:                                     # J_t^+ p_t = J_t^T ((J_t J_t^T + mu^2 I)^-1 p_t)
        qt = J_t.T @ np.array(chol_solve3(L, *pdot_t.tolist()))
    tip_ok = bool((qt >= lo).all() and (qt <= hi).all())
    n_sat, scale, bound, ws = 0, 1.0, not tip_ok, None
    low = None

    def lower_all():                          # the terms of (22)-(23) over all chambers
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
            if not tip_ok:                    # step 1
                qt, sat, ws = box_dls(J_t, pdot_t, lo, hi, damping, warm=warm)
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
                # Eqs. (22)-(23) over the free chambers with a zero tip target: q_dot_t = 0 and
                # p_b - J_b q_dot_t = pb, so only the projector of the restricted J_t is needed.
                # A zero projector (as many free chambers as the tip task has rows, or fewer) leaves
                # these terms exactly zero.
                N = null_projector(J_t[:, use], zero=False)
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


def box_dls(A: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray, damping: float,
            max_iter: int | None = None, warm: tuple | None = None) -> tuple:
    """min |A x - b|^2 + mu^2 |x|^2 subject to lo <= x <= hi (primal active-set method).

    Starts from the feasible x = clip(0); each iteration re-solves the damped problem over the free
    columns with the saturated ones fixed at their bounds, steps to the first bound it meets, or
    releases the saturated column whose multiplier has the wrong sign. Strictly convex, so it ends
    at the optimum in finitely many steps (bounded by max_iter, default 4n + 4).
    Args: A (k, n), b (k,), lo/hi (n,) with lo <= hi (infinite entries allowed); warm: optional
    (at_lo, at_hi) masks of a previous solution to start from (the same optimum, fewer iterations).
    Returns (x (n,), saturated (n,) bool: columns held at a bound, the working set (at_lo, at_hi)
    to start the next problem from).
    """
    k, n = A.shape
    if k == 3 and n:                                        # the float kernel (same steps, ~3x faster)
        lo_l, hi_l = lo.tolist(), hi.tolist()
        out = box_dls3(A.tolist(), b.tolist(), lo_l, hi_l, damping * damping, max_iter, warm)
        if out is not None:
            x, st = out
            tol = [1e-12 * (1.0 + abs(x_i)) for x_i in x]
            return np.array(x), np.array([s_i != 0 for s_i in st]), (
                np.array([s_i != 0 and x_i <= a + t for s_i, x_i, a, t in zip(st, x, lo_l, tol)]),
                np.array([s_i != 0 and x_i >= c - t for s_i, x_i, c, t in zip(st, x, hi_l, tol)]))
    # More rows (the guard's barriers stacked on the tip task): the same method on numpy arrays.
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
            cand = _solve_dls(A, b, mu2) if n else x.copy()
        else:
            free = ~fixed
            cand = x.copy()
            if free.any():
                Af = A[:, free]
                r = b - A[:, fixed] @ x[fixed]
                cand[free] = _solve_dls(Af, r, mu2)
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
    sat = at_lo | at_hi
    tol = 1e-12 * (1.0 + np.abs(x))
    return x, sat, (sat & (x <= lo + tol), sat & (x >= hi - tol))


def _solve_dls(Af, r, mu2):
    k = Af.shape[0]
    M = Af @ Af.T
    M.flat[:: k + 1] += mu2
    return Af.T @ np.linalg.solve(M, r)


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
