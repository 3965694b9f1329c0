"""Text on rendered frames: white on black lines in the corner (run name, time, status)."""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from mjsoft.steplog import STATUS_NAMES


@functools.cache
def _glyph(ch: str, px: int) -> np.ndarray:
    """Coverage mask (line height, advance) of one character, float32 in [0, 1]; Pillow's default font."""
    from PIL import Image, ImageDraw, ImageFont
    try:
        font = ImageFont.load_default(size=px)
    except TypeError:  # Pillow < 10.1: fixed bitmap font
        font = ImageFont.load_default()
    top, bottom = font.getbbox("Ag|")[1::2]
    width = max(1, int(np.ceil(font.getlength(ch))))
    img = Image.new("L", (width, bottom + 1))
    ImageDraw.Draw(img).text((0, 0), ch, fill=255, font=font)
    return np.asarray(img, dtype=np.float32)[max(0, top - 1):] / 255.0


def label(frame: np.ndarray, lines: Sequence[str]) -> np.ndarray:
    """Draw text lines, white on a black box, in the top-left corner of an RGB uint8 frame.

    Glyphs are rasterised once per character and size (cached) and composed with numpy, so a label
    costs ~0.1 ms a frame; without Pillow the frame is returned unchanged.
    """
    try:
        px = max(8, frame.shape[0] // 20)
        masks = [np.concatenate([_glyph(c, px) for c in line], axis=1) for line in lines if line]
    except ImportError:
        return frame
    out = np.array(frame, copy=True)
    y, pad = 2, 2
    for mask in masks:
        h = min(mask.shape[0], out.shape[0] - y - pad)
        w = min(mask.shape[1], out.shape[1] - 4 - pad)
        if h <= 0 or w <= 0:
            break
        out[y - 1: y + h + 1, 2: 4 + w + pad] = 0  # the box
        out[y: y + h, 4: 4 + w] = (255 * mask[:h, :w, None]).astype(np.uint8)
        y += h + pad
    return out


def caption(log, i: int, name: str | None) -> list[str]:
    """The label lines of log row ``i``: ``name`` (if any), then the time and the status."""
    status = STATUS_NAMES.get(int(log["status"][i]), "?")
    text = f"t = {log['time'][i] - log['time'][0]:5.2f} s  {status}"
    return [name, text] if name else [text]
