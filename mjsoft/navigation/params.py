"""Parameters of the reactive navigation policies (MFI and its APF baseline) and of their sensing.

One frozen, self-validating dataclass per concept. Each field carries its own check in its
metadata (a positive or non-negative number, a choice, a flag, ...), so every class checks its own
fields and its cross-field rules in :meth:`_Checked._check`. The defaults are the values that
worked on the sim3 arm (docs/navigation.md, "Parameters": the paper gives none). Units are SI: m,
s, m/s, m/s^2. Build from overrides with ``MFIParams.from_dict({...})``: an unknown key or a bad
value raises :class:`mjsoft.errors.MjsoftError` naming the key. numpy free.
"""

from __future__ import annotations

import dataclasses
import math

from mjsoft.config import is_finite
from mjsoft.errors import MjsoftError

MAX_ACTIVE_POINTS = 20   # per segment: the sensor and the guard cost grow with it (the suite uses 3-7)


def _positive(default, *, zero: bool = False):
    """A finite number > 0 (>= 0 with ``zero``: a gain that may be switched off), stored as float."""
    return dataclasses.field(default=default, metadata={"check": "zero" if zero else "positive"})


def _choice(default: str, *choices: str):
    return dataclasses.field(default=default, metadata={"check": "choice", "choices": (default,) + choices})


def _flag(default: bool):
    return dataclasses.field(default=default, metadata={"check": "flag"})


def _check_field(f: dataclasses.Field, value):
    """``value`` checked against the metadata of field ``f``; returns the value to store."""
    kind = f.metadata["check"]
    if kind == "choice":
        if value not in f.metadata["choices"]:
            raise MjsoftError(f"must be one of {', '.join(f.metadata['choices'])}; got {value!r}", key=f.name)
        return value
    if kind == "flag":
        if not isinstance(value, bool):
            raise MjsoftError(f"must be true or false, got {value!r}", key=f.name)
        return value
    if kind == "count":
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_ACTIVE_POINTS:
            raise MjsoftError(f"must be an integer in 1 .. {MAX_ACTIVE_POINTS}, got {repr(value)[:40]}", key=f.name)
        return value
    if kind == "unit3":
        try:
            vec = tuple(float(x) for x in value)
        except (TypeError, ValueError, OverflowError):
            raise MjsoftError(f"must be three numbers, got {value!r}", key=f.name) from None
        norm = math.sqrt(sum(x * x for x in vec)) if len(vec) == 3 else 0.0
        if len(vec) != 3 or not math.isfinite(norm) or norm == 0.0:
            raise MjsoftError(f"must be a non-zero, finite 3-vector, got {value!r}", key=f.name)
        return tuple(x / norm for x in vec)
    if kind == "optional" and value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not is_finite(value):
        raise MjsoftError(f"must be a finite number, got {repr(value)[:40]}", key=f.name)
    may_be_zero = kind in ("zero", "optional")
    if value < 0 or (value == 0 and not may_be_zero):
        raise MjsoftError(f"must be {'non-negative' if may_be_zero else 'positive'}, got {value!r}", key=f.name)
    return float(value)


@dataclasses.dataclass(frozen=True)
class _Checked:
    """Checks every field by its metadata on construction, then :meth:`_check`."""

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _check_field(f, getattr(self, f.name)))
        self._check()

    def _check(self) -> None:
        """Cross-field checks of the class."""

    @classmethod
    def from_dict(cls, overrides: dict | None = None):
        """The defaults with ``overrides`` applied; an unknown key raises MjsoftError naming it."""
        overrides = dict(overrides or {})
        known = {f.name for f in dataclasses.fields(cls)}
        for key in overrides:
            if key not in known:
                raise MjsoftError(f"unknown {cls.__name__} parameter (known: {', '.join(sorted(known))})",
                                  key=str(key))
        return cls(**overrides)

    @classmethod
    def coerce(cls, params):
        """None -> defaults; a dict -> :meth:`from_dict`; an instance of ``cls`` as is."""
        if params is None:
            return cls()
        if isinstance(params, cls):
            return params
        if isinstance(params, dict):
            return cls.from_dict(params)
        raise MjsoftError(f"must be a {cls.__name__}, a dict of overrides or None, got "
                          f"{type(params).__name__}", key="params")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class Sensing(_Checked):
    """What the environment senses, the same for every policy (a task's ``[sensing]`` table, Sec. V):
    the closest obstacle point to the tip and to each active point, only inside ``range``."""

    active_points_per_segment: int = dataclasses.field(default=3, metadata={"check": "count"})  # m of Sec. III-B
    range: float = _positive(0.06)          # m, r_l2: the sensing cutoff; lambda_b = 0 beyond, Eq. (25)
    margin: float | None = dataclasses.field(default=None, metadata={"check": "optional"})
    # m obstacle inflation seen by the sensor; None: the arm's outer radius + 8 mm (mjsoft.suite)
    # What the sensor gets wrong ([sensing] noise, latency, dropout; applied by mjsoft.motion.SensingDelay):
    # the policy reads them only to switch on its sensing filter (docs/navigation.md "Sensing filter").
    noise: float = _positive(0.0, zero=True)     # m, std of the Gaussian on each coordinate of a sensed point
    latency: float = _positive(0.0, zero=True)   # s, age of the points the policy sees
    dropout: float = _positive(0.0, zero=True)   # -, probability a sensed point is missing for a step

    @property
    def imperfect(self) -> bool:
        """Whether the task declares any noise, latency or dropout."""
        return bool(self.noise or self.latency or self.dropout)


@dataclasses.dataclass(frozen=True)
class CommonParams(_Checked):
    """Velocity integration, redundancy resolution and limits shared by MFI and APF."""

    # The body-task blending, Eq. (25): lambda_b = 1 below r_l1, 0 from the sensing range r_l2 on.
    r_l1: float = _positive(0.02)           # m
    # Velocity integration p_dot(t + dt) = p_dot(t) + F dt (Sec. IV), with safety caps.
    F_max: float = _positive(0.5)           # m/s^2, cap on |F| of the tip and of the body point
    v_max: float = _positive(0.1)           # m/s, cap on the integrated tip speed
    v_body_max: float = _positive(0.05)     # m/s, cap on the integrated active-point speed
    preserve_speed: bool = _flag(True)      # integrate the part of F orthogonal to p_dot as a rotation
    # Redundancy resolution, Eqs. (22)-(24).
    damping: float = _positive(0.02)        # mu of the damped pseudo-inverse J^T (J J^T + mu^2 I)^-1 (-), > 0:
                                            # the box problem's free columns can number fewer than the task rows
    K_pz_norm: float = _positive(0.25, zero=True)    # s^-2, K_pz / (l_mid - l_min)^2 of the z rate
    K_pz0_norm: float = _positive(0.25, zero=True)   # s^-2, K_pz0 / (l_mid - l_min)^2 of the base rate z0
    K_Dz: float = _positive(1.0, zero=True)          # s^-1, damping of the z rate
    z_max: float = _positive(0.02, zero=True)        # m/s, saturation of each z_i (anti wind-up)
    qdot_max: float = _positive(0.02)       # m/s, rate limit of every chamber (and base coordinate)
    # Body guard (not in the paper, docs/navigation.md "Body guard"): every sensed body point inside
    # r_guard_on keeps the barrier dr/dt >= -K_guard (r - r_guard), as guard_mode says.
    K_guard: float = _positive(3.0, zero=True)       # s^-1 (0 switches the guard off)
    r_guard: float = _positive(0.012, zero=True)     # m, about the body radius (11.5 mm for sim3)
    r_guard_on: float = _positive(0.03)     # m
    guard_points: str = _choice("all", "closest")    # every sensed body point inside r_guard_on, or the closest
    guard_mode: str = _choice("task", "project")     # barriers above the tip task, or a projection of the rates
    guard_weight: float = _positive(10.0)   # weight of the barrier rows against the tip rows ("task")
    # Stall rule (not in the paper, docs/navigation.md "Stall rule"); 0 switches it off.
    tip_sync: float = _positive(0.8, zero=True)      # - (fraction of the commanded speed)
    mode: str = _choice("auto", "full", "tip_only")  # (24), q_dot = q_dot_t, or tip_only if N < 3
    limits: str = _choice("active_set", "clip")      # limit-aware (default) or the clip-only baseline


@dataclasses.dataclass(frozen=True)
class MFIParams(CommonParams):
    """Magnetic-field-inspired navigation, Eqs. (7)-(20)."""

    # Speed control, Eq. (17).
    v_d: float = _positive(0.02)            # m/s, desired tip speed
    K_v: float = _positive(2.0)             # s^-1
    # Geometric heading control, Eqs. (14)-(16).
    K_omega: float = _positive(1.0, zero=True)       # s^-1
    r_ref: tuple = dataclasses.field(default=(0.0, 0.0, -1.0), metadata={"check": "unit3"})  # normalised
    # Switch to PD near the goal, Eqs. (13), (18).
    r_gl: float = _positive(0.03)           # m
    K_P: float = _positive(1.0)             # s^-2
    K_D: float = _positive(2.0, zero=True)  # s^-1
    # Boundary following, Eqs. (8)-(9): f = v / r inside r_l.
    c: float = _positive(0.09, zero=True)   # m/s (scales with v_d: c = 4.5 v_d)
    r_l: float = _positive(0.05)            # m
    # Avoidance, Eqs. (10)-(11): f = c_perp (1/r - 1/r_b) / r^2 inside r_b; also F_b of Eq. (20).
    c_perp: float = _positive(3e-6, zero=True)       # m^4/s^2
    r_b: float = _positive(0.03)            # m
    # Head-on rule for Eq. (7): |l_o| is kept at least head_on_sin (sine of the smallest approach angle).
    head_on_sin: float = _positive(0.1, zero=True)   # -
    # Slow-turning rule (not in the paper, docs/navigation.md "Integration"). False: the paper's (10).
    avoid_turn_cap: bool = _flag(True)
    # Sec. IV: the tip's current of Eq. (7) projected into the xy plane "up" (when its z component is
    # positive, the paper's rule), "always" or "never" (Eq. (8) only; Eq. (10) keeps the true current).
    tip_current_xy: str = _choice("up", "always", "never")
    # Follow rule (not in the paper, docs/navigation.md "Concave traps: the follow rule"): while an obstacle
    # lies toward the goal (r_o . r_g > 0 inside r_l), K_omega of (14)-(16) is scaled by follow_heading
    # until the obstacle no longer blocks and either nothing is sensed inside r_b or the tip is
    # follow_exit closer to the goal than it came while blocked. False: the paper's constant K_omega.
    follow_rule: bool = _flag(True)
    follow_heading: float = _positive(0.1, zero=True)   # -
    follow_exit: float = _positive(0.01, zero=True)     # m
    # Goal relaxation (not in the paper, docs/navigation.md "Goal relaxation"): inside r_gl, r_l and r_b of
    # (8)-(11) shrink to the goal's distance from the tip's sensed point. False: the paper's fields.
    goal_relax: bool = _flag(True)
    # Stuck gate and cap of the follow rule (docs/navigation.md "Concave traps: the stuck gate"): with
    # follow_stuck > 0 following starts only once the tip has gained less than follow_exit on the goal for
    # follow_stuck s; with follow_max > 0 it ends after follow_max s (the stuck clock restarts). 0: off.
    follow_stuck: float = _positive(10.0, zero=True)    # s
    follow_max: float = _positive(20.0, zero=True)      # s
    # The follow rule's blocking test (docs/navigation.md "Concave traps: the blocking test"): with
    # follow_between the obstacle blocks only if the goal lies beyond its sensed point (r_g . n > r), so a
    # tip that has come round to the goal's side stops following. False: any obstacle toward the goal (the
    # follow rule as first shipped).
    follow_between: bool = _flag(True)
    # Sensing filter (not in the paper, docs/navigation.md "Sensing filter"): only where the task declares
    # noise, latency or dropout, hold, low-pass and gate the sensed points and widen the guard's clearance.
    sense_filter: bool = _flag(False)

    def _check(self) -> None:
        if self.follow_heading > 1.0:
            raise MjsoftError(f"must lie in [0, 1], got {self.follow_heading}", key="follow_heading")
        if not self.r_b < self.r_l:
            raise MjsoftError(f"must be below r_l ({self.r_l}) as Eq. (11) requires, got {self.r_b}", key="r_b")
        if self.head_on_sin > 1.0:
            raise MjsoftError(f"must lie in [0, 1], got {self.head_on_sin}", key="head_on_sin")


@dataclasses.dataclass(frozen=True)
class APFParams(CommonParams):
    """Artificial-potential-field baseline (Ataka et al., ICRA 2016): Khatib-style fields."""

    K_att: float = _positive(0.25)          # s^-2, attraction of the tip to the goal
    K_damp: float = _positive(1.0, zero=True)        # s^-1, velocity damping of tip and active point
    eta: float = _positive(1e-5, zero=True)          # m^4/s^2, repulsion gain eta (1/rho - 1/rho0) / rho^2
    rho0: float = _positive(0.03)           # m, influence distance of the repulsion
