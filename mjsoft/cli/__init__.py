"""The ``mjsoft`` command line: the one place that wires the library together (one module per command)."""

from mjsoft.cli.main import main

__all__ = ["main"]
