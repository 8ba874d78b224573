"""Render's CPU-side state: residency and GPU-memory eviction, eye matrices, rig navigation."""
import numpy as np

from services.render.hmd.optics import head_matrix
from services.render.hmd.simulated import SimulatedHMD
from services.render.service_state import Residency, eye_views, rig_navigate


class FakePipe:
    def __init__(self):
        self.evicted = []

    def evict(self, key):
        self.evicted.append(key)


def test_drawable_keeps_order_and_skips_missing():
    r = Residency()
    for k in (5, 1, 9):
        r.add(k, 100, "rgb", 0)
    keys, sizes = r.drawable(np.array([9, 7, 5], np.int64), np.array([1.0, 2.0, 3.0], np.float32), 3)
    assert keys == [9, 5] and sizes == [1.0, 3.0]
    assert r.points == 300 and list(r.keys_in("rgb")) == [5, 1, 9] and len(r.keys_in("u8")) == 0


def test_make_room_evicts_least_recently_drawn_outside_the_draw_list():
    r, pipe = Residency(), FakePipe()
    for frame, k in enumerate((1, 2, 3, 4)):
        r.add(k, 100, "rgb", frame)
    assert r.make_room(pipe, 150, 400, keep={1}) == 2
    assert pipe.evicted == [2, 3] and r.points == 200 and 1 in r.count


def test_eye_views_and_rig():
    hmd = SimulatedHMD(scale=0.1, scene={})
    head = head_matrix([10, 0, 2], 0, 0)
    views, projs, tans = eye_views(hmd, head)
    left_eye = np.linalg.inv(views[0])[:3, 3]
    assert np.allclose(left_eye, [10 - 0.0315, 0, 2])
    rig = rig_navigate(np.eye(4), {"translate": [1, 2, 3]})
    assert np.allclose(rig[:3, 3], [1, 2, 3])
    turned = rig_navigate(rig, {"yaw": 90})           # no pivot given: about the rig's translation
    assert np.allclose(turned[:3, 3], [1, 2, 3]) and np.allclose(turned[:3, 0], [0, 1, 0], atol=1e-12)
    assert np.allclose(rig_navigate(turned, {"reset": True}), np.eye(4))


def test_a_turn_is_in_place_about_the_head():
    """A simulated/desktop head lives in scene coordinates: turning must not swing it around the
    scene origin. Render passes the head's scene position ((rig @ hmd head)[:3, 3]) as the pivot."""
    hmd_head = head_matrix([10, 0, 2], 0, 0)
    for rig in (np.eye(4), rig_navigate(np.eye(4), {"translate": [3, -4, 1], "yaw": 30})):
        head = rig @ hmd_head
        turned = rig_navigate(rig, {"yaw": 90}, pivot=head[:3, 3])
        new_head = turned @ hmd_head
        assert np.allclose(new_head[:3, 3], head[:3, 3], atol=1e-9)           # stays where it stands
        assert np.allclose(new_head[:3, :3], rig_navigate(np.eye(4), {"yaw": 90})[:3, :3] @ head[:3, :3])
    # translate then turn: the pivot is where the head stood (the turn applies after the translation)
    head = hmd_head
    moved = rig_navigate(np.eye(4), {"yaw": 45, "translate": [1, 0, 0]}, pivot=head[:3, 3])
    assert np.allclose((moved @ hmd_head)[:3, 3], [11, 0, 2])


def test_make_room_keeps_evicting_until_a_contiguous_range_fits():
    """The pipeline's RangeAllocator needs one free range: after the point total fits, make_room
    evicts on until pool_stats()["largest_free"] holds the node. Random node sizes at full pool:
    no upload refused (before: about half of them)."""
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
    p, r = Pipe(cap), Residency()
    refused = 0
    for f in range(3000):
        n = rnd.randint(1000, 16384)
        r.make_room(p, n, cap, set(), replacing=f)
        if p.upload(f, n):
            r.add(f, n, "rgb", f)
        else:
            refused += 1
    assert refused == 0
    assert r.points > 0.6 * cap and r.points == cap - p.a.free_points


def test_make_room_does_not_count_a_same_count_reupload():
    """A colour-scheme switch re-uploads a resident node with its count into its own range:
    nothing needs to leave for it, even with the pool full."""
    r, pipe = Residency(), FakePipe()
    pipe.pool_stats = lambda: {"largest_free": 0}
    for frame, k in enumerate((1, 2, 3, 4)):
        r.add(k, 100, "rgb", frame)
    assert r.make_room(pipe, 100, 400, keep=set(), replacing=3) == 0 and pipe.evicted == []
    assert r.make_room(pipe, 100, 400, keep=set(), replacing=9) >= 1 and pipe.evicted[0] == 1


def test_the_view_survives_a_restart_through_the_run_dir(tmp_path):
    """Render writes rig + simulated pose (or playing path) to the run dir; a new render reads it back."""
    import time
    from services.render.service_state import restore_view, view_state, write_view
    scene = {"bbox_min": [0, 0, 0], "bbox_max": [100, 50, 20]}
    a = SimulatedHMD(scale=0.1, scene=scene)
    a.set_pose([10, -5, 30], 25.0, -12.0)
    rig = rig_navigate(np.eye(4), {"translate": [1, 2, 3], "yaw": 30}, pivot=[10, -5, 30])
    write_view(tmp_path, view_state(rig, a, None))
    b = SimulatedHMD(scale=0.1, scene=scene)
    rig_b, path = restore_view(tmp_path, b)
    assert path is None and np.allclose(rig_b, rig, atol=1e-12, rtol=0)
    assert np.allclose(b.wait_poses().head, a.wait_poses().head, atol=1e-12, rtol=0)
    # a playing path goes on where it was
    a.play_path("orbit", 1.0, True)
    note = {"spec": "orbit", "speed": 1.0, "loop": True, "t0_wall": time.time() - (time.monotonic() - a._path_t0)}
    write_view(tmp_path, view_state(np.eye(4), a, note))
    c = SimulatedHMD(scale=0.1, scene=scene)
    _, path = restore_view(tmp_path, c)
    assert path["spec"] == "orbit" and abs(c._path_t0 - a._path_t0) < 0.05
    # no file (first start) or a broken one: identity rig, the HMD's own start
    (tmp_path / "render_view.json").write_text("{not json")
    rig_d, path = restore_view(tmp_path, SimulatedHMD(scale=0.1, scene=scene))
    assert path is None and np.allclose(rig_d, np.eye(4))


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
        rnd, r, refused = random.Random(1), Residency(), 0
        buf = bytearray(SlotLayout("none", 8000).nbytes)
        for f in range(400):
            n = rnd.randint(500, 8000)
            r.make_room(pipe, n, cap, set(), replacing=f)
            if pipe.upload(f, "none", n, buf[:SlotLayout("none", n).nbytes], np.zeros(3), np.eye(4), 0, "elevation"):
                r.add(f, n, "elevation", f)
            else:
                refused += 1
        assert refused == 0 and r.points == pipe.pool_stats()["points"] and r.points > 0.8 * cap
    finally:
        pipe.release()
        ctx.release()
