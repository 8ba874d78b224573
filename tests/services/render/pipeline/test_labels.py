"""Measurement labels, rendered for real on llvmpipe at UTM-scale coordinates: the distance text
sits on a dark backdrop just above each eye's projection of the line's midpoint, grows with its
text, and costs nothing (no atlas, no program) while no measurement has one."""

import numpy as np
import pytest

from services.render.pipeline.labels import LIFT_PX, Labels, atlas_for, font_px, layout
from services.render.pipeline.programs import ProgramCache
from services.render.point_renderer import NodeDraw

from .conftest import EYE
from .test_overlay import (
    A,
    B,
    E,
    make,  # noqa: F401  (a fixture, used by name)
    pixel,
    utm_eyes,
)

MID = (A + B) / 2


def _text(img):
    return (img[..., :3].astype(int) > 200).all(axis=-1)  # white text over the red plane


def _backdrop(img):
    rgb = img[..., :3].astype(int)
    return (rgb[..., 0] < 110) & (rgb[..., 1] < 40) & (rgb[..., 2] < 40)


def test_the_distance_label_sits_above_the_midpoint_in_both_eyes(make):
    p = make()
    p.set_overlay([E + A, E + B], [(0, 1)], labels=["12.345 m"])
    p.render(utm_eyes(), [NodeDraw(1)])
    atlas = atlas_for(font_px(EYE[1]))
    mr, mc = pixel(MID)
    for e in (0, 1):
        img = p.read_eye(e)
        rows, cols = np.nonzero(_text(img))
        assert len(rows) > 40, f"eye {e}: only {len(rows)} text pixels"
        assert rows.max() <= mr - LIFT_PX and rows.min() >= mr - LIFT_PX - atlas.line_h - 6  # just above
        width = atlas.width("12.345 m")
        assert abs((cols.min() + cols.max()) / 2 - mc) <= 3 and cols.max() - cols.min() <= width + 2
        assert cols.max() - cols.min() >= 0.7 * width
        box = _backdrop(img)[rows.min() - 2 : rows.max() + 3, cols.min() : cols.max() + 1]
        assert box.mean() > 0.4  # the backdrop behind the text


def test_longer_text_makes_a_wider_label_and_without_labels_nothing_is_built(make):
    spans = {}
    for text in ("1 m", "12345.678 ft"):
        p = make()
        p.set_overlay([E + A, E + B], [(0, 1)], labels=[text])
        p.render(utm_eyes(), [NodeDraw(1)])
        cols = np.nonzero(_text(p.read_eye(0)))[1]
        spans[text] = cols.max() - cols.min()
    assert spans["12345.678 ft"] > 2.5 * spans["1 m"]
    bare = make()
    bare.set_overlay([E + A, E + B], [(0, 1)])  # a line without a label
    bare.render(utm_eyes(), [NodeDraw(1)])
    assert not _text(bare.read_eye(0)).any()
    assert bare.overlay.labels.gl.prog is None and bare.overlay.labels.gl.tex is None


def test_anchors_project_in_float64_and_bad_labels_are_refused(gl_ctx):
    lab = Labels(gl_ctx, ProgramCache(gl_ctx))
    try:
        anchor = E + np.array([0.0005, 0.0, -10.0])  # half a millimetre off the axis
        lab.set([anchor], ["x"])
        lab._ready(font_px(EYE[1]))
        (v, _) = lab.vertices(utm_eyes(), EYE)
        rel = layout("x", atlas_for(font_px(EYE[1])))
        shift = v[:, :2] - rel[:, :2]
        assert np.allclose(shift, shift[0]) and tuple(shift[0]) == (EYE[0] / 2, EYE[1] / 2)
        lab.set([E + [0.0, 0.0, 10.0]], ["behind"])  # behind the eye: left out
        lab._ready(font_px(EYE[1]))
        assert all(len(part) == 0 for part in lab.vertices(utm_eyes(), EYE))
        with pytest.raises(ValueError):
            lab.set([anchor, anchor], ["one"])
        lab.set([[np.nan, 0, 0], anchor], ["gone", "kept"])  # a non-finite anchor is dropped
        assert lab.texts == ["kept"]
    finally:
        lab.release()


def test_layout_has_a_backdrop_and_a_quad_per_visible_character():
    atlas = atlas_for(12)
    v = layout("1.5 m", atlas)
    assert len(v) == 6 * (1 + 4)  # the space draws nothing
    assert (v[:6, 2] < 0).all() and (v[6:, 2] >= 0).all()  # backdrop solid, glyphs sampled
    assert v[:, 1].min() == LIFT_PX
    assert font_px(180) == 10 and font_px(1512) == 48 and font_px(840) == 30
