"""Arm parameters: one frozen, self-validating object per arm, loaded from models/*.toml.

The same :class:`Arm` feeds the kinematics, the MuJoCo model, the action spec, the controller
and the hardware limits; nothing downstream re-types a number. Units are SI (m, Pa, kg/m^3).
Schema and parameter sources: models/README.md.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import pathlib

import numpy as np

from mjsoft import resources
from mjsoft.config import Table, is_finite, read_toml
from mjsoft.errors import MjsoftError
from mjsoft.pressure_map import MAPS
from mjsoft.section import Section, voided_section

BASES = ("fixed", "planar")
SHEAR = ("auto", "on", "off")
SHEAR_AUTO = 0.01          # "auto": shear on where it adds more than this to a cantilever's tip deflection
_BASE_RANGE = 1.0          # m, default planar-base travel (±) on x and y (the file's base_range)
MAX_PERIOD = 0.1           # s, longest control period: each frame may step by slew_rate × period, so a long
                           # period means large pressure steps (and a slow watchdog)
MAX_SIZE = 10.0            # m, bound on every segment dimension (a continuum arm, not a typo of units)
LOSS_FACTOR = 0.2          # η: silicone rubbers near room temperature at a few Hz are of order 0.05-0.2 (Nashif,
                           # Jones and Henderson, Vibration Damping, Wiley 1985); the top of the range: at 0.1 the
                           # planar-base scenes go unstable under full-range base steps (4 ms). Not measured
STRAIN_LAWS = {"incompressible": 1.5, "linear": 0.0}    # material.strain_law -> thinning exponent
SEGMENT_KEYS = ("length", "actuator_radius", "l_min", "l_max", "outer_diameter",
                "inner_diameter", "chamber_diameter")


def _fail(source: str | None, key: str, reason: str) -> MjsoftError:
    return MjsoftError(reason, file=source, key=key)


def _finite(source, key, value, *, positive=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not is_finite(value):
        raise _fail(source, key, f"must be a finite number, got {repr(value)[:40]}")
    if positive and not value > 0:
        raise _fail(source, key, f"must be positive, got {value!r}")


@dataclasses.dataclass(frozen=True)
class Segment:
    """One section: a hollow elastomer tube with three chambers at 0°, 120°, 240° on radius r."""

    length: float             # L0, m
    actuator_radius: float    # r, m
    l_min: float              # chamber length change limits, m
    l_max: float
    outer_diameter: float     # m
    inner_diameter: float     # m
    chamber_diameter: float   # m
    key_prefix: str = dataclasses.field(default="segment", compare=False, repr=False)

    def check(self, source: str | None) -> None:
        k = self.key_prefix
        for name in ("length", "actuator_radius", "outer_diameter", "chamber_diameter"):
            _finite(source, f"{k}.{name}", getattr(self, name), positive=True)
        _finite(source, f"{k}.inner_diameter", self.inner_diameter)
        _finite(source, f"{k}.l_min", self.l_min)
        _finite(source, f"{k}.l_max", self.l_max)
        for name in ("length", "actuator_radius", "outer_diameter", "chamber_diameter", "l_min", "l_max"):
            value = getattr(self, name)
            if abs(value) > MAX_SIZE:
                raise _fail(source, f"{k}.{name}", f"must not exceed {MAX_SIZE:g} m in size, got {value!r}")
        if self.inner_diameter < 0:
            raise _fail(source, f"{k}.inner_diameter", f"must not be negative, got {self.inner_diameter!r}")
        if self.inner_diameter >= self.outer_diameter:
            raise _fail(source, f"{k}.inner_diameter",
                        f"must be smaller than outer_diameter ({self.outer_diameter})")
        if self.l_min >= self.l_max:
            raise _fail(source, f"{k}.l_min", f"must be below l_max ({self.l_max}), got {self.l_min}")
        if self.length + self.l_min <= 0:
            raise _fail(source, f"{k}.l_min",
                        f"chamber length L0 + l_min must stay positive (L0 = {self.length})")
        half = self.chamber_diameter / 2
        if not (self.inner_diameter / 2 <= self.actuator_radius - half
                and self.actuator_radius + half <= self.outer_diameter / 2):
            raise _fail(source, f"{k}.actuator_radius",
                        f"chamber (radius {self.actuator_radius} ± {half}) is not inside the wall "
                        f"[{self.inner_diameter / 2}, {self.outer_diameter / 2}]")

    @property
    def l_mid(self) -> float:
        """Mid-range chamber length change, the redundancy term's target (paper Sec. IV)."""
        return self.l_min + 0.5 * (self.l_max - self.l_min)

    @property
    def wall_area(self) -> float:
        """A_w: cross-section of the tube wall (annulus), m^2."""
        return math.pi / 4 * (self.outer_diameter**2 - self.inner_diameter**2)

    @property
    def chamber_area(self) -> float:
        """Cross-section of one chamber, m^2."""
        return math.pi / 4 * self.chamber_diameter**2

    @property
    def second_moment(self) -> float:
        """Second moment of area I of the tube wall about a diameter, m^4."""
        return math.pi / 64 * (self.outer_diameter**4 - self.inner_diameter**4)

    @property
    def polar_moment(self) -> float:
        """Polar moment J = 2 I of the tube, m^4."""
        return 2.0 * self.second_moment

    @property
    def outer_radius(self) -> float:
        return 0.5 * self.outer_diameter


@dataclasses.dataclass(frozen=True)
class Material:
    """Isotropic, linear-elastic stand-in for the elastomer."""

    young_modulus: float   # E, Pa
    density: float         # kg/m^3
    poisson_ratio: float
    loss_factor: float = LOSS_FACTOR    # η = E''/E', the joints' damping (first mode ζ = η/2)
    strain_law: str = "incompressible"  # one of STRAIN_LAWS: how the pressurised wall takes large strain

    def check(self, source: str | None) -> None:
        _finite(source, "material.young_modulus", self.young_modulus, positive=True)
        _finite(source, "material.density", self.density, positive=True)
        _finite(source, "material.poisson_ratio", self.poisson_ratio)
        if not 0.0 <= self.poisson_ratio < 0.5:
            raise _fail(source, "material.poisson_ratio", f"must lie in [0, 0.5), got {self.poisson_ratio}")
        _finite(source, "material.loss_factor", self.loss_factor, positive=True)
        if self.loss_factor > 2.0:
            raise _fail(source, "material.loss_factor", f"must not exceed 2 (ζ1 = 1), got {self.loss_factor!r}")
        if self.strain_law not in STRAIN_LAWS:
            raise _fail(source, "material.strain_law",
                        f"must be one of {', '.join(STRAIN_LAWS)}; got {self.strain_law!r}")

    @property
    def thinning_exponent(self) -> float:
        """n of the bend gain λ^n of a segment stretched by λ under pressure (:func:`mjsoft.rod.prb_rest_shape`):
        1.5 for an incompressible wall (the chamber's push p·A/λ at r/√λ against E·I/λ² per current length;
        uniaxial stretch of an incompressible solid, Ogden, Non-Linear Elastic Deformations, 1984),
        0 for the linear rod."""
        return STRAIN_LAWS[self.strain_law]

    @property
    def shear_modulus(self) -> float:
        """G = E / (2 (1 + nu)), Pa."""
        return self.young_modulus / (2.0 * (1.0 + self.poisson_ratio))


@dataclasses.dataclass(frozen=True)
class Actuation:
    """How chambers are fed and the rig's settings, read by the pressure plant, the command pipeline
    and the rig driver alike (models/README.md gives each value's source)."""

    chambers_per_actuator: int = 1      # the prototype feeds each chamber *pair* from one regulator
    pressure_max: float | None = None   # Pa, hard ceiling; None: the paper's map at l_max
    pressure_map: str = "calibrated"    # length -> pressure map, one of pressure_map.MAPS
    slew_rate: float = 1.0e6            # Pa/s, largest pressure rate a command may ask
    period: float = 0.02                # s, the rig's control period (50 Hz)

    def check(self, source: str | None) -> None:
        if (isinstance(self.chambers_per_actuator, bool) or not isinstance(self.chambers_per_actuator, int)
                or self.chambers_per_actuator < 1):
            raise _fail(source, "actuation.chambers_per_actuator",
                        f"must be a positive integer, got {self.chambers_per_actuator!r}")
        if self.pressure_max is not None:
            _finite(source, "actuation.pressure_max", self.pressure_max, positive=True)
        if self.pressure_map not in MAPS:
            raise _fail(source, "actuation.pressure_map",
                        f"must be one of {', '.join(MAPS)}; got {self.pressure_map!r}")
        _finite(source, "actuation.slew_rate", self.slew_rate, positive=True)
        _finite(source, "actuation.period", self.period, positive=True)
        if self.period > MAX_PERIOD:
            raise _fail(source, "actuation.period", f"must not exceed {MAX_PERIOD:g} s (each frame may change the "
                        f"pressure by slew_rate × period), got {self.period!r}")


@dataclasses.dataclass(frozen=True)
class Arm:
    """A multi-segment soft continuum arm. Chamber order: (l_11, l_12, l_13, l_21, ...)."""

    name: str
    segments: tuple[Segment, ...]
    material: Material
    base: str = "fixed"
    base_range: float = _BASE_RANGE     # m, planar-base travel (±) on x and y
    actuation: Actuation = Actuation()
    shear: str = "auto"                 # Timoshenko shear slides in the rod: one of SHEAR
    source: str | None = dataclasses.field(default=None, compare=False)

    def __post_init__(self):
        src = self.source
        if not isinstance(self.name, str) or not self.name:
            raise _fail(src, "name", "must be a non-empty string")
        if self.base not in BASES:
            raise _fail(src, "base", f"must be one of {', '.join(BASES)}; got {self.base!r}")
        _finite(src, "base_range", self.base_range, positive=True)
        if self.base_range > MAX_SIZE:
            raise _fail(src, "base_range", f"must not exceed {MAX_SIZE:g} m, got {self.base_range!r}")
        if not self.segments:
            raise _fail(src, "segments", "an arm needs at least one segment")
        if self.shear not in SHEAR:
            raise _fail(src, "shear", f"must be one of {', '.join(SHEAR)}; got {self.shear!r}")
        object.__setattr__(self, "segments", tuple(self.segments))
        for seg in self.segments:
            seg.check(src)
        self.material.check(src)
        self.actuation.check(src)

    # --- sizes ------------------------------------------------------------------------------
    @property
    def n_segments(self) -> int:
        return len(self.segments)

    @property
    def n_chambers(self) -> int:
        """3N chamber length changes."""
        return 3 * len(self.segments)

    @property
    def planar(self) -> bool:
        return self.base == "planar"

    @property
    def n_action(self) -> int:
        """Action size: the two base coordinates first (planar base), then the 3N chambers."""
        return self.n_chambers + (2 if self.planar else 0)

    @functools.cached_property
    def kinematic_constants(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(L0 per segment, r per segment) as tuples of floats, cached for the kinematics' hot path."""
        return (tuple(float(s.length) for s in self.segments),
                tuple(float(s.actuator_radius) for s in self.segments))

    # --- per-segment arrays (fresh copies: the object stays immutable) ------------------------
    @functools.cached_property
    def sections(self) -> tuple[Section, ...]:
        """The voided section of every segment (3 × ``chambers_per_actuator`` holes)."""
        n = 3 * self.actuation.chambers_per_actuator
        return tuple(voided_section(s, n, self.material.poisson_ratio) for s in self.segments)

    @property
    def shear_ratio(self) -> float:
        """Shear over bending tip deflection of the whole arm as a cantilever under a tip load (Timoshenko):
        3 E I / (κ G A L²), of the stubbiest section. sim3 0.2 %, proto2 5 %."""
        E, G, L = self.material.young_modulus, self.material.shear_modulus, self.total_length
        return max(3 * E * s.second_moment / (s.shear_coefficient * G * s.area * L**2) for s in self.sections)

    @property
    def has_shear(self) -> bool:
        """Whether the rod gets shear slides: ``shear`` "on", or "auto" where :attr:`shear_ratio` > SHEAR_AUTO."""
        return self.shear == "on" or (self.shear == "auto" and self.shear_ratio > SHEAR_AUTO)

    @property
    def first_mode(self) -> float:
        """ω1 of a uniform clamped beam with the arm's mean voided section, rad/s: 1.875² √(E I/(ρ A L⁴))
        (an estimate: the joints' damping and the references' sampling read it)."""
        EI = self.material.young_modulus * np.mean([s.second_moment for s in self.sections])
        mu = self.material.density * np.mean([s.area for s in self.sections])
        return 1.875**2 * math.sqrt(EI / (mu * self.total_length**4))

    @property
    def L0(self) -> np.ndarray:
        return np.array([s.length for s in self.segments])

    @property
    def r(self) -> np.ndarray:
        return np.array([s.actuator_radius for s in self.segments])

    @property
    def total_length(self) -> float:
        """Rest length of the backbone, sum of L0, m."""
        return float(sum(s.length for s in self.segments))

    @property
    def q_min(self) -> np.ndarray:
        """Lower chamber limits, shape (3N,)."""
        return np.repeat([s.l_min for s in self.segments], 3)

    @property
    def q_max(self) -> np.ndarray:
        """Upper chamber limits, shape (3N,)."""
        return np.repeat([s.l_max for s in self.segments], 3)

    @property
    def l_mid(self) -> np.ndarray:
        """Mid-range chamber lengths, shape (3N,)."""
        return np.repeat([s.l_mid for s in self.segments], 3)

    @property
    def actuator_area(self) -> np.ndarray:
        """Area A pushed by one pressure channel per segment (chambers per channel × chamber area), (N,)."""
        return np.array([s.chamber_area for s in self.segments]) * self.actuation.chambers_per_actuator

    @property
    def pressure_gain(self) -> np.ndarray:
        """The paper's linear map gain E·A_w/(A·L0) per chamber, Pa/m, shape (3N,) (Sec. IV)."""
        g = [self.material.young_modulus * s.wall_area / (a * s.length)
             for s, a in zip(self.segments, self.actuator_area)]
        return np.repeat(g, 3)

    @property
    def pressure_max(self) -> float:
        """Hard pressure ceiling, Pa: the file's value, else the paper's map at the largest l_max."""
        if self.actuation.pressure_max is not None:
            return float(self.actuation.pressure_max)
        return float(np.max(self.pressure_gain * np.maximum(self.q_max, 0.0)))

    @property
    def action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) of the action, each (n_action,): the base's ±base_range (m, planar base), then
        q_min, q_max (m). The MJCF ctrlrange, the action spec and the controller's box read this."""
        b = np.full(2 if self.planar else 0, self.base_range)
        return np.concatenate([-b, self.q_min]), np.concatenate([b, self.q_max])

    def with_base(self, base: str) -> Arm:
        """The same arm on another base ("fixed" | "planar")."""
        return dataclasses.replace(self, base=base)


def arm_from_dict(data: dict, source: str | None = None) -> Arm:
    """Build an :class:`Arm` from the parsed TOML schema of models/README.md."""
    top = Table(data, source)
    name = top.string("name")
    n = top.number("segments", integer=True, positive=True)
    base = top.string("base", "fixed", choices=BASES)
    base_range = top.number("base_range", _BASE_RANGE, positive=True)
    shear = top.string("shear", "auto", choices=SHEAR)
    seg_t = top.table("segment", required=True)
    common = {k: seg_t.number(k) for k in SEGMENT_KEYS}
    seg_t.done()
    overrides: dict[int, dict] = {}
    for t in top.tables("segment_overrides"):
        idx = t.number("index", integer=True)
        if not 1 <= idx <= n:
            raise t.error("index", f"must be a segment number in 1..{n}, got {idx}")
        if idx in overrides:
            raise t.error("index", f"segment {idx} is overridden twice")
        overrides[idx] = {k: t.number(k) for k in SEGMENT_KEYS if t.has(k)} | {"_prefix": t.prefix}
        t.done()
    segments = []
    for i in range(1, n + 1):
        values = dict(common)
        prefix = "segment"
        if i in overrides:
            prefix = overrides[i].pop("_prefix")
            values.update(overrides[i])
        segments.append(Segment(**values, key_prefix=prefix))
    mat_t = top.table("material", required=True)
    material = Material(young_modulus=mat_t.number("young_modulus"), density=mat_t.number("density"),
                        poisson_ratio=mat_t.number("poisson_ratio"),
                        loss_factor=mat_t.number("loss_factor", LOSS_FACTOR, positive=True),
                        strain_law=mat_t.string("strain_law", "incompressible", choices=tuple(STRAIN_LAWS)))
    mat_t.done()
    act_t = top.table("actuation")
    defaults = Actuation()
    actuation = Actuation(chambers_per_actuator=act_t.number("chambers_per_actuator", 1, integer=True),
                          pressure_max=act_t.number("pressure_max", None, positive=True),
                          pressure_map=act_t.string("pressure_map", defaults.pressure_map, choices=MAPS),
                          slew_rate=act_t.number("slew_rate", defaults.slew_rate, positive=True),
                          period=act_t.number("period", defaults.period, positive=True))
    act_t.done()
    top.done()
    return Arm(name=name, segments=tuple(segments), material=material, base=base, base_range=base_range,
               actuation=actuation, shear=shear, source=source)


def load_arm(name_or_path: str | pathlib.Path) -> Arm:
    """Load a shipped arm by name (``"sim3"``, ``"proto2"``) or any arm TOML file by path.

    Raises:
        MjsoftError: unknown name, unreadable file, or any invalid key (file, key and reason).
    """
    if isinstance(name_or_path, Arm):
        return name_or_path
    path = resources.find(name_or_path, resources.models_dir(), "arm")
    return arm_from_dict(read_toml(path), source=str(path))


def available_arms() -> list[str]:
    """Names of the arms in models/."""
    return resources.available(resources.models_dir())
