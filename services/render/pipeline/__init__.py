"""The multi-pass point rendering pipeline (paper sections 3.2, 3.3, 4, 5), every technique
switchable at runtime through config.

Public API: :class:`PointPipeline`, :class:`EyeView`, :class:`DrawItem`, :class:`DrawList`,
:func:`perspective`, :func:`look_at`, :func:`hidden_area_ring`. Modules: ``pool`` (point-range
allocator), ``residency`` (GPU buffers + node table), ``frame`` (vectorised per-frame assembly),
``programs`` (config -> shader variants), ``gbuffer`` (targets), ``passes`` (image passes),
``colors`` (every colour table), ``gl`` (glClipControl, float depth via ctypes).
"""
from .pipeline import PointPipeline, notes_for
from .programs import Options, options_from
from .views import DrawItem, DrawList, EyeView, hidden_area_ring, look_at, near_of, perspective

__all__ = ["PointPipeline", "EyeView", "DrawItem", "DrawList", "perspective", "look_at",
           "hidden_area_ring", "near_of", "Options", "options_from", "notes_for"]
