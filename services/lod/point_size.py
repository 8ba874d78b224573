"""Adaptive point size per node (paper, section 5.1).

Rule: for each drawn node find its deepest drawn descendant (itself if none is drawn); the size
*that* descendant's spacing calls for at its distance is applied to the node. So every ancestor
on the path to the finest drawn detail draws its points as small as that detail's: an ancestor's
points are interleaved with its descendants' (additive LoD), and sized for its own sparse spacing
they would clutter the fine region. Sizes come from the node's box and spacing (the spacing its
points have in world units, projected at the node's distance), not from its level, because
kd-tree nodes of one level can differ wildly in density.

Ties (several drawn descendants at the same deepest depth in different branches): the smallest
of their sizes wins, the choice that never inflates points over fine detail; holes it leaves
elsewhere are the post-processing fill's job, as in the paper.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def deepest_descendant_sizes(parent_pos, depth, base):
    """Propagate (depth, size) of the deepest descendant up a selection stored parents-first.

    ``parent_pos[i]``: index of row i's parent among the rows (-1 for a root); parents precede
    their children. ``depth[i]``: tree depth, -1 for rows that are not drawn (they never win).
    ``base[i]``: the size row i's own spacing calls for. Returns the adaptive size per row.
    """
    n = parent_pos.shape[0]
    best_d = depth.copy()
    best_s = base.copy()
    for i in range(n - 1, -1, -1):
        p = parent_pos[i]
        if p < 0 or best_d[i] < 0:
            continue
        if best_d[i] > best_d[p] or (best_d[i] == best_d[p] and best_s[i] < best_s[p]):
            best_d[p] = best_d[i]
            best_s[p] = best_s[i]
    return best_s


def point_sizes(
    mode: str, parent_pos: np.ndarray, depth: np.ndarray, base: np.ndarray, size_px: float, min_px: float, max_px: float
) -> np.ndarray:
    """Final per-row point size in pixels (float32).

    adaptive: deepest-descendant size times ``size_px`` (``point_size_px`` is the scale of adaptive
    sizes), then clamped to [min_px, max_px], so ``point_size_max_px`` is the largest size drawn
    whatever the scale; fixed: ``size_px`` for every row.
    """
    if mode == "fixed" or len(base) == 0:
        return np.full(len(base), size_px, dtype=np.float32)
    s = deepest_descendant_sizes(parent_pos, depth, base)
    lo, hi = min(min_px, max_px), max(min_px, max_px)
    return np.clip(s * size_px, lo, hi).astype(np.float32)
