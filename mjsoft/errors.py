"""The one exception type of mjsoft for user mistakes (bad files, bad arguments)."""

from __future__ import annotations


class MjsoftError(Exception):
    """A user-facing error: names the file, the key and the reason in one line.

    The CLI prints ``str(err)`` and exits with status 2, without a traceback.
    """

    def __init__(self, reason: str, *, file: str | None = None, key: str | None = None):
        self.file = None if file is None else str(file)
        self.key = key
        self.reason = reason
        super().__init__(self.format())

    def format(self) -> str:
        where = []
        if self.file:
            where.append(self.file)
        if self.key:
            where.append(f"key '{self.key}'")
        prefix = ": ".join(where)
        return f"{prefix}: {self.reason}" if prefix else self.reason
