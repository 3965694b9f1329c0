"""The three plants of the soft arm, one class each behind one interface, and their registry ``PLANTS``.

The action is the paper's joint vector: chamber length changes l_ij, (3N,), after the planar base's
(x0, y0) where the arm has one. A plant decides what it means:

* ``kinematic`` -- the paper's own simulation: each step writes the rod's joint positions from the modal
  (constant-curvature) kinematics of the command and runs only ``mj_kinematics``; no dynamics,
  ``data.time`` advances by the timestep, one geometric update per step call whatever ``nstep``.
* ``length`` -- ideal length-controlled chambers: position servos on the chamber tendons. The servo asks
  for the polyline length of the modal arc (:func:`mjsoft.rod.tendon_targets`).
* ``pressure`` -- the pneumatic prototype. Its input is the channel pressures p (Pa, the rig's unit),
  clipped to [0, pressure_max] (a chamber cannot pull); every chamber tendon is pushed with p·A and the
  spine and axial tendons carry the wall's reaction (:mod:`mjsoft.model`). A length action goes through
  the pressure map (:mod:`mjsoft.pressure_map`) in front of it. The joints' rest shapes get the PRB
  correction (:func:`mjsoft.rod.prb_rest_shape`) every ``CORRECT_EVERY`` steps, so the rod's statics
  are the continuous tube's at any link count.

Each plant declares its chamber actuators for :func:`mjsoft.model.build_spec`, its default timestep
(``discrete`` integrator) and link count. Every chamber actuator has a first-order lag ``CHAMBER_TAU``.
"""

from __future__ import annotations

import numpy as np

from mjsoft import names, rod
from mjsoft._mujoco import mujoco

KP_RATIO = 1000.0        # length servo gain / chamber stiffness: 300 sags 0.17 mm, 3000 is 1.8x slower
CHAMBER_TAU = 0.05       # s, first-order lag of every chamber actuator (filling time)
CORRECT_EVERY = 5        # steps between updates of the PRB correction (pressure plant); it varies slowly


def chamber_stiffness(arm) -> np.ndarray:
    """Axial stiffness of one chamber line of the tube, N/m, per segment (N,): beam theory,
    a force F at radius r strains it by F/(E A_w) + F r²/(E I)."""
    E = arm.material.young_modulus
    return np.array([E / (s.length * (1.0 / s.wall_area + s.actuator_radius**2 / s.second_moment))
                     for s in arm.segments])


def _chamber_lag(actuator) -> None:
    """First-order lag ctrl -> act (chamber filling): a step command must not hit the rod at once."""
    actuator.dyntype = mujoco.mjtDyn.mjDYN_FILTEREXACT
    actuator.dynprm[0] = CHAMBER_TAU


class RodJoints:
    """qpos addresses of the rod's joints, read once by name, and the writer of a modal shape into them."""

    def __init__(self, model, arm, n_links: int):
        jq = lambda name: model.joint(name).qposadr[0]  # noqa: E731
        seg, links = range(1, arm.n_segments + 1), range(1, n_links + 1)
        self.slide = np.array([[jq(names.slide(i, k)) for k in links] for i in seg])       # (n_segments, N)
        ball = np.array([[jq(names.bend(i, k)) for k in links] for i in seg])
        self.ball = ball[:, :, None] + np.arange(4)          # (n_segments, N, 4) quaternion addresses
        self.base = np.array([jq(name) for name in names.BASE_JOINTS]) if arm.planar else None
        self.arm, self.n_links = arm, n_links
        self.geometry = rod.Geometry(arm, n_links)

    def write(self, qpos, q, base) -> None:
        """Put the modal shape of q (3N,) and the base position (2,) or None into ``qpos``."""
        quat, e = rod.joint_configuration(self.arm, q, self.n_links, self.geometry)
        qpos[self.slide] = e[:, None]
        qpos[self.ball] = quat[:, None, :]
        if base is not None:
            qpos[self.base] = base


class Plant:
    """One plant of a compiled model: ``apply`` a command, ``advance`` the state.

    Args:
        arm: :class:`mjsoft.arm.Arm`.  model, data: ``mujoco.MjModel`` / ``MjData`` (raw).
        joints: the model's :class:`RodJoints`.  pressure_map: the length -> pressure map in front of the
            pressure plant (:class:`mjsoft.pressure_map.PressureMap`).
    """

    name = ""
    timestep = 0.002     # s, default (`discrete` integrator)
    links = 5            # links per segment, default. `mjsoft bench model`, sim3 length plant, 4/5/6/10 links:
                         # p95 tip error 0.81/0.56/0.45/0.32 % at 20/15/15/4.6x real time (pressure 21x,
                         # proto2 length 49x, pressure 42x at 5): 5 holds both the 1 % and the speed targets
    dynamic = True       # MuJoCo integrates it (health-checked); the kinematic plant only writes shapes
    motions = None       # the model's moving obstacles (:class:`mjsoft.motion.ObstacleMotions`), set by the physics

    def __init__(self, arm, model, data, joints: RodJoints, pressure_map):
        self.arm, self.m, self.d, self.joints, self.pressure_map = arm, model, data, joints, pressure_map
        seg = range(1, arm.n_segments + 1)
        self.act_chambers = np.array([model.actuator(names.chamber(i, j)).id for i in seg for j in names.CHAMBERS])
        self.act_base = (np.array([model.actuator(n).id for n in names.BASE_JOINTS]) if arm.planar else None)
        ids = self.act_chambers      # written through a slice where consecutive (a view, not a scatter)
        self._chamber_rows = slice(int(ids[0]), int(ids[-1]) + 1) if (np.diff(ids) == 1).all() else ids
        self._ctrl = data.ctrl

    @staticmethod
    def add_actuators(spec, arm) -> None:
        """Add this plant's chamber actuators (named :func:`mjsoft.names.chamber`) to ``spec``."""
        raise NotImplementedError

    def apply(self, q, base) -> None:
        """Command chamber length changes q (m, (3N,), in range) and the base position (m, (2,) or None)."""
        self._chambers(q)
        if base is not None:
            self.d.ctrl[self.act_base] = base

    def _chambers(self, q) -> None:
        raise NotImplementedError

    def start(self, q, base) -> None:
        """Apply the command of a fresh start (build, reset)."""
        self.apply(q, base)

    def reset_schedule(self) -> None:
        """The state was set from outside (reset, copy): start any internal schedule over."""

    def advance(self, nstep: int) -> int:
        """Advance up to ``nstep`` timesteps; returns how many ran (a chunk: health is checked after it)."""
        self._step(nstep)
        return nstep

    def _step(self, nstep: int) -> None:
        """``nstep`` mj_steps; moving obstacles are put in place before each one (and after the last)."""
        if not self.motions:
            mujoco.mj_step(self.m, self.d, nstep)
            return
        for _ in range(nstep):
            self.motions.apply(self.d)
            mujoco.mj_step(self.m, self.d)
        self.motions.apply(self.d)

    def set_pressures(self, p) -> None:
        raise ValueError(f"the {self.name} plant takes chamber lengths, not pressures: use the pressure plant")


class LengthPlant(Plant):
    """Ideal length-controlled chambers: a position servo on every chamber tendon (ctrl = tendon length, m)."""

    name = "length"
    timestep = 0.004     # s: same tip error as 2 ms (0.485 vs 0.485 % p95, sim3, 5 links) at half the cost;
                         # its stiff servos make `discrete` iterate (2-4x a pressure step)

    @staticmethod
    def add_actuators(spec, arm) -> None:
        k_ch = chamber_stiffness(arm)
        for i, seg in enumerate(arm.segments, start=1):
            for j in names.CHAMBERS:
                a = spec.add_actuator(name=names.chamber(i, j), target=names.chamber(i, j),
                                      trntype=mujoco.mjtTrn.mjTRN_TENDON)
                a.set_to_position(kp=KP_RATIO * k_ch[i - 1], dampratio=1.0)
                a.ctrlrange = (0.5 * (seg.length + seg.l_min), seg.length + seg.l_max)
                # No force limit: a saturated stiff servo loses the integrator's implicit treatment and
                # chatters (measured on proto2). An ideal length chamber pushes through an obstacle
                # (sim3 step into a wall: ~15 mm); the pressure plant is force-limited by nature.
                _chamber_lag(a)

    def _chambers(self, q) -> None:
        self._ctrl[self._chamber_rows] = rod.tendon_target_list(self.arm, np.asarray(q, dtype=float).tolist(),
                                                                  self.joints.n_links)


class KinematicPlant(LengthPlant):
    """The paper's simulation: the modal shape of the command written into the joints (the length model's
    actuators are compiled and left idle)."""

    name = "kinematic"
    timestep = 0.002
    links = 10           # 0.28 % p95 tip error (0.61 % at 5), 300x real time either way
    dynamic = False

    def __init__(self, *args):
        super().__init__(*args)
        self._q, self._base = np.zeros(self.arm.n_chambers), None
        self._qpos_prev = np.zeros(self.m.nq)

    def apply(self, q, base) -> None:
        self._q, self._base = q, base        # written in advance(): the velocity is the difference

    def start(self, q, base) -> None:
        self.apply(q, base)
        self.joints.write(self.d.qpos, q, base)

    def advance(self, nstep: int) -> int:
        m, d = self.m, self.d
        np.copyto(self._qpos_prev, d.qpos)
        self.joints.write(d.qpos, self._q, self._base)
        dt = nstep * m.opt.timestep
        mujoco.mj_differentiatePos(m, d.qvel, dt, self._qpos_prev, d.qpos)
        d.time += dt
        if self.motions:
            self.motions.apply(d)
        mujoco.mj_kinematics(m, d)
        return nstep


class PressurePlant(Plant):
    """The pneumatic prototype: ctrl = channel pressure (Pa) on every chamber tendon (force p·A)."""

    name = "pressure"

    def __init__(self, *args):
        super().__init__(*args)
        seg = range(1, self.arm.n_segments + 1)
        self.act_spine = np.array([self.m.actuator(names.spine(i)).id for i in seg])
        self.act_axial = np.array([self.m.actuator(names.axial(i)).id for i in seg])
        self._ball = self.joints.ball.reshape(-1, 4)
        self._slide = self.joints.slide.reshape(-1)
        self._two_h = np.repeat(self.arm.L0 / self.joints.n_links, self.joints.n_links)   # link length per joint
        self._step_count = 0

    @staticmethod
    def add_actuators(spec, arm) -> None:
        areas, pmax = arm.actuator_area, arm.pressure_max
        for i in range(1, arm.n_segments + 1):
            for j in names.CHAMBERS:
                a = spec.add_actuator(name=names.chamber(i, j), target=names.chamber(i, j),
                                      trntype=mujoco.mjtTrn.mjTRN_TENDON)
                a.gainprm[0] = areas[i - 1]
                a.ctrlrange = (0.0, pmax)
                _chamber_lag(a)
            for name, sign in ((names.spine(i), -1.0), (names.axial(i), 1.0)):
                a = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_TENDON)
                a.gainprm[0] = sign * areas[i - 1]
                a.ctrlrange = (0.0, 3.0 * pmax)
                _chamber_lag(a)

    def _chambers(self, q) -> None:
        self.set_pressures(self.pressure_map.pressure(q))

    def set_pressures(self, p) -> None:
        """Channel pressures, Pa, (3N,), clipped to [0, pressure_max]; the spine and axial tendons carry
        each segment's summed end-cap load."""
        p = np.clip(p, 0.0, self.arm.pressure_max)
        d = self.d
        d.ctrl[self.act_chambers] = p
        total = p.reshape(self.arm.n_segments, 3).sum(axis=1)
        d.ctrl[self.act_spine] = total
        d.ctrl[self.act_axial] = total

    def reset_schedule(self) -> None:
        self._step_count = 0

    def advance(self, nstep: int) -> int:
        # The steps run in C, in chunks between two PRB corrections.
        phase = self._step_count % CORRECT_EVERY
        if phase == 0:
            self._correct()
        k = min(nstep, CORRECT_EVERY - phase)
        self._step(k)
        self._step_count += k
        return k

    def _correct(self) -> None:
        """The joints' spring references from the current joint state (not from the command)."""
        m, d = self.m, self.d
        ref_quat, ref_e = rod.prb_rest_shape(d.qpos[self._ball], d.qpos[self._slide], self._two_h,
                                             self.arm.material.thinning_exponent)
        m.qpos_spring[self._ball] = ref_quat
        m.qpos_spring[self._slide] = ref_e


PLANTS: dict[str, type[Plant]] = {p.name: p for p in (KinematicPlant, LengthPlant, PressurePlant)}


def get(name: str) -> type[Plant]:
    """The plant class named ``name`` (one of :data:`PLANTS`)."""
    try:
        return PLANTS[name]
    except KeyError:
        raise ValueError(f"plant must be one of {tuple(PLANTS)}, got {name!r}") from None
