"""Where each cloud is in the scene: its float64 model matrix, set at start from the run file and
moved by interaction's ``cloud_model`` messages.

Why render keeps them: the matrices of the nodes on the GPU must change between two frames, and
a node uploaded later must get its cloud's current matrix with its upload. Interaction repeats
its transforms every second (so a restarted render catches up): the same matrix again costs a
comparison, not a pass over the resident nodes.
"""

from __future__ import annotations

import logging

import numpy as np

from services.render.point_renderer import PointRenderer
from services.render.residency import Residency


def apply_cloud_model(pipe, keys, model: np.ndarray) -> bool:
    """Give a cloud's resident nodes a new float64 model matrix through the renderer's
    ``set_model(keys, model)``; nodes uploaded later get the matrix with their upload. False
    when the renderer cannot move resident nodes."""
    setter = getattr(pipe, "set_model", None)
    if not callable(setter):
        return False
    setter(list(keys), np.asarray(model, np.float64).reshape(4, 4))
    return True


class CloudModels:
    def __init__(self, matrices, renderer: PointRenderer, residency: Residency, log: logging.Logger):
        self.matrices = [np.asarray(m, np.float64).reshape(4, 4) for m in matrices]
        self.renderer = renderer
        self.residency = residency
        self.log = log
        self.version = 0  # counts matrix changes: what is drawn through them follows
        self.transforms = 0  # heartbeat: transforms applied to resident nodes
        self.note: dict = {}  # heartbeat: the model matrix of each transformed cloud

    def model(self, cloud: int) -> np.ndarray:
        """The matrix a node of ``cloud`` is uploaded with (identity for a cloud the run file lacks)."""
        return self.matrices[cloud] if 0 <= cloud < len(self.matrices) else np.eye(4)

    def transform(self, cloud: int, matrix: np.ndarray) -> bool:
        """Move ``cloud`` to ``matrix``; True when it moved (a known cloud, a new matrix)."""
        if not (0 <= cloud < len(self.matrices)) or np.array_equal(self.matrices[cloud], matrix):
            return False
        self.matrices[cloud] = matrix
        self.version += 1
        if apply_cloud_model(self.renderer, self.residency.keys_of_cloud(cloud), matrix):
            self.transforms += 1
            self.note[f"model_{cloud}"] = matrix.ravel().tolist()
        else:
            self.log.warning("this pipeline cannot move resident nodes: cloud %d moves as it reloads", cloud)
        return True
