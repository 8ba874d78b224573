"""The adaptive point-size rule of the paper (5.1) on hand-built trees."""

import numpy as np

from services.lod.point_size import deepest_descendant_sizes, point_sizes
from services.lod.scene import effective_spacing
from services.lod.selection import select
from services.lod.synthetic import stereo_eyes
from services.lod.types import CloudView, SelectionRequest
from tests.services.lod.reference import eye_position, hand_tree


def test_deepest_descendant_propagates_with_ties_to_the_smallest():
    parent_pos = np.array([-1, 0, 0, 1, 2, 3], np.int32)
    depth = np.array([0, 1, 1, 2, 2, -1], np.int32)  # row 5 is a load request: never wins
    base = np.array([5.0, 4.0, 4.5, 3.0, 2.0, 0.1])
    got = deepest_descendant_sizes(parent_pos, depth, base)
    assert got.tolist() == [2.0, 3.0, 2.0, 3.0, 2.0, 0.1]


def test_a_deeper_descendant_wins_over_a_smaller_shallower_one():
    parent_pos = np.array([-1, 0, 0, 2], np.int32)
    depth = np.array([0, 1, 1, 2], np.int32)
    base = np.array([9.0, 0.5, 6.0, 3.0])
    assert deepest_descendant_sizes(parent_pos, depth, base).tolist() == [3.0, 0.5, 3.0, 3.0]


def test_scale_then_clamp_and_fixed_mode():
    pp, d, b = np.array([-1, 0], np.int32), np.array([0, 1], np.int32), np.array([50.0, 0.2])
    # 0.2 * 2 = 0.4 is raised to the 1 px floor
    assert point_sizes("adaptive", pp, d, b, 2.0, 1.0, 12.0).tolist() == [1.0, 1.0]
    # 30 * 1.5 = 45 is cut to the 12 px cap: point_size_max_px is the largest size drawn
    assert point_sizes("adaptive", pp, d, np.array([50.0, 30.0]), 1.5, 1.0, 12.0).tolist() == [12.0, 12.0]
    assert point_sizes("adaptive", pp, d, np.array([50.0, 4.0]), 2.0, 1.0, 12.0).tolist() == [8.0, 8.0]
    assert point_sizes("fixed", pp, d, b, 3.0, 1.0, 12.0).tolist() == [3.0, 3.0]


def _tree():
    """Looking along +x from the origin at a flat strip 10..30 m ahead (ids: heap-like)."""

    def box(x0, x1):
        return ((x0, -10.0, 0.0), (x1, 10.0, 0.1))

    boxes = [
        box(10, 30),
        box(10, 20),
        box(20, 30),
        box(10, 15),
        box(15, 20),
        box(20, 25),
        box(25, 30),
        box(10, 12.5),
        box(12.5, 15),
    ]
    parents = [-1, 0, 0, 1, 1, 2, 2, 3, 3]
    spacing = [1.0, 0.7, 0.7, 0.5, 0.25, 0.5, 0.5, 0.35, 0.35]
    return hand_tree(boxes, parents, [100] * 9, spacing), spacing


def _base(nodes, spacing, eyes, n):
    c = (nodes.bbox_min[n] + nodes.bbox_max[n]) / 2
    return max(spacing[n] * e.focal_px / np.linalg.norm(c - eye_position(e)) for e in eyes)


def test_adaptive_sizes_on_a_hand_built_tree():
    nodes, spacing = _tree()
    eyes = stereo_eyes((0.0, 0.0, 1.0), 0.0, -3.0)
    sel = select(
        SelectionRequest(
            (CloudView("h", nodes),),
            eyes,
            10**9,
            min_node_px=0.0,
            resident={"h": [0, 1, 2, 3, 4, 7]},
            point_size_px=1.0,
            point_size_min_px=1e-3,
            point_size_max_px=1e6,
        )
    )
    size = dict(zip(sel.draw_node.tolist(), sel.draw_point_size_px.tolist()))
    assert sorted(size) == [0, 1, 2, 3, 4, 7]
    assert sorted(n for _, n in sel.load) == [5, 6, 8]
    base = {n: _base(nodes, spacing, eyes, n) for n in size}
    # deepest drawn descendant of 0, 1 and 3 is 7; 2's children are not drawn; 4 and 7 are leaves
    expected = {0: base[7], 1: base[7], 3: base[7], 2: base[2], 4: base[4], 7: base[7]}
    for n, v in expected.items():
        assert np.isclose(size[n], v, rtol=1e-5), (n, size[n], v)
    # from spacing and distance, not from the level: siblings 3 and 4 differ
    assert not np.isclose(size[4], base[3], rtol=0.05)


def test_clamped_to_the_configured_range_through_select():
    nodes, _ = _tree()
    eyes = stereo_eyes((0.0, 0.0, 1.0), 0.0, -3.0)
    sel = select(
        SelectionRequest(
            (CloudView("h", nodes),),
            eyes,
            10**9,
            min_node_px=0.0,
            resident={"h": list(range(9))},
            point_size_px=2.0,
            point_size_min_px=30.0,
            point_size_max_px=40.0,
        )
    )
    s = sel.draw_point_size_px
    # scaled first, then clamped: the configured range is the drawn range whatever point_size_px
    assert len(s) == 9 and np.all((s >= 30.0 - 1e-4) & (s <= 40.0 + 1e-4))


def test_spacing_falls_back_to_the_box_when_missing():
    nodes = hand_tree(
        [((0, 0, 0), (10, 20, 1)), ((0, 0, 0), (10, 0, 0)), ((3, 3, 3), (3, 3, 3))],
        [-1, 0, 0],
        [200, 5, 1],
        [0.0, np.nan, 0.0],
    )
    half = (nodes.bbox_max - nodes.bbox_min) / 2
    sp = effective_spacing(nodes, half)
    assert np.isclose(sp[0], np.sqrt(20 * 10 / 200))  # surface: sqrt(area / points)
    assert np.isclose(sp[1], 10 / 5)  # a line: length / points
    assert sp[2] == 0.0  # one location
