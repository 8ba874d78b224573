"""What render draws over the clouds: interaction's overlay through the clouds' model matrices,
handed to the renderer only when it or the matrices changed; the controllers' rays."""

import logging

import numpy as np
import pytest

from protocol import messages as M
from services.render.cloud_models import CloudModels
from services.render.residency import Residency
from services.render.scene_overlay import SceneOverlay, overlay_scene

LOG = logging.getLogger("test")


class BareRenderer:
    """A PointRenderer without an overlay pass (like the simple pass)."""

    name = "fake"
    eye_size = (1, 1)

    def __init__(self):
        self.overlays, self.pointers, self.models = [], [], []

    def configure(self, config):
        return []

    def upload(self, *a):
        return True

    def evict(self, key):
        pass

    def pool_stats(self):
        return {"largest_free": None}

    def set_model(self, keys, model):
        self.models.append((keys, model))

    def eye_projection(self, tangents, gl_projection):
        return gl_projection

    def resize(self, eye_size, eyes=None):
        self.eye_size = tuple(eye_size)

    def render(self, eyes, draws):
        return {}

    def read_eye(self, eye):
        return np.zeros((1, 1, 4), np.uint8)

    def eye_texture(self, eye):
        return None

    def release(self):
        pass


class Renderer(BareRenderer):
    """An OverlayRenderer (like the pipeline)."""

    def set_overlay(self, points, segments=(), point_colors=None, segment_colors=None, labels=None):
        self.overlays.append((np.asarray(points), labels))

    def set_pointers(self, rays):
        self.pointers.append(list(rays))


def overlay_msg(seq, world, labels=None):
    w = np.asarray(world, np.float64)
    return M.Overlay(
        seq, np.zeros(len(w), np.int32).tobytes(), w.tobytes(), np.array([[0, 1]], np.int32).tobytes(), labels
    )


def test_render_takes_world_points_through_each_clouds_model():
    m1 = np.eye(4)
    m1[:3, :3] *= 0.5
    m1[:3, 3] = [-318574.0, -424531.0, -200.0]  # a launcher-style recentring
    world = np.array([[637148.02, 849062.46, 422.24], [636268.20, 849260.72, 427.92], [1.0, 2.0, 3.0]])
    out = overlay_scene([1, 1, 7], world, [np.eye(4), m1])
    assert np.allclose(out[:2], world[:2] * 0.5 + m1[:3, 3], rtol=0, atol=1e-9)
    assert np.array_equal(out[2], world[2])  # unknown cloud: left as is
    with pytest.raises(ValueError):
        overlay_scene([0], world, [np.eye(4)])


def test_the_overlay_is_handed_over_once_and_again_when_its_cloud_moves():
    r = Renderer()
    clouds = CloudModels([np.eye(4)], r, Residency(r), LOG)
    ov = SceneOverlay(r, LOG)
    ov.update(clouds)  # nothing received yet
    assert r.overlays == []
    ov.received(overlay_msg(1, [[1, 2, 3], [4, 5, 6]], ["5.196 m"]))
    ov.update(clouds)
    ov.received(overlay_msg(2, [[1, 2, 3], [4, 5, 6]], ["5.196 m"]))  # interaction repeats it
    ov.update(clouds)
    assert len(r.overlays) == 1 and (ov.points, ov.labels) == (2, 1)
    moved = np.eye(4)
    moved[:3, 3] = [10, 0, 0]
    assert clouds.transform(0, moved) and not clouds.transform(0, moved.copy())
    ov.clouds_moved()
    ov.update(clouds)
    assert len(r.overlays) == 2 and np.allclose(r.overlays[1][0], [[11, 2, 3], [14, 5, 6]])
    assert clouds.transforms == 1 and clouds.note == {"model_0": moved.ravel().tolist()}


def test_a_renderer_without_an_overlay_pass_is_handed_nothing():
    r = BareRenderer()
    ov = SceneOverlay(r, LOG)
    ov.received(overlay_msg(1, [[1, 2, 3], [4, 5, 6]]))
    ov.update(CloudModels([], r, Residency(r), LOG))
    ov.show_pointers([((0, 0, 0), (0, 0, 1))], lambda ray: ray)
    assert (ov.points, ov.labels) == (0, 0) and r.overlays == [] and r.pointers == []


def test_pointers_go_through_the_rig_and_once_more_when_they_went_away():
    r = Renderer()
    ov = SceneOverlay(r, LOG)
    ov.show_pointers((), lambda ray: ray)  # none, none before: nothing to say
    ov.show_pointers([((0, 0, 0), (0, 0, 1))], lambda ray: ["scene", ray])
    ov.show_pointers((), lambda ray: ray)
    ov.show_pointers((), lambda ray: ray)
    assert r.pointers == [[["scene", ((0, 0, 0), (0, 0, 1))]], []]
