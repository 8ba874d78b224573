"""protocol.point_layout: slot byte layouts and attribute packing, as the loader writes and the
render process reads them."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.point_layout import ALIGN, SCHEME_LAYOUT, SlotLayout, columns_for_scheme, pack_attribute


@pytest.mark.parametrize("layout,count", [("rgba8", 5), ("u8", 7), ("u16", 3), ("u8x2", 9), ("none", 4)])
def test_sections_are_aligned_and_views_see_what_was_written(layout, count):
    sl = SlotLayout(layout, count)
    assert sl.position_bytes % ALIGN == 0 and sl.attribute_bytes % ALIGN == 0
    buf = bytearray(sl.nbytes)
    pos, attr = sl.views(buf)
    pos[:] = np.arange(count * 3, dtype=np.float32).reshape(count, 3)
    if attr is not None:
        attr[...] = 7
    pos2, attr2 = sl.views(bytes(buf))
    np.testing.assert_array_equal(pos2, pos)
    assert (attr2 is None) == (layout == "none")
    if attr2 is not None:
        assert (attr2 == 7).all() and attr2.shape[0] == count


def test_rgb_depth_is_the_datasets_not_the_nodes():
    dark16 = {c: np.array([0, 200, 65535], np.uint16) for c in ("red", "green", "blue")}
    out16 = pack_attribute("rgba8", dark16, rgb_bits=16)
    np.testing.assert_array_equal(out16[:, 0], [0, 0, 255])  # 200 of 65535 is nearly black
    out8 = pack_attribute(
        "rgba8", {c: np.array([0, 200, 255], np.uint16) for c in ("red", "green", "blue")}, rgb_bits=8
    )
    np.testing.assert_array_equal(out8[:, 1], [0, 200, 255])
    assert (out8[:, 3] == 255).all()


def test_returns_pack_number_and_count_and_schemes_fall_back_without_columns():
    out = pack_attribute("u8x2", {"return_number": np.array([1, 2]), "number_of_returns": np.array([2, 2])})
    np.testing.assert_array_equal(out, [[1, 2], [2, 2]])
    assert columns_for_scheme("rgb", ("X", "Y", "Z", "intensity")) == ()
    assert columns_for_scheme("intensity", ("intensity",)) == ("intensity",)
    assert set(SCHEME_LAYOUT) == {"rgb", "classification", "intensity", "elevation", "return_number", "level"}
