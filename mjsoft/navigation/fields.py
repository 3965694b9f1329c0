"""Tip and body vector fields of the magnetic-field-inspired navigation (Sec. III) and of the APF
baseline. Pure functions on 3-vectors (world frame, SI units).

Notation (docs/navigation.md): r_o points from the robot point to the closest obstacle point,
n = r_o / |r_o|, l_a the unit velocity, r_g = p_g - p the point-to-goal vector. Fields are
accelerations (m/s^2): the policy integrates them, p_dot(t + dt) = p_dot(t) + F dt (Sec. IV).

The kernels work on 3-tuples of Python floats (a numpy call costs ~1 us on 3-vectors, the float
arithmetic of a whole 3-vector operation less); the four field functions take numpy arrays or
sequences and return numpy arrays. The numpy forms of Eq. (14) and the log of Eq. (15) serve the
rare branches (antiparallel vectors, rotations near pi). Test oracles: tests/navigation/reference.py.

Sign fixes against the printed equations (docs/navigation.md):
* Eq. (10): the avoidance current is l_o_perp = -l_o, which makes F_a a push away from the obstacle,
  orthogonal to the velocity: F_a = -f (n - (l_a.n) l_a) for the unprojected current.
* Eq. (20): F_b = (r_o / r) f points *into* the obstacle; the repulsion is -(r_o / r) f.
* Eq. (11)'s claim l_o^T F_a = 0 is false; the zero-work identity is l_a^T F_a = 0 (and l_a^T F = 0).
"""

from __future__ import annotations

import math

import numpy as np

from mjsoft.navigation import so3
from mjsoft.navigation.so3 import ANTI_EPS, EPS, PI_EPS

_R_MIN = 1e-6        # m, distances are floored here (contact: the direction is lost, gains stay finite)
_V_EPS = 1e-9        # m/s, below this speed there is no heading (Eq. (17)'s zero-velocity rule)


# --- 3-vector helpers ---------------------------------------------------------------------------
def _f3(v) -> list:
    """A 3-vector as a list of Python floats."""
    if type(v) is np.ndarray:
        return v.tolist()
    a, b, c = v
    return [float(a), float(b), float(c)]


def unit(x: float, y: float, z: float) -> tuple[tuple, float]:
    """((x, y, z) / s, s) with s = |(x, y, z)|, or ((0, 0, 0), 0) when s <= 1e-12."""
    s = math.sqrt(x * x + y * y + z * z)
    if s <= EPS:
        return (0.0, 0.0, 0.0), 0.0
    return (x / s, y / s, z / s), s


# --- Eqs. (7)-(12): obstacle fields ----------------------------------------------------------------
def artificial_current(l_a, n, head_on_sin: float = 0.0, hint=None) -> tuple:
    """Eq. (7): l_o = l_a - (l_a.n) n, the velocity direction projected on the obstacle surface.

    Head-on rule (l_a nearly parallel to n, where Eq. (7) gives l_o -> 0 and no field acts):
    |l_o| is kept at least ``head_on_sin``; its direction is that of l_o itself while defined, else
    the part of ``hint`` (the point-to-goal vector) orthogonal to n, else a fixed perpendicular.
    With head_on_sin = 0 this is Eq. (7) exactly. Float triples in and out.
    """
    a0, a1, a2 = l_a
    n0, n1, n2 = n
    d = a0 * n0 + a1 * n1 + a2 * n2
    o0, o1, o2 = a0 - d * n0, a1 - d * n1, a2 - d * n2
    s = math.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
    if s >= head_on_sin:
        return (o0, o1, o2)
    if s > 1e-9:
        t = (o0 / s, o1 / s, o2 / s)
    else:
        t = so3.perpendicular(np.array(n), None if hint is None else np.array(hint)).tolist()
    return (head_on_sin * t[0], head_on_sin * t[1], head_on_sin * t[2])


def boundary_gain(r: float, v: float, r_l: float) -> float:
    """Eq. (9): f = v / r inside r < r_l, else 0 (1/s). r is floored at 1 um (contact)."""
    return v / max(r, _R_MIN) if r < r_l else 0.0


def boundary_field(l_a, l_o, cf: float) -> tuple:
    """Eq. (8): F = c l_a x (l_o x l_a) f = c f (l_o - (l_a.l_o) l_a), cf = c f. Orthogonal to l_a."""
    a0, a1, a2 = l_a
    o0, o1, o2 = l_o
    d = a0 * o0 + a1 * o1 + a2 * o2
    return (cf * (o0 - d * a0), cf * (o1 - d * a1), cf * (o2 - d * a2))


def repulsion_gain(r: float, k: float, r0: float) -> float:
    """k (1/r - 1/r0) / r^2 inside r < r0, else 0 (m/s^2); r floored at 1 um.

    The avoidance gain f of Eq. (11) (k = c_perp, r0 = r_b; also F_b of Eq. (20)) and the APF's
    Khatib repulsion, |grad| of U = k/2 (1/r - 1/r0)^2 (k = eta, r0 = rho0).
    """
    if r >= r0:
        return 0.0
    r = max(r, _R_MIN)
    return k * (1.0 / r - 1.0 / r0) / (r * r)


def avoidance_field(l_a, n, l_o, f: float) -> tuple:
    """Eq. (10) with l_o_perp = -l_o: F_a = l_a x (n x (-l_o)) f = f ((l_a.n) l_o - (l_a.l_o) n).

    Orthogonal to l_a for any l_o; for Eq. (7)'s l_o it is -f (n - (l_a.n) l_a): away from the obstacle.
    """
    dn = l_a[0] * n[0] + l_a[1] * n[1] + l_a[2] * n[2]
    do = l_a[0] * l_o[0] + l_a[1] * l_o[1] + l_a[2] * l_o[2]
    return (f * (dn * l_o[0] - do * n[0]), f * (dn * l_o[1] - do * n[1]), f * (dn * l_o[2] - do * n[2]))


def body_weights(r_ag, r_o, l_o, d_goal: float, r_l: float) -> tuple[int, int, int, int]:
    """Eq. (19) and the 2-of-3 rule: (w_a, w_b, w_c, w_tot).

    w_a = [cos(alpha) >= 0], alpha = angle(r_ag, r_o): the obstacle lies toward the goal (occlusion);
    w_b = [cos(gamma) >= 0], gamma = angle(r_ag, l_o); rule: w_b = 0 when l_o = 0 (cos gamma undefined);
    w_c = [|p - p_g| >= r_l] with d_goal = |p - p_g|: the tip has not reached the goal (r_l as printed).
    """
    w_a = int(r_ag[0] * r_o[0] + r_ag[1] * r_o[1] + r_ag[2] * r_o[2] >= 0.0)
    w_b = int(math.sqrt(l_o[0] * l_o[0] + l_o[1] * l_o[1] + l_o[2] * l_o[2]) > EPS
              and r_ag[0] * l_o[0] + r_ag[1] * l_o[1] + r_ag[2] * l_o[2] >= 0.0)
    w_c = int(d_goal >= r_l)
    return w_a, w_b, w_c, int(w_a + w_b + w_c >= 2)


# --- Eqs. (14)-(16): geometric heading control ----------------------------------------------------
def _geometric_control_np(v, r_g, r_ref, K_omega):
    """:func:`geometric_control` from the numpy forms (its rare branches)."""
    v, r_g, r_ref = np.array(v), np.array(r_g), np.array(r_ref)
    (u, speed), (g, dist) = so3.unit(v), so3.unit(r_g)
    if speed <= _V_EPS or dist == 0.0:
        return (0.0, 0.0, 0.0)
    R_v = so3.rotation_to(r_ref, u, hint=g)
    R_g = so3.rotation_to(r_ref, g, hint=u)
    w_g = -K_omega * so3.log(R_g.T @ R_v)
    return tuple(so3.cross(R_g @ w_g, v).tolist())


def _rotation_rows(r, u, hint):
    """:func:`so3.rotation_to` on float triples, as 9 row-major entries; None in the antiparallel case."""
    r0, r1, r2 = r
    u0, u1, u2 = u
    c = r0 * u0 + r1 * u1 + r2 * u2
    w0, w1, w2 = r1 * u2 - r2 * u1, r2 * u0 - r0 * u2, r0 * u1 - r1 * u0
    if c >= 0.0:
        d = 1.0 + c                   # I + hat(w) + hat(w)^2 / (1 + cos phi)
        return (1.0 + (-w2 * w2 - w1 * w1) / d, -w2 + (w1 * w0) / d, w1 + (w2 * w0) / d,
                w2 + (w0 * w1) / d, 1.0 + (-w2 * w2 - w0 * w0) / d, -w0 + (w2 * w1) / d,
                -w1 + (w0 * w2) / d, w0 + (w1 * w2) / d, 1.0 + (-w1 * w1 - w0 * w0) / d)
    (h0, h1, h2), sw = unit(w0, w1, w2)
    if not sw > ANTI_EPS:
        return None
    k = 1.0 - c                       # I + hat(w) + (1 - cos phi)(w_hat w_hat^T - I)
    return (1.0 + k * (h0 * h0 - 1.0), -w2 + k * (h0 * h1), w1 + k * (h0 * h2),
            w2 + k * (h1 * h0), 1.0 + k * (h1 * h1 - 1.0), -w0 + k * (h1 * h2),
            -w1 + k * (h2 * h0), w0 + k * (h2 * h1), 1.0 + k * (h2 * h2 - 1.0))


def geometric_control(v, r_g, r_ref, K_omega: float) -> tuple:
    """Eqs. (14)-(16): F_gc = hat(w_ref) v, w_ref = R_g w_g, hat(w_g) = -K_omega log(R_g^T R_v).

    Turns v toward r_g without changing its speed (F_gc is orthogonal to v). Zero when |v| <= 1e-9 m/s
    or r_g = 0 (no heading to control). Float triples in and out.
    """
    u, speed = unit(*v)
    g, dist = unit(*r_g)
    if speed <= _V_EPS or dist == 0.0:
        return (0.0, 0.0, 0.0)
    Rv = _rotation_rows(r_ref, u, g)
    Rg = _rotation_rows(r_ref, g, u)
    if Rv is None or Rg is None:
        return _geometric_control_np(v, r_g, r_ref, K_omega)
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = Rg
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = Rv
    # M = R_g^T R_v: only its skew part and trace enter the log of Eq. (15).
    m00 = a00 * b00 + a10 * b10 + a20 * b20
    m11 = a01 * b01 + a11 * b11 + a21 * b21
    m22 = a02 * b02 + a12 * b12 + a22 * b22
    m01 = a00 * b01 + a10 * b11 + a20 * b21
    m02 = a00 * b02 + a10 * b12 + a20 * b22
    m10 = a01 * b00 + a11 * b10 + a21 * b20
    m12 = a01 * b02 + a11 * b12 + a21 * b22
    m20 = a02 * b00 + a12 * b10 + a22 * b20
    m21 = a02 * b01 + a12 * b11 + a22 * b21
    s0, s1, s2 = m21 - m12, m02 - m20, m10 - m01          # vee(M - M^T) = 2 sin(beta) a
    sin2 = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
    beta = math.atan2(sin2, m00 + m11 + m22 - 1.0)
    if beta < 1e-4:
        k = 0.5 + beta * beta / 12.0
    elif math.pi - beta > PI_EPS:
        k = beta / sin2
    else:                                                  # near pi: the axis from the symmetric part
        return _geometric_control_np(v, r_g, r_ref, K_omega)
    w0, w1, w2 = -K_omega * (k * s0), -K_omega * (k * s1), -K_omega * (k * s2)   # w_g
    x0 = a00 * w0 + a01 * w1 + a02 * w2                   # w_ref = R_g w_g, Eq. (16)
    x1 = a10 * w0 + a11 * w1 + a12 * w2
    x2 = a20 * w0 + a21 * w1 + a22 * w2
    v0, v1, v2 = v
    return (x1 * v2 - x2 * v1, x2 * v0 - x0 * v2, x0 * v1 - x1 * v0)


# --- Eq. (18) and Eq. (20): the tip and the active point -------------------------------------------
def mfi_tip_field(p, v, p_g, r_o, prm, heading: float = 1.0) -> tuple:
    """Eq. (18): the tip's total field F_t and its terms.

    Args:
        p: tip position (3,), m (measured).  v: tip velocity (3,), m/s (the integrated state).
        p_g: goal (3,), m.  r_o: tip -> closest obstacle point (3,), m, or None when nothing is sensed.
        prm: :class:`~mjsoft.navigation.params.MFIParams`.
        heading: scale of K_omega in the heading control (14)-(16) (the policy's follow rule).
    Returns:
        (F_t (3,), terms) with terms a dict of the parts F, F_a, F_gc, F_v, F_pd, l_o and flags.
    """
    p0, p1, p2 = _f3(p)
    v = _f3(v)
    g0, g1, g2 = _f3(p_g)
    r_g = (g0 - p0, g1 - p1, g2 - p2)
    dist_g = math.sqrt(r_g[0] * r_g[0] + r_g[1] * r_g[1] + r_g[2] * r_g[2])
    speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    # Eq. (17)'s d, also l_a of (7)-(10); zero-velocity rule: the goal direction.
    l_a = (v[0] / speed, v[1] / speed, v[2] / speed) if speed > _V_EPS else unit(*r_g)[0]
    F = F_a = l_o = None
    r = math.inf
    if r_o is not None:
        o = _f3(r_o)
        n, r = unit(*o)
        r_l, r_b = prm.r_l, prm.r_b
        if prm.goal_relax and dist_g < prm.r_gl:
            # Goal relaxation (not in the paper, docs/navigation.md "Goal relaxation"): in the PD region
            # the obstacle fields act only where the tip is closer to the sensed point than the goal is.
            d_go = math.sqrt((p0 + o[0] - g0) ** 2 + (p1 + o[1] - g1) ** 2 + (p2 + o[2] - g2) ** 2)
            r_l, r_b = min(r_l, d_go), min(r_b, d_go)
        if r > 0.0 and (r < r_l or r < r_b):
            l_o = artificial_current(l_a, n, prm.head_on_sin, r_g)          # (7) + head-on rule
            # Boundary following (8)-(9) with the tip's xy projection when l_o points up (Sec. IV);
            # the avoidance (10) keeps the unprojected current so it always points away.
            l_ob = l_o
            if prm.tip_current_xy == "always" or (prm.tip_current_xy == "up" and l_o[2] > 0.0):
                l_ob = (l_o[0], l_o[1], 0.0)
            F = boundary_field(l_a, l_ob, prm.c * boundary_gain(r, speed, r_l))
            f = repulsion_gain(r, prm.c_perp, r_b)                            # (11)
            if prm.avoid_turn_cap and speed < prm.v_d:
                f *= speed / prm.v_d       # slow-turning rule (docs/navigation.md, "Integration")
            F_a = avoidance_field(l_a, n, l_o, f)                            # (10)
    F_o = (F[0] + F_a[0], F[1] + F_a[1], F[2] + F_a[2]) if F is not None else (0.0, 0.0, 0.0)  # (12)
    if dist_g >= prm.r_gl:
        F_gc = geometric_control(v, r_g, prm.r_ref, heading * prm.K_omega)            # (14)-(16)
        k = -prm.K_v * (speed - prm.v_d)
        F_v = (k * l_a[0], k * l_a[1], k * l_a[2])                           # (17)
        F_t = (F_o[0] + F_gc[0] + F_v[0], F_o[1] + F_gc[1] + F_v[1], F_o[2] + F_gc[2] + F_v[2])
        F_pd = None
    else:
        F_gc = F_v = None
        K_P, K_D = prm.K_P, prm.K_D                                          # (13)
        F_pd = (-K_P * (p0 - g0) - K_D * v[0], -K_P * (p1 - g1) - K_D * v[1], -K_P * (p2 - g2) - K_D * v[2])
        F_t = (F_o[0] + F_pd[0], F_o[1] + F_pd[1], F_o[2] + F_pd[2])
    arr = _arr_or_none
    return np.array(F_t), {"F": arr(F), "F_a": arr(F_a), "F_gc": arr(F_gc), "F_v": arr(F_v),
                           "F_pd": arr(F_pd), "l_o": arr(l_o), "r_tip": r, "pd": F_pd is not None}


def mfi_body_field(p_a, v_b, r_o, p, p_g, prm) -> tuple:
    """Eq. (20): F_ob = w_tot F + F_b for the active point.

    Args:
        p_a: active point (3,), m (measured).  v_b: its integrated velocity (3,), m/s.
        r_o: active point -> closest obstacle point (3,), m.  p: tip (3,).  p_g: goal (3,).
    F_b = -(r_o/r) f with f of Eq. (11) (sign fixed: a repulsion). F is Eq. (8) with the body's
    current projected into the xy plane always (Sec. IV); at zero speed F = 0 (f = v/r = 0).
    Returns (F_ob (3,), terms dict).
    """
    a0, a1, a2 = _f3(p_a)
    o = _f3(r_o)
    n, r = unit(*o)
    k = -repulsion_gain(r, prm.c_perp, prm.r_b)
    F_b = (k * n[0], k * n[1], k * n[2])
    u, speed = unit(*_f3(v_b))
    l_o = F = (0.0, 0.0, 0.0)
    g0, g1, g2 = _f3(p_g)
    r_ag = (g0 - a0, g1 - a1, g2 - a2)
    if speed > 1e-9:
        l_o = artificial_current(u, n, prm.head_on_sin, r_ag)
        l_o = (l_o[0], l_o[1], 0.0)                                    # projected into xy, always
        F = boundary_field(u, l_o, prm.c * boundary_gain(r, speed, prm.r_l))
    p0, p1, p2 = _f3(p)
    d0, d1, d2 = p0 - g0, p1 - g1, p2 - g2
    w_a, w_b, w_c, w_tot = body_weights(r_ag, o, l_o, math.sqrt(d0 * d0 + d1 * d1 + d2 * d2), prm.r_l)
    F_ob = np.array([w_tot * F[0] + F_b[0], w_tot * F[1] + F_b[1], w_tot * F[2] + F_b[2]])
    return F_ob, {"F_b": np.array(F_b), "F_body": np.array(F), "w": (w_a, w_b, w_c), "w_tot": w_tot}


# --- APF baseline (Ataka et al., ICRA 2016) --------------------------------------------------------
def apf_tip_field(p, v, p_g, r_o, prm) -> tuple:
    """APF tip field: -K_att (p - p_g) - K_damp v + repulsion from the sensed point. Returns (F, terms)."""
    p0, p1, p2 = _f3(p)
    v0, v1, v2 = _f3(v)
    g0, g1, g2 = _f3(p_g)
    K, D = prm.K_att, prm.K_damp
    F_att = (-K * (p0 - g0) - D * v0, -K * (p1 - g1) - D * v1, -K * (p2 - g2) - D * v2)
    F_rep = (0.0, 0.0, 0.0)
    r = math.inf
    if r_o is not None:
        o0, o1, o2 = _f3(r_o)
        r = math.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
        if r > 0.0:
            n = unit(o0, o1, o2)[0]
            k = -repulsion_gain(r, prm.eta, prm.rho0)
            F_rep = (k * n[0], k * n[1], k * n[2])
    return np.array([F_att[0] + F_rep[0], F_att[1] + F_rep[1], F_att[2] + F_rep[2]]), \
        {"F_att": np.array(F_att), "F_rep": np.array(F_rep), "r_tip": r}


def apf_body_field(p_a, v_b, r_o, p, p_g, prm) -> tuple:
    """APF active-point field: repulsion - K_damp v_b. Returns (F, terms)."""
    n, r = unit(*_f3(r_o))
    k = -repulsion_gain(r, prm.eta, prm.rho0)
    b0, b1, b2 = _f3(v_b)
    D = prm.K_damp
    F_rep = (k * n[0], k * n[1], k * n[2])
    return np.array([F_rep[0] - D * b0, F_rep[1] - D * b1, F_rep[2] - D * b2]), {"F_b": np.array(F_rep)}


# --- Sec. IV: velocity integration -----------------------------------------------------------------
def integrate_velocity(v, F, dt: float, F_max: float, v_max: float, preserve_speed: bool = True) -> np.ndarray:
    """p_dot(t + dt) = p_dot(t) + F dt, with |F| <= F_max and |p_dot| <= v_max; (3,) array.

    With ``preserve_speed`` the part of F orthogonal to p_dot (the zero-work fields) turns p_dot by
    the angle |F_perp| dt / |p_dot| (at most pi/2 per step) instead of adding to it: explicit Euler
    grows the speed as |v + F_perp dt|^2 = v^2 + |F_perp|^2 dt^2 (docs/navigation.md, "Integration").
    """
    F0, F1, F2 = _f3(F)
    f = math.sqrt(F0 * F0 + F1 * F1 + F2 * F2)
    if f > F_max:
        k = F_max / f
        F0, F1, F2 = F0 * k, F1 * k, F2 * k
    v0, v1, v2 = _f3(v)
    s = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    done = False
    if preserve_speed and s > 1e-9:
        u0, u1, u2 = v0 / s, v1 / s, v2 / s
        fpar = F0 * u0 + F1 * u1 + F2 * u2
        (e0, e1, e2), fp = unit(F0 - fpar * u0, F1 - fpar * u1, F2 - fpar * u2)
        if fp > 0.0:
            a = min(fp * dt / s, 0.5 * math.pi)
            ca, sa, fd = math.cos(a), math.sin(a), fpar * dt
            n0, n1, n2 = s * (ca * u0 + sa * e0) + fd * u0, s * (ca * u1 + sa * e1) + fd * u1, \
                s * (ca * u2 + sa * e2) + fd * u2
            done = True
    if not done:
        n0, n1, n2 = v0 + F0 * dt, v1 + F1 * dt, v2 + F2 * dt
    sn = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    if sn > v_max:
        k = v_max / sn
        return np.array([n0 * k, n1 * k, n2 * k])
    return np.array([n0, n1, n2])


def _arr_or_none(t):
    return None if t is None else np.array(t)
