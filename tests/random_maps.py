"""Random obstacle maps for the line-of-sight tests."""

import numpy as np


def random_map(rng: np.random.Generator, most: int) -> list[dict]:
    """1..most boxes and discs, half sizes and radii 1-8 m, centres in [10, 90]^2."""
    obstacles = []
    for _ in range(rng.integers(1, most + 1)):
        c = rng.uniform(10, 90, 2).tolist()
        if rng.random() < 0.5:
            obstacles.append(
                {"shape": "box", "center": c, "half_size": rng.uniform(1, 8, 2).tolist()}
            )
        else:
            obstacles.append({"shape": "disc", "center": c, "radius": float(rng.uniform(1, 8))})
    return obstacles
