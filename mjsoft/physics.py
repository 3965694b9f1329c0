"""dm_control ``Physics`` of the soft arm: lifecycle, the sim health monitor and the named read-outs.

The action is the paper's joint vector (chamber length changes l_ij, (3N,), after the planar base's two
coordinates where the arm has one, ``arm.n_action``); the plant (:mod:`mjsoft.plants`, chosen once at
:meth:`SoftArmPhysics.build`) decides what it means. The pressure plant also takes channel pressures
directly (:meth:`SoftArmPhysics.set_pressures`). The rod's geometry is :mod:`mjsoft.rod`; clearance and
contacts are :class:`mjsoft.sensing.ArmObstacles`.

The tendon of a chamber is a polyline through its disc sites, so a perfect arc of chamber length L0 + l
measures (L0 + l)·sinc(φ/2N); the :meth:`SoftArmPhysics.chamber_lengths` read-out inverts that relation.

Sim health: every step of a dynamic plant checks MuJoCo's warning counters and the finiteness and size
of qvel (MuJoCo warns on a bad qpos). On a divergence the state rolls back to the last good step,
``status`` becomes ``"diverged"`` and the physics freezes: no further commands, no further steps, never
NaN onward.
"""

from __future__ import annotations

import math

import numpy as np

from mjsoft import model as model_lib
from mjsoft import names, plants
from mjsoft._mujoco import dm_mujoco, mujoco, wrapper
from mjsoft.motion import ObstacleMotions
from mjsoft.pressure_map import get_map
from mjsoft.rod import HermiteSites, hermite_plan, lengths_from_tendons
from mjsoft.sensing import ArmObstacles

QVEL_MAX = 1.0e4     # |qvel| beyond this (m/s or rad/s) is a divergence even without a MuJoCo warning
_QVEL_MAX2 = QVEL_MAX * QVEL_MAX
_sum, _max = np.add.reduce, np.maximum.reduce      # reductions without the method wrappers


class SoftArmPhysics(dm_mujoco.Physics):
    """The soft arm's Physics: construct with :meth:`build`; read it only through the named read-outs.

    ``plant`` is the :class:`mjsoft.plants.Plant` in use (``plant.name`` its registry name).
    """

    @classmethod
    def build(cls, arm, scene=None, *, plant: str = "length", links_per_segment: int | None = None,
              gravity: bool = True, pressure_map: str | None = None,
              timestep: float | None = None) -> SoftArmPhysics:
        """Compile the model of ``arm`` in ``scene`` once and wrap it (arguments as :func:`model.build_spec`;
        ``pressure_map`` is the length -> pressure map in front of the pressure plant, None: the arm's own)."""
        n_links = model_lib.links_or_default(links_per_segment, plant)
        m = model_lib.build_model(arm, scene, links_per_segment=n_links, plant=plant, gravity=gravity,
                                  timestep=timestep)
        obj = cls.__new__(cls)
        obj._configure(arm, plants.get(plant), n_links, get_map(arm, pressure_map),
                       () if scene is None else tuple(scene.obstacles))
        dm_mujoco.Physics.__init__(obj, wrapper.MjData(wrapper.MjModel(m)))
        return obj

    # --- set-up --------------------------------------------------------------------------------
    def _configure(self, arm, plant_cls, n_links, pressure_map, obstacles):
        self.arm = arm
        self._plant_cls = plant_cls
        self.links_per_segment = n_links
        self.pressure_map = pressure_map
        self._obstacles = obstacles

    def copy(self, share_model=False):
        """A copy with the same arm, plant, command, status and full state."""
        new = self.__class__.__new__(self.__class__)
        new._configure(self.arm, self._plant_cls, self.links_per_segment, self.pressure_map, self._obstacles)
        new._warnings_cause_exception = True
        new._reload_from_data(self.data._make_copy(share_model=share_model))
        if self.motions:
            new.motions = new.plant.motions = self.motions.copy()
        new._command = self._command.copy()
        new.plant.apply(*new._split(new._command))      # the plant's own state; ctrl is copied below
        src, dst = self._d, new._d
        for field in ("qpos", "qvel", "act", "ctrl"):
            np.copyto(getattr(dst, field), getattr(src, field))
        np.copyto(new._m.qpos_spring, self._m.qpos_spring)
        dst.time = src.time
        new._status = self._status
        mujoco.mj_forward(new._m, dst)
        new._mark_good()
        return new

    def _reload_from_data(self, data):
        if not hasattr(self, "arm"):
            raise TypeError("SoftArmPhysics needs its arm: use SoftArmPhysics.build(...) or .copy()")
        super()._reload_from_data(data)
        self._index()
        self._start()

    def _index(self):
        m = self.model.ptr
        arm, n = self.arm, self.links_per_segment
        self._m, self._d = m, self.data.ptr
        self._joints = plants.RodJoints(m, arm, n)
        self.plant = self._plant_cls(arm, m, self._d, self._joints, self.pressure_map)
        seg = range(1, arm.n_segments + 1)
        lagged = [i for i in range(m.nu) if m.actuator_dyntype[i] != mujoco.mjtDyn.mjDYN_NONE]
        self._lag_act = np.array(lagged, dtype=int)
        self._lag_adr = np.array([m.actuator_actadr[i] for i in lagged], dtype=int)
        self._disc = np.array([[m.site(names.disc(i, k)).id for k in range(n + 1)] for i in seg])
        self._tip = m.site(names.TIP).id
        # Chamber tendon j of segment i runs straight through its chamber sites on discs 0..N: its length
        # is the polyline length of those sites (what mj_tendon computes, without the Jacobian).
        self._ch_sites = np.array([[m.site(names.chamber_site(i, k, j)).id for k in range(n + 1)]
                                   for i in seg for j in names.CHAMBERS])
        # The sites at either end of every tendon's pieces ((3N, N) flattened): one gather each.
        self._ch_ends = self._ch_sites[:, 1:].ravel(), self._ch_sites[:, :-1].ravel()
        self._point_cache: dict = {}
        links = [m.geom(names.link(i, k)).id for i in seg for k in range(1, n + 1)]
        obstacles = [m.geom(names.obstacle(k)).id for k in range(len(self._obstacles))]
        # Moving obstacles (mocap bodies): ``motions.place`` sets an episode's paths, the plant moves them.
        self.motions = ObstacleMotions(self._obstacles, m) if any(o.motion for o in self._obstacles) else None
        self.plant.motions = self.motions
        self._arm_obstacles = ArmObstacles(m, links, obstacles)
        self._jacp = np.zeros((3, m.nv))
        d = self._d       # live views of the state, taken once (each attribute read makes a new array)
        self._qpos, self._qvel, self._act, self._warn = d.qpos, d.qvel, d.act, d.warning.number
        self._site_xpos, self._site_xmat, self._abs_qvel = d.site_xpos, d.site_xmat, np.zeros(m.nv)
        self._good_qpos = np.zeros(m.nq)
        self._good_qvel = np.zeros(m.nv)
        self._good_act = np.zeros(m.na)
        self._low, self._high = arm.action_bounds
        self._planar = arm.planar

    def _start(self) -> None:
        """A fresh start at the rest command, chamber lags settled."""
        self._status = "ok"
        self._command = np.zeros(self.arm.n_action)
        if self.motions:
            self.motions.apply(self._d)
        self.plant.start(*self._split(self._command))
        self._settle_actuators()
        self._mark_good()
        self._stale = True

    def _mark_good(self) -> None:
        """The current state is the last good one; warnings so far are not ours."""
        self.plant.reset_schedule()
        self._n_warn = int(self._d.warning.number.sum())
        self._save_good()

    def _settle_actuators(self) -> None:
        """Chamber lag states = their commands: the rod starts in equilibrium with its command."""
        d = self._d
        d.act[self._lag_adr] = d.ctrl[self._lag_act]

    def reset(self, keyframe_id=None):
        super().reset(keyframe_id)
        self._start()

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
        if self.motions:
            self.motions.apply(d)
        self._status = "ok"
        self._command = np.clip(q, self._low, self._high)
        ql, base = self._split(self._command)
        self._joints.write(d.qpos, ql, base)
        d.qvel[:] = 0.0
        self.plant.apply(ql, base)
        self._settle_actuators()
        mujoco.mj_forward(self._m, d)
        self._mark_good()
        self._stale = False

    # --- commands --------------------------------------------------------------------------------
    @property
    def status(self) -> str:
        """``"ok"`` or ``"diverged"`` (frozen)."""
        return self._status

    def control_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) of the action, each (n_action,): base ±arm.base_range (m), then q_min, q_max (m)."""
        return self._low.copy(), self._high.copy()

    def command(self) -> np.ndarray:
        """The last (clipped) action given to :meth:`set_command` or :meth:`reset_to`, (n_action,)."""
        return self._command.copy()

    def set_command(self, action) -> None:
        """Validate, clip and apply an action of shape (n_action,).

        Raises:
            ValueError: wrong shape, NaN or inf. A diverged physics ignores further commands.
        """
        a = np.asarray(action, dtype=float)
        if a.shape != self._low.shape:
            raise ValueError(f"action must have shape ({self.arm.n_action},), got {a.shape}")
        if not all(map(math.isfinite, a.tolist())):      # (plain floats: cheaper than numpy on (n_action,))
            raise ValueError("action contains NaN or inf")
        if self._status != "ok":
            return
        self._command = np.minimum(np.maximum(a, self._low), self._high)      # clip
        self.plant.apply(*self._split(self._command))

    def set_pressures(self, p) -> None:
        """Channel pressures (Pa, (3N,), clipped to [0, pressure_max]) straight to the pressure plant.

        Raises:
            ValueError: wrong shape, NaN or inf, or a plant other than the pressure plant.
        """
        p = np.asarray(p, dtype=float)
        if p.shape != (self.arm.n_chambers,) or not np.isfinite(p).all():
            raise ValueError(f"pressures must be finite, of shape ({self.arm.n_chambers},), got {p.shape}")
        if self._status == "ok":
            self.plant.set_pressures(p)

    def _split(self, a):
        if self._planar:
            return a[2:], a[:2]
        return a, None

    # --- stepping --------------------------------------------------------------------------------
    def step(self, nstep: int = 1) -> None:
        """Advance ``nstep`` timesteps, checking the sim health after every chunk of the plant."""
        if self._status != "ok":
            return
        d = self._d
        if not self.plant.dynamic:
            self.plant.advance(nstep)       # one geometric update, kinematics included
            self._stale = "com"
            return
        if not self._healthy():          # the state was broken from outside between steps
            self._diverge()
            return
        left, advance = int(nstep), self.plant.advance
        while left > 0:
            t0 = d.time
            left -= advance(left)
            # MuJoCo resets the data on a bad qpos/qvel/qacc (time goes back, a counter goes up); RK4-like
            # blow-ups without a warning show as huge or non-finite velocities.
            if d.time <= t0 or not self._healthy():
                self._diverge()
                return
        self._save_good()
        self._stale = True

    def _healthy(self) -> bool:
        # A NaN anywhere in qvel makes the max NaN and the comparison False; a bad qpos makes MuJoCo warn.
        # qvel·qvel < QVEL_MAX² implies max |qvel| < QVEL_MAX (rounding is monotonic, the terms are >= 0) and
        # costs one call: the max is needed only above it (or on a NaN, an inf, an overflow), same verdict.
        qvel = self._qvel
        return sum(self._warn.tolist()) == self._n_warn and \
            (qvel.dot(qvel) < _QVEL_MAX2 or _max(np.abs(qvel, out=self._abs_qvel), initial=0.0) <= QVEL_MAX)

    def _save_good(self) -> None:
        self._good_qpos[:] = self._qpos
        self._good_qvel[:] = self._qvel
        if self._m.na:
            self._good_act[:] = self._act
        self._good_time = self._d.time

    def _diverge(self) -> None:
        """Roll back to the last good step and freeze."""
        d = self._d
        np.copyto(d.qpos, self._good_qpos)
        np.copyto(d.qvel, self._good_qvel)
        if self._m.na:
            np.copyto(d.act, self._good_act)
        d.time = self._good_time
        if self.motions:
            self.motions.apply(d)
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
        return self._site_xpos[self._tip].copy()

    def tip_velocity(self) -> np.ndarray:
        """World velocity of the arm tip, m/s, (3,)."""
        self._sync(com=True)
        mujoco.mj_jacSite(self._m, self._d, self._jacp, None, self._tip)
        return self._jacp @ self._qvel

    def chamber_lengths(self) -> np.ndarray:
        """Measured chamber length changes l_ij of the rod, m, (3N,) (polyline lengths, arc-corrected)."""
        self._sync()
        return lengths_from_tendons(self.arm, self.chamber_tendon_lengths(), self.links_per_segment)

    def chamber_tendon_lengths(self) -> np.ndarray:
        """Lengths of the chamber tendons (polylines through their disc sites), m, (3N,)."""
        self._sync()
        xpos = self._site_xpos
        d = xpos.take(self._ch_ends[0], 0) - xpos.take(self._ch_ends[1], 0)     # (3N·N, 3)
        d *= d
        piece = d[:, 0] + d[:, 2]      # in the order of the einsum this replaced (the suite's results depend on it)
        piece += d[:, 1]
        return _sum(np.sqrt(piece).reshape(-1, self.links_per_segment), 1)

    def base_position(self) -> np.ndarray:
        """Planar-base position (x0, y0), m, (2,); zeros for a fixed base."""
        if self._joints.base is None:
            return np.zeros(2)
        return self._d.qpos[self._joints.base].copy()

    def body_points(self, points) -> np.ndarray:
        """World positions of backbone points [(section, xi), ...] (1-based sections), m, (K, 3):
        the cubic Hermite curve of the disc centres and tangents (:func:`mjsoft.rod.hermite`)."""
        self._sync()
        return self._hermite(points)(self._site_xpos, self._site_xmat)

    def tip_and_body_points(self, points) -> np.ndarray:
        """:meth:`tip_position` then :meth:`body_points` of ``points``, one array (1 + K, 3), m."""
        self._sync()
        curve = self._hermite(points)
        out = np.empty((1 + len(curve), 3))
        out[0] = self._site_xpos[self._tip]
        out[1:] = curve(self._site_xpos, self._site_xmat)
        return out

    def _hermite(self, points) -> HermiteSites:
        key = tuple((int(a), float(b)) for a, b in points) if not isinstance(points, tuple) else points
        curve = self._point_cache.get(key)
        if curve is None:
            seg, k, h = hermite_plan(key, self.arm.n_segments, self.links_per_segment)
            curve = self._point_cache[key] = HermiteSites(self._disc[seg, k], self._disc[seg, k + 1], h)
        return curve

    def backbone_point(self, section: int, xi: float) -> np.ndarray:
        """World position of the backbone point (section, xi), m, (3,)."""
        return self.body_points([(section, xi)])[0]

    def disc_positions(self) -> np.ndarray:
        """World positions of every segment's discs 0..N, m, (n_segments, N+1, 3)."""
        self._sync()
        return self._d.site_xpos[self._disc].copy()

    def link_geom_ids(self) -> np.ndarray:
        """Geom ids of the arm links, base to tip."""
        return self._arm_obstacles.links.copy()

    def obstacle_geom_ids(self) -> np.ndarray:
        """Geom ids of the obstacles, in scene order."""
        return self._arm_obstacles.obstacles.copy()

    def obstacle_positions(self) -> np.ndarray:
        """World positions of the obstacles' centres, in scene order, m, (n_obstacles, 3)."""
        self._sync()
        return self._d.geom_xpos[self._arm_obstacles.obstacles].copy()

    def arm_obstacle_contacts(self) -> int:
        """Number of arm–obstacle contacts in the current configuration."""
        self._sync()
        return self._arm_obstacles.contacts(self._d)

    def min_clearance(self, bound: float = np.inf) -> float:
        """Smallest signed distance between any arm link and any obstacle, m (inf without obstacles);
        with ``bound``, a value at or above it wherever the distance is (see :class:`ArmObstacles`)."""
        self._sync()
        return self._arm_obstacles.min_clearance(self._d, bound)
