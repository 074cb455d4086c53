"""The palette shared by the MCAP scene and the videos, so that a log and a video read alike.

Colours are RGBA in 0..1. Agents keep their MJCF colours (`models/pursuer.xml`,
`models/evader.xml`); nothing here is strongly blue or strongly red, so those hues mark
the agents alone.
"""

from __future__ import annotations

RGBA = tuple[float, float, float, float]

REGIME_RGBA: dict[str, RGBA] = {
    "fresh": (0.10, 0.62, 0.25, 1.0),
    "delayed": (1.00, 0.60, 0.00, 1.0),
    "missing": (0.45, 0.45, 0.45, 0.35),
    "stale": (0.55, 0.45, 0.75, 0.9),
}
"""Link colour per sensor regime (keys `sensor.REGIME_NAMES`); the MCAP scene uses the same."""
PALETTE: dict[str, RGBA] = {
    **REGIME_RGBA,
    "rc_ring": (*REGIME_RGBA["fresh"][:3], 0.9),
    "rd_ring": (*REGIME_RGBA["delayed"][:3], 0.8),
    "capture": (0.85, 0.62, 0.00, 1.0),
    "blocked": (0.75, 0.10, 0.55, 0.9),
    "obstacle": (0.35, 0.33, 0.30, 1.0),
    "heading": (0.08, 0.08, 0.08, 1.0),
}
"""Every overlay colour. A ring has the colour of the regime of an evader just inside it
(rc: fresh, rd: delayed; the rd ring is dashed). A link an obstacle blocks (physical
mode) is drawn in "blocked", whatever the distance; obstacles in "obstacle" (their MJCF
colour)."""
CAPTION_RGBA: dict[str, RGBA] = {"band": (0.0, 0.0, 0.0, 1.0), "text": (1.0, 1.0, 1.0, 1.0)}
"""The videos' caption band above the view: the black of the view's margin, white text."""
ARENA_RGBA: dict[str, RGBA] = {"wall": (0.25, 0.25, 0.25, 1.0), "exit": (0.55, 0.55, 0.85, 1.0)}
"""The arena's outline in the MCAP scene, by boundary mode."""
AGENT_SHADES = (0.15, -0.6)
"""Mix of white (> 0) or black (< 0) in the first and the last shade of one side's
agents (`agent_shades`), the rest evenly between: mostly darker, since the lit spheres
come out lighter than their colour and a pale one would fade into the white floor."""


def agent_shades(rgba, n: int) -> list[RGBA]:
    """n shades of one side's colour (its MJCF `rgba`), lightest first, so that agents
    of one side stand apart in a video: one agent keeps the colour itself."""
    r, g, b, a = (float(c) for c in rgba)
    first, last = AGENT_SHADES
    shades = []
    for i in range(n):
        s = 0.0 if n == 1 else first + (last - first) * i / (n - 1)
        if s < 0:  # towards black
            shades.append((r * (1 + s), g * (1 + s), b * (1 + s), a))
        else:  # towards white
            shades.append((r + (1 - r) * s, g + (1 - g) * s, b + (1 - b) * s, a))
    return shades
