"""Text on rendered frames: white on black lines in the top-left corner (task, controller, time, status)
and a legend line of colour swatches at the bottom."""

from __future__ import annotations

import functools
import tomllib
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


def legend(frame: np.ndarray, items: Sequence[tuple[str, Sequence[float]]]) -> np.ndarray:
    """One line at the bottom-left of an RGB uint8 frame: per item a square of its colour (RGB(A) in
    [0, 1]) and its text, white, on a black box. Without Pillow the frame is returned unchanged."""
    try:
        px = max(8, frame.shape[0] // 26)
        masks = [np.concatenate([_glyph(c, px) for c in text], axis=1) for text, _ in items]
    except ImportError:
        return frame
    out = np.array(frame, copy=True)
    h = min(max(m.shape[0] for m in masks), out.shape[0] - 4)
    side, y, x, right = max(3, (2 * h) // 3), out.shape[0] - h - 3, 4, out.shape[1] - 2
    spans = []
    for (_, rgba), mask in zip(items, masks, strict=True):
        if x + side + 3 >= right:
            break
        spans.append((x, side, rgba, mask[:h, : max(0, right - x - side - 3)]))
        x += side + 3 + mask.shape[1] + px // 2
    out[y - 1: y + h + 1, 2: min(x, right + 2)] = 0  # the box
    for x0, side, rgba, mask in spans:
        top = y + (h - side) // 2
        out[top: top + side, x0: x0 + side] = (255 * np.asarray(rgba[:3])).astype(np.uint8)
        x1 = x0 + side + 3
        out[y: y + mask.shape[0], x1: x1 + mask.shape[1]] = (255 * mask[..., None]).astype(np.uint8)
    return out


def run_title(record, label: str | None = None) -> str:
    """A record's caption title: its task and controller (``label``, default the record's), e.g. "plane  MFI"."""
    task = record.metrics.get("task")
    if not task:
        try:
            task = tomllib.loads(record.task_toml).get("name")
        except tomllib.TOMLDecodeError:
            task = None
    controller = label or str(record.params.get("controller") or "").upper()
    return "  ".join(str(part) for part in (task, controller) if part)


def caption(log, i: int, name: str | None) -> list[str]:
    """The label lines of log row ``i``: ``name`` (the run's title, if any), then the time and the status."""
    status = STATUS_NAMES.get(int(log["status"][i]), "?")
    text = f"t = {log['time'][i] - log['time'][0]:5.2f} s  {status}"
    return [name, text] if name else [text]
