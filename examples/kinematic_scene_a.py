"""Scene (a) on the modal kinematics alone (the paper's own simulation), no MuJoCo: MFI and APF, their step
cost, and N perturbed variants of the scene.

    python examples/kinematic_scene_a.py [N]
"""

import sys

import numpy as np

from mjsoft.arm import load_arm
from mjsoft.navigation import APFPolicy, MFIPolicy
from mjsoft.navigation.kinematic_sim import benchmark, perturbed_scene_a, run, scene_a

arm = load_arm("sim3")
if len(sys.argv) > 1:
    rng = np.random.default_rng(1)
    variants = {"MFI": (MFIPolicy, {}), "MFI clip-only": (MFIPolicy, {"limits": "clip"}),
                "MFI guard projected": (MFIPolicy, {"guard_mode": "project"}),
                "MFI no guard": (MFIPolicy, {"K_guard": 0.0}), "APF": (APFPolicy, {})}
    scenes = [perturbed_scene_a(rng) for _ in range(int(sys.argv[1]))]
    for name, (cls, over) in variants.items():
        runs = [run(cls(arm, params=over), g, obs, steps=5000) for g, obs in scenes]
        reached = sum(r["first_reached"] is not None for r in runs)
        close = sum(r["min_clearance"] < 0.0115 for r in runs)
        print(f"{name}: reached {reached}/{len(runs)}, clearance below 11.5 mm in {close}, "
              f"smallest {min(r['min_clearance'] for r in runs) * 1000:.1f} mm")
goal, obstacles = scene_a()
for cls in (MFIPolicy, APFPolicy):
    res = run(cls(arm), goal, obstacles, steps=3000)
    us = benchmark(cls(arm), steps=3000) * 1e6
    us_free = benchmark(cls(arm), steps=3000, scene=(goal, [])) * 1e6     # the same goal, no plate
    print(f"{cls.__name__}: reached {res['first_reached'] is not None} (step {res['first_reached']}), "
          f"final error {res['final_error'] * 1000:.1f} mm, min clearance {res['min_clearance'] * 1000:.1f} mm, "
          f"{us:.0f} us per controller step ({us_free:.0f} us in free space)")
