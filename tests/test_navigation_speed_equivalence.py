"""The fast routes of the navigation step compute what their numpy/SVD definitions compute.

The redundancy resolution replaces SVDs by Cholesky-QR and 3x3 solves in floats, the box problem
and the fields run in plain floats; each is checked here against the definition it replaces (the
SVD projector, the SVD form of the damped pseudo-inverse, the numpy active-set loop, the fields
composed from the numpy helpers) on closed-loop inputs of scene (a) and on constructed corner cases.
"""

import math

import numpy as np
import pytest

from mjsoft import kinematics
from mjsoft.arm import load_arm
from mjsoft.navigation import APFPolicy, MFIParams, MFIPolicy, fields, policy
from mjsoft.navigation import kinematic_sim as ks
from mjsoft.navigation import redundancy as rd

SIM3 = load_arm("sim3")
MU = 0.02


def svd_projector(J):
    """I - V_r V_r^T, rank r counting singular values above 1e-10 of the largest (the definition)."""
    n = J.shape[1]
    _, s, Vt = np.linalg.svd(J, full_matrices=False)
    r = int(np.count_nonzero(s > 1e-10 * s[0])) if s[0] > 0 else 0
    return np.eye(n) - Vt[:r].T @ Vt[:r]


def svd_pinv(J, mu):
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    return (Vt.T * (s / (s * s + mu * mu))) @ U.T


def jacobians(count, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        q = rng.uniform(SIM3.q_min, SIM3.q_max)
        Jp = kinematics.points_and_jacobians(SIM3, q, [(3, 1.0), (2, 0.5)])[1]
        out.append((Jp[0], Jp[1]))
    return out


def test_projector_and_pinv_match_the_svd_on_column_subsets():
    rng = np.random.default_rng(1)
    for J_t, _ in jacobians(40):
        for nf in range(1, 10):
            cols = np.sort(rng.choice(9, nf, replace=False))
            J = J_t[:, cols]
            np.testing.assert_allclose(rd.null_projector(J), svd_projector(J), rtol=0, atol=1e-12)
            # A backward-stable solve of J J^T + mu^2 I (as LAPACK's, which the SVD form was compared
            # with before) is exact to ~eps times its condition number (s_max^2 + mu^2) / mu^2.
            P = svd_pinv(J, MU)
            cond = (np.linalg.norm(J, 2) ** 2 + MU * MU) / (MU * MU)
            np.testing.assert_allclose(rd.dls_pinv(J, MU), P, rtol=0, atol=1e-15 * cond * np.abs(P).max())


@pytest.mark.parametrize("sigma_min", [1.0, 1e-3, 1e-6, 1e-9, 1e-12, 0.0])
def test_projector_of_ill_conditioned_and_rank_deficient_matrices(sigma_min):
    rng = np.random.default_rng(2)
    U, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    for n in (1, 2, 3, 4, 9):
        V, _ = np.linalg.qr(rng.normal(size=(n, n)))
        s = np.array([3.0, 0.5, sigma_min])[: min(3, n)]
        J = U[:, : s.size] @ np.diag(s) @ V[: s.size]
        np.testing.assert_allclose(rd.null_projector(J), svd_projector(J), rtol=0, atol=1e-9)
    assert np.all(rd.null_projector(np.zeros((3, 4))) == np.eye(4))


def reference_task_priority(J_t, pdot_t, J_b, pdot_b, lam_b, z, mu):
    """Eqs. (22)-(24) exactly as documented, with the SVD projector and the SVD pseudo-inverses."""
    Jt_pinv, N_t = svd_pinv(J_t, mu), svd_projector(J_t)
    qt = Jt_pinv @ pdot_t
    Jtil = J_b @ N_t
    Jtil_pinv = svd_pinv(Jtil, mu)
    low = lam_b * (Jtil_pinv @ (pdot_b - J_b @ qt))
    Nz = z - Jtil_pinv @ (Jtil @ z)
    return qt, low + N_t @ (lam_b * Nz + (1.0 - lam_b) * z)


def test_task_priority_matches_the_svd_definition():
    rng = np.random.default_rng(3)
    for J_t, J_b in jacobians(30, seed=4):
        v_t, v_b, z = rng.normal(size=3) * 0.02, rng.normal(size=3) * 0.02, rng.normal(size=9) * 0.01
        lam = float(rng.uniform(0.05, 1.0))
        qt, low = rd.task_priority(J_t, v_t, J_b, v_b, lam, z, MU)
        qt0, low0 = reference_task_priority(J_t, v_t, J_b, v_b, lam, z, MU)
        np.testing.assert_allclose(qt, qt0, rtol=0, atol=1e-13)
        np.testing.assert_allclose(low, low0, rtol=0, atol=1e-11)


def closed_loop_resolve_inputs(cls, steps=400):
    """The arguments of every resolve call in a closed loop of scene (a) (and the free-space goal)."""
    calls = []
    orig = policy.resolve

    def spy(*a, **k):
        calls.append((a, k))
        return orig(*a, **k)

    policy.resolve = spy
    try:
        goal, obstacles = ks.scene_a()
        ks.run(cls(SIM3), goal, obstacles, steps=steps)
        ks.run(cls(SIM3), goal, (), steps=steps // 2)
    finally:
        policy.resolve = orig
    return calls


@pytest.mark.parametrize("cls", [MFIPolicy, APFPolicy])
def test_resolve_fast_routes_match_the_reference_routes(cls, monkeypatch):
    calls = closed_loop_resolve_inputs(cls)
    fast = [rd.resolve(*a, **k) for a, k in calls]
    # Reference routes: every projector from the SVD, the box problem by the numpy loop.
    monkeypatch.setattr(rd, "null_projector", lambda J, _JJt=None, _zero=None: rd._svd_projector(J))
    monkeypatch.setattr(rd, "_box_dls3", lambda *a: None)
    for (a, k), (q, info) in zip(calls, fast):
        q0, info0 = rd.resolve(*a, **k)
        np.testing.assert_allclose(q, q0, rtol=0, atol=1e-11)
        assert info["n_saturated"] == info0["n_saturated"] and info["limits_bound"] == info0["limits_bound"]
        if info0["warm"] is not None:
            assert all((w == w0).all() for w, w0 in zip(info["warm"], info0["warm"]))


@pytest.mark.parametrize("seed", range(8))
def test_float_box_solver_matches_the_numpy_loop(seed, monkeypatch):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(3, 9)) * rng.uniform(0.1, 30, size=9)
    b = rng.normal(size=3)
    lo = -rng.uniform(0, 0.05, 9) * (rng.uniform(size=9) > 0.4)
    hi = rng.uniform(0.01, 0.1, 9)
    hi[0] = np.inf
    warm = (rng.uniform(size=9) < 0.3, rng.uniform(size=9) < 0.3)
    out = [rd.box_dls(A, b, lo, hi, MU), rd.box_dls(A, b, lo, hi, MU, warm=warm)]
    monkeypatch.setattr(rd, "_box_dls3", lambda *a: None)
    ref = [rd.box_dls(A, b, lo, hi, MU), rd.box_dls(A, b, lo, hi, MU, warm=warm)]
    cond = (np.linalg.norm(A, 2) ** 2 + MU * MU) / (MU * MU)     # of the damped solves (~1e6 here)
    for (x, sat), (x0, sat0) in zip(out, ref):
        np.testing.assert_allclose(x, x0, rtol=0, atol=1e-15 * cond * np.abs(x0).max())
        assert (sat == sat0).all()


def reference_mfi_tip_field(p, v, p_g, r_o, prm):
    """Eq. (18) composed from the numpy helpers (the definition the float route mirrors)."""
    r_g = p_g - p
    l_a, speed = fields.direction(v, r_g)
    F = np.zeros(3)
    if r_o is not None:
        n, r = fields.unit(r_o)
        if r > 0.0 and (r < prm.r_l or r < prm.r_b):
            l_o = fields.artificial_current(l_a, n, prm.head_on_sin, r_g)
            l_ob = l_o if prm.tip_current_xy == "never" else fields.project_xy(l_o, prm.tip_current_xy == "up")
            f_a = fields.avoidance_gain(r, prm.c_perp, prm.r_b)
            if prm.avoid_turn_cap:
                f_a *= min(speed / prm.v_d, 1.0)           # the slow-turning rule
            F = fields.boundary_field(l_a, l_ob, prm.c, fields.boundary_gain(r, speed, prm.r_l)) + \
                fields.avoidance_field(l_a, n, l_o, f_a)
    if fields.norm(r_g) >= prm.r_gl:
        return F + fields.geometric_control(v, r_g, np.asarray(prm.r_ref), prm.K_omega) + \
            fields.speed_control(speed, l_a, prm.v_d, prm.K_v)
    return F + fields.pd_field(p, p_g, v, prm.K_P, prm.K_D)


def reference_integrate(v, F, dt, F_max, v_max):
    f = fields.norm(F)
    if f > F_max:
        F = F * (F_max / f)
    s = fields.norm(v)
    v_new = v + F * dt
    if s > 1e-9:
        u = v / s
        fpar = float(F @ u)
        e, fp = fields.unit(F - fpar * u)
        if fp > 0.0:
            a = min(fp * dt / s, 0.5 * math.pi)
            v_new = s * (math.cos(a) * u + math.sin(a) * e) + (fpar * dt) * u
    sn = fields.norm(v_new)
    return v_new * (v_max / sn) if sn > v_max else v_new


@pytest.mark.parametrize("xy", ["up", "always", "never"])
def test_float_fields_match_the_numpy_helpers(xy):
    rng = np.random.default_rng(5)
    prm = MFIParams(tip_current_xy=xy)
    for i in range(300):
        p = rng.uniform(-0.3, 0.3, 3)
        p_g = p + rng.normal(size=3) * (0.01 if i % 4 == 0 else 0.2)     # some inside r_gl (PD)
        v = rng.normal(size=3) * 0.05 if i % 7 else np.zeros(3)
        if i % 11 == 0:
            v = -0.05 * np.asarray(prm.r_ref)                              # antiparallel to r_ref
        r_o = rng.normal(size=3) * 0.02 if i % 5 else None
        if i % 13 == 0 and r_o is not None:
            r_o = -v * 0.3 if fields.norm(v) > 0 else r_o                  # head on
        F, _ = fields.mfi_tip_field(p, v, p_g, r_o, prm)
        np.testing.assert_allclose(F, reference_mfi_tip_field(p, v, p_g, r_o, prm), rtol=0, atol=1e-13)
        F = rng.normal(size=3) * (0.1 if i % 2 else 2.0)
        np.testing.assert_allclose(fields.integrate_velocity(v, F, 0.01, 0.5, 0.1),
                                   reference_integrate(v, F, 0.01, 0.5, 0.1), rtol=0, atol=1e-15)
        if r_o is not None:
            Fb, terms = fields.mfi_body_field(p, v, r_o, p_g + 0.1, p_g, prm)
            n, r = fields.unit(r_o)
            u, speed = fields.unit(v)
            F0 = np.zeros(3)
            l_o = np.zeros(3)
            if speed > 1e-9:
                l_o = fields.project_xy(fields.artificial_current(u, n, prm.head_on_sin, p_g - p), False)
                F0 = fields.boundary_field(u, l_o, prm.c, fields.boundary_gain(r, speed, prm.r_l))
            w = fields.body_weights(p, r_o, l_o, p_g + 0.1, p_g, prm.r_l)
            assert terms["w"] == w[:3] and terms["w_tot"] == w[3]
            ref = w[3] * F0 - fields.avoidance_gain(r, prm.c_perp, prm.r_b) * n
            np.testing.assert_allclose(Fb, ref, rtol=0, atol=1e-15)
