"""The command pipeline shared by every backend: lengths in, guarded pressures out.

    check (shape, finite) -> clip to [l_min, l_max] -> pressure map -> guard (ceiling, slew) -> wire

The stages are pure numpy functions; :class:`CommandPipeline` only adds the one piece of state
the slew limit needs (the last guarded pressure) with an explicit ``reset()``. The simulation and
the rig run the same object, so their command streams are identical up to the wire.
Units: lengths in m, pressures in Pa, shapes (3N,) with 3N the arm's chamber (= channel) count.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mjsoft.backends import protocol as P
from mjsoft.errors import MjsoftError
from mjsoft.pressure_map import get_map

DEFAULT_SLEW_RATE = 1.0e6     # Pa/s: 0 -> 300 kPa in 0.3 s (estimate, gentle on the elastomer)
DEFAULT_DT = 0.02             # s, control period (50 Hz)
MAX_DT = 0.1                  # s, longest control period: each frame may step by slew_rate × dt, so a long
                              # period would turn the ramp into one jump (0.1 s: 100 kPa at the default rate)
RESOLUTION = 1.0              # Pa, the wire's pressure quantum (integer Pa)
MAX_SLEW_RATE = 5.0e6         # Pa/s, the rig's ceiling: 0 -> 300 kPa in 60 ms, about the regulators' own response


def check_timing(*, dt: float, slew_rate: float, ack_timeout: float, watchdog: float = P.WATCHDOG_S) -> None:
    """The rig's timing limits, checked before connecting; MjsoftError naming the argument.

    ``dt`` in (0, MAX_DT]; ``slew_rate`` in (0, MAX_SLEW_RATE]; ``ack_timeout`` in (0, HOST_IDLE_S] (no other
    frame goes out while the host waits, so the wait must keep the promise of a frame every HEARTBEAT_S) and
    ``ack_timeout + dt + WATCHDOG_MARGIN_S`` below the board's watchdog (a lost reply, then the next slot).
    """
    def bad(x, hi):
        return not (isinstance(x, (int, float)) and math.isfinite(x) and 0 < x <= hi)
    if bad(dt, MAX_DT):
        raise MjsoftError(f"must lie in (0, {MAX_DT:g}] s (each frame may change the pressure by slew rate "
                          f"× period), got {dt}", key="dt")
    if bad(slew_rate, MAX_SLEW_RATE):
        raise MjsoftError(f"must lie in (0, {MAX_SLEW_RATE:g}] Pa/s, got {slew_rate}", key="slew_rate")
    if bad(ack_timeout, P.HOST_IDLE_S):
        raise MjsoftError(f"must lie in (0, {P.HOST_IDLE_S:g}] s (a frame at least every {P.HEARTBEAT_S:g} s, "
                          f"also while waiting for a reply), got {ack_timeout}", key="ack_timeout")
    if ack_timeout + dt + P.WATCHDOG_MARGIN_S >= watchdog:
        raise MjsoftError(f"ack timeout {ack_timeout:g} s + period {dt:g} s + margin {P.WATCHDOG_MARGIN_S:g} s "
                          f"must stay under the board's {watchdog:g} s watchdog", key="ack_timeout")


class InvalidCommand(ValueError):
    """A length command the pipeline refuses outright (wrong shape, NaN or inf). Nothing is sent."""


@dataclasses.dataclass(frozen=True)
class Stage:
    """Everything the pipeline computed for one command (arrays (3N,))."""

    q_command: np.ndarray       # as given, m
    q_clipped: np.ndarray       # clipped to [l_min, l_max], m
    p_target: np.ndarray        # pressure map of q_clipped, Pa
    p_guarded: np.ndarray       # after ceiling and slew limit, Pa (what goes to the wire/plant)
    length_clipped: np.ndarray  # bool: q_command was outside [l_min, l_max]
    ceiling: np.ndarray         # bool: p_target above the ceiling
    floor: np.ndarray           # bool: p_target below zero
    slew: np.ndarray            # bool: the slew limit cut the step

    def flags(self) -> dict[str, np.ndarray]:
        return {"length_clipped": self.length_clipped, "ceiling": self.ceiling,
                "floor": self.floor, "slew": self.slew}


# --- pure stages ------------------------------------------------------------------------------------
def check_lengths(q, n: int) -> np.ndarray:
    """Stage 1: ``q`` as a float array of shape (n,); raises :class:`InvalidCommand` otherwise."""
    try:
        arr = np.array(q, dtype=float)
    except (TypeError, ValueError) as err:
        raise InvalidCommand(f"length command is not numeric: {err}") from None
    if arr.shape != (n,):
        raise InvalidCommand(f"length command must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.isfinite(arr)).tolist()
        raise InvalidCommand(f"length command has non-finite values on channels {bad}")
    return arr


def clip_lengths(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stage 2: clip to the chamber limits. Returns (clipped, bool mask of clipped channels)."""
    out = np.clip(q, q_min, q_max)
    return out, out != q


def guard(p_target: np.ndarray, p_prev: np.ndarray, *, p_max: float, max_step: float,
          resolution: float = RESOLUTION):
    """Stage 4: the safety guard. Quantise, clip to [0, p_max], limit the step from ``p_prev``.

    Works on the wire's grid (multiples of ``resolution``) so rounding at the wire can never
    break either limit: the ceiling and the step are rounded *down* to the grid.

    Args:
        p_target: wanted pressures, Pa, (3N,). Non-finite values are treated as 0 (vent).
        p_prev: the previous guarded pressures, Pa, (3N,) (zeros after a vent).
        p_max: hard ceiling, Pa.  max_step: largest change per frame, Pa (slew rate × period).
    Returns:
        (p_guarded, ceiling_flags, floor_flags, slew_flags).
    """
    ceil = math.floor(p_max / resolution) * resolution
    step = math.floor(max_step / resolution) * resolution
    if step <= 0:
        raise ValueError(f"max_step {max_step} Pa is below the wire resolution {resolution} Pa")
    p = np.where(np.isfinite(p_target), p_target, 0.0)
    p = np.rint(p / resolution) * resolution
    prev = np.clip(np.rint(np.asarray(p_prev, dtype=float) / resolution) * resolution, 0.0, ceil)
    ceiling, floor = p > ceil, p < 0.0
    p = np.clip(p, 0.0, ceil)
    lo, hi = np.maximum(prev - step, 0.0), np.minimum(prev + step, ceil)
    slew = (p < lo) | (p > hi)
    return np.clip(p, lo, hi), ceiling, floor, slew


# --- the stateful wrapper ----------------------------------------------------------------------------
class CommandPipeline:
    """Lengths -> guarded pressures for one arm; remembers the last guarded pressure for the slew limit.

    Args:
        arm: :class:`mjsoft.arm.Arm` (limits, channel count, ceiling).
        pressure_map: ``"paper"``, ``"calibrated"``, a map object, or None for the arm's own
            (``arm.actuation.pressure_map``; see :func:`mjsoft.pressure_map.get_map`).
        dt: control period, s (default the arm's ``actuation.period``).
        slew_rate: largest pressure rate, Pa/s (default the arm's ``actuation.slew_rate``).
        p_max: ceiling, Pa; default the arm's ``pressure_max`` (never above it).
    """

    def __init__(self, arm, pressure_map=None, *, dt: float | None = None, slew_rate: float | None = None,
                 p_max: float | None = None):
        dt = arm.actuation.period if dt is None else dt
        slew_rate = arm.actuation.slew_rate if slew_rate is None else slew_rate
        if not (isinstance(dt, (int, float)) and 0 < dt <= MAX_DT):
            raise MjsoftError(f"control period must lie in (0, {MAX_DT:g}] s (each frame may change the pressure "
                              f"by slew rate × period), got {dt}", key="dt")
        if not (slew_rate > 0 and math.isfinite(slew_rate)):
            raise MjsoftError(f"slew rate must be positive, got {slew_rate}", key="slew_rate")
        self.arm = arm
        self.n = arm.n_chambers
        self.map = get_map(arm, pressure_map)
        self.q_min, self.q_max = arm.q_min, arm.q_max
        self.p_max = float(arm.pressure_max if p_max is None else min(p_max, arm.pressure_max))
        self.dt = float(dt)
        self.slew_rate = float(slew_rate)
        if self.max_step < RESOLUTION:
            raise MjsoftError(f"slew rate × period = {self.max_step} Pa is below {RESOLUTION} Pa per frame",
                              key="slew_rate")
        self.reset()

    @property
    def max_step(self) -> float:
        """Largest pressure change per frame, Pa: slew rate × control period."""
        return self.slew_rate * self.dt

    def reset(self) -> None:
        """After a vent: the pressure is back to zero, so the next ramp starts from zero."""
        self.p_prev = np.zeros(self.n)

    def front(self, q) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Stages 1-3: (q_command, q_clipped, length_clipped, p_target). Raises InvalidCommand."""
        qc = check_lengths(q, self.n)
        ql, clipped = clip_lengths(qc, self.q_min, self.q_max)
        return qc, ql, clipped, np.asarray(self.map.pressure(ql), dtype=float)

    def __call__(self, q) -> Stage:
        """Run all stages on one command and advance the slew state."""
        qc, ql, clipped, p_target = self.front(q)
        p, ceiling, floor, slew = guard(p_target, self.p_prev, p_max=self.p_max, max_step=self.max_step)
        self.p_prev = p
        return Stage(qc, ql, p_target, p, clipped, ceiling, floor, slew)
