"""Render's record of what is on the GPU: the resident part of a draw list, GPU-memory eviction
(least recently drawn first, until one contiguous range fits), against fakes and the real pipeline."""

import numpy as np

from services.render.residency import Residency


class FakePipe:
    """A renderer with a buffer per node: any node fits while the point total does."""

    def __init__(self):
        self.evicted = []

    def evict(self, key):
        self.evicted.append(key)

    def pool_stats(self):
        return {"largest_free": None}


def test_drawable_keeps_order_and_skips_missing():
    r = Residency(FakePipe())
    for k in (5, 1, 9):
        r.add(k, 100, "rgb", 0)
    keys, sizes, counts = r.drawable(np.array([9, 7, 5], np.int64), np.array([1.0, 2.0, 3.0], np.float32), 3)
    assert counts is None
    assert keys == [9, 5] and sizes == [1.0, 3.0]
    assert r.points == 300 and list(r.keys_in("rgb")) == [5, 1, 9] and len(r.keys_in("u8")) == 0


def test_make_room_evicts_least_recently_drawn_outside_the_draw_list():
    pipe = FakePipe()
    r = Residency(pipe)
    for frame, k in enumerate((1, 2, 3, 4)):
        r.add(k, 100, "rgb", frame)
    assert r.make_room(150, 400, keep={1}) == 2
    assert pipe.evicted == [2, 3] and r.points == 200 and 1 in r.count


def test_make_room_keeps_evicting_until_a_contiguous_range_fits():
    """The pipeline's RangeAllocator needs one free range: after the point total fits, make_room
    evicts on until pool_stats()["largest_free"] holds the node. Random node sizes at full pool:
    no upload refused (counting points only, about half of them are)."""
    import random

    from services.render.pipeline.pool import RangeAllocator

    class Pipe:
        def __init__(self, cap):
            self.a, self.at = RangeAllocator(cap), {}

        def evict(self, k):
            self.a.free(self.at.pop(k))

        def upload(self, k, n):
            if k in self.at:
                self.evict(k)
            st = self.a.alloc(n)
            if st is None:
                return False
            self.at[k] = st
            return True

        def pool_stats(self):
            return {"largest_free": self.a.largest_free, "free_points": self.a.free_points}

    rnd = random.Random(1)
    cap = 200_000
    p = Pipe(cap)
    r = Residency(p)
    refused = 0
    for f in range(3000):
        n = rnd.randint(1000, 16384)
        r.make_room(n, cap, set(), replacing=f)
        if p.upload(f, n):
            r.add(f, n, "rgb", f)
        else:
            refused += 1
    assert refused == 0
    assert r.points > 0.6 * cap and r.points == cap - p.a.free_points


def test_make_room_does_not_count_a_same_count_reupload():
    """A colour-scheme switch re-uploads a resident node with its count into its own range:
    nothing needs to leave for it, even with the pool full."""
    pipe = FakePipe()
    pipe.pool_stats = lambda: {"largest_free": 0}
    r = Residency(pipe)
    for frame, k in enumerate((1, 2, 3, 4)):
        r.add(k, 100, "rgb", frame)
    assert r.make_room(100, 400, keep=set(), replacing=3) == 0 and pipe.evicted == []
    assert r.make_room(100, 400, keep=set(), replacing=9) >= 1 and pipe.evicted[0] == 1


def test_make_room_against_the_real_pipeline_pool_refuses_no_upload():
    """The same churn on the real PointPipeline (EGL): its pool_stats() drives make_room."""
    import random

    import pytest

    moderngl = pytest.importorskip("moderngl")
    from protocol import config as cfg
    from protocol.point_layout import SlotLayout
    from services.render.service import make_renderer

    try:
        ctx = moderngl.create_standalone_context(backend="egl", require=450)
    except Exception as exc:  # pragma: no cover - no EGL here
        pytest.skip(f"no EGL: {exc}")
    cap = 100_000
    pipe = make_renderer(ctx, (32, 32), cfg.defaults(), cap)
    assert pipe.name == "pipeline"
    try:
        rnd, r, refused = random.Random(1), Residency(pipe), 0
        buf = bytearray(SlotLayout("none", 8000).nbytes)
        for f in range(400):
            n = rnd.randint(500, 8000)
            r.make_room(n, cap, set(), replacing=f)
            if pipe.upload(f, "none", n, buf[: SlotLayout("none", n).nbytes], np.zeros(3), np.eye(4), 0, "elevation"):
                r.add(f, n, "elevation", f)
            else:
                refused += 1
        assert refused == 0 and r.points == pipe.pool_stats()["points"] and r.points > 0.8 * cap
    finally:
        pipe.release()
        ctx.release()


def test_lod_hears_the_resident_set_3_frames_after_a_change_else_every_30():
    r = Residency(FakePipe())
    assert r.report_due(1)  # the first frame: lod knows nothing yet
    r.reported(1)
    r.add(7, 10, "rgb", 2)
    assert not r.report_due(3) and r.report_due(4)
    r.reported(4)
    assert not any(r.report_due(f) for f in range(5, 34)) and r.report_due(34)
    r.evict(7)
    assert r.changed and len(r) == 0 and r.points == 0
