"""argparse types shared by the sub-commands (a bad value is argparse's one-line usage error, exit 2), and the
check that an output file can be written, made before anything runs."""

from __future__ import annotations

import argparse
import math
import os
import pathlib
import tempfile

from mjsoft.episode import MAX_SEED
from mjsoft.errors import MjsoftError


def _integer(text: str, lo: int, hi: int | None, what: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if v < lo or (hi is not None and v > hi):
        raise argparse.ArgumentTypeError(f"must be {what}, got {text}")
    return v


def positive_int(text: str) -> int:
    """An integer >= 1 (counts: seeds, samples, steps, channels)."""
    return _integer(text, 1, None, "a positive integer")


def seed(text: str) -> int:
    """A random seed in 0 .. MAX_SEED."""
    return _integer(text, 0, MAX_SEED, "in 0 .. 2**31 - 1")


def links_per_segment(text: str) -> int:
    """Links per rod segment: at least 2 (a joint sits between two discs)."""
    return _integer(text, 2, None, "at least 2 (a joint sits between two discs)")


def positive_float(text: str) -> float:
    """A finite number > 0 (periods, rates, timeouts, pressures); NaN and inf are refused."""
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text!r}")
    return v


def check_output_file(path: str | os.PathLike, key: str, suffixes: tuple[str, ...] | None = None) -> pathlib.Path:
    """Check, before any work, that a file can be written at ``path`` (its folder may not exist yet).

    Raises a one-line MjsoftError naming ``key`` for a wrong suffix, a folder at ``path``, a file
    where a folder of the path should be, or a folder that cannot take a new file.
    """
    path = pathlib.Path(path)
    if suffixes and path.suffix.lower() not in suffixes:
        raise MjsoftError(f"must end in {' or '.join(suffixes)}, got {str(path)!r}", key=key)
    if path.is_dir():
        raise MjsoftError(f"{str(path)!r} is a folder, not a file name", key=key)
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise MjsoftError(f"cannot write {str(path)!r}: {str(parent)!r} is a file, not a folder", key=key)
    try:   # the one sure test: make and remove a file there (root ignores permission bits)
        fd, probe = tempfile.mkstemp(prefix=".mjsoft-probe-", dir=parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise MjsoftError(f"cannot write into {str(parent)!r} ({err.strerror})", key=key) from None
    return path


def workers(text: str):
    """``auto`` (one per core) or an integer >= 1: the worker processes of a sweep."""
    return text if text == "auto" else _integer(text, 1, None, "a positive integer or 'auto'")


def add_sweep_arguments(p) -> None:
    """``--workers``, ``--executor``, ``--address``: how a sweep runs (:func:`mjsoft.sweep.run_sweep`)."""
    p.add_argument("--workers", type=workers, default=None, metavar="N|auto",
                   help="worker processes (default 1: this process; auto: one per core); with Ray, the most "
                   "tasks in flight (default: as many as the cluster runs)")
    p.add_argument("--executor", choices=("process", "ray"), default="process",
                   help="process: a pool on this machine; ray: Ray tasks (pip install 'mjsoft[ray]')")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="the Ray cluster to join (with --executor ray; default a local Ray)")


def sweep_options(args) -> dict:
    """The sweep arguments as :func:`mjsoft.sweep.run_sweep` keywords (``--address`` needs Ray)."""
    if args.address is not None and args.executor != "ray":
        raise MjsoftError("needs --executor ray", key="--address")
    workers = args.workers if args.workers is not None else None if args.executor == "ray" else 1
    return {"workers": workers, "executor": args.executor, "address": args.address}
