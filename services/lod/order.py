"""Front-to-back order of the drawn nodes, for the reverse painter's algorithm (paper, 4.2).

Early depth testing rejects a fragment only if something nearer was drawn before it, so nodes go
nearest first. The key is the distance from the viewer to the node's *box* (0 when the viewer is
inside it): a big node that surrounds the viewer is drawn first, since some of its points are
the nearest of all. Ties (nested boxes that both contain the viewer) go coarser first, then by
global index, so the order is deterministic.

Two orders are produced: one for the eye pair (from the eyes' midpoint; single-pass stereo draws
both eyes at once) and one per eye (multi-pass stereo draws each eye with its own order).
"""
from __future__ import annotations

import numpy as np


def front_to_back(distance: np.ndarray, depth: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Permutation sorting rows by (distance, depth, index) ascending."""
    return np.lexsort((index, depth, distance))
