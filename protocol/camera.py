"""The projection convention every process agrees on: a frustum given by its edge tangents.

Poses carry OpenGL projections (depth -1..1) built here from a headset's per-eye tangents (left,
right, bottom, top; left and bottom negative, as OpenVR's GetProjectionRaw after its top/bottom
swap); lod reads the depth range back to extract frustum planes, and the render pipeline builds
its own infinite reverse-Z matrix for drawing. One function, so the matrices cannot drift apart.
"""

from __future__ import annotations

import numpy as np

#: The eyes' near plane, in the head's metres: the HMD's projection (which lod culls with) and the
#: render pipeline's reverse-Z one both use it, so a point lod selects is never clipped by render
#: and none render would draw is dropped by lod (5 cm: a hand's width before the eye).
EYE_NEAR = 0.05


def projection_from_tangents(
    tangents: tuple[float, float, float, float],
    near: float,
    far: float | None = None,
    depth_range: str = "neg_one_to_one",
    reverse_z: bool = False,
) -> np.ndarray:
    """4x4 float64 projection of an (asymmetric) frustum.

    ``neg_one_to_one``: the OpenGL matrix. ``zero_to_one`` with ``reverse_z``: near -> 1,
    far -> 0 (``far=None``: infinite far plane), as glClipControl + reverse-Z wants;
    ``zero_to_one`` without it: near -> 0, far -> 1. A missing far plane is 1e7 where one is needed.
    """
    l, r, b, t = tangents
    p = np.zeros((4, 4))
    p[0, 0] = 2.0 / (r - l)
    p[0, 2] = (r + l) / (r - l)
    p[1, 1] = 2.0 / (t - b)
    p[1, 2] = (t + b) / (t - b)
    p[3, 2] = -1.0
    if depth_range == "neg_one_to_one":
        f = 1e7 if far is None else far
        p[2, 2] = -(f + near) / (f - near)
        p[2, 3] = -2.0 * f * near / (f - near)
    elif reverse_z:
        if far is None:
            p[2, 3] = near
        else:
            p[2, 2] = near / (far - near)
            p[2, 3] = near * far / (far - near)
    else:
        f = 1e7 if far is None else far
        p[2, 2] = -f / (f - near)
        p[2, 3] = -f * near / (f - near)
    return p
