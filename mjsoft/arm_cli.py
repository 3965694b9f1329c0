"""``mjsoft arm NAME_OR_FILE``: load, check and summarise an arm definition."""

from __future__ import annotations

import json

import numpy as np

from mjsoft import kinematics
from mjsoft.arm import available_arms, load_arm


def _show(args) -> int:
    arm = load_arm(args.arm)
    q = np.zeros(arm.n_chambers)
    tip = kinematics.tip_transform(arm, q)[:3, 3]
    info = {
        "name": arm.name, "source": arm.source, "segments": arm.n_segments, "base": arm.base,
        "total_length_m": arm.total_length, "l_min_m": arm.q_min.min(), "l_max_m": arm.q_max.max(),
        "pressure_gain_Pa_per_m": arm.pressure_gain.tolist()[::3],
        "pressure_max_Pa": arm.pressure_max, "straight_tip_m": tip.tolist(),
    }
    print(json.dumps(info, indent=2, default=float))
    return 0


def add_cli(sub) -> None:
    p = sub.add_parser("arm", help="load, check and summarise an arm definition")
    p.add_argument("arm", help=f"shipped name ({', '.join(available_arms())}) or path to a TOML file")
    p.set_defaults(func=_show)
