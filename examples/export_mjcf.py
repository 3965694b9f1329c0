"""The arm as standalone MJCF (``mjsoft export``), opened in plain MuJoCo: no mjsoft in the loop.

    python examples/export_mjcf.py [OUT_DIR]            # default: a new temporary folder
    python -m mujoco.viewer --mjcf OUT_DIR/scene.xml    # MuJoCo's own viewer (needs a display)
"""

import pathlib
import sys
import tempfile

import mujoco
import numpy as np

from mjsoft.export import export

out = pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else pathlib.Path(tempfile.mkdtemp(prefix="mjsoft_mjcf_"))
paths = export("plane", out)                        # the plane task: sim3, its plate and goal, length servos
m = mujoco.MjModel.from_xml_path(str(paths["scene"]))
d = mujoco.MjData(m)
mujoco.mj_resetDataKeyframe(m, d, m.key("rest").id)   # straight, every servo holding its rest length
chambers = [m.actuator(f"seg{i}_ch1").id for i in (1, 2, 3)]
d.ctrl[chambers] += 0.005                             # chamber 1 of every segment 5 mm longer: a bend
mujoco.mj_step(m, d, round(2.0 / m.opt.timestep))
tip = d.site("tip").xpos
print(f"{m.nbody} bodies, {m.njnt} joints, {m.ntendon} tendons, {m.nu} actuators, dt {m.opt.timestep} s")
print(f"after 2 s: tip at {np.round(tip * 1000, 1)} mm, {np.linalg.norm(tip - m.site('goal').pos) * 1000:.0f} mm "
      f"from the goal")
print("\n".join(str(p) for p in paths.values()))
