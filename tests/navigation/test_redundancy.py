"""Task-priority redundancy resolution (Eqs. (22)-(25)), damped pseudo-inverse, actuator limits, and
the fast kernels (Cholesky, Cholesky-QR, the float box solver) against their SVD/numpy definitions."""

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from mjsoft import kinematics
from mjsoft.arm import load_arm
from mjsoft.navigation import APFPolicy, MFIPolicy, policy
from mjsoft.navigation import _small_linalg as la
from mjsoft.navigation import kinematic_sim as ks
from mjsoft.navigation import redundancy as rd

from . import reference as ref

ARM = load_arm("sim3")
TIP = (3, 1.0)
MU = 0.02


def jac(q, pts=(TIP, (2, 0.5))):
    return kinematics.points_and_jacobians(ARM, q, list(pts))[1]


def test_blend_weight_eq25():
    assert rd.blend_weight(0.01, 0.02, 0.06) == 1.0
    assert rd.blend_weight(0.06, 0.02, 0.06) == 0.0
    assert rd.blend_weight(0.04, 0.02, 0.06) == pytest.approx(0.5)
    r = np.linspace(0.0, 0.08, 801)
    w = np.array([rd.blend_weight(x, 0.02, 0.06) for x in r])
    assert np.all(np.diff(w) <= 1e-12) and np.max(np.abs(np.diff(w))) < 0.01   # monotone, continuous


def test_damped_pinv_is_bounded_near_singularity():
    rng = np.random.default_rng(0)
    U, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    V, _ = np.linalg.qr(rng.normal(size=(9, 9)))
    for sigma_min in [1.0, 1e-2, 1e-4, 1e-8, 0.0]:
        J = U @ np.diag([30.0, 2.0, sigma_min]) @ V[:3]
        P = la.dls_pinv(J, MU)
        assert np.linalg.norm(P, 2) <= 1 / (2 * MU) + 1e-9
        assert np.all(np.isfinite(P))
    J = U @ np.diag([30.0, 2.0, 1.0]) @ V[:3]             # well conditioned: close to the true pinv
    np.testing.assert_allclose(la.dls_pinv(J, MU), np.linalg.pinv(J), atol=1e-3)


def _unbounded(J_t, v_t, J_b=None, v_b=None, lam=0.0, z=None):
    """resolve with a box that never binds: Eqs. (22)-(24) as they stand."""
    big = np.full(J_t.shape[1], np.inf)
    return rd.resolve(J_t, v_t, -big, big, J_b=J_b, pdot_b=v_b, lam_b=lam, z=z, damping=MU)[0]


def test_task_priority_tracks_tip_and_uses_null_space():
    q = np.array([0.01, 0.02, 0.015, 0.02, 0.005, 0.01, 0.012, 0.02, 0.03])
    Jp = jac(q)
    J_t, J_b = Jp[0], Jp[1]
    v_t = np.array([0.01, -0.005, 0.002])
    v_b = np.array([-0.01, 0.01, 0.0])
    z = np.full(9, 0.01)
    qt = _unbounded(J_t, v_t)
    qd = _unbounded(J_t, v_t, J_b, v_b, 1.0, z)
    np.testing.assert_allclose(J_t @ qd, v_t, atol=2e-6)               # tip task unchanged
    err0 = np.linalg.norm(J_b @ qt - v_b)
    assert np.linalg.norm(J_b @ qd - v_b) < 0.5 * err0                 # body task improved
    low0 = _unbounded(J_t, v_t, J_b, v_b, 0.0, z) - qt                 # lambda_b = 0: Eq. (23) only
    np.testing.assert_allclose(J_t @ low0, 0.0, atol=2e-6)


@pytest.mark.parametrize("seed", range(6))
def test_box_dls_matches_reference_solver(seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(3, 9)) * rng.uniform(0.1, 30, size=9)
    b = rng.normal(size=3)
    lo = -rng.uniform(0, 0.05, 9) * (rng.uniform(size=9) > 0.4)
    hi = rng.uniform(0.01, 0.1, 9)
    x, sat, _ = rd.box_dls(A, b, lo, hi, MU)
    ref = lsq_linear(np.vstack([A, MU * np.eye(9)]), np.concatenate([b, np.zeros(9)]), bounds=(lo, hi),
                     tol=1e-14, lsmr_tol="auto", max_iter=1000)
    cost = lambda y: np.sum((A @ y - b) ** 2) + MU**2 * np.sum(y**2)   # noqa: E731
    assert np.all(x >= lo) and np.all(x <= hi)
    assert cost(x) <= cost(ref.x) + 1e-10


def _at_lmin():
    q = ARM.q_min.copy()
    J_t = jac(q, [TIP])[0]
    dt = 0.01
    return q, J_t, (ARM.q_min - q) / dt, (ARM.q_max - q) / dt


def test_limit_aware_resolution_tracks_the_tip_on_the_bound():
    # At q = l_min, moving the tip sideways needs chamber 1 of each section to shorten: J+ p makes
    # those rates negative. Clipping loses much of the tip command; the limit-aware resolution
    # bends with the other chambers instead and tracks it.
    q, J_t, lo, hi = _at_lmin()
    v = np.array([0.02, 0.0, 0.0006])             # feasible: v_z >~ 0.024 |v_xy| at the straight pose
    assert (la.dls_pinv(J_t, MU) @ v).min() < 0
    clip, _ = rd.resolve(J_t, v, lo, hi, damping=MU, limits="clip")
    aware, info = rd.resolve(J_t, v, lo, hi, damping=MU)
    assert np.all(aware >= lo) and np.all(aware <= hi)
    assert info["limits_bound"] and info["n_saturated"] > 0
    assert np.linalg.norm(J_t @ aware - v) < 1e-3 * np.linalg.norm(v)
    assert np.linalg.norm(J_t @ clip - v) > 0.15 * np.linalg.norm(v)
    # A goal below: every rate of J+ p is negative, clipping stalls; the limit-aware resolution
    # gives the best feasible motion (sideways, the optimum of the box problem).
    v = np.array([0.02, 0.0, -0.005])
    assert (la.dls_pinv(J_t, MU) @ v).max() < 0
    clip, _ = rd.resolve(J_t, v, lo, hi, damping=MU, limits="clip")
    aware, _ = rd.resolve(J_t, v, lo, hi, damping=MU)
    np.testing.assert_allclose(clip, 0.0)
    best = rd.box_dls(J_t, v, lo, hi, MU)[0]
    np.testing.assert_allclose(aware, best)
    assert np.linalg.norm(J_t @ aware - v) < 0.3 * np.linalg.norm(v)
    assert (J_t @ aware)[0] > 0.015


def test_limit_aware_resolution_with_body_and_z_stays_in_the_box():
    q = ARM.q_min.copy()
    q[[1, 2, 4]] = [0.02, 0.044, 0.01]
    Jp = jac(q)
    lo, hi = (ARM.q_min - q) / 0.01, (ARM.q_max - q) / 0.01
    v_t = np.array([0.0, 0.02, -0.01])
    v_b = np.array([0.03, 0.0, 0.0])
    z = np.full(9, 0.02)
    qd, info = rd.resolve(Jp[0], v_t, lo, hi, J_b=Jp[1], pdot_b=v_b, lam_b=1.0, z=z, damping=MU)
    assert np.all(qd >= lo - 1e-12) and np.all(qd <= hi + 1e-12)
    best = rd.box_dls(Jp[0], v_t, lo, hi, MU)[0]
    # The tip keeps its priority: as well tracked as by the tip task alone.
    assert np.linalg.norm(Jp[0] @ qd - v_t) <= np.linalg.norm(Jp[0] @ best - v_t) + 1e-6
    # When nothing binds, the result is Eqs. (22)-(24) unchanged.
    q2 = np.full(9, 0.022)
    Jp2 = jac(q2)
    lo2, hi2 = (ARM.q_min - q2) / 0.01, (ARM.q_max - q2) / 0.01
    qd2, info2 = rd.resolve(Jp2[0], v_t, lo2, hi2, J_b=Jp2[1], pdot_b=v_b, lam_b=0.7, z=z, damping=MU)
    qt, low = ref.task_priority(Jp2[0], v_t, Jp2[1], v_b, 0.7, z, MU)
    assert not info2["limits_bound"]
    np.testing.assert_allclose(qd2, qt + low, rtol=0, atol=1e-11)


def test_tip_only_mode_ignores_body_and_z():
    q = np.full(9, 0.022)
    Jp = jac(q)
    big = np.full(9, 10.0)
    qd, _ = rd.resolve(Jp[0], np.array([0.01, 0, 0]), -big, big, J_b=Jp[1], pdot_b=np.ones(3), lam_b=1.0,
                       z=np.ones(9), damping=MU, tip_only=True)
    np.testing.assert_allclose(qd, la.dls_pinv(Jp[0], MU) @ np.array([0.01, 0, 0]))


def test_box_dls_warm_start_gives_the_same_optimum():
    rng = np.random.default_rng(7)
    A = rng.normal(size=(3, 9)) * 10
    lo, hi = np.zeros(9), np.full(9, 0.02)
    b = rng.normal(size=3) * 0.05
    x0, sat, warm = rd.box_dls(A, b, lo, hi, MU)
    assert ((warm[0] | warm[1]) == sat).all()
    for b2 in (b, b * 1.01, -b):
        ref = rd.box_dls(A, b2, lo, hi, MU)[0]
        x = rd.box_dls(A, b2, lo, hi, MU, warm=warm)[0]
        np.testing.assert_allclose(x, ref, atol=1e-12)


def _qp_reference(q0, G, b, lo, hi):
    """min |q - q0|^2 s.t. G q <= b, lo <= q <= hi, by SLSQP (the reference)."""
    from scipy.optimize import minimize

    cons = [{"type": "ineq", "fun": lambda q, g=g, bi=bi: bi - g @ q, "jac": lambda q, g=g: -g}
            for g, bi in zip(G, b)]
    res = minimize(lambda q: float((q - q0) @ (q - q0)), np.clip(q0, lo, hi), jac=lambda q: 2 * (q - q0),
                   bounds=list(zip(lo, hi)), constraints=cons, method="SLSQP",
                   options={"ftol": 1e-14, "maxiter": 500})
    return res.x


@pytest.mark.parametrize("seed", range(6))
def test_halfspace_box_is_the_projection(seed):
    rng = np.random.default_rng(seed)
    n = 9
    for _ in range(20):
        lo = -rng.uniform(0.0, 0.02, n)
        hi = rng.uniform(0.0, 0.02, n)
        lo[rng.random(n) < 0.3] = 0.0                       # chambers on a bound
        q0 = rng.uniform(lo, hi)
        g = rng.normal(size=n)
        b = float(g @ q0) - rng.uniform(0.0, 0.02)          # q0 violates the half-space
        q, nu = rd.halfspace_box(q0, g, b, lo, hi)
        assert np.all(q >= lo) and np.all(q <= hi) and nu >= 0.0
        np.testing.assert_allclose(q, np.clip(q0 - nu * g, lo, hi), atol=1e-15)   # optimality conditions
        best = float(np.clip(-np.sign(g) * np.inf, lo, hi) @ g)                  # smallest g.q in the box
        if best <= b - 1e-12:                               # feasible: on the boundary, the reference optimum
            assert abs(g @ q - b) <= 1e-12
            np.testing.assert_allclose(q, _qp_reference(q0, g[None], [b], lo, hi), atol=1e-7)
        else:                                               # infeasible: the corner minimising g.q
            assert g @ q == pytest.approx(best, abs=1e-12)
    q0 = np.zeros(n)
    q, nu = rd.halfspace_box(q0, np.ones(n), 1.0, -np.ones(n), np.ones(n))
    assert nu == 0.0 and np.array_equal(q, q0)             # already inside: unchanged


def test_guard_project_several_rows_matches_the_reference():
    rng = np.random.default_rng(7)
    n = 9
    for _ in range(20):
        lo, hi = -np.full(n, 0.02), np.full(n, 0.02)
        lo[:3] = 0.0                                        # three chambers on l_min
        q0 = rng.uniform(lo, hi)
        G = rng.normal(size=(3, n))
        b = G @ q0 - rng.uniform(-0.005, 0.02, 3)           # some rows violated
        b = np.maximum(b, 1e-3)                             # q = 0 is inside: feasible
        q = rd.guard_project(q0, G, b, lo, hi)
        assert np.all(q >= lo) and np.all(q <= hi)
        assert np.all(G @ q <= b + 1e-9)
        np.testing.assert_allclose(q, _qp_reference(q0, G, b, lo, hi), atol=1e-6)


# --- the fast kernels against their definitions ------------------------------------------------
def jacobians(count, seed=0):
    rng = np.random.default_rng(seed)
    return [tuple(jac(rng.uniform(ARM.q_min, ARM.q_max))) for _ in range(count)]


def test_projector_and_pinv_match_the_svd_on_column_subsets():
    rng = np.random.default_rng(1)
    for J_t, _ in jacobians(40):
        for nf in range(1, 10):
            J = J_t[:, np.sort(rng.choice(9, nf, replace=False))]
            np.testing.assert_allclose(la.null_projector(J), ref.svd_projector(J), rtol=0, atol=1e-12)
            # A backward-stable solve of J J^T + mu^2 I is exact to ~eps times its condition number
            # (s_max^2 + mu^2) / mu^2.
            P = ref.svd_pinv(J, MU)
            cond = (np.linalg.norm(J, 2) ** 2 + MU * MU) / (MU * MU)
            np.testing.assert_allclose(la.dls_pinv(J, MU), P, rtol=0, atol=1e-15 * cond * np.abs(P).max())


@pytest.mark.parametrize("sigma_min", [1.0, 1e-3, 1e-6, 1e-9, 1e-12, 0.0])
def test_projector_of_ill_conditioned_and_rank_deficient_matrices(sigma_min):
    rng = np.random.default_rng(2)
    U, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    for n in (1, 2, 3, 4, 9):
        V, _ = np.linalg.qr(rng.normal(size=(n, n)))
        s = np.array([3.0, 0.5, sigma_min])[: min(3, n)]
        J = U[:, : s.size] @ np.diag(s) @ V[: s.size]
        np.testing.assert_allclose(la.null_projector(J), ref.svd_projector(J), rtol=0, atol=1e-9)
    assert np.all(la.null_projector(np.zeros((3, 4))) == np.eye(4))


def test_unbounded_resolution_matches_the_svd_definition():
    rng = np.random.default_rng(3)
    for J_t, J_b in jacobians(30, seed=4):
        v_t, v_b, z = rng.normal(size=3) * 0.02, rng.normal(size=3) * 0.02, rng.normal(size=9) * 0.01
        lam = float(rng.uniform(0.05, 1.0))
        qt0, low0 = ref.task_priority(J_t, v_t, J_b, v_b, lam, z, MU)
        np.testing.assert_allclose(_unbounded(J_t, v_t), qt0, rtol=0, atol=1e-13)
        np.testing.assert_allclose(_unbounded(J_t, v_t, J_b, v_b, lam, z), qt0 + low0, rtol=0, atol=1e-11)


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
        ks.run(cls(ARM), goal, obstacles, steps=steps)
        ks.run(cls(ARM), goal, (), steps=steps // 2)
    finally:
        policy.resolve = orig
    return calls


@pytest.mark.parametrize("cls", [MFIPolicy, APFPolicy])
def test_resolve_on_closed_loop_inputs_matches_the_svd_and_numpy_routes(cls, monkeypatch):
    calls = closed_loop_resolve_inputs(cls)
    fast = [rd.resolve(*a, **k) for a, k in calls]
    # Reference routes: every projector from the SVD, the box problem by the numpy loop.
    monkeypatch.setattr(rd, "null_projector", lambda J, JJt=None, zero=None: ref.svd_projector(J))
    monkeypatch.setattr(rd, "box_dls3", lambda *a: None)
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
    monkeypatch.setattr(rd, "box_dls3", lambda *a: None)
    loop = [rd.box_dls(A, b, lo, hi, MU), rd.box_dls(A, b, lo, hi, MU, warm=warm)]
    cond = (np.linalg.norm(A, 2) ** 2 + MU * MU) / (MU * MU)     # of the damped solves (~1e6 here)
    for (x, sat, ws), (x0, sat0, ws0) in zip(out, loop):
        np.testing.assert_allclose(x, x0, rtol=0, atol=1e-15 * cond * np.abs(x0).max())
        assert (sat == sat0).all() and all((w == w0).all() for w, w0 in zip(ws, ws0))
