"""mjsoft: soft continuum manipulators in MuJoCo, navigated by the magnetic-field-inspired method.

Importing mjsoft also points mediapy at the ffmpeg binary that imageio-ffmpeg ships, so
``mediapy.write_video`` works in a user's own code on a machine without a system ffmpeg. mediapy
is heavy to import (IPython, matplotlib), so it is configured when it is first imported, not now.
"""

import importlib.abc
import importlib.machinery
import sys

from mjsoft.arm import Arm, available_arms, load_arm
from mjsoft.errors import MjsoftError

__version__ = "0.1.0"
__all__ = ["Arm", "MjsoftError", "available_arms", "load_arm", "__version__"]


def _point_at_ffmpeg(mediapy) -> None:
    """Point mediapy at imageio-ffmpeg's binary (``IMAGEIO_FFMPEG_EXE`` wins); unchanged where there is none."""
    try:
        import imageio_ffmpeg

        mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())
    except (ImportError, RuntimeError):
        pass  # no bundled binary for this platform: mediapy keeps looking for `ffmpeg` on PATH


class _ConfigureMediapy(importlib.abc.MetaPathFinder):
    """Finds nothing itself; wraps mediapy's loader so that the module is configured once it has run."""

    def find_spec(self, name, path=None, target=None):
        if name != "mediapy":
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        run = spec.loader.exec_module

        def exec_module(module):
            run(module)
            _point_at_ffmpeg(module)

        spec.loader.exec_module = exec_module  # this spec's own loader instance
        return spec


def _configure_mediapy() -> None:
    if "mediapy" in sys.modules:
        _point_at_ffmpeg(sys.modules["mediapy"])
    elif not any(isinstance(f, _ConfigureMediapy) for f in sys.meta_path):
        sys.meta_path.insert(0, _ConfigureMediapy())


_configure_mediapy()
