"""The g-buffer holds the targets the enabled passes read and nothing else (real EGL allocations)."""

from __future__ import annotations

import itertools

import pytest

from services.render.pipeline import PointPipeline
from services.render.pipeline.programs import RESOLVE_TILE

from .conftest import EYE, base_config

POST = ("fill", "ssao", "edl", "blur")
ALWAYS = ["color", "depth", "eye_color[0]", "eye_color[1]"]


@pytest.fixture
def pipe(gl_ctx):
    p = PointPipeline(gl_ctx, EYE, base_config(), capacity_points=16)
    yield p
    p.release()


@pytest.mark.parametrize("on", list(itertools.product((False, True), repeat=4)))
def test_each_combination_of_post_passes_allocates_only_what_it_reads(pipe, on):
    passes = dict(zip(POST, on))
    pipe.configure(base_config(**passes))
    names = [t.name for t in pipe.gbuf.targets()]
    expected = ALWAYS[:2]
    if any(on):
        expected += ["ping[0]", "ping[1]"]
    if passes["fill"]:  # the one pass that rewrites depth
        expected += ["ping_depth[0]", "ping_depth[1]"]
    assert names == expected + ALWAYS[2:]
    px = 2 * EYE[0] * EYE[1]
    both_eyes, one_eye = 4 * px, 4 * px // 2  # every texel 4 bytes (RGBA8, DEPTH32F, R32F)
    assert pipe.gbuf.nbytes() == (len(names) - 2) * both_eyes + 2 * one_eye


def test_msaa_and_the_compute_path_add_their_own_targets_only(pipe):
    pipe.configure(base_config(msaa=4))
    assert [t.name for t in pipe.gbuf.targets()] == ALWAYS[:2] + ["ms_color", "ms_depth"] + ALWAYS[2:]
    px = 2 * EYE[0] * EYE[1]
    assert {t.name: t.nbytes for t in pipe.gbuf.targets()}["ms_depth"] == 4 * 4 * px
    pipe.configure(base_config(point_path="compute"))
    assert [t.name for t in pipe.gbuf.targets()] == ALWAYS[:2] + ["cs_words", "cs_tiles"] + ALWAYS[2:]
    word = pipe.point_pass.word_bits // 8  # one (depth, colour) word per pixel: 4 bytes on llvmpipe
    assert {t.name: t.nbytes for t in pipe.gbuf.targets()}["cs_words"] == word * px
    tiles = -(-2 * EYE[0] // RESOLVE_TILE) * -(-EYE[1] // RESOLVE_TILE)  # a flag per resolve tile
    assert {t.name: t.nbytes for t in pipe.gbuf.targets()}["cs_tiles"] == 4 * tiles
