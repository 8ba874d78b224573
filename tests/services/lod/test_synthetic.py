import numpy as np
import pytest

from protocol.camera import projection_from_tangents as perspective
from services.lod.synthetic import stereo_eyes, terrain_nodes
from tests.services.lod.reference import eye_position


@pytest.mark.parametrize("n", [1, 2, 10, 1000, 1023])
def test_terrain_nodes_is_a_valid_kd_hierarchy(n):
    t = terrain_nodes(n, seed=1)
    assert len(t) == n and t.parent[0] == -1
    for i in range(1, n):
        p = t.parent[i]
        assert i in t.children(p)
        assert np.all(t.bbox_min[p] <= t.bbox_min[i]) and np.all(t.bbox_max[i] <= t.bbox_max[p])
        assert t.depth[i] == t.depth[p] + 1
    kids = np.zeros(n, np.int64)
    for i in range(n):
        kids[i] = sum(t.subtree_count[c] for c in t.children(i))
    assert np.array_equal(t.subtree_count, t.own_count + kids)
    assert np.all(t.spacing > 0)


def test_spacing_shrinks_with_depth():
    t = terrain_nodes(4095)
    per_level = [np.median(t.spacing[t.depth == d]) for d in range(12)]
    ratios = np.array(per_level[1:]) / np.array(per_level[:-1])
    assert np.all((ratios > 0.6) & (ratios < 0.8))  # ~1/sqrt(2) per level


def test_stereo_eyes_are_an_ipd_apart_and_project_forward():
    left, right = stereo_eyes((10.0, 20.0, 1.7), 90.0, 0.0, ipd=0.064)
    pl, pr = eye_position(left), eye_position(right)
    assert np.isclose(np.linalg.norm(pl - pr), 0.064)
    assert pl[0] < pr[0]  # looking +y, the right eye is at +x
    ahead = np.array([10.0, 30.0, 1.7, 1.0])
    clip = left.proj @ left.view @ ahead
    assert clip[3] > 0 and np.all(np.abs(clip[:3] / clip[3]) <= 1)


def test_reverse_z_maps_near_to_one_and_far_to_zero():
    p = perspective((-1, 1, -1, 1), 0.1, 100.0, "zero_to_one", reverse_z=True)
    for z, want in ((-0.1, 1.0), (-100.0, 0.0)):
        c = p @ np.array([0, 0, z, 1.0])
        assert np.isclose(c[2] / c[3], want)
