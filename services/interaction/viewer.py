"""Render's viewer as the interaction service sees it: the last pose render published.

Why only read here: render owns the rig and moves it on a ``navigate`` action; interaction uses
the pose to aim a pick along the line of sight, to turn a pick radius in pixels into an angle, and
to turn a teleport target (scene coordinates) into a move of the rig relative to the head.
"""

from __future__ import annotations

import numpy as np

from protocol import messages as M
from services.interaction.arguments import vec3

EYE_HEIGHT = 1.7  # scene units above the picked point after a teleport


def eye_ray(pose: M.Pose | None) -> tuple[list, list]:
    """The eye centre's line of sight (scene frame): the desktop's and a controller-less pick."""
    if pose is None:
        raise ValueError("no pose from render yet: cannot aim a pick.")
    head = np.asarray(pose.head, np.float64).reshape(4, 4)
    return head[:3, 3].tolist(), (-head[:3, 2]).tolist()


def focal_px(pose: M.Pose | None) -> float:
    if pose is None:
        raise ValueError("no pose from render yet: give the pick radius in world units (radius).")
    p = np.asarray(pose.projs[0], np.float64).reshape(4, 4)
    return float(abs(p[1, 1]) * pose.height / 2.0)


def rig_move(pose: M.Pose | None, translate=None, yaw=None, teleport=None, reset: bool = False) -> M.RigMove:
    """The rig move a ``navigate`` asks for; a teleport becomes the translation that brings the head there."""
    t = np.zeros(3) if translate is None else vec3(translate, "translate")
    if teleport is not None:
        if pose is None:
            raise ValueError("no pose from render yet: cannot teleport.")
        head = np.asarray(pose.head, np.float64).reshape(4, 4)
        t = t + vec3(teleport, "teleport") - head[:3, 3]
    if not (np.any(t) or yaw or reset):
        raise ValueError("navigate needs translate, yaw, teleport or reset.")
    return M.RigMove(t.tolist() if np.any(t) else None, float(yaw) if yaw else None, bool(reset))
