"""Every examples/*.py script runs clean in a fresh interpreter (exit 0), writing only to a temporary folder."""

import importlib.util
import os
import pathlib
import subprocess
import sys

import pytest

REPO = pathlib.Path(__file__).resolve().parent.parent
EXAMPLES = sorted((REPO / "examples").glob("*.py"))


def _needs(script: pathlib.Path) -> str | None:
    """Why the script cannot run here, or None."""
    if script.name == "gymnasium_env.py" and importlib.util.find_spec("gymnasium") is None:
        return "gymnasium is not installed (pip install 'mjsoft[gym]')"
    if script.name == "video.py":
        from mjsoft import render

        if not render.gl_available():
            return "no OpenGL context for offscreen rendering"
    return None


def test_there_is_an_example_per_use():
    names = {p.name for p in EXAMPLES}
    assert {"suite_loop.py", "video.py", "validation.py", "gymnasium_env.py", "fake_board.py",
            "export_mjcf.py"} <= names


@pytest.mark.slow
@pytest.mark.parametrize("script", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_runs(script, tmp_path):
    reason = _needs(script)
    if reason:
        pytest.skip(reason)
    env = dict(os.environ, TMPDIR=str(tmp_path), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip(), "an example says what it did"
    assert not (REPO / "examples" / "renders").exists()
