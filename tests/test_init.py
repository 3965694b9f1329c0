"""``import mjsoft``: light, and mediapy finds ffmpeg in a user's own code afterwards.

Each case runs in a fresh interpreter whose PATH holds no ``ffmpeg``, so only the binary that
imageio-ffmpeg ships can make ``mediapy.write_video`` work.
"""

import os
import pathlib
import shutil
import subprocess
import sys

import pytest

imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")

WRITE = """
import numpy as np
import mediapy
frames = np.zeros((7, 32, 48, 3), np.uint8)
frames[:, :, :24] = 200
mediapy.write_video({path!r}, frames, fps=10)
"""


def _run(code: str, tmp_path: pathlib.Path) -> subprocess.CompletedProcess:
    bare = tmp_path / "bin"   # PATH with python only: no system ffmpeg to fall back on
    bare.mkdir(exist_ok=True)
    env = {k: v for k, v in os.environ.items() if k != "IMAGEIO_FFMPEG_EXE"}
    env["PATH"] = str(bare)
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120,
                          cwd=tmp_path)


def _frames(path: pathlib.Path) -> int:
    return imageio_ffmpeg.count_frames_and_secs(str(path))[0]


@pytest.mark.parametrize("order", ["mjsoft first", "mediapy first"])
def test_mediapy_write_video_works_after_import_mjsoft(tmp_path, order):
    out = tmp_path / "clip.mp4"
    imports = "import mjsoft\n" if order == "mjsoft first" else "import mediapy\nimport mjsoft\n"
    proc = _run(imports + WRITE.format(path=str(out)), tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert _frames(out) == 7


def test_without_mjsoft_mediapy_finds_no_ffmpeg(tmp_path):
    """The control case: on this PATH mediapy alone fails, so the test above tests mjsoft's wiring."""
    if shutil.which("ffmpeg", path=str(tmp_path / "bin")):
        pytest.skip("an ffmpeg is on the bare PATH")
    out = tmp_path / "clip.mp4"
    proc = _run(WRITE.format(path=str(out)), tmp_path)
    assert proc.returncode != 0
    assert "ffmpeg" in proc.stderr and not out.exists()


def test_import_mjsoft_loads_neither_mujoco_nor_mediapy(tmp_path):
    code = ("import sys, mjsoft\n"
            "heavy = [m for m in ('mujoco', 'dm_control', 'mediapy', 'matplotlib') if m in sys.modules]\n"
            "print(heavy)")
    proc = _run(code, tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "[]"
