"""Choosing MUJOCO_GL before mujoco/dm_control are imported: EGL, else OSMesa, else no rendering.

Each case runs in a fresh interpreter (the choice is fixed at import). A broken EGL is made by
pointing glvnd at no vendor library; where that does not break EGL here, those cases skip.
"""

import os
import subprocess
import sys

import numpy as np
import pytest

from mjsoft import gl

TASK = """name = "short"
arm = "sim3"
plant = "kinematic"
duration = 0.3
[goal]
position = [0.1, 0.0, 0.4]
"""


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env.update(extra)
    return env


def _no_egl_env():
    env = _env(__EGL_VENDOR_LIBRARY_FILENAMES="/nonexistent/vendor.json")
    if gl.probe("egl", env):
        pytest.skip("EGL still starts with no glvnd vendor: cannot simulate a machine without EGL here")
    return env


def _python(code, env):
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)


def test_probe_rejects_unknown_backend():
    with pytest.raises(ValueError, match="egl"):
        gl.probe("glx")


def test_a_user_choice_is_kept_without_probing():
    code = ("import os; from mjsoft import gl; gl.probe = None; print(gl.choose_backend()); "
            "print(os.environ['MUJOCO_GL'])")
    out = _python(code, _env(MUJOCO_GL="osmesa"))
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["osmesa", "osmesa"]


def test_nothing_changes_once_mujoco_is_imported():
    code = "import mujoco, os; from mjsoft import gl; print(repr(gl.choose_backend()), 'MUJOCO_GL' in os.environ)"
    out = _python(code, _env())
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["''", "False"]


def test_without_any_backend_simulation_runs_and_rendering_is_one_line_error(tmp_path):
    """MUJOCO_GL=disable (what is chosen where neither EGL nor OSMesa starts)."""
    (tmp_path / "short.toml").write_text(TASK)
    env = _env(MUJOCO_GL="disable")
    cmd = [sys.executable, "-m", "mjsoft.cli", "run", str(tmp_path / "short.toml"), "--out", str(tmp_path)]
    ok = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stderr
    assert "short MFI" in ok.stdout
    before = set(tmp_path.iterdir())
    bad = subprocess.run(cmd + ["--video", str(tmp_path / "v.gif")], env=env, capture_output=True, text=True,
                         timeout=300)
    assert bad.returncode == 2
    assert "Traceback" not in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    assert "no offscreen OpenGL" in bad.stderr
    assert set(tmp_path.iterdir()) == before       # found before the run: nothing simulated, no record


def test_without_egl_the_cli_falls_back_and_simulates(tmp_path):
    env = _no_egl_env()
    code = ("from mjsoft import gl; b = gl.choose_backend(); from mjsoft import suite; "
            "e = suite.load('sim3', 'plane', task_kwargs={'plant': 'kinematic'}); e.reset(); print(b)")
    out = _python(code, env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[-1] == ("osmesa" if gl.probe("osmesa", env) else "disable")


def test_osmesa_fallback_renders_the_frame_egl_renders(tmp_path):
    env = _no_egl_env()
    if not gl.probe("osmesa", env):
        pytest.skip("OSMesa (libosmesa6) is not installed")
    if not gl.probe("egl"):
        pytest.skip("no EGL to compare with")
    code = ("import sys, numpy as np; from mjsoft import render; import mujoco\n"
            "from mjsoft.arm import load_arm; from mjsoft.physics import SoftArmPhysics\n"
            "from mjsoft.scene import Scene\n"
            "ph = SoftArmPhysics.build(load_arm('sim3'), Scene(), plant='kinematic')\n"
            "r = render.make_renderer(ph.model.ptr, 64, 48); mujoco.mj_forward(ph.model.ptr, ph.data.ptr)\n"
            "r.update_scene(ph.data.ptr, camera='front'); np.save(sys.argv[1], r.render()); r.close()\n"
            "import os; print(os.environ['MUJOCO_GL'])")
    frames = {}
    for name, e in (("fallback", env), ("egl", _env())):
        out = subprocess.run([sys.executable, "-c", code, str(tmp_path / f"{name}.npy")], env=e, capture_output=True,
                             text=True, timeout=300)
        assert out.returncode == 0, out.stderr
        frames[name] = (out.stdout.split()[-1], np.load(tmp_path / f"{name}.npy").astype(int))
    assert frames["fallback"][0] == "osmesa" and frames["egl"][0] == "egl"
    a, b = frames["fallback"][1], frames["egl"][1]
    assert a.std() > 5                                   # a real picture, not a blank frame
    assert np.abs(a - b).mean() < 2.0                    # the same software rasteriser underneath


@pytest.mark.parametrize("backend", gl.BACKENDS)
def test_probe_says_yes_exactly_where_a_frame_renders(backend, tmp_path):
    """The probe's answer is the renderer's: no backend that imports but cannot make a context."""
    code = ("import sys, numpy as np; from mjsoft import render; import mujoco\n"
            "from mjsoft.arm import load_arm; from mjsoft.model import build_model\n"
            "m = build_model(load_arm('sim3'), plant='kinematic'); d = mujoco.MjData(m); mujoco.mj_forward(m, d)\n"
            "r = render.make_renderer(m, 32, 24); r.update_scene(d, camera='front')\n"
            "assert r.render().std() > 1; r.close()")
    out = _python(code, _env(MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend))
    assert gl.probe(backend, _env()) == (out.returncode == 0), out.stderr[-500:]
