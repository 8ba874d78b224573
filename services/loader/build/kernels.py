"""The kd-tree build's compiled kernels in one namespace, and :func:`warm_up`, which loads every
signature the build calls from numba's on-disk cache (or compiles it) before memory is budgeted.
"""

from __future__ import annotations

import numpy as np

from .partition import assign_buckets, counting_sort, kd_build, open_boxes
from .sampling import grid_sample, keep_one, own_box, sample_bottom_up, tight_boxes  # noqa: F401


def warm_up() -> None:
    """Compile (or load from cache) every kernel on a tiny input."""
    x = np.array([0, 3, 1, 2], np.int32)
    r = kd_build(x.copy(), x.copy(), x.copy(), np.arange(4, dtype=np.int64), 2)
    sample_bottom_up(x, x, x, r[0], r[1], r[3], r[4], r[8], 1)
    out = np.empty(4, np.int32)
    single = (np.array([-1], np.int8), np.zeros(1, np.int64), np.array([-1], np.int32), np.array([-1], np.int32))
    strided = np.zeros(8, np.int32)[::2]  # the X, Y, Z fields of the records a block routes
    for c in (x, strided):
        assign_buckets(c, c, c, 0, *single, np.zeros(1, np.int32), open_boxes(*single), out)
    counting_sort(out, 1)
    tight_boxes(x, x, x, np.array([0, 2, 3, 4], np.int64), r[3], r[4])
    # the signatures the top of the tree calls from Python (services.loader.build.assemble)
    box = np.array([[0, 0, 0, 3, 3, 3]], np.int64)
    picked, _ = grid_sample(x, x, x, np.arange(4, dtype=np.int64), box[0, :3], box[0, 3:], 2)
    keep_one(picked, np.arange(4, dtype=np.int64), np.array([0, 0, 1, 1], np.int32), 0, 1)
