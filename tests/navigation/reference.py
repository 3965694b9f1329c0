"""numpy and SVD definitions of the navigation formulas: the oracles the production kernels are checked against.

Written as the equations read (docs/navigation.md), on numpy 3-vectors, with the same rules for the
cases the paper leaves open. Production runs the float kernels of mjsoft.navigation.fields and the
Cholesky kernels of mjsoft.navigation._small_linalg; these are never called by it.
"""

import math

import numpy as np

from mjsoft.navigation import so3


def norm(v):
    return math.sqrt(float(v @ v))


# --- fields, Eqs. (7)-(20) -----------------------------------------------------------------------
def direction(v, r_g, v_eps=1e-9):
    """Eq. (17)'s d: v / |v| when |v| > v_eps, else r_g / |r_g| (also l_a of (7)-(10)). Returns (d, |v|)."""
    s = norm(v)
    if s > v_eps:
        return v / s, s
    return so3.unit(r_g)[0], s


def artificial_current(l_a, n, head_on_sin=0.0, hint=None):
    """Eq. (7) with the head-on rule."""
    l_o = l_a - float(l_a @ n) * n
    s = norm(l_o)
    if s >= head_on_sin:
        return l_o
    t = l_o / s if s > 1e-9 else so3.perpendicular(n, hint)
    return head_on_sin * t


def project_xy(l_o, only_if_up):
    """Sec. IV: the current projected into the xy plane (only when it points up, for the tip)."""
    if only_if_up and l_o[2] <= 0.0:
        return l_o
    return np.array([l_o[0], l_o[1], 0.0])


def boundary_gain(r, v, r_l):
    """Eq. (9)."""
    return v / max(r, 1e-6) if r < r_l else 0.0


def boundary_field(l_a, l_o, c, f):
    """Eq. (8): c l_a x (l_o x l_a) f."""
    return c * f * np.cross(l_a, np.cross(l_o, l_a))


def inverse_square_gain(r, k, r0):
    """Eq. (11) / Khatib: k (1/r - 1/r0) / r^2 inside r0."""
    if r >= r0:
        return 0.0
    r = max(r, 1e-6)
    return k * (1.0 / r - 1.0 / r0) / r**2


def avoidance_field(l_a, n, l_o, f):
    """Eq. (10) with l_o_perp = -l_o: l_a x (n x (-l_o)) f."""
    return f * np.cross(l_a, np.cross(n, -l_o))


def geometric_control(v, r_g, r_ref, K_omega):
    """Eqs. (14)-(16) from the numpy rotations."""
    u, speed = so3.unit(v)
    g, dist = so3.unit(r_g)
    if speed <= 1e-9 or dist == 0.0:
        return np.zeros(3)
    R_v = so3.rotation_to(r_ref, u, hint=g)
    R_g = so3.rotation_to(r_ref, g, hint=u)
    w_g = -K_omega * so3.log(R_g.T @ R_v)
    return so3.hat(R_g @ w_g) @ v


def body_weights(p_a, r_o, l_o, p, p_g, r_l):
    """Eq. (19) and the 2-of-3 rule: (w_a, w_b, w_c, w_tot)."""
    r_ag = p_g - p_a
    w_a = int(float(r_ag @ r_o) >= 0.0)
    w_b = int(norm(l_o) > 1e-12 and float(r_ag @ l_o) >= 0.0)
    w_c = int(norm(p - p_g) >= r_l)
    return w_a, w_b, w_c, int(w_a + w_b + w_c >= 2)


def mfi_tip_field(p, v, p_g, r_o, prm):
    """Eq. (18) composed from the definitions above."""
    r_g = p_g - p
    l_a, speed = direction(v, r_g)
    F = np.zeros(3)
    if r_o is not None:
        n, r = so3.unit(r_o)
        if r > 0.0 and (r < prm.r_l or r < prm.r_b):
            l_o = artificial_current(l_a, n, prm.head_on_sin, r_g)
            l_ob = l_o if prm.tip_current_xy == "never" else project_xy(l_o, prm.tip_current_xy == "up")
            f_a = inverse_square_gain(r, prm.c_perp, prm.r_b)
            if prm.avoid_turn_cap:
                f_a *= min(speed / prm.v_d, 1.0)           # the slow-turning rule
            F = boundary_field(l_a, l_ob, prm.c, boundary_gain(r, speed, prm.r_l)) + \
                avoidance_field(l_a, n, l_o, f_a)
    if norm(r_g) >= prm.r_gl:
        return F + geometric_control(v, r_g, np.asarray(prm.r_ref), prm.K_omega) - prm.K_v * (speed - prm.v_d) * l_a
    return F - prm.K_P * (p - p_g) - prm.K_D * v                   # + Eq. (13)


def mfi_body_field(p_a, v_b, r_o, p, p_g, prm):
    """Eq. (20): (F_ob, (w_a, w_b, w_c, w_tot))."""
    n, r = so3.unit(r_o)
    u, speed = so3.unit(v_b)
    F, l_o = np.zeros(3), np.zeros(3)
    if speed > 1e-9:
        l_o = project_xy(artificial_current(u, n, prm.head_on_sin, p_g - p_a), False)
        F = boundary_field(u, l_o, prm.c, boundary_gain(r, speed, prm.r_l))
    w = body_weights(p_a, r_o, l_o, p, p_g, prm.r_l)
    return w[3] * F - inverse_square_gain(r, prm.c_perp, prm.r_b) * n, w


def apf_tip_field(p, v, p_g, r_o, prm):
    """Attraction, damping and the Khatib repulsion."""
    F = -prm.K_att * (p - p_g) - prm.K_damp * v
    if r_o is not None and norm(r_o) > 0.0:
        F = F - inverse_square_gain(norm(r_o), prm.eta, prm.rho0) * so3.unit(r_o)[0]
    return F


def integrate_velocity(v, F, dt, F_max, v_max):
    """Sec. IV with the speed-preserving rotation and the caps."""
    f = norm(F)
    if f > F_max:
        F = F * (F_max / f)
    s = norm(v)
    v_new = v + F * dt
    if s > 1e-9:
        u = v / s
        fpar = float(F @ u)
        e, fp = so3.unit(F - fpar * u)
        if fp > 0.0:
            a = min(fp * dt / s, 0.5 * math.pi)
            v_new = s * (math.cos(a) * u + math.sin(a) * e) + (fpar * dt) * u
    sn = norm(v_new)
    return v_new * (v_max / sn) if sn > v_max else v_new


# --- redundancy, Eqs. (22)-(25) ------------------------------------------------------------------
def svd_projector(J):
    """I - V_r V_r^T, rank r counting singular values above 1e-10 of the largest."""
    n = J.shape[1]
    _, s, Vt = np.linalg.svd(J, full_matrices=False)
    r = int(np.count_nonzero(s > 1e-10 * s[0])) if s[0] > 0 else 0
    return np.eye(n) - Vt[:r].T @ Vt[:r]


def svd_pinv(J, mu):
    """The damped pseudo-inverse V diag(s / (s^2 + mu^2)) U^T."""
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    return (Vt.T * (s / (s * s + mu * mu))) @ U.T


def task_priority(J_t, pdot_t, J_b, pdot_b, lam_b, z, mu):
    """Eqs. (22)-(24): (q_dot_t, the sum of the lower-priority terms), SVD throughout."""
    Jt_pinv, N_t = svd_pinv(J_t, mu), svd_projector(J_t)
    qt = Jt_pinv @ pdot_t
    Jtil = J_b @ N_t
    Jtil_pinv = svd_pinv(Jtil, mu)
    low = lam_b * (Jtil_pinv @ (pdot_b - J_b @ qt))
    Nz = z - Jtil_pinv @ (Jtil @ z)
    return qt, low + N_t @ (lam_b * Nz + (1.0 - lam_b) * z)
