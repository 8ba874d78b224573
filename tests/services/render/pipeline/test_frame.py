"""Per-frame assembly: float64 node-to-eye transforms, order, and a CPU cost flat in node count."""

import sys

import numpy as np
import pytest

from services.render.pipeline import look_at, perspective
from services.render.pipeline.frame import build_frame
from services.render.pipeline.node_store import NodeStore, attribute_words

from .conftest import grid, rgba, slot_bytes


def _store(ctx, origins, model=np.eye(4), n=4):
    store = NodeStore(ctx, capacity_points=max(len(origins) * n, 16), max_nodes=16)
    pos = grid(2, 2, 1.0, 1.0)[:n]
    for k, o in enumerate(origins):
        assert store.upload(100 + k, "rgba8", n, slot_bytes("rgba8", pos, rgba(n, (9, 9, 9))), o, model, k % 5)
    return store


def test_utm_scale_translation_is_exact(gl_ctx):
    """A node 5,000 km from the world origin, 10.25 m from the eye: float32 sees only 10.25."""
    o = np.array([5_123_456.75, 4_987_654.5, 312.0])
    eye = o + np.array([0.0, -10.25, 0.0])
    view = look_at(eye, o, up=(0, 0, 1))
    store = _store(gl_ctx, [o])
    proj = perspective(-1, 1, -1, 1, 0.1)
    fr = build_frame(store, np.array([100]), np.array([2.0], np.float32), [view, view], [proj, proj], 1)
    # the node origin in clip space: x = y = 0, z = near, w = distance
    np.testing.assert_allclose(fr.draws[0, 0:4], [0.0, 0.0, 0.1, 10.25], atol=1e-6)
    np.testing.assert_allclose(fr.draws[0, 4:8], fr.draws[0, 0:4])
    assert (fr.pr[0, 0, :, 3] == 0).all()  # rotation only: no big number on the GPU
    # the naive path (float32 world coordinates) is off by decimetres
    naive = (view.astype(np.float32) @ np.r_[o, 1].astype(np.float32))[:3]
    assert np.abs(naive - [0, 0, -10.25]).max() > 0.05


def test_front_to_back_and_missing_keys(gl_ctx):
    origins = [np.array([0, 0, -z], float) for z in (30, 10, 50, 20)]
    store = _store(gl_ctx, origins)
    keys = np.array([100, 101, 999, 102, 103])  # 999 is not resident
    sizes = np.arange(5, dtype=np.float32)
    P = [perspective(-1, 1, -1, 1, 0.1)]
    fr = build_frame(store, keys, sizes, [np.eye(4)], P, 1, "front_to_back")
    assert fr.nodes == 4 and fr.points == 16
    assert list(fr.draws[:, 3]) == [10, 20, 30, 50]  # clip w = distance along the view
    assert list(fr.draws[:, 8]) == [1, 4, 0, 3]  # sizes follow their nodes
    given = build_frame(store, keys, sizes, [np.eye(4)], P, 1, "given")
    assert list(given.draws[:, 3]) == [30, 10, 50, 20]
    pool = build_frame(store, keys[::-1], sizes[::-1], [np.eye(4)], P, 1, "pool")
    assert list(pool.draws[:, 3]) == [30, 10, 50, 20]  # upload order (100, 101, 102, 103)
    assert list(pool.draws[:, 8]) == [0, 1, 3, 4]  # sizes still follow their nodes
    assert (fr.indirect[:, 1] == 1).all() and (fr.indirect[:, 0] == 4).all()
    assert list(fr.indirect[:, 3]) == [0, 1, 2, 3]  # base instance = draw record
    assert fr.groups == [(0, 0, 4)]
    stereo = build_frame(store, keys, sizes, [np.eye(4), np.eye(4)], P + P, 2)
    assert (stereo.indirect[:, 1] == 2).all()


def test_counts_draw_the_first_points_of_a_node_and_follow_it(gl_ctx):
    """A node drawn in part (the budget's remainder): its command draws its first points only,
    whatever order the frame puts the nodes in; a count above the node's is the node whole."""
    origins = [np.array([0, 0, -z], float) for z in (30, 10, 50, 20)]
    store = _store(gl_ctx, origins)
    keys = np.array([100, 101, 999, 102, 103])  # 999 is not resident
    counts = np.array([4, 4, 4, 3, 9])  # node 102 in part
    P = [perspective(-1, 1, -1, 1, 0.1)]
    fr = build_frame(store, keys, np.ones(5, np.float32), [np.eye(4)], P, 1, "front_to_back", counts)
    assert list(fr.draws[:, 3]) == [10, 20, 30, 50] and list(fr.indirect[:, 0]) == [4, 4, 4, 3]
    assert fr.points == 15
    pool = build_frame(store, keys[::-1], np.ones(5, np.float32), [np.eye(4)], P, 1, "pool", counts[::-1])
    assert list(pool.draws[:, 3]) == [30, 10, 50, 20] and list(pool.indirect[:, 0]) == [4, 4, 3, 4]


def test_clouds_grouped_keeping_order(gl_ctx):
    store = NodeStore(gl_ctx, capacity_points=64, max_nodes=16)
    pos = grid(2, 2, 1.0, 1.0)
    m2 = np.eye(4)
    m2[0, 3] = 1000.0
    for k, (z, m) in enumerate([(30, np.eye(4)), (10, m2), (20, np.eye(4)), (5, m2)]):
        store.upload(k, "rgba8", 4, slot_bytes("rgba8", pos, rgba(4, (1, 1, 1))), np.array([0, 0, -z], float), m, 0)
    fr = build_frame(store, np.arange(4), np.ones(4, np.float32), [np.eye(4)], [perspective(-1, 1, -1, 1, 0.1)], 1)
    assert fr.groups == [(0, 0, 2), (1, 2, 2)]
    assert list(fr.draws[:, 3]) == [20, 30, 5, 10]  # front to back within each cloud
    assert fr.draws[2, 0] == pytest.approx(1000.0 * 1.0, rel=1e-6)


def test_frame_preparation_runs_no_python_per_node(gl_ctx):
    """build_frame at 5,000 nodes makes exactly the Python calls it makes at 50: the per-node work
    is numpy's, so its cost stays flat in Python overhead (bench/render.py reports the time; a timed
    assertion here would fail on a loaded machine, not on slow code)."""

    def calls(n):
        store = NodeStore(gl_ctx, capacity_points=n, max_nodes=n)
        rng = np.random.default_rng(0)
        pos = np.zeros((1, 3), np.float32)
        origins = rng.normal(size=(n, 3)) * 100
        for k in range(n):
            store.upload(k, "rgba8", 1, slot_bytes("rgba8", pos, rgba(1, (1, 2, 3))), origins[k], np.eye(4), 3)
        v = look_at((1, 2, 3), (0, 0, 0))
        keys = np.argsort(np.linalg.norm(origins - (1, 2, 3), axis=1)).astype(np.int64)  # as lod sends
        sizes = np.ones(n, np.float32)
        P = [perspective(-1, 1, -1, 1, 0.1)] * 2
        build_frame(store, keys, sizes, [v, v], P, 1)  # warm: first-use caches
        seen = []
        sys.setprofile(lambda frame, event, arg: seen.append(event) if event in ("call", "c_call") else None)
        try:
            build_frame(store, keys, sizes, [v, v], P, 1)
        finally:
            sys.setprofile(None)
        store.release()
        return len(seen)

    assert calls(5000) == calls(50) > 0


def test_attribute_words_pack_each_layout():
    rgba8 = np.array([[1, 2, 3, 4]], np.uint8)
    assert attribute_words("rgba8", rgba8, 1)[0] == 0x04030201
    assert attribute_words("u8", np.array([7], np.uint8), 1)[0] == 7
    assert attribute_words("u16", np.array([65000], np.uint16), 1)[0] == 65000
    assert attribute_words("u8x2", np.array([[2, 3]], np.uint8), 1)[0] == 2 | (3 << 8)
    assert (attribute_words("none", None, 3) == 0).all()
