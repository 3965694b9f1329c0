# Until `drive` moves to mjsoft/cli/drive.py, mjsoft/backends/drive.py imports its argument types from here.
from mjsoft.cli.argtypes import links_per_segment, positive_float, positive_int, seed  # noqa: F401
