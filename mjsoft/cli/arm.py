"""``mjsoft arm NAME_OR_FILE``: load, check and summarise an arm definition."""

from __future__ import annotations

import json

import numpy as np

from mjsoft import kinematics
from mjsoft.arm import available_arms, load_arm


def show(args) -> int:
    arm = load_arm(args.arm)
    start = arm.q_min                                          # the tasks' default start
    straight = np.clip(0.0, arm.q_min, arm.q_max)              # rest length where the limits allow it
    info = {
        "name": arm.name, "source": arm.source, "segments": arm.n_segments, "base": arm.base,
        "total_length_m": arm.total_length,
        "segment_length_m": [s.length for s in arm.segments],
        "segment_l_min_m": [s.l_min for s in arm.segments], "segment_l_max_m": [s.l_max for s in arm.segments],
        "reach_m": float(sum(s.length + s.l_max for s in arm.segments)),
        "pressure_gain_Pa_per_m": arm.pressure_gain.tolist()[::3],
        "pressure_max_Pa": arm.pressure_max,
        "straight_tip_m": kinematics.point_transform(arm, straight)[:3, 3].tolist(),
        "start_tip_m": kinematics.point_transform(arm, start)[:3, 3].tolist(),
    }
    print(json.dumps(info, indent=2, default=float))
    return 0


def register(sub) -> None:
    p = sub.add_parser("arm", help="load, check and summarise an arm definition")
    p.add_argument("arm", help=f"shipped name ({', '.join(available_arms())}) or path to a TOML file")
    p.set_defaults(func=show)
