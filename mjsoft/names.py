"""The MJCF naming scheme of the arm model: every element is read by one of these names.

1-based segments i, links and discs k (discs 0..N, disc 0 being the previous segment's last disc or the
base), chambers j = 1, 2, 3; obstacles are 0-based in scene order.
"""

from __future__ import annotations

CHAMBERS = (1, 2, 3)
BASE = "base"                      # base body (planar base)
BASE_JOINTS = ("base_x", "base_y")  # its slides, and their actuators
BASE_GEOM = "base_geom"            # the pedestal (never collides)
TIP = "tip"                        # site at the arm tip (last disc)
GOAL = "goal"                      # goal site
FLOOR = "floor"                    # floor plane
PROBE = "probe"                    # distance probe of the sensor (never collides)
CAMERAS = ("front", "side", "top", "oblique")


def link(i: int, k: int) -> str:
    """Body of link k of segment i, and its capsule geom."""
    return f"seg{i}_link{k}"


def bend(i: int, k: int) -> str:
    """Ball joint of link k (bending and torsion)."""
    return f"seg{i}_link{k}_bend"


def slide(i: int, k: int) -> str:
    """Axial slide of link k."""
    return f"seg{i}_link{k}_ax"


def disc(i: int, k: int) -> str:
    """Site at the centre of disc k (the backbone point at arc length k·ds)."""
    return f"seg{i}_disc{k}"


def chamber_site(i: int, k: int, j: int) -> str:
    """Site of chamber j on disc k, at the actuator radius."""
    return f"seg{i}_disc{k}_ch{j}"


def chamber(i: int, j: int) -> str:
    """Chamber tendon j of segment i, and its actuator."""
    return f"seg{i}_ch{j}"


def spine(i: int) -> str:
    """Tendon through the disc centres of segment i (an actuator in the pressure plant)."""
    return f"seg{i}_spine"


def axial(i: int) -> str:
    """Fixed tendon over the slides of segment i (an actuator in the pressure plant)."""
    return f"seg{i}_axial"


def obstacle(k: int) -> str:
    """Obstacle geom k, 0-based in scene order."""
    return f"obstacle{k}"
