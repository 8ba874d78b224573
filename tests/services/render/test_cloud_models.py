"""apply_cloud_model: a cloud's new model matrix reaches the resident nodes where the renderer can move them."""

import numpy as np

from services.render.cloud_models import apply_cloud_model


def test_render_hook_prefers_set_model():
    seen = []
    pipe = type("P", (), {"set_model": lambda self, keys, m: seen.append((keys, m))})()
    assert apply_cloud_model(pipe, [5, 6], np.eye(4))
    assert seen and seen[0][0] == [5, 6]
    assert not apply_cloud_model(object(), [1], np.eye(4))
