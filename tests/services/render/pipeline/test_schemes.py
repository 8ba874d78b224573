"""Colour schemes map a known attribute to the colour of colors.py; switching re-uploads only it."""

import numpy as np
import pytest

from services.render.pipeline import PointPipeline, colors
from services.render.pipeline.pipeline import notes_for
from services.render.pipeline.programs import options_from
from services.render.point_renderer import NodeDraw

from .conftest import EYE, base_config, eyes, grid, slot_bytes


@pytest.fixture
def pipe(gl_ctx):
    p = PointPipeline(gl_ctx, EYE, base_config(point_size_px=4.0), capacity_points=100_000)
    yield p
    p.release()


def _center_color(p):
    img = p.read_eye(0)
    return tuple(int(v) for v in img[64, 64, :3])


def _node(p, key, layout, attr, z=0.0, depth=0, origin=(0.0, 0.0, -10.0)):
    pos = grid(40, 40, 4.0, 4.0, z)
    a = None if attr is None else np.repeat(np.asarray([attr]), len(pos), axis=0).reshape((len(pos),) + np.shape(attr))
    assert p.upload(key, layout, len(pos), slot_bytes(layout, pos, a), np.array(origin), np.eye(4), depth, "x")


def _close(a, b, tol=2):
    assert max(abs(x - y) for x, y in zip(a, b)) <= tol, (a, b)


@pytest.mark.parametrize("cls", [2, 5, 6, 9, 18, 40])
def test_classification(pipe, cls):
    pipe.configure(base_config(point_size_px=4.0, color_scheme="classification"))
    _node(pipe, 1, "u8", np.uint8(cls))
    pipe.render(eyes(), [NodeDraw(1)])
    _close(_center_color(pipe), colors.classification_color(cls))


def test_asprs_table_shape():
    assert len(colors.ASPRS_CLASSES) == 19
    assert colors.ASPRS_CLASSES[2][0] == "ground" and colors.ASPRS_CLASSES[9][0] == "water"
    b = colors.classification_color(9)
    assert b[2] > b[0] and b[2] > b[1]  # water is blue


@pytest.mark.parametrize("value", [0, 20000, 65535])
def test_intensity(pipe, value):
    pipe.configure(base_config(point_size_px=4.0, color_scheme="intensity"))
    _node(pipe, 1, "u16", np.uint16(value))
    pipe.render(eyes(), [NodeDraw(1)])
    _close(_center_color(pipe), colors.intensity_color(value))


@pytest.mark.parametrize("rn", [1, 2, 3, 9])
def test_return_number(pipe, rn):
    pipe.configure(base_config(point_size_px=4.0, color_scheme="return_number"))
    _node(pipe, 1, "u8x2", np.array([rn, 4], np.uint8))
    pipe.render(eyes(), [NodeDraw(1)])
    _close(_center_color(pipe), colors.return_color(rn))


@pytest.mark.parametrize("level", [0, 3, 11])
def test_level(pipe, level):
    pipe.configure(base_config(point_size_px=4.0, color_scheme="level"))
    _node(pipe, 1, "none", None, depth=level)
    pipe.render(eyes(), [NodeDraw(1)])
    _close(_center_color(pipe), colors.level_color(level))


def test_elevation_ramp(pipe):
    pipe.configure(
        base_config(point_size_px=4.0, color_scheme="elevation", **{"elevation.min": 90.0, "elevation.max": 110.0})
    )
    # node origin z = -10 in the cloud frame, the model lifts it by 105: world z = 95, t = 0.25
    model = np.eye(4)
    model[2, 3] = 105.0
    pos = grid(40, 40, 4.0, 4.0)
    pipe.upload(1, "none", len(pos), slot_bytes("none", pos, None), np.array([0, 0, -10.0]), model, 0, "elevation")
    view = np.eye(4)
    view[2, 3] = -105.0  # eye at world z 105, looking down -z
    pipe.render(eyes(view=view), [NodeDraw(1)])
    _close(_center_color(pipe), colors.elevation_color(0.25))


def test_rgb_and_mismatched_layout(pipe):
    _node(pipe, 1, "rgba8", np.array([10, 200, 30, 255], np.uint8))
    pipe.render(eyes(), [NodeDraw(1)])
    assert _center_color(pipe) == (10, 200, 30)
    pipe.configure(base_config(point_size_px=4.0, color_scheme="classification"))
    pipe.render(eyes(), [NodeDraw(1)])  # not re-uploaded yet: neutral grey
    assert _center_color(pipe) == colors.MISMATCH


def test_switch_rewrites_only_the_attribute(pipe):
    _node(pipe, 1, "rgba8", np.array([10, 200, 30, 255], np.uint8))
    start = int(pipe.store.start[pipe.store._rows[1]])
    before = pipe.store.positions.read()
    pipe.configure(base_config(point_size_px=4.0, color_scheme="classification"))
    # the loader sends the same node again with the new layout (positions unchanged)
    _node(pipe, 1, "u8", np.uint8(6))
    assert int(pipe.store.start[pipe.store._rows[1]]) == start  # same range, not reallocated
    assert pipe.store.positions.read() == before
    pipe.render(eyes(), [NodeDraw(1)])
    _close(_center_color(pipe), colors.classification_color(6))


def test_gbuffer_allocates_only_what_passes_read(pipe):
    assert pipe.gbuf.ping == [] and pipe.gbuf.ping_depth == [] and pipe.gbuf.ms_fbo is None
    pipe.configure(base_config(edl=True))
    assert len(pipe.gbuf.ping) == 2 and pipe.gbuf.ping_depth == []
    pipe.configure(base_config(fill=True, msaa=4))
    assert len(pipe.gbuf.ping_depth) == 2 and pipe.gbuf.ms_fbo is not None
    pipe.configure(base_config())
    assert pipe.gbuf.ping == [] and pipe.gbuf.ms_fbo is None


def test_notes_and_post_order():
    o = options_from({"paraboloids": True, "post_order": "blur,edl", "edl": True, "blur": True, "fill": True})
    assert o.post_chain == ("blur", "edl", "fill")
    assert any("early depth" in n for n in notes_for(o))
    with pytest.raises(ValueError):
        options_from({"post_order": "edl,edl"})
    with pytest.raises(ValueError):
        options_from({"msaa": 3})
