"""What a video frame says about itself: the legend band below the view and each agent's label.

The legend band (`legend_band`) is a strip of `LEGEND_BAND_PX` rows under the view,
never over the arena, drawn once per renderer: a swatch and a word for each overlay of
`legend_items` (the rc and rd rings, the links by regime, a capture, and in the physical
mode with occlusion a blocked link). Each agent gets a label, `P0`, `P1`, ... for the
pursuers and `E0`, ... for the evaders, beside its disc (`AgentLabels`), so that agents of
one side, drawn in shades of their colour (`style.agent_shades`), are told apart by name.
Frames narrower than `LEGEND_MIN_WIDTH_PX` carry no legend and no labels: they would not
be legible.
"""

from __future__ import annotations

import functools

import numpy as np

from crs_mujoco.game.config import EnvConfig
from crs_mujoco.record.caption import _font, _rgb
from crs_mujoco.record.style import PALETTE, RGBA

LEGEND_BAND_PX = 22
"""Rows of the legend band below the view, at a width of 480 px or more (narrower frames
get a band and font scaled by width / 480)."""
LEGEND_FONT_PX = 12
LEGEND_MIN_WIDTH_PX = 240
"""Frames narrower than this get no legend band and no agent labels."""
LEGEND_BACKGROUND: RGBA = (1.0, 1.0, 1.0, 1.0)
"""The band is white, as the arena's floor, so that a swatch looks as the overlay does."""
LEGEND_TEXT: RGBA = (0.1, 0.1, 0.1, 1.0)
LABEL_FONT_PX = 11
"""Font size of an agent's label at a width of 480 px."""
LABEL_TEXT: RGBA = (0.05, 0.05, 0.05, 1.0)
LABEL_HALO: RGBA = (1.0, 1.0, 1.0, 1.0)
"""A label is near-black with a white halo: legible on the floor and on any overlay."""


def legend_rows(width: int, height: int) -> int:
    """Rows of the legend band of a width x height frame (0: none)."""
    if width < LEGEND_MIN_WIDTH_PX:
        return 0
    return max(1, min(round(LEGEND_BAND_PX * min(1.0, width / 480)), height // 6))


def legend_items(config: EnvConfig) -> list[tuple[str, str | None, str]]:
    """(word, `PALETTE` key, swatch: "line", "dashed", "cross", or "text" for a word
    alone) per overlay the frames of `config` can show, in the legend's order."""
    items: list[tuple[str, str | None, str]] = [
        ("rc ring", "rc_ring", "line"),
        ("rd ring", "rd_ring", "dashed"),
        ("links:", None, "text"),
        ("fresh", "fresh", "line"),
        ("delayed", "delayed", "line"),
        ("missing", "missing", "line"),
        ("stale", "stale", "line"),
        ("captured", "capture", "cross"),
    ]
    if config.physical and config.occlusion == "block":
        items.append(("blocked", "blocked", "line"))
    return items


def _over(rgba, background: RGBA = LEGEND_BACKGROUND) -> tuple[int, int, int]:
    """An overlay colour as it shows over the background (lines are unlit)."""
    a = rgba[3]
    return _rgb([a * c + (1 - a) * b for c, b in zip(rgba[:3], background[:3])])


def legend_band(config: EnvConfig, width: int, height: int) -> np.ndarray:
    """(height, width, 3) uint8: the legend of `legend_items`, swatches and words in one
    row, in a font that fits the width."""
    from PIL import Image, ImageDraw

    image = Image.new("RGB", (width, height), _rgb(LEGEND_BACKGROUND))
    draw = ImageDraw.Draw(image)
    items = legend_items(config)
    scale = min(1.0, width / 480)
    size = max(6, round(height * LEGEND_FONT_PX / LEGEND_BAND_PX))
    while True:
        font = _font(size)
        swatch, gap = 2.2 * size, 0.9 * size
        need = sum(
            (0 if kind == "text" else swatch + 0.4 * size) + draw.textlength(w, font=font)
            for w, _, kind in items
        )
        need += gap * (len(items) - 1)
        if need <= width - 8 * scale or size <= 6:
            break
        size -= 1
    x, mid = (width - need) / 2, height / 2
    thick = max(1, round(2 * scale))
    for word, key, kind in items:
        colour = None if key is None else _over(PALETTE[key])
        if kind == "text":
            draw.text((x, mid), word, font=font, fill=_rgb(LEGEND_TEXT), anchor="lm")
            x += draw.textlength(word, font=font) + 0.5 * gap
            continue
        if kind == "cross":
            r = 0.35 * size
            c = x + swatch / 2
            draw.line([(c - r, mid - r), (c + r, mid + r)], fill=colour, width=thick + 1)
            draw.line([(c - r, mid + r), (c + r, mid - r)], fill=colour, width=thick + 1)
        elif kind == "dashed":
            dash = swatch / 5
            for k in (0, 2, 4):
                draw.line([(x + k * dash, mid), (x + (k + 1) * dash, mid)], colour, thick)
        else:
            draw.line([(x, mid), (x + swatch, mid)], fill=colour, width=thick)
        x += swatch + 0.4 * size
        draw.text((x, mid), word, font=font, fill=_rgb(LEGEND_TEXT), anchor="lm")
        x += draw.textlength(word, font=font) + gap
    return np.asarray(image)


def agent_label_names(config: EnvConfig) -> list[str]:
    """`P0`, `P1`, ... then `E0`, ...: the labels of the agents, pursuers first."""
    return [f"P{i}" for i in range(config.n_pursuers)] + [f"E{k}" for k in range(config.n_evaders)]


@functools.lru_cache(maxsize=256)
def _label_patch(text: str, size: int) -> tuple[np.ndarray, np.ndarray]:
    """(h, w, 3) float colours and (h, w, 1) float alpha of `text` with its halo."""
    from PIL import Image, ImageDraw

    font = _font(size)
    halo = max(1, round(size / 6))
    probe = ImageDraw.Draw(Image.new("L", (1, 1)))
    left, top, right, bottom = probe.textbbox((0, 0), text, font=font, stroke_width=halo)
    image = Image.new("RGBA", (right - left, bottom - top), (0, 0, 0, 0))
    ImageDraw.Draw(image).text(
        (-left, -top),
        text,
        font=font,
        fill=(*_rgb(LABEL_TEXT), 255),
        stroke_width=halo,
        stroke_fill=(*_rgb(LABEL_HALO), 255),
    )
    rgba = np.asarray(image, dtype=np.float64) / 255.0
    return rgba[..., :3] * 255.0, rgba[..., 3:]


class AgentLabels:
    """Draws each agent's label beside its disc, onto a rendered frame."""

    def __init__(self, config: EnvConfig, width: int) -> None:
        self.names = agent_label_names(config)
        self.size = max(7, round(LABEL_FONT_PX * min(1.0, width / 480)))
        self.enabled = width >= LEGEND_MIN_WIDTH_PX

    def draw(self, image: np.ndarray, pixels: np.ndarray, radius_px: np.ndarray, alpha) -> None:
        """Blend the labels into `image` (H, W, 3) uint8, in place: agent j's just up and
        right of its disc (centre `pixels[j]` (col, row), radius `radius_px[j]` pixels),
        at opacity `alpha[j]`; a label is clipped at the frame's edge."""
        if not self.enabled:
            return
        height, width = image.shape[:2]
        for j, name in enumerate(self.names):
            colour, cover = _label_patch(name, self.size)
            h, w = cover.shape[:2]
            col = int(round(pixels[j][0] + 0.8 * radius_px[j]))
            row = int(round(pixels[j][1] - 0.8 * radius_px[j])) - h
            r0, c0 = max(row, 0), max(col, 0)
            r1, c1 = min(row + h, height), min(col + w, width)
            if r0 >= r1 or c0 >= c1:
                continue
            a = cover[r0 - row : r1 - row, c0 - col : c1 - col] * alpha[j]
            patch = image[r0:r1, c0:c1].astype(np.float64)
            mixed = a * colour[r0 - row : r1 - row, c0 - col : c1 - col] + (1 - a) * patch
            image[r0:r1, c0:c1] = np.rint(mixed).astype(np.uint8)
