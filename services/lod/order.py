"""Front-to-back order of the drawn nodes, for the reverse painter's algorithm (paper, 4.2).

Early depth testing rejects a fragment only if something nearer was drawn before it, so nodes go
nearest first. The key is the distance from the viewer to the node's *box* (0 when the viewer is
inside it): a big node that surrounds the viewer is drawn first, since some of its points are
the nearest of all. Nested boxes that both contain the viewer go coarser first; the order is a
deterministic function of the selection.

Two orders are produced: one for the eye pair (from the eyes' midpoint; single-pass stereo draws
both eyes at once) and one per eye (multi-pass stereo draws each eye with its own order).
"""

from __future__ import annotations

import numpy as np


def front_to_back(distance: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Permutation sorting rows by distance; rows at distance 0 (the viewer inside) coarsest first.

    One quicksort on a float key (a lexsort or a stable sort costs 3-8x more at 30k rows):
    distance-0 rows get the key ``depth - 1e6`` so they lead, coarse before fine.
    """
    key = np.where(distance > 0.0, distance, depth.astype(np.float64) - 1e6)
    return np.argsort(key)
