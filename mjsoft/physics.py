"""dm_control ``Physics`` of the soft arm: named read-outs, three plants behind one action.

The action is the paper's joint vector: chamber length changes l_ij, shape (3N,), with the two planar-base
coordinates first when the arm has a planar base (``arm.n_action``). The plant decides what it means:

* ``kinematic`` -- the paper's own simulation. Each step writes the rod's joint positions from the modal
  (constant-curvature) kinematics of the command and runs only ``mj_kinematics`` (plus tendons and
  collision detection on demand); no dynamics, ``data.time`` advances by the timestep.
* ``length`` -- ideal length-controlled chambers: position servos on the chamber tendons.
* ``pressure`` -- the pneumatic prototype: the command goes through a pressure map
  (:mod:`mjsoft.pressure_map`, ``"calibrated"`` beam theory or the ``"paper"``'s linear map) and every
  chamber tendon is pushed with p·A (pressures clipped to [0, pressure_max]: a chamber cannot pull);
  the shape follows the elastic rod. Two O(β²) discretisation effects of the rigid links are corrected
  in the joints' rest shapes (:meth:`SoftArmPhysics._prb_correction`), so the rod's statics are the
  continuous tube's at any link count.

Timestep: ``model.default_timestep(plant)`` (``discrete`` integrator; 4 ms for the length plant, 2 ms for
the others). The kinematic plant does one
geometric update per :meth:`SoftArmPhysics.step` call, whatever ``nstep``.

The tendon of a chamber is a polyline through its disc sites, so a perfect arc of chamber length L0 + l
measures (L0 + l)·sinc(φ/2N) (chords of the arc; φ the segment's bending angle, N links). Length targets
and the :meth:`SoftArmPhysics.chamber_lengths` read-out use that exact relation, so the servo asks for the
arc and not for a polyline that is too long.

Sim health: every step checks MuJoCo's warning counters and the finiteness and size of qvel (MuJoCo warns
on a bad qpos). On a
divergence the state rolls back to the last good step, ``status`` becomes ``"diverged"`` and the physics
freezes: no further commands, no further steps, never NaN onward.
"""

from __future__ import annotations

import math

from mjsoft.gl import choose_backend  # noqa: I001 - must precede the first mujoco import

choose_backend()

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import mujoco as dm_mujoco  # noqa: E402
from dm_control.mujoco import wrapper  # noqa: E402

from mjsoft import model as model_lib  # noqa: E402
from mjsoft.pressure_map import get_map  # noqa: E402
from mjsoft.sensing import BoxBounds  # noqa: E402

_SQRT3 = math.sqrt(3.0)
QVEL_MAX = 1.0e4     # |qvel| beyond this (m/s or rad/s) is a divergence even without a MuJoCo warning
DISTMAX = 1.0        # m, search radius of mj_geomDistance in min_clearance()
CORRECT_EVERY = 5    # steps between updates of the PRB correction (pressure plant); it varies slowly


def _sinc(x):
    """sin(x)/x, exact at 0."""
    return np.sinc(np.asarray(x) / np.pi)


def segment_curvatures(arm, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-segment curvature coordinates (u, v) (rad) and arc length s (m) of q (3N,), each (N,)."""
    ql = np.asarray(q, dtype=float).reshape(arm.n_segments, 3)
    r = arm.r
    u = (ql[:, 1] + ql[:, 2] - 2.0 * ql[:, 0]) / (3.0 * r)
    v = (ql[:, 2] - ql[:, 1]) / (_SQRT3 * r)
    return u, v, arm.L0 + ql.mean(axis=1)


def _sinc_f(x: float) -> float:
    """sin(x)/x for a float, exact at 0."""
    return math.sin(x) / x if abs(x) > 1e-8 else 1.0 - x * x / 6.0


def _bend_f(l1: float, l2: float, l3: float, r: float) -> float:
    """Bending angle phi = |(u, v)| of a section from its three chamber lengths (floats)."""
    return math.hypot((l2 + l3 - 2.0 * l1) / (3.0 * r), (l3 - l2) / (_SQRT3 * r))


def _per_segment(arm, values):
    """(L0, r, (a, b, c)) of each segment: its constants and its three entries of ``values`` (3N,)."""
    vl = np.asarray(values, dtype=float).tolist()
    L0s, rs = arm.kinematic_constants
    return [(L0s[i], rs[i], vl[3 * i:3 * i + 3]) for i in range(arm.n_segments)]


def tendon_targets(arm, q, n_links: int) -> np.ndarray:
    """Polyline length of each chamber tendon when segment i is the modal arc of q, m, (3N,)."""
    out = []
    for L0, r, (l1, l2, l3) in _per_segment(arm, q):
        c = _sinc_f(_bend_f(l1, l2, l3, r) / (2 * n_links))
        out += [(L0 + l1) * c, (L0 + l2) * c, (L0 + l3) * c]
    return np.array(out)


def lengths_from_tendons(arm, lengths, n_links: int) -> np.ndarray:
    """Inverse of :func:`tendon_targets`: chamber length changes (3N,) from measured tendon lengths."""
    out = []
    for L0, r, (t1, t2, t3) in _per_segment(arm, lengths):
        phi_p = _bend_f(t1, t2, t3, r)     # = phi·sinc(phi/2N); a few fixed-point steps solve for phi
        phi = phi_p
        for _ in range(6):
            phi = phi_p / _sinc_f(phi / (2 * n_links))
        c = _sinc_f(phi / (2 * n_links))
        out += [t1 / c - L0, t2 / c - L0, t3 / c - L0]
    return np.array(out)


class _Geometry:
    """Per-segment constants of the kinematic map, computed once (arrays (n_segments,))."""

    def __init__(self, arm, n_links: int):
        self.n = n_links
        self.r = arm.r
        self.L0 = arm.L0
        self.c = np.array([model_lib.joint_offset(seg, n_links) for seg in arm.segments])
        self.half = self.L0 / (2 * n_links)
        self.b = self.half + self.c


def joint_configuration(arm, q, n_links: int, geometry: _Geometry | None = None):
    """PRB joint values that lay the rod's discs on the modal arcs of q.

    Every ball joint of segment i turns by the arc's zero-twist rotation over ds,
    exp(hat((−v, u, 0)/N)); the slide makes the disc spacing the arc's chord (s/N)·sinc(β/2), β = φ/N.
    Returns (quat (n_segments, 4) as w, x, y, z; e (n_segments,), m).
    """
    g = _Geometry(arm, n_links) if geometry is None else geometry
    ql = np.asarray(q, dtype=float).reshape(-1, 3)
    un = (ql[:, 1] + ql[:, 2] - 2.0 * ql[:, 0]) / (3.0 * g.r * g.n)
    vn = (ql[:, 2] - ql[:, 1]) / (_SQRT3 * g.r * g.n)
    s = g.L0 + ql.mean(axis=1)
    beta = np.hypot(un, vn)
    sh = np.sinc(beta / (2 * np.pi))            # sinc(β/2)
    h = 0.5 * sh                                # sin(β/2)/β
    quat = np.empty((len(un), 4))
    quat[:, 0] = np.cos(beta / 2)
    quat[:, 1] = -vn * h
    quat[:, 2] = un * h
    quat[:, 3] = 0.0
    # Disc k -> k+1 is (0, 0, a) + R (0, 0, b) with a = ds/2 - c + e, b = ds/2 + c: pick e so that its
    # length is the arc's chord.
    chord = s / g.n * sh
    bs = g.b * np.sin(beta)
    a = -g.b * np.cos(beta) + np.sqrt(np.maximum(chord * chord - bs * bs, 0.0))
    return quat, a - (g.half - g.c)


class SoftArmPhysics(dm_mujoco.Physics):
    """The soft arm's Physics: construct with :meth:`build`; read it only through the named read-outs."""

    plant = "length"

    @classmethod
    def build(cls, arm, scene=None, *, plant: str = "length", links_per_segment: int | None = None,
              gravity: bool = True, pressure_map: str = "calibrated",
              timestep: float | None = None) -> SoftArmPhysics:
        """Compile the model of ``arm`` in ``scene`` once and wrap it (arguments as :func:`model.build_spec`)."""
        n_links = model_lib.links_or_default(links_per_segment, plant)
        m = model_lib.build_model(arm, scene, links_per_segment=n_links, plant=plant, gravity=gravity,
                                  timestep=timestep)
        obj = cls.__new__(cls)
        obj._configure(arm, plant, n_links, pressure_map)
        dm_mujoco.Physics.__init__(obj, wrapper.MjData(wrapper.MjModel(m)))
        return obj

    # --- set-up --------------------------------------------------------------------------------
    def _configure(self, arm, plant, n_links, pressure_map):
        if plant not in model_lib.PLANTS:
            raise ValueError(f"plant must be one of {model_lib.PLANTS}, got {plant!r}")
        self.arm = arm
        self.plant = plant
        self.links_per_segment = n_links
        self.pressure_map_name = pressure_map
        self.pressure_map = get_map(arm, pressure_map)

    def copy(self, share_model=False):
        """A copy with the same arm, plant, command, status and full state."""
        new = self.__class__.__new__(self.__class__)
        new._configure(self.arm, self.plant, self.links_per_segment, self.pressure_map_name)
        new._warnings_cause_exception = True
        new._reload_from_data(self.data._make_copy(share_model=share_model))
        src, dst = self._d, new._d
        for field in ("qpos", "qvel", "act", "ctrl", "qpos_spring"):
            holder_src = self._m if field == "qpos_spring" else src
            holder_dst = new._m if field == "qpos_spring" else dst
            np.copyto(getattr(holder_dst, field), getattr(holder_src, field))
        dst.time = src.time
        new._command = self._command.copy()
        new._status = self._status
        mujoco.mj_forward(new._m, dst)
        new._mark_good()
        return new

    def _reload_from_data(self, data):
        if not hasattr(self, "arm"):
            raise TypeError("SoftArmPhysics needs its arm: use SoftArmPhysics.build(...) or .copy()")
        self._ready = False
        super()._reload_from_data(data)
        self._index()
        self._status = "ok"
        self._command = self._rest_command()
        self._apply(self._command)
        self._settle_actuators()
        self._mark_good()
        self._stale = True
        self._ready = True

    def _index(self):
        m = self.model.ptr
        arm, n = self.arm, self.links_per_segment
        self._m, self._d = m, self.data.ptr
        jq = lambda name: m.joint(name).qposadr[0]  # noqa: E731
        seg = range(1, arm.n_segments + 1)
        self._q_ax = np.array([[jq(f"seg{i}_link{k}_ax") for k in range(1, n + 1)] for i in seg])
        ball = np.array([[jq(f"seg{i}_link{k}_bend") for k in range(1, n + 1)] for i in seg])
        self._q_ball = ball[:, :, None] + np.arange(4)       # (n_segments, N, 4) quaternion addresses
        self._ball_flat = self._q_ball.reshape(-1, 4)
        self._geometry = _Geometry(arm, n)
        self._ax_flat = self._q_ax.reshape(-1)
        # Link length 2h between two joints, per joint (m), for the PRB correction.
        self._two_h = np.repeat(arm.L0 / n, n)
        self._correct = self.plant == "pressure"
        self._step_count = 0
        self._q_base = np.array([jq("base_x"), jq("base_y")]) if arm.planar else None
        act = lambda name: m.actuator(name).id  # noqa: E731
        self._act_ch = np.array([act(f"seg{i}_ch{j}") for i in seg for j in (1, 2, 3)])
        self._act_base = np.array([act("base_x"), act("base_y")]) if arm.planar else None
        lagged = [i for i in range(m.nu) if m.actuator_dyntype[i] != mujoco.mjtDyn.mjDYN_NONE]
        self._lag_act = np.array(lagged, dtype=int)
        self._lag_adr = np.array([m.actuator_actadr[i] for i in lagged], dtype=int)
        if self.plant == "pressure":
            self._act_spine = np.array([act(f"seg{i}_spine") for i in seg])
            self._act_axial = np.array([act(f"seg{i}_axial") for i in seg])
        self._disc = np.array([[m.site(f"seg{i}_disc{k}").id for k in range(n + 1)] for i in seg])
        self._tip = m.site("tip").id
        # Chamber tendon j of segment i runs straight through the sites seg{i}_disc{k}_ch{j}, k = 0..N:
        # its length is the polyline length of those sites (what mj_tendon computes, without the Jacobian).
        self._ch_sites = np.array([[m.site(f"seg{i}_disc{k}_ch{j}").id for k in range(n + 1)]
                                   for i in seg for j in (1, 2, 3)])
        self._point_cache: dict = {}
        self._links = np.array([m.geom(f"seg{i}_link{k}").id for i in seg for k in range(1, n + 1)])
        obstacles = []
        while True:
            try:
                obstacles.append(m.geom(f"obstacle{len(obstacles)}").id)
            except KeyError:
                break
        self._obstacles = np.array(obstacles, dtype=int)
        self._link_set = set(self._links.tolist())
        self._obstacle_set = set(obstacles)
        self._obstacle_bounds = BoxBounds(m, self._obstacles)
        self._link_rbound = m.geom_rbound[self._links][:, None].copy()
        self._jacp = np.zeros((3, m.nv))
        self._qpos_prev = np.zeros(m.nq)
        self._good_qpos = np.zeros(m.nq)
        self._good_qvel = np.zeros(m.nv)
        self._good_act = np.zeros(m.na)
        self._fromto = np.zeros(6)
        lo, hi = arm.q_min, arm.q_max
        if arm.planar:
            b = model_lib.BASE_RANGE
            lo, hi = np.concatenate([[-b, -b], lo]), np.concatenate([[b, b], hi])
        self._low, self._high = lo, hi

    def _mark_good(self) -> None:
        """A fresh start: the current state is the last good one; warnings so far are not ours."""
        self._step_count = 0
        self._n_warn = int(self._d.warning.number.sum())
        self._save_good()

    def _rest_command(self) -> np.ndarray:
        return np.zeros(self.arm.n_action)

    # --- commands --------------------------------------------------------------------------------
    @property
    def status(self) -> str:
        """``"ok"`` or ``"diverged"`` (frozen)."""
        return self._status

    def control_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) of the action, each (n_action,): base ±BASE_RANGE (m), then q_min, q_max (m)."""
        return self._low.copy(), self._high.copy()

    def command(self) -> np.ndarray:
        """The last applied (clipped) action, (n_action,)."""
        return self._command.copy()

    def set_command(self, action) -> None:
        """Validate, clip and apply an action of shape (n_action,).

        Raises:
            ValueError: wrong shape, NaN or inf. A diverged physics ignores further commands.
        """
        a = np.asarray(action, dtype=float)
        if a.shape != (self.arm.n_action,):
            raise ValueError(f"action must have shape ({self.arm.n_action},), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError("action contains NaN or inf")
        if self._status != "ok":
            return
        self._command = np.minimum(np.maximum(a, self._low), self._high)      # clip
        self._apply(self._command)

    def _split(self, a):
        if self.arm.planar:
            return a[:2], a[2:]
        return None, a

    def _apply(self, a) -> None:
        base, q = self._split(a)
        d = self._d
        if self.plant == "kinematic":
            self._write_shape(q, base)   # joint positions are set in step(); no actuators in use
            return
        if self.plant == "length":
            d.ctrl[self._act_ch] = tendon_targets(self.arm, q, self.links_per_segment)
        else:
            p = np.clip(self.pressure_map.pressure(q), 0.0, self.arm.pressure_max)
            d.ctrl[self._act_ch] = p
            total = p.reshape(self.arm.n_segments, 3).sum(axis=1)
            d.ctrl[self._act_spine] = total
            d.ctrl[self._act_axial] = total
        if base is not None:
            d.ctrl[self._act_base] = base

    def _write_shape(self, q, base) -> None:
        """Write the modal shape of q (and the base position) into qpos; kinematics are stale after."""
        if self.plant == "kinematic" and getattr(self, "_ready", False):
            return   # kinematic plant: step() writes the shape (velocity from the difference)
        self._set_qpos(self._d.qpos, q, base)

    def _set_qpos(self, qpos, q, base) -> None:
        quat, e = joint_configuration(self.arm, q, self.links_per_segment, self._geometry)
        qpos[self._q_ax] = e[:, None]
        qpos[self._q_ball] = quat[:, None, :]
        if base is not None:
            qpos[self._q_base] = base

    def _settle_actuators(self) -> None:
        """Chamber lag states = their commands: the rod starts in equilibrium with its command."""
        d = self._d
        d.act[self._lag_adr] = d.ctrl[self._lag_act]

    def reset(self, keyframe_id=None):
        super().reset(keyframe_id)
        self._status = "ok"
        self._command = self._rest_command()
        self._apply(self._command)
        self._settle_actuators()
        self._mark_good()
        self._stale = True

    def reset_to(self, q) -> None:
        """Put the rod on the modal shape of q ((3N,) or the full action (n_action,)), velocities zero,
        and make q the command."""
        q = np.asarray(q, dtype=float)
        if self.arm.planar and q.shape == (self.arm.n_chambers,):
            q = np.concatenate([self._command[:2], q])
        if q.shape != (self.arm.n_action,) or not np.all(np.isfinite(q)):
            raise ValueError(f"reset_to needs a finite q of shape ({self.arm.n_chambers},) or "
                             f"({self.arm.n_action},), got {q.shape}")
        d = self._d
        mujoco.mj_resetData(self._m, d)
        self._status = "ok"
        self._command = np.clip(q, self._low, self._high)
        base, ql = self._split(self._command)
        self._set_qpos(d.qpos, ql, base)
        d.qvel[:] = 0.0
        self._apply(self._command)
        self._settle_actuators()
        mujoco.mj_forward(self._m, d)
        self._mark_good()
        self._stale = False

    # --- stepping --------------------------------------------------------------------------------
    def step(self, nstep: int = 1) -> None:
        """Advance ``nstep`` timesteps, checking the sim health after every one."""
        if self._status != "ok":
            return
        m, d = self._m, self._d
        if self.plant == "kinematic":
            np.copyto(self._qpos_prev, d.qpos)
            base, q = self._split(self._command)
            self._set_qpos(d.qpos, q, base)
            dt = nstep * m.opt.timestep
            mujoco.mj_differentiatePos(m, d.qvel, dt, self._qpos_prev, d.qpos)
            d.time += dt
            mujoco.mj_kinematics(m, d)
            self._stale = "com"
            return
        warn = d.warning.number          # live view of MuJoCo's warning counters
        if not self._healthy(warn):          # the state was broken from outside between steps
            self._diverge()
            return
        # The steps run in C, in chunks between two PRB corrections (one chunk for the length plant);
        # health is checked after each chunk and the last good state is the one after the previous call.
        left = int(nstep)
        while left > 0:
            k = left
            if self._correct:
                phase = self._step_count % CORRECT_EVERY
                if phase == 0:
                    self._prb_correction()
                k = min(left, CORRECT_EVERY - phase)
            t0 = d.time
            mujoco.mj_step(m, d, k)
            self._step_count += k
            left -= k
            # MuJoCo resets the data on a bad qpos/qvel/qacc (time goes back, a counter goes up); RK4-like
            # blow-ups without a warning show as huge or non-finite velocities.
            if d.time <= t0 or not self._healthy(warn):
                self._diverge()
                return
        self._save_good()
        self._stale = True

    def _prb_correction(self) -> None:
        """Rest shapes of the joints that make the discrete rod's statics those of the continuous tube.

        Two O(β²) effects of rigid links with a joint between two discs, β the joint's bend: the chamber
        tendons' moment about the joint is F·d·cos(β/2) instead of F·d, and the disc-to-disc distance is
        the chord (2h + e)·cos(β/2) while the tube's backbone between the discs is an arc of the same
        length. Each step, the ball's spring reference becomes w·(1 − cos(β/2)) (so k·β = F·d at rest)
        and the slide's reference (2h + e)·(1 − cos(β/2)/sinc(β/2)) (the arc through the discs keeps the
        tube's length); both from the current joint state, not from the command. Without them the
        pressure plant of sim3 misses beam theory by 3.7 % of the arm length (p95) at 5 links.
        """
        m, d = self._m, self._d
        quat = d.qpos[self._ball_flat]
        vec = quat[:, 1:]
        sin_half = np.linalg.norm(vec, axis=1)
        beta = 2.0 * np.arctan2(sin_half, quat[:, 0])
        half = 0.5 * beta
        cos_half = np.cos(half)
        # Reference rotation: same axis, angle β(1 − cos(β/2)).
        ref_half = half * (1.0 - cos_half)
        scale = np.where(sin_half > 1e-12, np.sin(ref_half) / np.maximum(sin_half, 1e-300), 0.0)
        ref = m.qpos_spring
        ref[self._ball_flat[:, 0]] = np.cos(ref_half)
        ref[self._ball_flat[:, 1:]] = vec * scale[:, None]
        e = d.qpos[self._ax_flat]
        ref[self._ax_flat] = (self._two_h + e) * (1.0 - cos_half / _sinc(half))

    def _healthy(self, warn) -> bool:
        d = self._d
        # A NaN anywhere in qvel makes the max NaN and the comparison False; a bad qpos makes MuJoCo warn.
        return warn.sum() == self._n_warn and np.abs(d.qvel).max(initial=0.0) <= QVEL_MAX

    def _save_good(self) -> None:
        d = self._d
        np.copyto(self._good_qpos, d.qpos)
        np.copyto(self._good_qvel, d.qvel)
        if self._m.na:
            np.copyto(self._good_act, d.act)
        self._good_time = d.time

    def _diverge(self) -> None:
        """Roll back to the last good step and freeze."""
        d = self._d
        np.copyto(d.qpos, self._good_qpos)
        np.copyto(d.qvel, self._good_qvel)
        if self._m.na:
            np.copyto(d.act, self._good_act)
        d.time = self._good_time
        d.qacc[:] = 0.0
        self._status = "diverged"
        mujoco.mj_kinematics(self._m, d)
        self._stale = "com"

    def _sync(self, com: bool = False) -> None:
        """Bring position-dependent quantities up to date with qpos (cheap: kinematics, then the
        com-based motion axes that Jacobians need)."""
        m, d = self._m, self._d
        if self._stale is True:
            mujoco.mj_kinematics(m, d)
            self._stale = "com"
        if com and self._stale == "com":
            mujoco.mj_comPos(m, d)
            self._stale = False

    # --- read-outs -------------------------------------------------------------------------------
    def tip_position(self) -> np.ndarray:
        """World position of the arm tip (last disc), m, (3,)."""
        self._sync()
        return self._d.site_xpos[self._tip].copy()

    def tip_velocity(self) -> np.ndarray:
        """World velocity of the arm tip, m/s, (3,)."""
        self._sync(com=True)
        mujoco.mj_jacSite(self._m, self._d, self._jacp, None, self._tip)
        return self._jacp @ self._d.qvel

    def chamber_lengths(self) -> np.ndarray:
        """Measured chamber length changes l_ij of the rod, m, (3N,) (polyline lengths, arc-corrected)."""
        self._sync()
        return lengths_from_tendons(self.arm, self.chamber_tendon_lengths(), self.links_per_segment)

    def chamber_tendon_lengths(self) -> np.ndarray:
        """Lengths of the chamber tendons (polylines through their disc sites), m, (3N,)."""
        self._sync()
        p = self._d.site_xpos[self._ch_sites]             # (3N, N+1, 3)
        seg = p[:, 1:] - p[:, :-1]
        return np.sqrt(np.einsum("ijk,ijk->ij", seg, seg)).sum(axis=1)

    def base_position(self) -> np.ndarray:
        """Planar-base position (x0, y0), m, (2,); zeros for a fixed base."""
        if self._q_base is None:
            return np.zeros(2)
        return self._d.qpos[self._q_base].copy()

    def body_points(self, points) -> np.ndarray:
        """World positions of backbone points [(section, xi), ...] (1-based sections), m, (K, 3).

        Between two discs the backbone is the cubic Hermite curve of the disc centres and tangents.
        """
        self._sync()
        key = tuple((int(a), float(b)) for a, b in points) if not isinstance(points, tuple) else points
        plan = self._point_cache.get(key)
        if plan is None:
            plan = self._point_cache[key] = self._point_plan(key)
        s0, s1, h = plan
        d = self._d
        p0, p1 = d.site_xpos[s0], d.site_xpos[s1]
        t0 = d.site_xmat[s0][:, 2::3]                     # disc z axes (third column of xmat)
        t1 = d.site_xmat[s1][:, 2::3]
        c = np.sqrt(((p1 - p0) ** 2).sum(axis=1))[:, None]
        return h[:, 0:1] * p0 + h[:, 1:2] * c * t0 + h[:, 2:3] * p1 + h[:, 3:4] * c * t1

    def _point_plan(self, points):
        """Disc sites and Hermite weights (h00, h10, h01, h11) of backbone points, for body_points."""
        n = self.links_per_segment
        s0, s1, h = [], [], []
        for section, xi in points:
            section, xi = int(section), float(xi)
            if not 1 <= section <= self.arm.n_segments or not 0.0 <= xi <= 1.0:
                raise ValueError(f"point ({section}, {xi}) is not (section in 1..{self.arm.n_segments}, "
                                 "xi in [0, 1])")
            x = xi * n
            k = min(int(x), n - 1)
            t = x - k
            s0.append(self._disc[section - 1, k])
            s1.append(self._disc[section - 1, k + 1])
            h.append((2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t, -2 * t**3 + 3 * t**2, t**3 - t**2))
        return np.array(s0, dtype=int), np.array(s1, dtype=int), np.array(h, dtype=float).reshape(-1, 4)

    def backbone_point(self, section: int, xi: float) -> np.ndarray:
        """World position of the backbone point (section, xi), m, (3,)."""
        return self.body_points([(section, xi)])[0]

    def disc_positions(self) -> np.ndarray:
        """World positions of every segment's discs 0..N, m, (n_segments, N+1, 3)."""
        self._sync()
        return self._d.site_xpos[self._disc].copy()

    def link_geom_ids(self) -> np.ndarray:
        """Geom ids of the arm links, base to tip."""
        return self._links.copy()

    def obstacle_geom_ids(self) -> np.ndarray:
        """Geom ids of the obstacles, in scene order."""
        return self._obstacles.copy()

    def arm_obstacle_contacts(self) -> int:
        """Number of arm–obstacle contacts in the current configuration."""
        if not len(self._obstacles):
            return 0
        self._sync()
        mujoco.mj_collision(self._m, self._d)
        d = self._d
        g1, g2 = d.contact.geom1, d.contact.geom2
        links, obst = self._link_set, self._obstacle_set
        return int(sum((a in links and b in obst) or (b in links and a in obst)
                       for a, b in zip(g1.tolist(), g2.tolist())))

    def min_clearance(self) -> float:
        """Smallest signed distance between any arm link and any obstacle, m (inf without obstacles)."""
        if not len(self._obstacles):
            return math.inf
        self._sync()
        m, d = self._m, self._d
        # Pairs in the order of a lower bound (link bounding sphere to obstacle bounding box); stop once
        # the bound passes the best distance found: the exact minimum at a few mj_geomDistance calls.
        lower = self._obstacle_bounds(d, d.geom_xpos[self._links]) - self._link_rbound
        order = np.argsort(lower, axis=None).tolist()
        flat = lower.ravel().tolist()
        n_obs = len(self._obstacles)
        best = math.inf
        for idx in order:
            if flat[idx] >= best:
                break
            g, o = self._links[idx // n_obs], self._obstacles[idx % n_obs]
            best = min(best, mujoco.mj_geomDistance(m, d, int(g), int(o), DISTMAX, self._fromto))
        return best
