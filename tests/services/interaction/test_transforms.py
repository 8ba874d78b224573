"""Cloud transforms: composition about a pivot, exact quarter turns, the render hook on a real
GPU residency table (EGL on llvmpipe)."""
from __future__ import annotations

import numpy as np
import pytest

from services.interaction import transforms as T
from services.render.service_state import apply_cloud_model

LO, HI = (636001.76, 848935.2, 406.26), (637179.22, 849497.9, 520.51)     # autzen's box (feet)


def arranged():
    return T.translation([-(LO[0] + HI[0]) / 2, -(LO[1] + HI[1]) / 2, -LO[2]])


def test_rotation_about_the_centre_keeps_the_centre():
    m0 = arranged()
    c0 = T.centre(m0, LO, HI)
    m = T.compose(m0, rotate={"z": 37.0}, scale=0.5, bbox=(LO, HI))
    assert np.allclose(T.centre(m, LO, HI), c0, atol=1e-9)
    # a corner turned by 37 degrees and halved about the centre
    corner = T.to_scene(m, HI) - c0
    before = T.to_scene(m0, HI) - c0
    a = np.radians(37.0)
    expect = 0.5 * np.array([np.cos(a) * before[0] - np.sin(a) * before[1],
                             np.sin(a) * before[0] + np.cos(a) * before[1], before[2]])
    assert np.allclose(corner, expect, atol=1e-9)
    assert T.uniform_scale(m) == pytest.approx(0.5)


def test_quarter_turns_are_exact_and_compose():
    m0 = arranged()
    m = m0
    for _ in range(4):
        m = T.compose(m, rotate={"z": 90.0}, bbox=(LO, HI))
    assert np.array_equal(m[:3, :3], np.eye(3))
    assert np.allclose(m, m0, atol=1e-9)
    # two steps of 10 degrees are one of 20, about a fixed pivot
    p = [10.0, -20.0, 3.0]
    two = T.compose(T.compose(m0, rotate={"z": 10.0}, pivot=p), rotate={"z": 10.0}, pivot=p)
    one = T.compose(m0, rotate={"z": 20.0}, pivot=p)
    assert np.allclose(two, one, atol=1e-9)
    assert np.allclose(T.to_scene(one, T.to_world(m0, p)), p)          # the pivot stays put


def test_bad_transforms_are_refused():
    with pytest.raises(ValueError, match="positive"):
        T.compose(arranged(), scale=0.0, bbox=(LO, HI))
    with pytest.raises(ValueError, match="affine"):
        T.as_matrix(np.ones((4, 4)))
    with pytest.raises(ValueError, match="non-zero"):
        T.ray_to_world(arranged(), [0, 0, 0], [0, 0, 0])


def test_render_hook_moves_resident_rows_without_growing_the_matrix_table():
    moderngl = pytest.importorskip("moderngl")
    from services.render.pipeline.residency import Residency
    from tests.services.render.pipeline.conftest import slot_bytes
    ctx = moderngl.create_standalone_context(backend="egl", require=450)
    try:
        res = Residency(ctx, 10_000)
        pos = np.zeros((10, 3), np.float32)
        m0, m1 = arranged(), T.translation([1000.0, 0, 0]) @ arranged()
        for node in range(3):                          # cloud 0: three nodes, cloud 1: one node
            assert res.upload(node, "none", 10, slot_bytes("none", pos, None), [LO[0], LO[1], 500.0 + node], m0, 1)
        k1 = (1 << 32) | 0
        assert res.upload(k1, "none", 10, slot_bytes("none", pos, None), [LO[0], LO[1], 500.0], m1, 1)
        pipe = type("P", (), {"res": res})()
        m = m0
        for _ in range(100):                           # an interactive drag: 100 matrices
            m = T.compose(m, rotate={"z": 3.0}, scale=1.01, bbox=(LO, HI))
            assert apply_cloud_model(pipe, [0, 1, 2], m)
        assert len(res.models) == 2                    # replaced in place, not 100 new entries
        rows = [res._rows[k] for k in (0, 1, 2)]
        cid = int(res.record[rows[0], 5])
        assert np.array_equal(res.models[cid], m)
        assert {int(res.record[r, 5]) for r in rows} == {cid}
        assert np.allclose(res.record[rows, 3], [T.to_scene(m, [LO[0], LO[1], 500.0 + n])[2] for n in range(3)])
        other = int(res.record[res._rows[k1], 5])
        assert other != cid and np.array_equal(res.models[other], m1)   # the other cloud did not move
        # a node of cloud 0 uploaded after the transform finds the same matrix by value
        assert res.upload(3, "none", 10, slot_bytes("none", pos, None), [LO[0], LO[1], 500.0], m, 1)
        assert int(res.record[res._rows[3], 5]) == cid
        # two clouds sharing a matrix: moving one splits it off
        assert apply_cloud_model(pipe, [k1], m)
        assert int(res.record[res._rows[k1], 5]) == cid
        m2 = T.compose(m, rotate={"z": 90.0}, bbox=(LO, HI))
        assert apply_cloud_model(pipe, [k1], m2)
        assert int(res.record[res._rows[k1], 5]) != cid and np.array_equal(res.models[cid], m)
        res.release()
    finally:
        ctx.release()


def test_render_hook_prefers_set_model():
    seen = []
    pipe = type("P", (), {"set_model": lambda self, keys, m: seen.append((keys, m))})()
    assert apply_cloud_model(pipe, [5, 6], np.eye(4))
    assert seen and seen[0][0] == [5, 6]
    assert not apply_cloud_model(object(), [1], np.eye(4))
