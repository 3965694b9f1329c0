"""The MuJoCo rod against the modal kinematics: a few seeded random commands per plant, the steady shapes'
errors (what ``mjsoft validate`` prints in full).

    python examples/validation.py [SAMPLES]
"""

import sys

from mjsoft.arm import load_arm
from mjsoft.validate import run_validation

samples = int(sys.argv[1]) if len(sys.argv) > 1 else 3
for arm, plant in [(load_arm(a), p) for a in ("sim3", "proto2") for p in ("length", "pressure")]:
    r = run_validation(arm, plant=plant, samples=samples, seed=0)
    tip, pct = r["tip_error_mm"], r["tip_error_pct_length"]
    print(f"{arm.name:6s} {plant:8s} {samples} samples: tip error mean {tip['mean']:.3f} mm, max {tip['max']:.3f} mm "
          f"({pct['max']:.2f} % of the arm), steady after {r['steady_time_s']['max']:.2f} s at most, "
          f"wall {r['wall_time_s']:.1f} s")
