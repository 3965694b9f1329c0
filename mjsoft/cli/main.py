"""The ``mjsoft`` parser and its error handling.

A user's mistake (bad file, key or argument) prints one line and exits 2, never a traceback; a closed
stdout (``mjsoft ... | head``) ends quietly.
"""

from __future__ import annotations

import argparse
import os
import sys

from mjsoft.gl import choose_backend  # noqa: I001 - must precede the first mujoco import

choose_backend()  # MUJOCO_GL, read by mujoco/dm_control at import: egl, else osmesa, else none

from mjsoft import __version__  # noqa: E402
from mjsoft.cli import arm, bench, benchmark, drive, export, render, run, validate, view  # noqa: E402
from mjsoft.errors import MjsoftError  # noqa: E402


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own usage errors: one line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mjsoft", description="Soft continuum manipulators in MuJoCo: "
                     "modal kinematics, dynamic model, MFI navigation, rendering, hardware.")
    parser.add_argument("--version", action="version", version=f"mjsoft {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for module in (arm, bench, benchmark, validate, run, render, view, export, drive):
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        try:
            return _run(argv)
        finally:
            sys.stdout.flush()  # a closed pipe shows here, not in Python's flush at exit
    except BrokenPipeError:
        # The reader went away (``| head``): say nothing, and keep the exit-time flush quiet.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141              # 128 + SIGPIPE, as for a program the signal ends


def _run(argv) -> int:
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
