"""The reactive policy loop shared by MFI and APF: sensing, velocity integration, redundancy, limits.

A policy maps an observation (dict of numpy arrays, or a dm_control TimeStep) to the commanded
chamber lengths (absolute, m; the two base coordinates first for a planar base). Its state (the
commanded q, the integrated tip and active-point velocities, z, the last rate) lives in the object
and is cleared by :meth:`reset`. Subclasses supply the two fields (tip and active point).

Where each quantity comes from (docs/navigation.md, "Interface"): positions and r_o = sensed point
- measured point are measured; the velocities p_dot_t, p_dot_b are the policy's integrated states
(Sec. IV); the Jacobians come from the modal kinematics at the commanded q; q is integrated from
the policy's own command, initialised from the measured chamber lengths and base position.
The per-step arithmetic on 3-vectors and on the n rates runs in plain floats: a numpy call costs
more than the arithmetic at these sizes.
"""

from __future__ import annotations

import math

import numpy as np

from mjsoft import kinematics
from mjsoft.errors import MjsoftError
from mjsoft.navigation import fields
from mjsoft.navigation.params import CommonParams, Sensing
from mjsoft.navigation.redundancy import blend_weight, guard_project, resolve
from mjsoft.navigation.sense_filter import SenseFilter

_KEYS = ("tip_position", "chamber_lengths", "goal", "body_points", "sensed_points", "sensed_valid")


class ReactivePolicy:
    """Base class: subclasses set ``params_type`` and implement :meth:`tip_field` / :meth:`body_field`.

    Args:
        arm: the :class:`~mjsoft.arm.Arm` (with its base).  dt: control period, s.
        sensing: the task's :class:`~mjsoft.navigation.params.Sensing` (active points per segment,
            range r_l2), a dict of its fields or None (the defaults); the observation must come
            from a sensor with the same settings.
        params: the policy's parameters (``params_type``), a dict of overrides or None.
    """

    params_type = CommonParams

    def __init__(self, arm, dt: float = 0.01, sensing=None, params=None):
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise MjsoftError(f"must be a positive number of seconds, got {dt!r}", key="dt")
        self.arm = arm
        self.dt = float(dt)
        self.sensing = Sensing.coerce(sensing)
        self.params = prm = self.params_type.coerce(params)
        self.r_l2 = self.sensing.range
        if not prm.r_l1 < self.r_l2:
            raise MjsoftError(f"must be below the sensing range r_l2 ({self.r_l2}), got {prm.r_l1}", key="r_l1")
        self.points = kinematics.active_points(arm, self.sensing.active_points_per_segment)
        self._tip_point = (arm.n_segments, 1.0)
        self._off = 2 if arm.planar else 0
        self.n = arm.n_action
        # The rate box and z constants as float lists (the per-step arithmetic is on floats); the bounds are
        # the arm's (base travel first), the same the model's ctrlrange and the action spec read.
        lo, hi = arm.action_bounds
        self._q_lo_l = np.asarray(lo, float).tolist()
        self._q_hi_l = np.asarray(hi, float).tolist()
        self._l_mid_l = np.broadcast_to(np.asarray(arm.l_mid, float), (arm.n_chambers,)).tolist()
        self.tip_only = prm.mode == "tip_only" or (prm.mode == "auto" and arm.n_segments < 3)
        # Sensing filter: built only where the task declares imperfect sensing (noise-free runs untouched).
        use = getattr(prm, "sense_filter", False) and self.sensing.imperfect
        self._filter = SenseFilter(self.sensing, prm.v_body_max) if use else None
        self._margin = self._filter.margin if use else 0.0   # m the guard adds to its clearance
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
        if self._filter is not None:
            self._filter.reset()

    @property
    def commanded(self) -> np.ndarray | None:
        """The current command q (copy), or None before the first call."""
        return None if self._q is None else self._q.copy()

    def _start(self, obs) -> None:
        """q from the measured chamber lengths (and base), p_dot_t from the measured tip velocity."""
        q = np.asarray(obs["chamber_lengths"], float)
        if q.shape != (self.arm.n_chambers,):
            raise MjsoftError(f"must have shape ({self.arm.n_chambers},), got {q.shape}", key="chamber_lengths")
        if not np.all(np.isfinite(q)):
            # The first command starts from the measured lengths: without them there is nothing to hold.
            raise MjsoftError("non-finite on the first step: no start configuration to command from",
                              key="chamber_lengths")
        q = np.clip(q, self.arm.q_min, self.arm.q_max)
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

    # --- one control step ------------------------------------------------------------------------
    def __call__(self, observation) -> np.ndarray:
        obs = getattr(observation, "observation", observation)
        for key in _KEYS:
            if key not in obs:
                raise MjsoftError("missing from the observation", key=key)
        if self._q is None:
            self._start(obs)
        p = np.asarray(obs["tip_position"], float)
        p_g = np.asarray(obs["goal"], float)
        sensed = np.asarray(obs["sensed_points"], float)
        body = np.asarray(obs["body_points"], float)
        valid = np.asarray(obs["sensed_valid"], float) > 0.5
        if self._filter is not None:
            sensed, valid = self._filter(sensed, valid, np.vstack([p, body]))
        ql = self._q.tolist()
        r_o_tip, k, r_body, guarded = self._sense(p, body, sensed, valid)
        J_t, J_b, guard_rows = self._jacobians(k, guarded)
        F_t, terms = self._tip_task(p, p_g, r_o_tip)
        pdot_b, lam_b, bterms = self._body_task(k, r_body, J_b, body, sensed, p, p_g)
        z = self._z_task(ql, p)
        lo, hi = self._rate_box(ql)
        qdot, rinfo = resolve(J_t, self._v_t, lo, hi, J_b=J_b, pdot_b=pdot_b, lam_b=lam_b, z=z,
                              damping=self.params.damping, limits=self.params.limits, tip_only=self.tip_only,
                              warm=self._warm)                                     # Eqs. (22)-(24)
        self._warm = rinfo.pop("warm")
        qdot, guard = self._guard(qdot, guard_rows, k, body, sensed, J_t, lo, hi, J_b, pdot_b, lam_b, z)
        rinfo["guard"] = guard
        rinfo["guarded"] = [(i, r_i) for i, r_i, _ in guard_rows]
        if not np.isfinite(qdot).all():
            qdot = np.zeros(self.n)
            rinfo["non_finite"] = True
        self._stall_rule(J_t, qdot, guard)
        q_new = self._integrate(ql, qdot)
        self.last_info = {**terms, **bterms, "F_t": F_t, "v_tip": self._v_t.copy(), "v_body": pdot_b,
                          "lambda_b": lam_b, "active_index": k, "r_body": r_body, "z": z,
                          "tip_only": self.tip_only, **rinfo}
        return q_new.copy()

    def _sense(self, p, body, sensed, valid):
        """Sec. V, reactive sensing: only the closest points, only inside r_l2.

        Returns (r_o of the tip or None, index k of the active point (-1: none), its distance
        r_body, the guarded body points [(index, r)] inside r_guard_on: the active point first
        and, with guard_points = "all", every other sensed one).
        """
        prm = self.params
        sl = sensed.tolist()
        vl = valid.tolist()
        r_o_tip = None
        if vl[0]:
            (s0, s1, s2), (p0, p1, p2) = sl[0], p.tolist()
            d0, d1, d2 = s0 - p0, s1 - p1, s2 - p2
            if d0 * d0 + d1 * d1 + d2 * d2 < self.r_l2 * self.r_l2:
                r_o_tip = np.array([d0, d1, d2])
        k, r_body = -1, math.inf
        guarded = []
        if self.tip_only or not any(vl[1:]):
            return r_o_tip, k, r_body, guarded
        best = math.inf
        r2s = {}
        for i, b in enumerate(body.tolist()):
            if vl[i + 1]:
                s0, s1, s2 = sl[i + 1]
                d0, d1, d2 = s0 - b[0], s1 - b[1], s2 - b[2]
                r2s[i] = r2 = d0 * d0 + d1 * d1 + d2 * d2
                if r2 < best:                     # the first of equal minima, as argmin
                    k, best = i, r2
        if k >= 0:
            r_body = math.sqrt(best)
            if r_body >= self.r_l2:
                k, r_body = -1, math.inf
        if k >= 0 and prm.K_guard > 0.0 and r_body < prm.r_guard_on:
            guarded.append((k, r_body))
            if prm.guard_points == "all":
                lim2 = prm.r_guard_on * prm.r_guard_on
                guarded += [(i, math.sqrt(r2)) for i, r2 in r2s.items() if i != k and r2 < lim2]
        return r_o_tip, k, r_body, guarded

    def _jacobians(self, k, guarded):
        """Position Jacobians of p(q, xi) of Eq. (21) (Sec. IV) at the commanded q, one batched call:
        (J_t, J_b or None, [(index, r, J)] of the guarded points)."""
        q = self._q
        pts = [self._tip_point] if k < 0 else [self._tip_point, self.points[k]]
        extra = [i for i, _ in guarded if i != k]
        pts += [self.points[i] for i in extra]
        _, Jp = kinematics.points_and_jacobians(self.arm, q[self._off:], pts, q[:2] if self._off else None)
        row = {i: 2 + j for j, i in enumerate(extra)}
        row[k] = 1
        return Jp[0], (Jp[1] if k >= 0 else None), [(i, r_i, Jp[row[i]]) for i, r_i in guarded]

    def _tip_task(self, p, p_g, r_o_tip):
        """Eq. (18) (or the APF field), integrated p_dot(t + dt) = p_dot(t) + F dt (Sec. IV)."""
        prm = self.params
        F_t, terms = self.tip_field(p, self._v_t, p_g, r_o_tip)
        self._v_t = fields.integrate_velocity(self._v_t, F_t, self.dt, prm.F_max, prm.v_max, prm.preserve_speed)
        return F_t, terms

    def _body_task(self, k, r_body, J_b, body, sensed, p, p_g):
        """Eq. (20) on the active point, integrated; its weight lambda_b of Eq. (25).

        p_dot_b restarts from the commanded motion of the point, J_b q_dot, only when the active
        point appears or jumps by more than one index (docs/navigation.md, "Whole body").
        Returns (p_dot_b or None, lambda_b, terms).
        """
        if k < 0:
            self._v_b = np.zeros(3)
            self._active = k
            return None, 0.0, {}
        prm = self.params
        if self._active < 0 or abs(k - self._active) > 1:
            self._v_b = J_b @ self._qdot
        F_b, bterms = self.body_field(body[k], self._v_b, sensed[1 + k] - body[k], p, p_g)
        self._v_b = fields.integrate_velocity(self._v_b, F_b, self.dt, prm.F_max, prm.v_body_max, prm.preserve_speed)
        self._active = k
        return self._v_b, blend_weight(r_body, prm.r_l1, self.r_l2), bterms

    def _z_task(self, ql, p):
        """Constraint avoidance z (Sec. IV), saturated at z_max; None in tip-only mode.

        z_dot = -K_pz/(l_mid - l_min)^2 (q - l_mid 1) - K_Dz q_dot, and for a planar base
        z0_dot = -K_pz0/(l_mid - l_min)^2 (q0 - p_xy) - K_Dz q0_dot (p_xy: the measured tip).
        """
        if self.tip_only:
            return None
        prm, dt, off = self.params, self.dt, self._off
        K_D, K_p, K_p0, z_max = prm.K_Dz, prm.K_pz_norm, prm.K_pz0_norm, prm.z_max
        ref = (p.tolist()[:2] if off else []) + self._l_mid_l
        z = []
        for qi, vi, zi, ri, i in zip(ql, self._qdot.tolist(), self._z.tolist(), ref, range(self.n)):
            zd = -K_D * vi - (K_p0 if i < off else K_p) * (qi - ri)
            z.append(min(max(zi + zd * dt, -z_max), z_max))
        self._z = z = np.array(z)
        return z

    def _rate_box(self, ql):
        """Rates that keep q + q_dot dt inside [q_min, q_max] and |q_dot_i| <= qdot_max: (lo, hi)."""
        dt, qd_max = self.dt, self.params.qdot_max
        lo = np.array([max((a - x) / dt, -qd_max) for a, x in zip(self._q_lo_l, ql)])
        hi = np.array([min((b - x) / dt, qd_max) for b, x in zip(self._q_hi_l, ql)])
        return lo, hi

    def _guard(self, qdot, guard_rows, k, body, sensed, J_t, lo, hi, J_b, pdot_b, lam_b, z):
        """Body guard (not in the paper; docs/navigation.md, "Body guard"): the barriers
        n_i.J_i q_dot <= K_guard h_i, h = r - r_guard for the active point and h = r for the other
        guarded points, over the tip task ("task") or as a projection of the rates ("project").
        Returns (q_dot, the largest barrier excess of the resolved rates: 0 when none binds)."""
        if not guard_rows:
            return qdot, 0.0
        prm = self.params
        G, b = [], []
        for i, r_i, J_i in guard_rows:
            n_o = (sensed[1 + i] - body[i]) / max(r_i, 1e-9)
            G.append(J_i.T @ n_o)
            b.append(prm.K_guard * (r_i - prm.r_guard if i == k else r_i) - prm.K_guard * self._margin)
        G, b = np.array(G), np.array(b)
        excess = G @ qdot - b
        guard = float(excess.max())
        if not guard > 0.0:
            return qdot, 0.0
        if prm.guard_mode == "task":
            qdot = self._guard_task(qdot, excess, G, b, J_t, lo, hi, J_b, pdot_b, lam_b, z)
            excess = G @ qdot - b
        if float(excess.max()) > 0.0:
            qdot = guard_project(qdot, G, b, lo, hi)
        return qdot, guard

    def _guard_task(self, qdot, excess, G, b, J_t, lo, hi, J_b, pdot_b, lam_b, z):
        """Re-solve with the violated barrier rows held as equalities G_a q_dot = b_a, weighted
        ``guard_weight`` above the tip rows in the same box problem (the tip gives way in task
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

    def _stall_rule(self, J_t, qdot, guard) -> None:
        """Stall rule (not in the paper; docs/navigation.md, "Stall rule"): when the delivered tip
        velocity u = J_t q_dot misses the command by more than tip_sync |p_dot_t| and no barrier
        binds, p_dot_t takes u's direction at its own speed."""
        if self.params.tip_sync > 0.0 and guard == 0.0:
            u = (J_t @ qdot).tolist()
            v = self._v_t.tolist()
            sv, su = math.hypot(*v), math.hypot(*u)
            if su > 1e-6 and math.dist(u, v) > self.params.tip_sync * sv:
                self._v_t = np.array(u) * (sv / su)

    def _integrate(self, ql, qdot) -> np.ndarray:
        """q(t + dt) = q + q_dot dt, clipped to [q_min, q_max]; keeps the rate it delivered."""
        dt = self.dt
        qn = [min(max(x + v * dt, a), b) for x, v, a, b in zip(ql, qdot.tolist(), self._q_lo_l, self._q_hi_l)]
        self._qdot = np.array([(y - x) / dt for y, x in zip(qn, ql)])
        self._q = np.array(qn)
        return self._q
