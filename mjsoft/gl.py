"""The offscreen OpenGL backend (``MUJOCO_GL``), chosen before mujoco and dm_control are imported.

Both libraries read ``MUJOCO_GL`` once, at import, and dm_control fails its *import* when the named
backend cannot start (``MUJOCO_GL=egl`` without a working EGL display raises ImportError from
``import dm_control.mujoco``), after which PyOpenGL is bound to that platform for the process. So the
choice is made first, in a subprocess probe that creates (and frees) a small context with dm_control's
own renderer: importing a renderer module is not enough (dm_control's OSMesa module imports without
libOSMesa and fails only at the first context):

1. ``MUJOCO_GL`` set by the user: kept as it is;
2. a display (``DISPLAY`` or ``WAYLAND_DISPLAY`` set): ``glfw``, so MuJoCo's interactive viewer works,
   when a hidden window can be made there;
3. otherwise ``egl`` (headless, GPU or Mesa llvmpipe), else ``osmesa`` (libosmesa6), else
   ``disable``: simulation works, rendering reports one clear error.

The probe costs about 0.3 s per backend and runs once per process, only when ``MUJOCO_GL`` is unset.
"""

from __future__ import annotations

import os
import subprocess
import sys

BACKENDS = ("glfw", "egl", "osmesa")
# Creates a context of the named backend and frees it; prints the backend dm_control took.
_PROBE = "from dm_control import _render; _render.Renderer(8, 8).free(); print(_render.BACKEND)"
# dm_control's glfw renderer only warns where no window can be made: the probe makes a hidden one itself.
_PROBE_GLFW = ("import sys, glfw\nok = glfw.init()\nglfw.window_hint(glfw.VISIBLE, glfw.FALSE)\n"
               "w = ok and glfw.create_window(8, 8, 'probe', None, None)\nprint('glfw' if w else 'none')")


def probe(backend: str, env: dict | None = None) -> bool:
    """Whether dm_control can create a ``backend`` context (``glfw`` | ``egl`` | ``osmesa``), in a subprocess."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    env = dict(os.environ if env is None else env, MUJOCO_GL=backend)
    if backend == "glfw":
        if not (env.get("DISPLAY") or env.get("WAYLAND_DISPLAY")):
            return False
        env.pop("PYOPENGL_PLATFORM", None)   # PyOpenGL's own (GLX / Wayland) binding for a window
    else:
        env["PYOPENGL_PLATFORM"] = backend
    try:
        code = _PROBE_GLFW if backend == "glfw" else _PROBE
        proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return proc.returncode == 0 and proc.stdout.split()[-1:] == [backend]


def choose_backend() -> str:
    """Set ``MUJOCO_GL`` if unset (see the module doc) and return it.

    Once mujoco or dm_control is imported the choice is fixed: nothing is changed then.
    """
    current = os.environ.get("MUJOCO_GL")
    if current is not None or "mujoco" in sys.modules or "dm_control" in sys.modules:
        return current or ""
    display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    for backend in BACKENDS if display else BACKENDS[1:]:
        if probe(backend):
            os.environ["MUJOCO_GL"] = backend
            return backend
    os.environ["MUJOCO_GL"] = "disable"
    return "disable"
