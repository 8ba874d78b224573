"""Per-frame data-subset selection (paper, section 3.1): the LoD service's pure core.

What to import and call (everything below is also importable from ``services.lod`` itself;
those names load lazily, so ``import services.lod`` does not pull numba in)::

    from services.lod import (CloudView, Eye, SelectionRequest, Selection, DrawItem, select,
                              BudgetController)

    controller = BudgetController.from_config(config)            # target_fps, dynamic_budget, budget
    previous = None
    each frame:
        eyes = (Eye(view_l, proj_l, (w, h), "zero_to_one"), Eye(view_r, proj_r, (w, h), "zero_to_one"))
        request = SelectionRequest.from_config(config, clouds, eyes, resident=resident,
                                               previous=previous, budget_points=controller.budget)
        sel = select(request)                                     # ~0.5 ms at 100k nodes
        draw: sel.draw (tuple of DrawItem(cloud_id, node, point_size_px, distance), front to back
              for the eye pair) or the columns sel.draw_cloud / draw_node / draw_point_size_px;
              sel.eye_order[e] reorders them front to back for eye e (sel.draw_for_eye(e)).
        load: sel.load, (cloud_id, node) most wanted first; evict: sel.evict_candidates, least
              wanted first (resident but not drawn).
        stats: sel.stats.as_dict() | {"budget": controller.state()}
        previous = sel
        controller.update(measured_frame_ms, points_drawn=sel.points_drawn)
        # or, knowing which selection that frame drew and what it drew of it (the service does):
        # controller.update(frame_ms, saturated=drawn_sel.stats.over_budget > 0 and frame_points >= 0.9 * drawn_sel.points_selected)

Inputs: ``CloudView(cloud_id, nodes: protocol.dataset.NodeTable, model: 4x4 float64)``; eyes
with float64 column-vector view/projection matrices (clip = P @ V @ M @ p) and a depth range:
``"neg_one_to_one"`` (OpenGL default) or ``"zero_to_one"`` (glClipControl, reverse-Z). The
``resident`` set is a frozenset of (cloud_id, node) or a mapping cloud_id -> node-id array; pass
the same object while it is unchanged (its conversion is memoised by identity). ``unavailable``
(nodes whose points do not read) takes the same forms: never requested, passed through to their
children at 0 points (see :mod:`.kernel`).

Guarantees (each one tested in tests/services/lod): a node outside both eyes' frusta is never
selected (the plane test equals a brute-force corner test); ``points_selected`` (drawn plus
requested) never exceeds the budget, shared by all clouds; priority is the projected size in
pixels (``inf`` with an eye inside the box); only resident nodes are drawn, and a non-resident
node is requested while its subtree waits; the same request gives the same selection; at a
fixed pose and a budget that wobbles inside the hysteresis band nothing pops.

Modules, one concept each: :mod:`.types` (request/response), :mod:`.frustum` (planes, eye-relative
camera arrays), :mod:`.scene` (memoised per-hierarchy arrays), :mod:`.kernel` (the compiled heap
traversal), :mod:`.point_size` (adaptive sizes, paper 5.1), :mod:`.order` (front to back),
:mod:`.selection` (``select``, the call that ties them), :mod:`.budget` (the dynamic budget), :mod:`.simulated`
(a renderer model to measure the controller), :mod:`.synthetic` (kd-tree terrain and stereo eyes
for tests and benchmarks). The thin service loop (sockets: poses in, draw lists and load requests
out, frame stats into the controller) is :mod:`.service`, run as ``python -m services.lod.service``.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "CloudView": "types",
    "Eye": "types",
    "SelectionRequest": "types",
    "Selection": "types",
    "DrawItem": "types",
    "SelectionStats": "types",
    "select": "selection",
    "BudgetController": "budget",
    "SimulatedRenderer": "simulated",
    "run_hold": "simulated",
    "terrain_nodes": "synthetic",
    "stereo_eyes": "synthetic",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'services.lod' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"services.lod.{module}"), name)
    globals()[name] = value
    return value
