"""``mjsoft view TASK|RECORD``: a policy live in MuJoCo's viewer, or a record replayed (:mod:`mjsoft.viewer`)."""

from __future__ import annotations

import argparse
import pathlib

from mjsoft.cli import argtypes
from mjsoft.episode import CONTROLLERS
from mjsoft.tasks import PLANTS


def _non_negative_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not v >= 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return v


def _view(args) -> int:
    from mjsoft import viewer

    if pathlib.Path(args.target).is_dir():
        out = viewer.view_record(args.target, duration=args.duration, speed=args.speed)
        print(f"replayed {out['rows']} log rows to t = {out['sim_time_s']:.2f} s (record status {out['status']})")
    else:
        out = viewer.view_task(args.target, args.controller, args.plant, args.seed, duration=args.duration,
                               speed=args.speed)
        reached = "" if out["reached_time_s"] is None else f", reached at {out['reached_time_s']:.2f} s"
        print(f"{out['steps']} steps to t = {out['sim_time_s']:.2f} s, goal distance "
              f"{1000 * out['goal_distance_m']:.1f} mm{reached}")
    return 0


def register(sub) -> None:
    """Add ``view`` to the ``mjsoft`` sub-command parsers ``sub``."""
    p = sub.add_parser("view", help="watch a policy live in MuJoCo's viewer, or replay a record (needs a display)",
                       description="A task (shipped name or TOML file) runs its policy live in the passive viewer "
                       "with the sensed obstacle points drawn (magenta) and the goal (green); a record folder is "
                       "replayed. Needs a display (DISPLAY or WAYLAND_DISPLAY).")
    p.add_argument("target", metavar="TASK|RECORD", help="shipped task name, task TOML file, or a record folder")
    p.add_argument("--controller", choices=CONTROLLERS, default="mfi", help="policy for a task (default mfi)")
    p.add_argument("--plant", choices=PLANTS, default=None, help="override the task's plant")
    p.add_argument("--seed", type=argtypes.seed, default=0, help="episode seed, 0 to 2**31 - 1 (default 0)")
    p.add_argument("--duration", type=_non_negative_float, default=None,
                   help="stop after this much simulated time, s (default: the whole episode, then wait for the "
                   "window to close)")
    p.add_argument("--speed", type=argtypes.positive_float, default=1.0,
                   help="simulated seconds per wall-clock second (default 1: real time)")
    p.set_defaults(func=_view)
