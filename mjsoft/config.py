"""Strict TOML reading for model and task files: every key checked, every mistake one MjsoftError.

Only the edges of the program (model files, task files, CLI) read TOML; library code takes
parameter objects. A :class:`Table` hands out values by key, checks type and range, and at
:meth:`Table.done` rejects keys nobody asked for (typos are errors, not silently ignored).
"""

from __future__ import annotations

import math
import pathlib
import tomllib
from typing import Any

from mjsoft.errors import MjsoftError


def read_toml(path: str | pathlib.Path) -> dict:
    """Parse a TOML file, turning I/O and syntax errors into one-line MjsoftErrors."""
    path = pathlib.Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise MjsoftError("file not found", file=path) from None
    except tomllib.TOMLDecodeError as err:
        raise MjsoftError(f"not valid TOML ({err})", file=path) from None
    except UnicodeDecodeError as err:
        raise MjsoftError(f"not valid TOML (not UTF-8 text: byte {err.start})", file=path) from None
    except IsADirectoryError:
        raise MjsoftError("is a folder, not a TOML file", file=path) from None
    except OSError as err:
        raise MjsoftError(f"cannot read ({err.strerror})", file=path) from None


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def is_finite(x: Any) -> bool:
    """``x`` is a finite number; False (not OverflowError) for an integer too large for a float."""
    try:
        return math.isfinite(x)
    except OverflowError:
        return False


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


class Table:
    """Checked access to one TOML table; ``prefix`` gives dotted key names in errors."""

    def __init__(self, data: Any, file: str | pathlib.Path | None, prefix: str = ""):
        self.file = None if file is None else str(file)
        self.prefix = prefix
        if not isinstance(data, dict):
            raise MjsoftError("must be a table", file=self.file, key=prefix or None)
        self.data = data
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def error(self, name: str, reason: str) -> MjsoftError:
        return MjsoftError(reason, file=self.file, key=self.key(name))

    def has(self, name: str) -> bool:
        return name in self.data

    def raw(self, name: str, default: Any = ..., *, required: bool = False) -> Any:
        self.used.add(name)
        if name not in self.data:
            if required or default is ...:
                raise self.error(name, "missing required key")
            return default
        return self.data[name]

    def number(self, name: str, default: Any = ..., *, positive: bool = False,
               nonnegative: bool = False, integer: bool = False) -> float:
        value = self.raw(name, default)
        if value is None or (value is default and name not in self.data):
            return value
        if integer:
            if not isinstance(value, int) or isinstance(value, bool):
                raise self.error(name, f"must be an integer, got {value!r}")
        elif not _is_number(value):
            raise self.error(name, f"must be a number, got {value!r}")
        if not is_finite(value):
            raise self.error(name, f"must be finite, got {_short(value)}")
        if positive and not value > 0:
            raise self.error(name, f"must be positive, got {value!r}")
        if nonnegative and value < 0:
            raise self.error(name, f"must not be negative, got {value!r}")
        return int(value) if integer else float(value)

    def string(self, name: str, default: Any = ..., *, choices: tuple[str, ...] | None = None) -> str:
        value = self.raw(name, default)
        if value is default and name not in self.data:
            return value
        if not isinstance(value, str):
            raise self.error(name, f"must be a string, got {value!r}")
        if choices is not None and value not in choices:
            raise self.error(name, f"must be one of {', '.join(choices)}; got '{value}'")
        return value

    def boolean(self, name: str, default: Any = ...) -> bool:
        value = self.raw(name, default)
        if value is default and name not in self.data:
            return value
        if not isinstance(value, bool):
            raise self.error(name, f"must be true or false, got {value!r}")
        return value

    def vector(self, name: str, default: Any = ..., *, length: int | None = None,
               nonnegative: bool = False) -> tuple[float, ...]:
        value = self.raw(name, default)
        if value is default and name not in self.data:
            return value
        if not isinstance(value, list) or not all(_is_number(v) for v in value):
            raise self.error(name, f"must be a list of numbers, got {value!r}")
        if length is not None and len(value) != length:
            raise self.error(name, f"must have {length} entries, got {len(value)}")
        if not all(is_finite(v) for v in value):
            raise self.error(name, "must hold finite numbers only")
        if nonnegative and any(v < 0 for v in value):
            raise self.error(name, "must not hold negative numbers")
        return tuple(float(v) for v in value)

    def table(self, name: str, *, required: bool = False) -> Table:
        value = self.raw(name, {} if not required else ..., required=required)
        if not isinstance(value, dict):
            raise self.error(name, "must be a table")
        return Table(value, self.file, self.key(name))

    def tables(self, name: str) -> list[Table]:
        value = self.raw(name, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.error(name, "must be an array of tables ([[...]])")
        return [Table(v, self.file, f"{self.key(name)}[{i}]") for i, v in enumerate(value)]

    def done(self) -> None:
        """Reject keys that were never read (unknown keys, usually typos)."""
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise self.error(unknown[0], "unknown key")
