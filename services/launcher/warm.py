"""Fill numba's on-disk cache with every compiled kernel at install time (``setup.sh``).

Why here: the builder's kernels belong to the loader and the selection's to lod, and only the
launcher may import both; the selection is specialised on real dataset columns, so a small
dataset is built from a synthetic cloud the way ``pcvr build`` writes every dataset.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from protocol.dataset import open_dataset
from services.loader.build import build_dataset, kernels
from services.loader.synth import Town
from services.lod.warm import warm_up


def warm_up_kernels(points: int = 4000) -> float:
    """Seconds the selection's warm-up took (the builder's and `pcvr synth`'s kernels compile first)."""
    kernels.warm_up()
    Town(16).records(0, 16)
    rng = np.random.default_rng(0)
    xyz = np.c_[rng.uniform(0, 100, (points, 2)), rng.uniform(0, 5, points)]
    with tempfile.TemporaryDirectory(prefix="pcvr-warm-") as tmp:
        src = Path(tmp) / "warm.xyz"
        np.savetxt(src, xyz, fmt="%.3f")
        out = Path(tmp) / "warm.pcvr"
        build_dataset([str(src)], str(out), leaf_size=200, quiet=True)
        ds = open_dataset(str(out))
        try:
            return warm_up([ds.nodes])
        finally:
            ds.close()
