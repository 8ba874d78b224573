"""Cloud transforms: composition about a pivot, exact quarter turns, render's hook."""

from __future__ import annotations

import numpy as np
import pytest

from services.interaction import transforms as T

LO, HI = (636001.76, 848935.2, 406.26), (637179.22, 849497.9, 520.51)  # autzen's box (feet)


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
    expect = 0.5 * np.array(
        [np.cos(a) * before[0] - np.sin(a) * before[1], np.sin(a) * before[0] + np.cos(a) * before[1], before[2]]
    )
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
    assert np.allclose(T.to_scene(one, T.to_world(m0, p)), p)  # the pivot stays put


def test_bad_transforms_are_refused():
    with pytest.raises(ValueError, match="positive"):
        T.compose(arranged(), scale=0.0, bbox=(LO, HI))
    with pytest.raises(ValueError, match="affine"):
        T.as_matrix(np.ones((4, 4)))
    with pytest.raises(ValueError, match="non-zero"):
        T.ray_to_world(arranged(), [0, 0, 0], [0, 0, 0])
