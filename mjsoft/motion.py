"""Moving obstacles and imperfect sensing as plain data: the ``[obstacle.motion]`` and ``[sensing]`` tables.

A :class:`Motion` gives an obstacle's displacement from its file position at time t (the obstacle's
``position`` is its pose at t = 0, after ``[randomize]``). A :class:`SensingNoise` describes what the
sensor gets wrong — Gaussian noise on each sensed point, a latency, and dropouts — and
:class:`SensingDelay` applies it step by step to the closest points a sensor reports, with the
episode's random generator. :class:`ObstacleMotions` moves the moving obstacles' mocap bodies in a
compiled model (the plants call it every physics step). numpy only.
"""

from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np

from mjsoft import names
from mjsoft.config import Table, is_finite

KINDS = ("linear", "sine", "waypoints")
_KIND_KEYS = {"linear": {"velocity"}, "sine": {"amplitude", "period", "phase"}, "waypoints": {"waypoints"}}


@dataclasses.dataclass(frozen=True)
class Motion:
    """An obstacle's motion; every position in the world frame, m, times in s.

    kind "linear": offset v·t.  "sine": offset A·sin(2π t / period + phase) − A·sin(phase) (zero at t = 0,
    so the file position is the pose at the start).  "waypoints": rows (t, x, y, z) of absolute positions,
    linear between, the first row before its time, the last held after it; the file position is ignored
    in favour of the path (:meth:`position` returns the path itself).
    """

    kind: str
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    amplitude: tuple[float, float, float] = (0.0, 0.0, 0.0)
    period: float = 1.0
    phase: float = 0.0
    waypoints: tuple[tuple[float, float, float, float], ...] = ()

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"motion kind must be one of {KINDS}, got {self.kind!r}")
        if not self.period > 0:
            raise ValueError(f"period must be positive, got {self.period}")
        if self.kind == "waypoints":
            w = np.asarray(self.waypoints, dtype=float)
            if w.ndim != 2 or w.shape[1] != 4 or len(w) < 1 or np.any(np.diff(w[:, 0]) <= 0):
                raise ValueError("waypoints must be rows (t, x, y, z) with increasing t")

    def position(self, p0, t) -> np.ndarray:
        """Obstacle position at time(s) t. p0: (3,) position at t = 0, m; t: scalar or (T,) s -> (3,) or (T, 3)."""
        t = np.asarray(t, dtype=float)
        tt = t[..., None]
        if self.kind == "linear":
            return np.asarray(p0, dtype=float) + tt * np.asarray(self.velocity)
        if self.kind == "sine":
            a = np.asarray(self.amplitude)
            return np.asarray(p0, dtype=float) + a * (np.sin(2 * math.pi * tt / self.period + self.phase)
                                                      - math.sin(self.phase))
        w = np.asarray(self.waypoints, dtype=float)
        # np.interp holds the first and the last value outside the table's times.
        return np.stack([np.interp(t, w[:, 0], w[:, k]) for k in (1, 2, 3)], axis=-1)

    def shifted(self, delta) -> Motion:
        """The motion for an obstacle moved by ``delta`` (3,) m, e.g. by ``[randomize]``: a waypoint
        path moves with it; linear and sine motions are relative to the position already."""
        if self.kind != "waypoints":
            return self
        d = np.asarray(delta, dtype=float)
        return dataclasses.replace(self, waypoints=tuple((w[0], *map(float, np.asarray(w[1:]) + d))
                                                         for w in self.waypoints))

    def start(self, p0) -> np.ndarray:
        """Position at t = 0 (a waypoint path's first point; otherwise p0), (3,) m."""
        return self.position(p0, 0.0)

    def to_dict(self) -> dict:
        """The ``[obstacle.motion]`` table that :func:`motion_from_table` reads back to an equal Motion."""
        out: dict = {"kind": self.kind}
        if self.kind == "linear":
            out["velocity"] = list(self.velocity)
        elif self.kind == "sine":
            out |= {"amplitude": list(self.amplitude), "period": self.period, "phase": self.phase}
        else:
            out["waypoints"] = [list(w) for w in self.waypoints]
        return out


def motion_from_table(t: Table) -> Motion:
    """Validate one ``[obstacle.motion]`` table (schema in tasks/README.md once wired).

    Raises:
        MjsoftError: unknown kind, a key of another kind, wrong vector lengths, non-finite numbers,
            a non-positive period, or waypoint times that do not increase (file, key and reason).
    """
    kind = t.string("kind", choices=KINDS)
    for key in sorted(set(t.data) - _KIND_KEYS[kind] - {"kind"}):
        if any(key in keys for keys in _KIND_KEYS.values()):
            raise t.error(key, f"does not apply to kind '{kind}' (it takes {', '.join(sorted(_KIND_KEYS[kind]))})")
    if kind == "linear":
        motion = Motion(kind, velocity=t.vector("velocity", length=3))
    elif kind == "sine":
        motion = Motion(kind, amplitude=t.vector("amplitude", length=3), period=t.number("period", positive=True),
                        phase=t.number("phase", 0.0))
    else:
        motion = Motion(kind, waypoints=_waypoints(t))
    t.done()
    return motion


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _waypoints(t: Table) -> tuple[tuple[float, float, float, float], ...]:
    rows = t.raw("waypoints")
    if not isinstance(rows, list) or not rows:
        raise t.error("waypoints", "must be a non-empty list of [t, x, y, z] rows")
    out = []
    for i, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != 4 or not all(_is_number(v) for v in row):
            raise t.error("waypoints", f"row {i} must be [t, x, y, z] (4 numbers), got {row!r}")
        if not all(is_finite(v) for v in row):
            raise t.error("waypoints", f"row {i} must hold finite numbers only, got {row!r}")
        out.append(tuple(float(v) for v in row))
    for i in range(1, len(out)):
        if not out[i][0] > out[i - 1][0]:
            raise t.error("waypoints", f"times must increase: row {i} has t = {out[i][0]} after {out[i - 1][0]}")
    if out[0][0] < 0:
        raise t.error("waypoints", f"times must not be negative, got {out[0][0]}")
    return tuple(out)


# --- imperfect sensing ------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class SensingNoise:
    """What the sensor gets wrong. Off by default (every field 0).

    noise: standard deviation of the Gaussian added to each coordinate of a sensed point, m.
    latency: age of the points the policy sees, s (rounded to whole control steps).
    dropout: probability that a sensed point is missing for one step, in [0, 1).
    """

    noise: float = 0.0
    latency: float = 0.0
    dropout: float = 0.0

    def __post_init__(self):
        if not (self.noise >= 0 and self.latency >= 0 and 0 <= self.dropout < 1):
            raise ValueError(f"need noise >= 0, latency >= 0, 0 <= dropout < 1; got {self}")

    @property
    def active(self) -> bool:
        return bool(self.noise or self.latency or self.dropout)


SENSING_KEYS = ("noise", "latency", "dropout")


def sensing_noise_from_table(t: Table) -> SensingNoise:
    """Read ``noise``, ``latency`` and ``dropout`` from the task's ``[sensing]`` table.

    Reads only those three keys (``margin`` stays the task loader's); the caller calls ``t.done()``.
    """
    noise = t.number("noise", 0.0, nonnegative=True)
    latency = t.number("latency", 0.0, nonnegative=True)
    dropout = t.number("dropout", 0.0, nonnegative=True)
    if not dropout < 1:
        raise t.error("dropout", f"must be below 1 (a probability a point is missing), got {dropout}")
    return SensingNoise(noise, latency, dropout)


def corrupt(points: np.ndarray, valid: np.ndarray, rng: np.random.Generator, noise: float,
            dropout: float) -> tuple[np.ndarray, np.ndarray]:
    """Noise and dropouts on one step's sensed points.

    Args:
        points: (K, 3) closest obstacle points, m; rows where ``valid`` is False are ignored (left zero).
        valid: (K,) bool, the points the sensor found. rng: the episode's generator.
        noise: Gaussian standard deviation per coordinate, m. dropout: probability a valid point is lost.
    Returns:
        (points (K, 3), valid (K,)): new arrays; a dropped point becomes invalid and zero.
    The draws are the same number every step (K normals x 3, K uniforms) whatever is valid, so one
    seed gives one noise sequence.
    """
    points = np.array(points, dtype=float)
    valid = np.array(valid, dtype=bool)
    n = rng.standard_normal(points.shape) if noise else 0.0
    keep = rng.random(len(valid)) >= dropout if dropout else np.ones(len(valid), dtype=bool)
    valid &= keep
    points = np.where(valid[:, None], points + noise * n, 0.0)
    return points, valid


class SensingDelay:
    """The sensor's output as the policy sees it: corrupted now, delivered ``latency`` later.

    Call once per control step with the true sensed points; returns the ones ``steps`` steps old
    (at the first steps, the oldest available: the first reading). ``reset()`` at each episode.
    The two halves are :meth:`measure` (noise and dropouts on what the sensor measures) and
    :meth:`deliver` (the latency), for a sensor that processes its measurement in between
    (:meth:`mjsoft.sensing.ClosestPointSensor.sense` inflates the noisy surface points).

    Args:
        noise: the settings. control_dt: the control period, s (latency rounds to whole steps).
    """

    def __init__(self, noise: SensingNoise, control_dt: float):
        self.settings = noise
        self.steps = int(round(noise.latency / control_dt))
        self._queue: collections.deque = collections.deque(maxlen=self.steps + 1)

    def reset(self) -> None:
        self._queue.clear()

    def measure(self, points: np.ndarray, valid: np.ndarray, rng: np.random.Generator):
        """This step's noise and dropouts (:func:`corrupt`): (points, valid), new arrays."""
        return corrupt(points, valid, rng, self.settings.noise, self.settings.dropout)

    def deliver(self, points: np.ndarray, valid: np.ndarray):
        """This step's (points, valid) in; the ones ``steps`` steps old out."""
        self._queue.append((points, valid))
        return self._queue[0]

    def __call__(self, points: np.ndarray, valid: np.ndarray, rng: np.random.Generator):
        """(K, 3) points and (K,) valid flags now -> the (points, valid) the policy sees this step."""
        if not self.settings.active:
            return points, valid
        return self.deliver(*self.measure(points, valid, rng))


# --- moving obstacles in a compiled model ----------------------------------------------------------
class ObstacleMotions:
    """The moving obstacles of one model, each a mocap body named ``obstacle<k>`` (:mod:`mjsoft.model`).

    Args:
        obstacles: the scene's obstacles (those with a ``motion``); ``model``: the compiled MjModel.
    ``place`` moves one's path for an episode (``[randomize]``); ``apply(data)`` puts every moving obstacle
    where its motion is at ``data.time`` (the plants call it before every physics step).
    """

    def __init__(self, obstacles, model):
        self.paths = {k: (np.asarray(o.position, float), o.motion) for k, o in enumerate(obstacles)
                      if o.motion is not None}
        self.mocap = {k: int(model.body(names.obstacle(k)).mocapid[0]) for k in self.paths}

    def __bool__(self) -> bool:
        return bool(self.paths)

    def copy(self) -> ObstacleMotions:
        new = object.__new__(ObstacleMotions)
        new.paths, new.mocap = dict(self.paths), self.mocap
        return new

    def place(self, k: int, position, motion: Motion) -> None:
        """Obstacle k starts from ``position`` (3,) m and follows ``motion``."""
        self.paths[k] = (np.asarray(position, float), motion)

    def apply(self, data) -> None:
        t = data.time
        for k, (p0, motion) in self.paths.items():
            data.mocap_pos[self.mocap[k]] = motion.position(p0, t)
