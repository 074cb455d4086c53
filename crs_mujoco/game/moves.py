"""The move tables (docs/rules.md: Moves). Index order is part of the API.

North is +y, east is +x; move 8 is hover for both sides.
"""

from __future__ import annotations

import numpy as np

PURSUER_MOVES = np.array(
    [(0, 2), (2, 0), (0, -2), (-2, 0), (0, 1), (1, 0), (0, -1), (-1, 0), (0, 0)], dtype=np.int64
)
"""(9, 2) int64, cells per control step, pursuers' moves in index order."""
EVADER_MOVES = np.concatenate(
    [PURSUER_MOVES, np.array([(1, 1), (1, -1), (-1, -1), (-1, 1)], dtype=np.int64)]
)
"""(13, 2) int64, evaders' moves: the pursuers' nine, then the four diagonals."""
HOVER = 8
"""Index of the hover move (0, 0) in both tables."""
MAX_MOVE = float(np.sqrt((EVADER_MOVES**2).sum(-1)).max())
"""Cells per control step of the longest move (2: the evaders' moves hold the pursuers')."""
N_PURSUER_MOVES = len(PURSUER_MOVES)
N_EVADER_MOVES = len(EVADER_MOVES)


def displacement(actions: np.ndarray, table: np.ndarray, in_play: np.ndarray) -> np.ndarray:
    """Cells each agent is asked to move this step.

    actions: (B, N) int move indices; table: (M, 2) move table;
    in_play: (B, N) bool. Agents out of play do not move. Returns (B, N, 2) int64.
    """
    return table[actions] * in_play[..., None]
