"""The one entry to MuJoCo and dm_control: makes the GL choice (``MUJOCO_GL``) before either is imported.

Both libraries read ``MUJOCO_GL`` once, at import (:mod:`mjsoft.gl`), so every module of the package
imports them from here: ``from mjsoft._mujoco import mujoco, dm_mujoco``.
"""

from mjsoft.gl import choose_backend

choose_backend()

import mujoco  # noqa: E402
from dm_control import mujoco as dm_mujoco  # noqa: E402
from dm_control.mujoco import wrapper  # noqa: E402

__all__ = ["dm_mujoco", "mujoco", "wrapper"]
