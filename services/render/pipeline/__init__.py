"""The multi-pass point rendering pipeline (paper sections 3.2, 3.3, 4, 5), every technique
switchable at runtime through config.

Use (what the render service does each frame; EyeView, NodeDraws and NodeDraw are
:mod:`services.render.point_renderer`'s, the interface this pipeline implements)::

    pipe = PointPipeline(ctx, (w, h), config, capacity_points=config["gpu_memory_points"])
    pipe.configure(new_config)                    # -> notes ("paraboloids on: ...")
    pipe.upload(key, layout, count, slot_bytes, origin_f64, model_f64, depth, scheme)  # False: full
    pipe.evict(key)
    eyes = [EyeView(view_f64, perspective(l, r, b, t, near), hidden_mesh_ndc) for each eye]
    stats = pipe.render(eyes, NodeDraws(keys_int64, sizes_f32))   # or a list of NodeDraw
    pipe.eye_texture(e) / pipe.read_eye(e)

Modules, one concept each: ``pool`` (point-range allocator), ``node_store`` (the GPU pool buffers
and the per-node table), ``frame`` (vectorised per-frame assembly, float64 transforms),
``programs`` (config -> options -> shader variants, compiled-program cache), ``gbuffer``
(targets, allocated per enabled pass), ``passes`` (MSAA and compute resolve, fill / SSAO / EDL /
blur, present), ``hidden_area`` (the hidden-area mask), ``point_pass`` (the two point paths' draws),
``overlay`` (the measuring overlay: markers on picked points, a line per measurement, controller
pointers, after the post chain; config ``overlay``), ``labels`` (each measurement's distance as
text), ``colors`` (every colour table), ``views`` (reverse-Z projection, look-at, a stand-in mask),
``gl`` (glClipControl, float depth, copies, divisors, texture clears and buffer textures via
ctypes), ``path_choice`` and ``resolve_choice`` (the point path, and the compute path's resolve,
chosen by measurement). GLSL lives in ``shaders/``.

Two point paths (config ``point_path``):
``gl_points`` (multi-draw-indirect GL_POINTS, every point technique) and ``compute`` (a
compute-shader rasterizer: one atomic max of a (depth, colour) word per pixel, points at their
size and shape, resolved into the g-buffer so the mask and the post chain run unchanged, nodes
of points larger than 6 px handed to GL_POINTS in the same frame; shaders/points_compute.glsl); ``auto`` (the default) times both on the first frames and keeps the
faster (``path_choice``).
"""

from .pipeline import PointPipeline, notes_for
from .programs import Options, options_from
from .views import hidden_area_ring, look_at, near_of, perspective

__all__ = [
    "Options",
    "PointPipeline",
    "hidden_area_ring",
    "look_at",
    "near_of",
    "notes_for",
    "options_from",
    "perspective",
]
