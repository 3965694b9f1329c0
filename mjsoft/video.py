"""Writing frames to files: image and video sizes, codecs, atomic writes (a temporary sibling, then a
rename), through mediapy and the ffmpeg binary that imageio-ffmpeg ships."""

from __future__ import annotations

import os
import pathlib

from mjsoft.errors import MjsoftError


def _ffmpeg():
    import imageio_ffmpeg
    import mediapy

    mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())
    return mediapy


MAX_SIDE = 8192          # px, largest frame side (MuJoCo's offscreen buffer)


def check_size(size, path) -> tuple[int, int]:
    """(width, height) for an image or video at ``path``: 2 .. MAX_SIDE, even for H.264 (``.mp4``)."""
    w, h = (int(v) for v in size)
    if w < 2 or h < 2:
        raise MjsoftError(f"image size must be at least 2x2, got {w}x{h}", key="size")
    if w > MAX_SIDE or h > MAX_SIDE:
        raise MjsoftError(f"image size must be at most {MAX_SIDE}x{MAX_SIDE}, got {w}x{h}", key="size")
    if _codec(path) == "h264" and (w % 2 or h % 2):
        raise MjsoftError(f"H.264 video needs an even width and height, got {w}x{h}", key="size")
    return w, h


def _written(path, write) -> pathlib.Path:
    """Call ``write(tmp)`` on a temporary sibling of ``path``, then rename it to ``path``."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_video(path, frames, n: int, shape_hw, fps: float, *, progress: bool, desc: str) -> pathlib.Path:
    """Stream ``n`` frames (an iterable of (h, w, 3) uint8 arrays) into a video at ``path``, ``fps`` frames a
    second; a progress bar when ``progress``."""
    from tqdm import tqdm

    def write(tmp):
        with _ffmpeg().VideoWriter(tmp, shape=shape_hw, fps=fps, codec=_codec(path)) as writer:
            for frame in tqdm(frames, total=n, desc=desc, unit="frame", disable=not progress, leave=False):
                writer.add_image(frame)

    return _written(path, write)


def _codec(path) -> str:
    suffix = pathlib.Path(path).suffix.lower()
    return {".gif": "gif", ".mp4": "h264"}.get(suffix, suffix[1:])


def write_image(path, img) -> pathlib.Path:
    """An RGB uint8 image as a PNG at ``path``."""
    return _written(path, lambda tmp: _ffmpeg().write_image(tmp, img))
