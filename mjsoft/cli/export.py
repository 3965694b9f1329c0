"""``mjsoft export ARM|TASK --out DIR``: the arm as a standalone MJCF file and a scene that includes it."""

from __future__ import annotations

from mjsoft import export
from mjsoft.cli import argtypes
from mjsoft.tasks import PLANTS


def export_cmd(args) -> int:
    paths = export.export(args.what, args.out, plant=args.plant, links_per_segment=args.links,
                          gravity=args.gravity == "on")
    for path in paths.values():
        print(path)
    return 0


def register(sub) -> None:
    p = sub.add_parser("export", help="write the arm as standalone MJCF (arm file, scene, README)",
                       description="Write <arm>.xml (the robot), scene.xml (includes it: floor, lights, cameras, "
                       "a task's obstacles and goal) and README.md (parameters and their sources) into --out. "
                       "Plain MuJoCo loads scene.xml: python -m mujoco.viewer --mjcf DIR/scene.xml")
    p.add_argument("what", metavar="ARM|TASK", help="a shipped arm or task name, or an arm or task TOML file")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the three files (created)")
    p.add_argument("--plant", default=None, choices=PLANTS,
                   help="whose chamber actuators (default: the task's plant; length for an arm or a kinematic "
                   "task, whose own plant has no dynamics: kinematic exports the model it compiles)")
    p.add_argument("--links", type=argtypes.links_per_segment, default=None, help="links per segment (at least 2)")
    p.add_argument("--gravity", default="on", choices=("on", "off"))
    p.set_defaults(func=export_cmd)
