"""The MJCF naming scheme of the arm model: every element is read by one of these names.

1-based segments i, links and discs k (discs 0..N, disc 0 being the previous segment's last disc or the
base), chambers j = 1, 2, 3; obstacles 0-based in scene order.
"""

CHAMBERS = (1, 2, 3)
BASE = "base"                          # base body (planar base)
BASE_JOINTS = ("base_x", "base_y")     # its slides, and their actuators
BASE_GEOM = "base_geom"                # the pedestal (never collides)
TIP = "tip"                            # site at the arm tip (last disc)
GOAL = "goal"                          # goal site
FLOOR = "floor"                        # floor plane
PROBE = "probe"                        # the sensor's distance probe (never collides)
CAMERAS = ("front", "side", "top", "oblique")

link = lambda i, k: f"seg{i}_link{k}"                     # body of link k, and its capsule geom
bend = lambda i, k: f"seg{i}_link{k}_bend"                # ball joint of link k (bending, torsion)
slide = lambda i, k: f"seg{i}_link{k}_ax"                 # axial slide of link k
shear = lambda i, k, a: f"seg{i}_link{k}_sh{a}"           # shear slide of link k along its x or y (a)
disc = lambda i, k: f"seg{i}_disc{k}"                     # site at disc k's centre (arc length k·ds)
chamber_site = lambda i, k, j: f"seg{i}_disc{k}_ch{j}"    # site of chamber j on disc k
chamber = lambda i, j: f"seg{i}_ch{j}"                    # chamber tendon j, and its actuator
spine = lambda i: f"seg{i}_spine"                         # tendon through the disc centres (pressure plant)
axial = lambda i: f"seg{i}_axial"                         # fixed tendon over the slides (pressure plant)
obstacle = lambda k: f"obstacle{k}"                       # obstacle geom k
