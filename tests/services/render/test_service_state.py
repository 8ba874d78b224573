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
    turned = rig_navigate(rig, {"yaw": 90})
    assert np.allclose(turned[:3, 3], [1, 2, 3]) and np.allclose(turned[:3, 0], [0, 1, 0], atol=1e-12)
    assert np.allclose(rig_navigate(turned, {"reset": True}), np.eye(4))
