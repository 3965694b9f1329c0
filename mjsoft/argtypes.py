"""argparse types shared by the sub-commands: a bad value is argparse's one-line usage error (exit 2)."""

from __future__ import annotations

import argparse
import math

MAX_SEED = 2**31 - 1   # dm_control seeds the task's RandomState with it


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
