"""What surrounds the arm: obstacles and the goal. Plain data; the model builder turns it into MJCF.

Task files (tasks/*.toml) are read into a :class:`Scene` by :mod:`mjsoft.tasks`; the policy never
sees this object (it only senses closest points, see :mod:`mjsoft.sensing`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mjsoft.motion import Motion

SHAPES = ("box", "sphere", "capsule", "cylinder")
# MuJoCo half-size entries each shape uses.
SIZE_LEN = {"box": 3, "sphere": 1, "capsule": 2, "cylinder": 2}


def rotation(euler) -> np.ndarray:
    """MuJoCo's default euler convention (eulerseq "xyz", rotating axes): R = Rx(a) Ry(b) Rz(c)."""
    a, b, c = euler
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rz = np.array([[cc, -sc, 0], [sc, cc, 0], [0, 0, 1]])
    return rx @ ry @ rz


@dataclasses.dataclass(frozen=True)
class Obstacle:
    """One obstacle. ``size`` holds MuJoCo half-sizes; ``euler`` is MuJoCo's default convention
    (eulerseq "xyz", rotating axes), rad. ``motion`` (None: static) moves it from ``position`` over time."""

    shape: str
    position: tuple[float, float, float]
    size: tuple[float, ...]
    euler: tuple[float, float, float] = (0.0, 0.0, 0.0)
    motion: Motion | None = None

    def __post_init__(self):
        if self.shape not in SHAPES:
            raise ValueError(f"obstacle shape must be one of {SHAPES}, got {self.shape!r}")
        if len(self.size) != SIZE_LEN[self.shape]:
            raise ValueError(f"a {self.shape} takes {SIZE_LEN[self.shape]} half-sizes, got {len(self.size)}")


@dataclasses.dataclass(frozen=True)
class Scene:
    """Obstacles, goal marker and floor around an arm whose base sits at the origin, pointing +z."""

    obstacles: tuple[Obstacle, ...] = ()
    goal: tuple[float, float, float] | None = None
    goal_tolerance: float = 0.005
    floor: bool = True
