"""The reactive policy loop shared by MFI and APF: sensing, velocity integration, redundancy, limits.

A policy maps an observation (dict of numpy arrays, or a dm_control TimeStep) to the commanded
chamber length changes (absolute, m; the two base coordinates first for a planar base). Its state
(the commanded q, the integrated tip and active-point velocities, z, the last rate) lives in the
object and is cleared by :meth:`reset`. Subclasses supply the two fields (tip and active point).

Which quantity comes from where (docs/navigation.md):
* positions p, p_a (for r_g, r_o, r_ag, the base target p_xy) are the *measured* ones of the
  observation, and r_o = sensed point - measured point, as the paper senses them;
* velocities p_dot_t, p_dot_b are the policy's integrated states (Sec. IV): the measured tip
  velocity only initialises p_dot_t after reset (syncing to the real velocity made things worse,
  mfi_notes item 17);
* Jacobians come from the modal kinematics at the *commanded* q (one batched call per step, for
  the tip and, when one is sensed, the active point);
* q is integrated from the policy's own command, initialised from the measured chamber lengths
  and base position on the first call after reset.
"""

from __future__ import annotations

import math

import numpy as np

from mjsoft import kinematics
from mjsoft.errors import MjsoftError
from mjsoft.navigation import fields
from mjsoft.navigation.params import CommonParams
from mjsoft.navigation.redundancy import blend_weight, guard_project, resolve

_KEYS = ("tip_position", "chamber_lengths", "goal", "body_points", "sensed_points", "sensed_valid")


class ReactivePolicy:
    """Base class: subclasses set ``params_type`` and implement :meth:`tip_field` / :meth:`body_field`."""

    params_type = CommonParams

    def __init__(self, arm, dt: float = 0.01, params=None):
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise MjsoftError(f"must be a positive number of seconds, got {dt!r}", key="dt")
        self.arm = arm
        self.dt = float(dt)
        self.params = self.params_type.coerce(params)
        prm = self.params
        self.points = kinematics.active_points(arm, prm.active_points_per_segment)
        self._tip_point = (arm.n_segments, 1.0)
        self._off = 2 if arm.planar else 0
        self.n = arm.n_action
        inf = np.full(self._off, np.inf)
        self._q_lo = np.concatenate([-inf, arm.q_min])
        self._q_hi = np.concatenate([inf, arm.q_max])
        self._l_mid = arm.l_mid
        # The same constants as float lists (the per-step vector arithmetic below is on floats).
        self._q_lo_l, self._q_hi_l = self._q_lo.tolist(), self._q_hi.tolist()
        self._l_mid_l = np.broadcast_to(np.asarray(arm.l_mid, float), (arm.n_chambers,)).tolist()
        self.tip_only = prm.mode == "tip_only" or (prm.mode == "auto" and arm.n_segments < 3)
        self.reset()

    # --- to be supplied by the subclass --------------------------------------------------------
    def tip_field(self, p, v, p_g, r_o):
        """(F_t (3,), terms dict) for the tip; r_o is None when nothing is sensed."""
        raise NotImplementedError

    def body_field(self, p_a, v_b, r_o, p, p_g):
        """(F (3,), terms dict) for the active point."""
        raise NotImplementedError

    # --- state -----------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the commanded state; the next call re-initialises it from the observation."""
        self._q = None
        self._v_t = np.zeros(3)
        self._v_b = np.zeros(3)
        self._active = -1
        self._z = np.zeros(self.n)
        self._qdot = np.zeros(self.n)
        self._warm = None              # working set of the last box problem (warm start)
        self.last_info: dict = {}

    @property
    def commanded(self) -> np.ndarray | None:
        """The current command q (copy), or None before the first call."""
        return None if self._q is None else self._q.copy()

    def _start(self, obs) -> None:
        q = np.asarray(obs["chamber_lengths"], float)
        if q.shape != (self.arm.n_chambers,):
            raise MjsoftError(f"must have shape ({self.arm.n_chambers},), got {q.shape}", key="chamber_lengths")
        if not np.all(np.isfinite(q)):
            # The first command starts from the measured lengths: without them there is nothing to hold.
            raise MjsoftError("non-finite on the first step: no start configuration to command from",
                              key="chamber_lengths")
        q = np.clip(q, self.arm.q_min, self.arm.q_max)
        m = len(self.points)
        if np.shape(obs["body_points"]) != (m, 3) or np.shape(obs["sensed_points"]) != (m + 1, 3):
            raise MjsoftError(f"body_points must be ({m}, 3) and sensed_points ({m + 1}, 3) for "
                              f"{self.params.active_points_per_segment} active points per segment, got "
                              f"{np.shape(obs['body_points'])} and {np.shape(obs['sensed_points'])}: build the "
                              "policy with the task's settings (params=task.controller_overrides(...))",
                              key="body_points")
        if self._off:
            base = np.asarray(obs.get("base_position", np.zeros(2)), float).reshape(2)
            if not np.all(np.isfinite(base)):
                raise MjsoftError("non-finite on the first step: no start configuration to command from",
                                  key="base_position")
            q = np.concatenate([base, q])
        self._q = q
        v = obs.get("tip_velocity")
        v = np.zeros(3) if v is None else np.asarray(v, float).reshape(3)
        self._v_t = v.copy() if np.all(np.isfinite(v)) else np.zeros(3)

    def _guard_task(self, qdot, excess, G, b, J_t, lo, hi, J_b, pdot_b, lam_b, z):
        """Re-solve with the violated barrier rows held as equalities G_a q_dot = b_a, weighted
        ``guard_weight`` above the tip rows in the same box problem (the tip then gives way in task
        space, along the directions the barriers leave it), the body and z terms in the null space of
        both. Rows the new rates violate join the set (at most one pass per row)."""
        prm = self.params
        w = prm.guard_weight
        act = excess > 0.0
        for _ in range(G.shape[0]):
            A = np.vstack([J_t, w * G[act]])
            tgt = np.concatenate([self._v_t, w * b[act]])
            qdot, _ = resolve(A, tgt, lo, hi, J_b=J_b, pdot_b=pdot_b, lam_b=lam_b, z=z,
                              damping=prm.damping, limits=prm.limits, tip_only=self.tip_only)
            new = (G @ qdot - b > 1e-12 * (1.0 + np.abs(b))) & ~act
            if not new.any():
                break
            act |= new
        return qdot

    # --- one control step ------------------------------------------------------------------------
    def __call__(self, observation) -> np.ndarray:
        obs = getattr(observation, "observation", observation)
        for key in _KEYS:
            if key not in obs:
                raise MjsoftError("missing from the observation", key=key)
        prm, dt = self.params, self.dt
        if self._q is None:
            self._start(obs)
        q = self._q
        p = np.asarray(obs["tip_position"], float)
        p_g = np.asarray(obs["goal"], float)
        sensed = np.asarray(obs["sensed_points"], float)
        valid = np.asarray(obs["sensed_valid"], float) > 0.5
        body = np.asarray(obs["body_points"], float)

        # Reactive sensing: only the closest points, only inside r_l2 (Sec. V). Plain floats: a numpy
        # call costs more than the arithmetic on these few 3-vectors.
        sl = sensed.tolist()
        vl = valid.tolist()
        r_o_tip = None
        if vl[0]:
            (s0, s1, s2), (p0, p1, p2) = sl[0], p.tolist()
            d0, d1, d2 = s0 - p0, s1 - p1, s2 - p2
            if d0 * d0 + d1 * d1 + d2 * d2 < prm.r_l2 * prm.r_l2:
                r_o_tip = np.array([d0, d1, d2])
        k, r_body = -1, math.inf
        if not self.tip_only and any(vl[1:]):
            best = math.inf
            for i, b in enumerate(body.tolist()):
                if vl[i + 1]:
                    s0, s1, s2 = sl[i + 1]
                    d0, d1, d2 = s0 - b[0], s1 - b[1], s2 - b[2]
                    r2 = d0 * d0 + d1 * d1 + d2 * d2
                    if r2 < best:                 # the first of equal minima, as argmin
                        k, best = i, r2
            if k >= 0:
                r_body = math.sqrt(best)
                if r_body >= prm.r_l2:
                    k, r_body = -1, math.inf

        # The body points the guard watches (inside r_guard_on): the active point, and with
        # guard_points = "all" every other sensed one.
        guard_idx = []
        if k >= 0 and prm.K_guard > 0.0 and r_body < prm.r_guard_on:
            guard_idx.append((k, r_body))
            if prm.guard_points == "all":
                lim2 = prm.r_guard_on * prm.r_guard_on
                for i, b in enumerate(body.tolist()):
                    if vl[i + 1] and i != k:
                        s0, s1, s2 = sl[i + 1]
                        d0, d1, d2 = s0 - b[0], s1 - b[1], s2 - b[2]
                        r2 = d0 * d0 + d1 * d1 + d2 * d2
                        if r2 < lim2:
                            guard_idx.append((i, math.sqrt(r2)))

        # Jacobians at the commanded q: tip, the active point if any, then the other guarded points
        # (one batched call).
        base_xy = q[:2] if self._off else None
        pts = [self._tip_point] if k < 0 else [self._tip_point, self.points[k]]
        extra = [i for i, _ in guard_idx if i != k]
        pts += [self.points[i] for i in extra]
        _, Jp = kinematics.points_and_jacobians(self.arm, q[self._off:], pts, base_xy)
        J_t = Jp[0]
        row = {i: 2 + j for j, i in enumerate(extra)}
        row[k] = 1
        guard_rows = [(i, r_i, Jp[row[i]]) for i, r_i in guard_idx]

        # Tip: Eq. (18) (or the APF field), integrated p_dot(t + dt) = p_dot(t) + F dt (Sec. IV).
        F_t, terms = self.tip_field(p, self._v_t, p_g, r_o_tip)
        self._v_t = fields.integrate_velocity(self._v_t, F_t, dt, prm.F_max, prm.v_max, prm.preserve_speed)

        # Active point: Eq. (20). Its integrated velocity is re-initialised from the commanded motion
        # of the point only when the closest point appears or jumps by more than one index
        # (mfi_notes item 12: resetting on every switch between neighbours wiped out the repulsion).
        J_b = pdot_b = None
        lam_b = 0.0
        bterms: dict = {}
        if k >= 0:
            J_b = Jp[1]
            if self._active < 0 or abs(k - self._active) > 1:
                self._v_b = J_b @ self._qdot
            F_b, bterms = self.body_field(body[k], self._v_b, sensed[1 + k] - body[k], p, p_g)
            self._v_b = fields.integrate_velocity(self._v_b, F_b, dt, prm.F_max, prm.v_body_max,
                                                  prm.preserve_speed)
            pdot_b = self._v_b
            lam_b = blend_weight(r_body, prm.r_l1, prm.r_l2)             # Eq. (25)
        else:
            self._v_b = np.zeros(3)
        self._active = k

        # Constraint avoidance z (Sec. IV): z_dot = -K_pz/(l_mid - l_min)^2 (q - l_mid 1) - K_Dz q_dot,
        # and for a planar base z0_dot = -K_pz0/(l_mid - l_min)^2 (q0 - p_xy) - K_Dz q0_dot; saturated.
        # Plain floats: one pass over the n entries instead of a numpy call per operation.
        z = None
        ql = q.tolist()
        if not self.tip_only:
            K_D, K_p, K_p0, z_max = prm.K_Dz, prm.K_pz_norm, prm.K_pz0_norm, prm.z_max
            off = self._off
            ref = (p.tolist()[:2] if off else []) + self._l_mid_l
            z = []
            for qi, vi, zi, ri, i in zip(ql, self._qdot.tolist(), self._z.tolist(), ref, range(self.n)):
                zd = -K_D * vi - (K_p0 if i < off else K_p) * (qi - ri)
                z.append(min(max(zi + zd * dt, -z_max), z_max))                   # clip
            self._z = z = np.array(z)

        # Eqs. (22)-(24), limit-aware: q + q_dot dt stays inside [q_min, q_max].
        qd_max = prm.qdot_max
        lo = np.array([max((a - x) / dt, -qd_max) for a, x in zip(self._q_lo_l, ql)])
        hi = np.array([min((b - x) / dt, qd_max) for b, x in zip(self._q_hi_l, ql)])
        qdot, rinfo = resolve(J_t, self._v_t, lo, hi, J_b=J_b, pdot_b=pdot_b, lam_b=lam_b, z=z,
                              damping=prm.damping, limits=prm.limits, tip_only=self.tip_only, warm=self._warm)
        self._warm = rinfo.pop("warm")
        guard = 0.0
        if guard_rows:
            # Body guard (not in the paper; docs/navigation.md): the tip task can drag the body into an
            # edge that the null space cannot avoid. A barrier n_i.J_i q_dot <= K_guard h_i for each
            # guarded point: h = r - r_guard for the active point (its distance may fall no faster
            # than K_guard (r - r_guard), and below r_guard it is pushed back out), h = r for the
            # other sensed points ("all": none may enter the inflated obstacle, where the sensed
            # direction is lost). The rates closest to the resolved ones that satisfy every barrier
            # inside the box take priority over the tip (it gives way along those directions only).
            G, b = [], []
            for i, r_i, J_i in guard_rows:
                n_o = (sensed[1 + i] - body[i]) / max(r_i, 1e-9)
                G.append(J_i.T @ n_o)
                b.append(prm.K_guard * (r_i - prm.r_guard if i == k else r_i))
            G, b = np.array(G), np.array(b)
            excess = G @ qdot - b
            if float(excess.max()) > 0.0:
                guard = float(excess.max())
                if prm.guard_mode == "task":
                    qdot = self._guard_task(qdot, excess, G, b, J_t, lo, hi, J_b, pdot_b, lam_b, z)
                    excess = G @ qdot - b
                if float(excess.max()) > 0.0:
                    qdot = guard_project(qdot, G, b, lo, hi)
        rinfo["guard"] = guard
        rinfo["guarded"] = [(i, r_i) for i, r_i, _ in guard_rows]
        if not np.isfinite(qdot).all():
            qdot = np.zeros(self.n)
            rinfo["non_finite"] = True
        # Stall rule (not in the paper): a commanded tip velocity that the box cannot deliver at all (a
        # straight arm on l_min cannot move its tip down, mfi_notes item 9) leaves the fields in an
        # equilibrium where nothing moves; the integrated velocity then takes the direction the
        # rates do deliver, at its own speed. Not while a barrier binds (the tip gives way there).
        if prm.tip_sync > 0.0 and guard == 0.0:
            u = (J_t @ qdot).tolist()
            v = self._v_t.tolist()
            sv, su = math.hypot(*v), math.hypot(*u)
            if su > 1e-6 and math.dist(u, v) > prm.tip_sync * sv:
                self._v_t = np.array(u) * (sv / su)
        qn = [min(max(x + v * dt, a), b) for x, v, a, b in zip(ql, qdot.tolist(), self._q_lo_l, self._q_hi_l)]
        q_new = np.array(qn)                                                       # clip
        self._qdot = np.array([(y - x) / dt for y, x in zip(qn, ql)])
        self._q = q_new
        self.last_info = {**terms, **bterms, "F_t": F_t, "v_tip": self._v_t.copy(), "v_body": pdot_b,
                          "lambda_b": lam_b, "active_index": k, "r_body": r_body, "z": z,
                          "tip_only": self.tip_only, **rinfo}
        return q_new.copy()
