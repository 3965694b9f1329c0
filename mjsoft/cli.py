"""The ``mjsoft`` command line. Each concept module adds its own sub-command.

A user's mistake (bad file, key or argument) prints one line and exits 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from mjsoft.errors import MjsoftError

# Sub-command providers: each module has ``add_cli(subparsers)`` that registers its commands
# with ``set_defaults(func=handler)``; handlers take the parsed args and return an exit code.
_PROVIDERS = (
    "mjsoft.arm_cli",
    "mjsoft.bench",
    "mjsoft.validate",
    "mjsoft.episode",
    "mjsoft.render",
    "mjsoft.drive_cli",
)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own usage errors: one line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mjsoft", description="Soft continuum manipulators in MuJoCo: "
                     "modal kinematics, dynamic model, MFI navigation, rendering, hardware.")
    from mjsoft import __version__
    parser.add_argument("--version", action="version", version=f"mjsoft {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in _PROVIDERS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as err:
            if err.name and name.startswith(err.name):  # provider not installed
                continue
            raise
        module.add_cli(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from mjsoft.gl import choose_backend

    choose_backend()  # MUJOCO_GL, read by mujoco/dm_control at import: egl, else osmesa, else none
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except MjsoftError as err:
        print(f"mjsoft {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mjsoft {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
