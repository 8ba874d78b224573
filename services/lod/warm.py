"""Compile the selection kernels before the first pose needs them.

Why: the kernels are numba functions cached on disk (``__pycache__`` beside their sources). On a
fresh install, or after a source change, the first :func:`~services.lod.selection.select` compiles
them: about 20 s of CPU (measured on the 2-core CI machine; 40 s of wall time under load). Done
inside the service loop on the first pose, that blocks the heartbeat, and the launcher, rightly,
kills the "hung" service; the next one starts the compile again and is killed again. So the
service compiles in a thread at start while its loop keeps beating, and ``setup.sh`` fills the
cache at install time, like the builder's kernels.

Each numba function is specialised per argument type, so the warm-up runs :func:`select` the way
the service does: real :class:`~protocol.dataset.NodeTable` columns (a dataset's own, or the small one
:mod:`services.launcher.warm` builds), float64 eyes in both depth conventions, with and without a
resident set and a previous selection, with both point-size modes.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from protocol import config as cfg
from protocol.dataset import NodeTable

_PASSES = (("adaptive", "neg_one_to_one"), ("fixed", "zero_to_one"))


def _eyes(nodes: NodeTable, depth_range: str):
    from services.lod.synthetic import stereo_eyes

    lo, hi = nodes.bbox_min[0], nodes.bbox_max[0]
    centre, ext = (lo + hi) / 2, float(np.max(hi - lo)) or 1.0
    above = (centre[0], centre[1] - ext, hi[2] + ext)
    return stereo_eyes(above, 0.0, -45.0, depth_range=depth_range, reverse_z=depth_range == "zero_to_one")


def warm_up(tables: Sequence[NodeTable]) -> float:
    """Run every selection variant the service uses over ``tables`` (its clouds); seconds taken
    (about 0.3 s once numba's cache holds the kernels)."""
    from services.lod.selection import select
    from services.lod.types import CloudView, SelectionRequest

    t0 = time.perf_counter()
    if not len(tables):
        return 0.0
    clouds = [CloudView(i, t, np.eye(4)) for i, t in enumerate(tables)]
    for mode, depth_range in _PASSES:
        config = cfg.merged(cfg.defaults(), {"point_size": mode})
        eyes = _eyes(tables[0], depth_range)
        first = select(SelectionRequest.from_config(config, clouds, eyes, resident={}, previous=None))
        everything = {i: np.arange(len(t), dtype=np.int64) for i, t in enumerate(tables)}
        select(SelectionRequest.from_config(config, clouds, eyes, resident=everything, previous=first))
    return time.perf_counter() - t0
