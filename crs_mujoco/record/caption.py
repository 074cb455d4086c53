"""The caption band of a video frame: a strip above the view, never over the arena."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from crs_mujoco.game.config import EnvConfig
from crs_mujoco.record.style import CAPTION_RGBA

CAPTION_BAND_PX = 28
"""Rows of the caption band above the view, at a width of 480 px or more (narrower frames
get a band and font scaled by width / 480, at most a quarter of the height)."""
CAPTION_FONT_PX = 16
CAPTION_INSET_PX = 8
"""Left and right margin of the caption text in its band."""


@functools.cache
def _font(size: int):
    """DejaVu Sans (shipped with matplotlib) at `size` px, or Pillow's default font."""
    from PIL import ImageFont

    try:
        import matplotlib

        path = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
        return ImageFont.truetype(str(path), size)
    except (ImportError, OSError):
        try:
            return ImageFont.load_default(size)
        except TypeError:  # Pillow < 10.1: one bitmap size
            return ImageFont.load_default()


def _rgb(rgba) -> tuple[int, int, int]:
    return tuple(round(255 * c) for c in rgba[:3])


def caption_band(left: str, right: str, width: int, height: int) -> np.ndarray:
    """(height, width, 3) uint8: `left` left-aligned and `right` right-aligned, white on
    the band colour, in a font that fits the width."""
    from PIL import Image, ImageDraw

    image = Image.new("RGB", (width, height), _rgb(CAPTION_RGBA["band"]))
    if left or right:
        draw = ImageDraw.Draw(image)
        inset = CAPTION_INSET_PX * min(1.0, width / 480)
        size = max(6, round(height * CAPTION_FONT_PX / CAPTION_BAND_PX))
        while size > 6:
            font = _font(size)
            need = draw.textlength(left, font=font) + draw.textlength(right, font=font)
            if need + 2 * inset + size <= width:
                break
            size -= 1
        font = _font(size)
        colour = _rgb(CAPTION_RGBA["text"])
        draw.text((inset, height / 2), left, font=font, fill=colour, anchor="lm")
        draw.text((width - inset, height / 2), right, font=font, fill=colour, anchor="rm")
    return np.asarray(image)


def caption_rows(width: int, height: int) -> int:
    """Rows of the caption band of a width x height frame."""
    return max(1, min(round(CAPTION_BAND_PX * min(1.0, width / 480)), height // 4))


def delay_caption(cfg: EnvConfig) -> str:
    """The caption's channel: `tau = 5` for the paper's, else how the delay is drawn and
    the loss and report keeping that differ from the defaults."""
    parts = [
        {
            "fixed": f"tau = {cfg.tau}",
            "uniform": f"tau ~ U{{{cfg.tau_min}..{cfg.tau}}}",
            "geometric": f"tau ~ {cfg.tau_min} + Geom (mean {cfg.tau}, <= {cfg.max_delay})",
        }[cfg.tau_dist]
    ]
    if cfg.packet_loss:
        parts.append(f"loss {cfg.packet_loss:g}{' (all)' if cfg.loss_in_fresh else ''}")
    if cfg.max_report_age:
        parts.append(f"keep {cfg.max_report_age}")
    if cfg.known_start:
        parts.append("start known")
    return "   ".join(parts)


def radii_caption(cfg: EnvConfig) -> str:
    """`rc = 10   rd = 20`, or each pursuer's radii for a heterogeneous team
    (`rc = 20/5/5   rd = 40/10/10`)."""

    def one(value) -> str:
        return "/".join(f"{v:g}" for v in value) if isinstance(value, tuple) else f"{value:g}"

    return f"rc = {one(cfg.rc)}   rd = {one(cfg.rd)}"
