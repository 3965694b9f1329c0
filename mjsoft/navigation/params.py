"""Parameters of the reactive navigation policies (MFI and its APF baseline). numpy free.

One frozen, self-validating dataclass per policy; the defaults are the values that worked on the
sim3 arm (../shared/design/mfi_notes.md, "Values that worked": the paper gives none). Units are SI:
m, s, m/s, m/s^2. Build from overrides with ``MFIParams.from_dict({...})``: an unknown key or a bad
value raises :class:`mjsoft.errors.MjsoftError` naming the key.
"""

from __future__ import annotations

import dataclasses
import math

from mjsoft.config import is_finite
from mjsoft.errors import MjsoftError

MODES = ("auto", "full", "tip_only")
MAX_ACTIVE_POINTS = 20   # per segment: the sensor and the guard cost grow with it (the suite uses 3-5)
LIMIT_MODES = ("active_set", "clip")


@dataclasses.dataclass(frozen=True)
class CommonParams:
    """Sensing, velocity integration, redundancy resolution and limits shared by MFI and APF."""

    # Sensing and the body-task blending, Eq. (25): obstacles are seen only inside r_l2.
    r_l1: float = 0.02            # m, lambda_b = 1 below
    r_l2: float = 0.06            # m, lambda_b = 0 beyond; also the sensing cutoff
    active_points_per_segment: int = 3   # m of Sec. III-B (tip excluded)
    # Velocity integration p_dot(t + dt) = p_dot(t) + F dt (Sec. IV), with safety caps.
    F_max: float = 0.5            # m/s^2, cap on |F| of the tip and of the body point
    v_max: float = 0.1            # m/s, cap on the integrated tip speed
    v_body_max: float = 0.05      # m/s, cap on the integrated active-point speed
    preserve_speed: bool = True   # integrate the part of F orthogonal to p_dot as a rotation
    # Redundancy resolution, Eqs. (22)-(24).
    damping: float = 0.02         # mu of the damped pseudo-inverse J^T (J J^T + mu^2 I)^-1 (-), > 0: the box
                                  # problem's free columns can number fewer than the task rows
    K_pz_norm: float = 0.25       # s^-2, K_pz / (l_mid - l_min)^2 of the z rate
    K_pz0_norm: float = 0.25      # s^-2, K_pz0 / (l_mid - l_min)^2 of the base rate z0
    K_Dz: float = 1.0             # s^-1, damping of the z rate
    z_max: float = 0.02           # m/s, saturation of each z_i (anti wind-up)
    qdot_max: float = 0.02        # m/s, rate limit of every chamber (and base coordinate), part of the box
    # Body guard (not in the paper): every sensed body point inside r_guard_on of its obstacle keeps
    # the barrier condition dr/dt >= -K_guard (r - r_guard) (pushed back out below r_guard), inside the
    # rate box and over the tip task, as guard_mode says (notes 14-15, docs/navigation.md).
    K_guard: float = 3.0          # s^-1 (0 switches the guard off)
    r_guard: float = 0.012        # m, about the body radius (11.5 mm for sim3)
    r_guard_on: float = 0.03      # m
    guard_points: str = "all"     # "all" sensed body points inside r_guard_on, or the "closest" only
    guard_mode: str = "task"      # "task": the violated barriers ride above the tip task; "project": only
                                  # the smallest change of the resolved rates (docs/navigation.md)
    guard_weight: float = 10.0    # weight of the barrier rows against the tip rows ("task")
    # Stall rule (not in the paper; docs/navigation.md): when the rates deliver a tip velocity u = J_t q_dot
    # with |u - p_dot_t| > tip_sync |p_dot_t| (the limits leave most of the command out) and no barrier
    # binds, the integrated p_dot_t takes u's direction at its own speed. 0 switches it off.
    tip_sync: float = 0.8         # - (fraction of the commanded speed)
    mode: str = "auto"            # "full" (24), "tip_only" (q_dot = q_dot_t), "auto": tip_only if N < 3
    limits: str = "active_set"    # "active_set" (limit-aware, default) or "clip" (clip-only baseline)

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name in _CHOICES:
                choices = _CHOICES[f.name]
                if value not in choices:
                    raise MjsoftError(f"must be one of {', '.join(choices)}; got {value!r}", key=f.name)
            elif f.name in ("preserve_speed", "avoid_turn_cap"):
                if not isinstance(value, bool):
                    raise MjsoftError(f"must be true or false, got {value!r}", key=f.name)
            elif f.name == "active_points_per_segment":
                if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_ACTIVE_POINTS:
                    raise MjsoftError(f"must be an integer in 1 .. {MAX_ACTIVE_POINTS}, got {repr(value)[:40]}",
                                      key=f.name)
            elif f.name == "r_ref":
                try:
                    vec = tuple(float(x) for x in value)
                except (TypeError, ValueError, OverflowError):
                    raise MjsoftError(f"must be three numbers, got {value!r}", key=f.name) from None
                norm = math.sqrt(sum(x * x for x in vec)) if len(vec) == 3 else 0.0
                if len(vec) != 3 or not math.isfinite(norm) or norm == 0.0:
                    raise MjsoftError(f"must be a non-zero, finite 3-vector, got {value!r}", key=f.name)
                object.__setattr__(self, f.name, tuple(x / norm for x in vec))
            else:
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not is_finite(value):
                    raise MjsoftError(f"must be a finite number, got {repr(value)[:40]}", key=f.name)
                if value < 0 or (value == 0 and f.name not in _MAY_BE_ZERO):
                    raise MjsoftError(f"must be {'non-negative' if f.name in _MAY_BE_ZERO else 'positive'}"
                                      f", got {value!r}", key=f.name)
                object.__setattr__(self, f.name, float(value))
        if not self.r_l1 < self.r_l2:
            raise MjsoftError(f"must be below r_l2 ({self.r_l2}), got {self.r_l1}", key="r_l1")
        self._check()

    def _check(self) -> None:
        """Cross-field checks of a subclass."""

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


_CHOICES = {"mode": MODES, "limits": LIMIT_MODES, "guard_points": ("all", "closest"),
            "guard_mode": ("task", "project"),
            "tip_current_xy": ("up", "always", "never")}
# Gains that may be switched off.
_MAY_BE_ZERO = {"tip_sync", "K_guard", "r_guard", "K_pz_norm", "K_pz0_norm", "K_Dz", "z_max", "K_omega",
                "K_D", "c", "c_perp", "K_damp", "eta", "head_on_sin"}


@dataclasses.dataclass(frozen=True)
class MFIParams(CommonParams):
    """Magnetic-field-inspired navigation, Eqs. (7)-(20)."""

    # Speed control, Eq. (17).
    v_d: float = 0.02             # m/s, desired tip speed
    K_v: float = 2.0              # s^-1
    # Geometric heading control, Eqs. (14)-(16).
    K_omega: float = 1.0          # s^-1
    r_ref: tuple = (0.0, 0.0, -1.0)   # static unit reference vector (normalised on construction)
    # Switch to PD near the goal, Eqs. (13), (18).
    r_gl: float = 0.03            # m
    K_P: float = 1.0              # s^-2
    K_D: float = 2.0              # s^-1
    # Boundary following, Eqs. (8)-(9): f = v / r inside r_l.
    c: float = 0.09               # m/s (scales with v_d: c = 4.5 v_d)
    r_l: float = 0.05             # m
    # Avoidance, Eqs. (10)-(11): f = c_perp (1/r - 1/r_b) / r^2 inside r_b; also F_b of Eq. (20).
    c_perp: float = 3e-6          # m^4/s^2
    r_b: float = 0.03             # m
    # Head-on rule for Eq. (7): |l_o| is kept at least head_on_sin (sine of the smallest approach angle).
    head_on_sin: float = 0.1      # -
    # Slow-turning rule (not in the paper; docs/navigation.md): below v_d the avoidance field (10)
    # scales with |p_dot| / v_d, so it never turns p_dot faster than at v_d. False: the paper's (10).
    avoid_turn_cap: bool = True
    # Sec. IV: the tip's current of Eq. (7) is projected into the xy plane "up" (when its z component
    # is positive, the paper's rule), "always" or "never" (Eq. (8) only; Eq. (10) keeps the true current).
    tip_current_xy: str = "up"

    def _check(self) -> None:
        if not self.r_b < self.r_l:
            raise MjsoftError(f"must be below r_l ({self.r_l}) as Eq. (11) requires, got {self.r_b}", key="r_b")
        if self.head_on_sin > 1.0:
            raise MjsoftError(f"must lie in [0, 1], got {self.head_on_sin}", key="head_on_sin")


@dataclasses.dataclass(frozen=True)
class APFParams(CommonParams):
    """Artificial-potential-field baseline (Ataka et al., ICRA 2016): Khatib-style fields."""

    K_att: float = 0.25           # s^-2, attraction of the tip to the goal
    K_damp: float = 1.0           # s^-1, velocity damping of tip and active point
    eta: float = 1e-5             # m^4/s^2, repulsion gain eta (1/rho - 1/rho0) / rho^2
    rho0: float = 0.03            # m, influence distance of the repulsion
