"""The selection against brute-force references: culling, budget, priority, clouds, residency."""

import numpy as np
import pytest

from protocol.camera import EYE_NEAR
from services.lod.scene import clear_cache
from services.lod.selection import select
from services.lod.synthetic import stereo_eyes, terrain_nodes
from services.lod.types import CloudView, SelectionRequest
from tests.services.lod.reference import all_nodes, ancestors, eye_position, hand_tree, outside_all, projected_size

BIG = 10**15


def _model(scale=1.0, yaw_deg=0.0, t=(0.0, 0.0, 0.0)):
    a = np.radians(yaw_deg)
    m = np.eye(4)
    m[:3, :3] = scale * np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    m[:3, 3] = t
    return m


def _keys(sel, which="selected"):
    return {n for c, n in (sel.selected_keys if which == "selected" else sel.drawn_keys)}


def _random_pose(rng):
    pos = (rng.uniform(-500, 4500), rng.uniform(-500, 4500), rng.uniform(-60, 400))
    return pos, rng.uniform(0, 360), rng.uniform(-80, 60)


POSES = [
    ((2000, 2000, 30), 30, -10),
    ((-300, -300, 200), 45, -20),
    ((2000, 2000, 30), 0, 85),
    ((4200, 1000, 10), 180, 0),
    ((1000, 1000, -80), 0, -30),
    ((2000, -1000, 1500), 90, -60),
]


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("depth_range,reverse", [("neg_one_to_one", False), ("zero_to_one", True)])
def test_frustum_culling_selects_exactly_the_nodes_no_corner_test_rejects(terrain, pose, depth_range, reverse):
    """Unlimited budget, no detail culling: selected == nodes not behind one plane of both eyes."""
    eyes = stereo_eyes(*pose, depth_range=depth_range, reverse_z=reverse)
    cv = CloudView("t", terrain)
    sel = select(SelectionRequest((cv,), eyes, BIG, min_node_px=0.0, resident=all_nodes("t", terrain)))
    expected = set(np.flatnonzero(~outside_all(terrain, np.eye(4), eyes)).tolist())
    assert _keys(sel) == expected
    assert sel.stats.culled_frustum == sum(
        1 for n in range(len(terrain)) if n not in expected and terrain.parent[n] in expected
    )


def test_frustum_culling_with_a_rotated_scaled_translated_model(terrain, rng):
    model = _model(2.0, 33.0, (-1000.0, 500.0, 5.0))
    for _ in range(4):
        eyes = stereo_eyes(*_random_pose(rng))
        sel = select(
            SelectionRequest(
                (CloudView("t", terrain, model),), eyes, BIG, min_node_px=0.0, resident=all_nodes("t", terrain)
            )
        )
        assert _keys(sel) == set(np.flatnonzero(~outside_all(terrain, model, eyes)).tolist())


def test_union_of_both_eyes_keeps_a_node_only_one_eye_sees():
    # Looking along +x, "right" is -y. Tangent 1.3 to the right: inside the right eye's frustum
    # (right tangent 1.39), outside the left eye's (1.24).
    nodes = hand_tree([((9.9, -13.1, -0.1), (10.1, -12.9, 0.1))], [-1], [10], [0.01])
    left, right = stereo_eyes((0, 0, 0), 0.0, 0.0)
    assert outside_all(nodes, np.eye(4), (left,))[0] and not outside_all(nodes, np.eye(4), (right,))[0]
    cv = CloudView("x", nodes)
    got = [
        len(select(SelectionRequest((cv,), eyes, BIG, min_node_px=0.0, resident={"x": [0]})).draw)
        for eyes in ((left,), (right,), (left, right))
    ]
    assert got == [0, 1, 1]


def test_nodes_outside_both_frusta_are_never_selected_under_a_budget(terrain, rng):
    res = all_nodes("t", terrain)
    for _ in range(12):
        eyes = stereo_eyes(*_random_pose(rng))
        sel = select(
            SelectionRequest(
                (CloudView("t", terrain),),
                eyes,
                int(rng.integers(10**4, 10**7)),
                min_node_px=float(rng.uniform(0, 30)),
                resident=res,
            )
        )
        out = outside_all(terrain, np.eye(4), eyes)
        assert not any(out[n] for n in _keys(sel))


def test_budget_is_never_exceeded(terrain, rng):
    own = terrain.own_count
    prev = None
    for i in range(40):
        eyes = stereo_eyes(*_random_pose(rng)) if i % 4 == 0 or prev is None else eyes
        budget = int(rng.choice([0, 5_000, 12_000, 100_000, 1_000_000, 3_000_000, 20_000_000]))
        resident = {"t": np.flatnonzero(rng.random(len(terrain)) < rng.uniform(0.2, 1.0))}
        sel = select(
            SelectionRequest(
                (CloudView("t", terrain),),
                eyes,
                budget,
                resident=resident,
                previous=prev,
                hysteresis=float(rng.choice([0.0, 0.05, 0.2])),
            )
        )
        drawn = sel.draw_node
        assert sel.points_selected <= budget
        assert sel.points_selected == own[drawn].sum() + own[sel.load_node].sum()
        assert sel.points_drawn == own[drawn].sum()
        prev = sel


def test_budget_is_filled_up_to_the_first_node_that_does_not_fit(terrain):
    eyes = stereo_eyes(*POSES[0])
    res = all_nodes("t", terrain)
    for budget in (50_000, 400_000, 2_000_000):
        sel = select(SelectionRequest((CloudView("t", terrain),), eyes, budget, resident=res, hysteresis=0.0))
        assert sel.stats.over_budget > 0
        assert budget - sel.points_selected < terrain.own_count.max()  # the next node did not fit


def test_priority_is_the_projected_size(terrain):
    model = _model(1.5, 20.0, (100.0, -50.0, 0.0))
    eyes = stereo_eyes((1500, 900, 40), 60, -15)
    sel = select(SelectionRequest((CloudView("t", terrain, model),), eyes, 5_000_000, resident=all_nodes("t", terrain)))
    ref = projected_size(terrain, eyes, model)
    assert len(sel.draw_node) > 20
    np.testing.assert_allclose(sel.draw_priority, ref[sel.draw_node], rtol=1e-9)


def _single_node_clouds(rng, k):
    clouds = []
    for i in range(k):
        c = np.array([rng.uniform(10, 400), rng.uniform(-60, 60), rng.uniform(-10, 10)])
        h = rng.uniform(0.5, 20.0, 3)
        clouds.append(CloudView(f"c{i}", hand_tree([(c - h, c + h)], [-1], [1000], [0.1])))
    return tuple(clouds)


def test_budget_goes_to_the_largest_projected_sizes_in_priority_order(rng):
    clouds = _single_node_clouds(rng, 30)
    eyes = stereo_eyes((0, 0, 0), 0.0, 0.0)
    sizes = np.array(
        [projected_size(c.nodes, eyes)[0] if not outside_all(c.nodes, np.eye(4), eyes)[0] else -np.inf for c in clouds]
    )
    assert np.isfinite(sizes).sum() >= 12
    sel = select(SelectionRequest(clouds, eyes, 10_500, min_node_px=0.0, hysteresis=0.0))  # all loads
    expected = [clouds[i].cloud_id for i in np.argsort(-sizes)[:10]]
    assert [cid for cid, _ in sel.load] == expected
    assert np.all(np.diff(sel.load_priority) <= 0)
    assert sel.points_selected == 10_000 and not sel.draw


def test_priority_grows_as_a_node_comes_closer_or_gets_bigger():
    eyes = stereo_eyes((0, 0, 0), 0.0, 0.0)
    pr = []
    for dist, half in ((100, 1), (50, 1), (25, 1), (25, 2), (25, 4)):
        nodes = hand_tree([((dist - half, -half, -half), (dist + half, half, half))], [-1], [10], [0.1])
        pr.append(select(SelectionRequest((CloudView("a", nodes),), eyes, BIG, resident={"a": [0]})).draw_priority[0])
    assert all(a < b for a, b in zip(pr, pr[1:]))


def test_detail_culling_drops_nodes_below_min_pixels(terrain):
    eyes = stereo_eyes(*POSES[1])
    res = all_nodes("t", terrain)
    sizes = projected_size(terrain, eyes)
    few = select(SelectionRequest((CloudView("t", terrain),), eyes, BIG, min_node_px=40.0, resident=res))
    many = select(SelectionRequest((CloudView("t", terrain),), eyes, BIG, min_node_px=4.0, resident=res))
    assert len(few.draw) < len(many.draw)
    assert np.all(sizes[few.draw_node[few.draw_node != 0]] >= 40.0)
    assert few.stats.culled_detail > 0


def test_a_far_large_cloud_yields_points_to_a_small_near_one():
    big = terrain_nodes(4095, size=(4000.0, 4000.0), seed=1)
    small = terrain_nodes(255, size=(40.0, 40.0), relief=2.0, points_per_node=2_000, seed=2)
    eyes = stereo_eyes((-20.0, 20.0, 4.0), 0.0, -10.0, far=None)  # standing before the small cloud
    big_cv = CloudView("big", big, _model(t=(20_000.0, -2000.0, 0.0)))  # 20 km away
    small_cv = CloudView("small", small, _model(t=(0.0, 0.0, 0.0)))
    res = {"big": np.arange(len(big)), "small": np.arange(len(small))}
    budget = 1_000_000

    def points(sel, cid):
        nodes = big if cid == "big" else small
        c = sel.cloud_ids.index(cid)
        return int(nodes.own_count[sel.draw_node[sel.draw_cloud == c]].sum())

    alone_big = select(SelectionRequest((big_cv,), eyes, budget, resident=res))
    alone_small = select(SelectionRequest((small_cv,), eyes, budget, resident=res))
    both = select(SelectionRequest((big_cv, small_cv), eyes, budget, resident=res))
    assert both.points_selected <= budget
    assert points(alone_big, "big") > 0.8 * budget * 0.95
    assert points(both, "small") >= 0.9 * points(alone_small, "small") > 0
    assert points(both, "big") < points(alone_big, "big") - points(both, "small") // 2
    assert points(both, "big") + points(both, "small") == both.points_drawn


def test_non_resident_nodes_are_requested_and_their_resident_ancestors_drawn(terrain, rng):
    eyes = stereo_eyes(*POSES[0])
    resident = set(np.flatnonzero(rng.random(len(terrain)) < 0.7).tolist()) | {0}
    sel = select(
        SelectionRequest((CloudView("t", terrain),), eyes, 3_000_000, resident=frozenset(("t", n) for n in resident))
    )
    drawn = set(sel.draw_node.tolist())
    assert drawn <= resident and sel.load
    for n in drawn:
        assert set(ancestors(terrain, n)) <= drawn
    for _, n in sel.load:
        assert n not in resident and int(terrain.parent[n]) in drawn
    assert set(sel.evict_node.tolist()) == resident - drawn
    assert all(cid == "t" for cid, _ in sel.evict_candidates)


def test_evict_candidates_come_unreached_first_then_least_wanted(terrain):
    eyes = stereo_eyes(*POSES[0])
    res = all_nodes("t", terrain)
    sel = select(SelectionRequest((CloudView("t", terrain),), eyes, 1_000_000, resident=res))
    sizes = projected_size(terrain, eyes)
    outside = outside_all(terrain, np.eye(4), eyes)
    ev = sel.evict_node
    visited = np.array([terrain.parent[n] in set(sel.draw_node.tolist()) for n in ev])
    keys = np.where(visited & ~outside[ev], sizes[ev], -np.inf)
    assert np.all(keys[1:] >= keys[:-1]) and np.isinf(keys[0]) and np.isfinite(keys[-1])
    assert len(ev) == len(terrain) - len(sel.draw)


def test_draw_order_is_front_to_back_for_the_pair_and_each_eye(terrain):
    eyes = stereo_eyes((1200, 1500, 25), 200, -20)
    sel = select(SelectionRequest((CloudView("t", terrain),), eyes, 4_000_000, resident=all_nodes("t", terrain)))
    assert np.all(np.diff(sel.draw_distance) >= 0)
    mid = (eye_position(eyes[0]) + eye_position(eyes[1])) / 2
    bmin, bmax = terrain.bbox_min[sel.draw_node], terrain.bbox_max[sel.draw_node]
    ref = np.linalg.norm(np.maximum(np.maximum(bmin - mid, mid - bmax), 0), axis=1)
    np.testing.assert_allclose(sel.draw_distance, ref, rtol=1e-9, atol=1e-9)
    for e in range(2):
        d = sel.draw_eye_distance[sel.eye_order[e], e]
        assert np.all(np.diff(d) >= 0)
        assert [it.node for it in sel.draw_for_eye(e)] == sel.draw_node[sel.eye_order[e]].tolist()


def test_camera_inside_a_node_gives_it_top_priority(terrain):
    eyes = stereo_eyes((1234.0, 2345.0, 0.0), 10, 0)  # at ground level, inside the root box
    sel = select(
        SelectionRequest((CloudView("t", terrain),), eyes, int(terrain.own_count[0]), resident=all_nodes("t", terrain))
    )
    assert sel.draw_node.tolist() == [0] and np.isinf(sel.draw_priority[0])
    full = select(SelectionRequest((CloudView("t", terrain),), eyes, 3_000_000, resident=all_nodes("t", terrain)))
    inside = [
        n
        for n in full.draw_node.tolist()
        if np.all((terrain.bbox_min[n] <= eye_position(eyes[0])) & (eye_position(eyes[0]) <= terrain.bbox_max[n]))
    ]
    assert len(inside) >= 3 and np.all(np.isinf(full.draw_priority[np.isin(full.draw_node, inside)]))


def test_a_cloud_behind_the_viewer_is_not_selected(terrain):
    eyes = stereo_eyes((-100.0, 2000.0, 10.0), 180.0, 0.0)  # west of the terrain, looking west
    sel = select(
        SelectionRequest((CloudView("t", terrain),), eyes, BIG, min_node_px=0.0, resident=all_nodes("t", terrain))
    )
    assert not sel.draw and not sel.load and sel.stats.culled_frustum == 1


def test_degenerate_boxes_one_point_all_equal_and_flat():
    eyes = stereo_eyes((0, 0, 0), 0.0, 0.0)
    point = hand_tree([((10.0, 0.0, 0.0), (10.0, 0.0, 0.0))], [-1], [1], [0.0])
    sel = select(SelectionRequest((CloudView("p", point),), eyes, 100, resident={"p": [0]}))
    assert sel.draw_node.tolist() == [0] and np.isfinite(sel.draw_point_size_px).all()
    behind = select(SelectionRequest((CloudView("p", point, _model(t=(-20.0, 0, 0))),), eyes, 100, resident={"p": [0]}))
    assert not behind.draw
    same = hand_tree([((10.0, 1.0, 1.0), (10.0, 1.0, 1.0))] * 3, [-1, 0, 0], [5, 5, 5], [0.0] * 3)
    sel = select(SelectionRequest((CloudView("s", same),), eyes, 100, min_node_px=0.0, resident={"s": [0, 1, 2]}))
    assert sorted(sel.draw_node.tolist()) == [0, 1, 2] and sel.points_drawn == 15
    flat = terrain_nodes(511, size=(100.0, 100.0), relief=0.0, origin=(0.0, -50.0, -1.0))
    flat.bbox_max[:, 2] = -1.0  # zero height
    flat_eyes = stereo_eyes((-5.0, 0.0, 1.0), 0.0, -20.0)
    sel = select(
        SelectionRequest((CloudView("f", flat),), flat_eyes, BIG, min_node_px=0.0, resident=all_nodes("f", flat))
    )
    assert _keys(sel) == set(np.flatnonzero(~outside_all(flat, np.eye(4), flat_eyes)).tolist())
    assert 0 < len(sel.draw) < len(flat)


def test_utm_scale_coordinates_select_as_at_the_origin():
    off = np.array([5_432_100.0, 4_987_600.0, 350.0])
    local = terrain_nodes(2047, seed=5)
    utm = terrain_nodes(2047, seed=5, origin=tuple(off))
    pose = ((1500.0, 800.0, 20.0), 70.0, -12.0)
    e_local = stereo_eyes(*pose)
    e_utm = stereo_eyes(tuple(np.array(pose[0]) + off), *pose[1:])
    a = select(SelectionRequest((CloudView("t", local),), e_local, 3_000_000, resident=all_nodes("t", local)))
    b = select(SelectionRequest((CloudView("t", utm),), e_utm, 3_000_000, resident=all_nodes("t", utm)))
    c = select(
        SelectionRequest((CloudView("t", local, _model(t=off)),), e_utm, 3_000_000, resident=all_nodes("t", local))
    )
    assert len(a.draw) > 50
    for s in (b, c):
        assert sorted(s.draw_node.tolist()) == sorted(a.draw_node.tolist())
        ia, ib = np.argsort(a.draw_node), np.argsort(s.draw_node)
        np.testing.assert_allclose(s.draw_point_size_px[ib], a.draw_point_size_px[ia], rtol=1e-6)
        np.testing.assert_allclose(s.draw_distance[ib], a.draw_distance[ia], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(s.draw_priority[ib], a.draw_priority[ia], rtol=1e-6)
    sel = select(SelectionRequest((CloudView("t", utm),), e_utm, BIG, min_node_px=0.0, resident=all_nodes("t", utm)))
    assert _keys(sel) == set(np.flatnonzero(~outside_all(utm, np.eye(4), e_utm, origin=off)).tolist())


@pytest.mark.parametrize("scale", [1e-3, 1e3])
def test_a_scaled_cloud_seen_from_a_scaled_distance_selects_as_unscaled(terrain, scale):
    """Scaled by its model matrix and seen by a head scaled alike (position, eye separation, near and
    far planes): the same nodes, the same point sizes, the same priorities in the same order."""
    for pose in POSES[:3]:
        base = stereo_eyes(*pose)
        eyes = stereo_eyes(
            tuple(np.array(pose[0]) * scale), *pose[1:], ipd=0.064 * scale, near=EYE_NEAR * scale, far=5000.0 * scale
        )
        a = select(SelectionRequest((CloudView("t", terrain),), base, 3_000_000, resident=all_nodes("t", terrain)))
        b = select(
            SelectionRequest(
                (CloudView("t", terrain, _model(scale)),), eyes, 3_000_000, resident=all_nodes("t", terrain)
            )
        )
        assert len(a.draw) >= 8  # nodes to compare (8 looking down from 30 m, 301 otherwise)
        assert sorted(b.draw_node.tolist()) == sorted(a.draw_node.tolist()), f"pose {pose}"
        assert sorted(b.load_node.tolist()) == sorted(a.load_node.tolist())
        ia, ib = np.argsort(a.draw_node), np.argsort(b.draw_node)
        np.testing.assert_allclose(b.draw_point_size_px[ib], a.draw_point_size_px[ia], rtol=1e-9)
        np.testing.assert_allclose(b.draw_priority[ib], a.draw_priority[ia], rtol=1e-9)
        np.testing.assert_allclose(b.draw_distance[ib], a.draw_distance[ia] * scale, rtol=1e-9)
        # front to back alike: the order differs only among nodes at the same distance
        np.testing.assert_allclose(b.draw_distance, a.draw_distance * scale, rtol=1e-9)


def test_the_same_request_gives_the_same_selection(terrain):
    eyes = stereo_eyes(*POSES[0])
    req = SelectionRequest((CloudView("t", terrain),), eyes, 2_000_000, resident=all_nodes("t", terrain))
    a = select(req)
    clear_cache()
    b = select(req)
    for f in ("draw_node", "draw_point_size_px", "draw_distance", "load_node", "evict_node"):
        assert np.array_equal(getattr(a, f), getattr(b, f))
    assert b.stats.cold and not select(req).stats.cold


def test_fixed_point_size_mode(terrain):
    eyes = stereo_eyes(*POSES[0])
    sel = select(
        SelectionRequest(
            (CloudView("t", terrain),),
            eyes,
            1_000_000,
            resident=all_nodes("t", terrain),
            point_size="fixed",
            point_size_px=3.5,
        )
    )
    assert len(sel.draw) and np.all(sel.draw_point_size_px == 3.5)


def test_from_config_takes_the_keys_of_protocol_config(terrain):
    from protocol.config import defaults

    cfg = defaults() | {"budget": 123_456, "min_node_px": 3.0, "point_size": "fixed"}
    req = SelectionRequest.from_config(cfg, (CloudView("t", terrain),), stereo_eyes(*POSES[0]))
    assert (req.budget_points, req.min_node_px, req.point_size) == (123_456, 3.0, "fixed")
    assert SelectionRequest.from_config(cfg, (), stereo_eyes(*POSES[0]), budget_points=7).budget_points == 7


def test_no_clouds_and_bad_requests():
    eyes = stereo_eyes((0, 0, 0))
    assert select(SelectionRequest((), eyes, 10)).points_selected == 0
    with pytest.raises(ValueError):
        SelectionRequest((), (), 10)
    nodes = terrain_nodes(3)
    with pytest.raises(ValueError):
        SelectionRequest((CloudView("a", nodes), CloudView("a", nodes)), eyes, 10)


def test_selections_larger_than_the_first_buffers_grow_and_stay_exact():
    nodes = terrain_nodes(20_001, seed=9)  # > 8192 selected: the output buffers grow
    eyes = stereo_eyes((2000.0, 2000.0, 3000.0), 0.0, -89.0, far=None)  # the whole terrain below
    sel = select(SelectionRequest((CloudView("t", nodes),), eyes, BIG, min_node_px=0.0, resident=all_nodes("t", nodes)))
    expected = set(np.flatnonzero(~outside_all(nodes, np.eye(4), eyes)).tolist())
    assert len(expected) > 10_000
    assert _keys(sel) == expected and sel.points_selected == int(nodes.own_count[list(expected)].sum())


def test_the_floor_is_the_roots_in_view_and_a_budget_at_the_floor_draws_every_one():
    """A near cloud's children outrank a far cloud's root; at a budget of exactly the floor (and
    with last frame's selection, so the hysteresis band applies to new nodes) every root in view
    is still drawn, and the root behind the eyes is not counted."""
    near = terrain_nodes(255, size=(40.0, 40.0), relief=2.0, points_per_node=2_000, seed=2)
    far = terrain_nodes(63, size=(400.0, 400.0), points_per_node=3_000, seed=3)
    behind = terrain_nodes(15, size=(40.0, 40.0), points_per_node=1_000, seed=4)
    eyes = stereo_eyes((-20.0, 20.0, 4.0), 0.0, -10.0, far=None)
    clouds = (
        CloudView("near", near),
        CloudView("far", far, _model(t=(3_000.0, -200.0, 0.0))),
        CloudView("behind", behind, _model(t=(-2_000.0, 0.0, 0.0))),
    )
    res = {c.cloud_id: np.arange(len(c.nodes)) for c in clouds}
    roomy = select(SelectionRequest(clouds, eyes, 10_000_000, resident=res))
    visible = [c for c in clouds if c.cloud_id != "behind"]
    floor = sum(int(c.nodes.own_count[c.nodes.parent < 0].sum()) for c in visible)
    assert roomy.stats.points_floor == floor
    is_far_root = (roomy.draw_cloud == 1) & (roomy.draw_node == 0)
    near_children = (roomy.draw_cloud == 0) & (roomy.draw_node != 0)
    assert roomy.draw_priority[near_children].max() > roomy.draw_priority[is_far_root][0]  # outranked
    tight = select(SelectionRequest(clouds, eyes, floor, resident=res, previous=roomy))
    assert tight.points_selected <= floor
    assert tight.drawn_keys == {("near", 0), ("far", 0)}
    below = select(SelectionRequest(clouds, eyes, floor - 1, resident=res, previous=tight))
    assert below.points_selected <= floor - 1 and len(below.draw_node) == 1  # the budget still rules


def test_partial_nodes_fill_the_budget_to_the_point(terrain, rng):
    """The first node that does not fit is drawn in part (the remainder of the budget), its
    children are not entered, and the budget still holds, with last frame's hysteresis too."""
    eyes = stereo_eyes(*POSES[0])
    res = all_nodes("t", terrain)
    prev = None
    for budget in (12_345, 50_001, 400_007, 2_000_003):
        whole = select(SelectionRequest((CloudView("t", terrain),), eyes, budget, resident=res, hysteresis=0.0))
        sel = select(
            SelectionRequest((CloudView("t", terrain),), eyes, budget, resident=res, hysteresis=0.0, partial_nodes=True)
        )
        assert sel.points_selected == sel.points_drawn == budget  # to the point
        own = terrain.own_count[sel.draw_node]
        part = np.flatnonzero(sel.draw_count < own)
        assert len(part) == 1 and sel.draw_count[part[0]] == budget - whole.points_selected
        assert sel.stats.over_budget >= 1  # the budget limited this selection (the controller's anti-windup)
        assert np.array_equal(np.delete(sel.draw_count, part), np.delete(own, part))
        assert not np.isin(terrain.parent[sel.draw_node], sel.draw_node[part]).any()  # no child of it
        assert int(sel.draw_count.sum()) == budget and len(whole.draw_count) == len(whole.draw_node)
        assert np.array_equal(whole.draw_count, terrain.own_count[whole.draw_node])
        again = select(
            SelectionRequest((CloudView("t", terrain),), eyes, budget, resident=res, previous=prev, partial_nodes=True)
        )
        assert again.points_selected <= budget
        prev = again


def _unavailable_inner_nodes(terrain, sel, k):
    """``k`` drawn inner nodes of ``sel`` with drawn children: the unreadable nodes of a test."""
    drawn = set(sel.draw_node.tolist())
    inner = [n for n in sel.draw_node.tolist() if {int(terrain.child_lo[n]), int(terrain.child_hi[n])} & drawn]
    return [0] + inner[1 : 1 + k]


def test_unavailable_nodes_are_passed_through_to_their_children(terrain):
    """A node that does not read costs nothing, is never drawn or requested, and the selection
    goes on below it: the rest is what it would be were the node drawn, point sizes included."""
    eyes = stereo_eyes(*POSES[0])
    cv = (CloudView("t", terrain),)
    res = all_nodes("t", terrain)
    full = select(SelectionRequest(cv, eyes, BIG, resident=res))
    bad = _unavailable_inner_nodes(terrain, full, 5)
    unavailable = {"t": np.array(bad)}
    rest = {"t": np.setdiff1d(np.arange(len(terrain)), bad)}
    sel = select(SelectionRequest(cv, eyes, BIG, resident=rest, unavailable=unavailable))
    assert set(sel.draw_node.tolist()) == set(full.draw_node.tolist()) - set(bad)
    assert not set(bad) & set(sel.load_node.tolist()) and len(sel.load_node) == 0
    assert sel.stats.unavailable_nodes == len(bad)
    assert sel.points_drawn == sel.points_selected == full.points_drawn - int(terrain.own_count[bad].sum())
    size_of = dict(zip(full.draw_node.tolist(), full.draw_point_size_px.tolist()))
    assert all(size_of[n] == s for n, s in zip(sel.draw_node.tolist(), sel.draw_point_size_px.tolist()))
    budget = full.points_drawn // 3  # under a budget: it still holds, and nothing unavailable is charged
    tight = select(SelectionRequest(cv, eyes, budget, resident=rest, unavailable=unavailable, partial_nodes=True))
    assert tight.points_selected == tight.points_drawn == budget
    assert not set(bad) & set(tight.draw_node.tolist()) | set(tight.load_node.tolist())


def test_an_unavailable_root_lets_its_children_be_requested_and_a_resident_copy_is_still_drawn(terrain):
    eyes = stereo_eyes(*POSES[0])
    cv = (CloudView("t", terrain),)
    blocked = select(SelectionRequest(cv, eyes, 3_000_000))
    assert blocked.load_node.tolist() == [0]  # without: the root is wanted, nothing below it ever
    sel = select(SelectionRequest(cv, eyes, 3_000_000, unavailable=frozenset({("t", 0)})))
    kids = {int(terrain.child_lo[0]), int(terrain.child_hi[0])}
    assert set(sel.load_node.tolist()) == kids and len(sel.draw_node) == 0 and sel.points_selected > 0
    assert sel.stats.points_floor == 0  # an unreadable root is no floor
    copy = select(SelectionRequest(cv, eyes, 3_000_000, resident=frozenset({("t", 0)}), unavailable={"t": [0]}))
    assert copy.draw_node.tolist() == [0] and set(copy.load_node.tolist()) == kids  # the old copy on the GPU
