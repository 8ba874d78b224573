"""A disabled technique compiles nothing: the programs a pipeline holds after real frames on EGL."""

from __future__ import annotations

import numpy as np
import pytest

from services.render.pipeline import PointPipeline, hidden_area_ring
from services.render.point_renderer import NodeDraw

from .conftest import EYE, add_plane, base_config, eyes


def _frame(gl_ctx, **cfg) -> PointPipeline:
    """A pipeline after one frame of a plane, with the HMD's hidden-area mesh given (as always)."""
    p = PointPipeline(gl_ctx, EYE, base_config(**cfg), capacity_points=20_000)
    add_plane(p, 1, n=60)
    p.render(eyes(hidden=hidden_area_ring(0.8, 24)), [NodeDraw(1)])
    return p


def _files(p: PointPipeline) -> list[str]:
    return sorted(name for name, _ in p.programs._progs)


def test_with_every_technique_off_only_the_point_program_is_compiled(gl_ctx):
    p = _frame(gl_ctx)  # hidden mesh off though meshes come, overlay on but empty
    try:
        assert _files(p) == ["points"]
        ((_, defines),) = p.programs._progs
        assert not any(v is True for _, v in defines)  # no technique's #define in it
    finally:
        p.release()


@pytest.mark.parametrize(
    "changes,added",
    [
        ({"hidden_mesh": True}, ["hidden_mesh"]),
        ({"edl": True}, ["edl"]),
        ({"ssao": True}, ["ssao"]),
        ({"fill": True}, ["fill", "fill"]),
        ({"blur": True}, ["blur", "blur"]),
        ({"msaa": 4}, ["resolve"]),
        ({"paraboloids": True}, []),  # a define of the one point program
    ],
)
def test_a_technique_compiles_its_own_programs_and_nothing_once_off_again(gl_ctx, changes, added):
    p = _frame(gl_ctx, **changes)
    try:
        assert _files(p) == sorted(["points", *added])
        compiled = len(p.programs)
        p.configure(base_config())
        p.render(eyes(hidden=hidden_area_ring(0.8, 24)), [NodeDraw(1)])
        assert len(p.programs) == compiled + (1 if changes.get("paraboloids") else 0)  # the all-off point variant
        assert np.any(p.read_eye(0)[..., 0] == 255)
    finally:
        p.release()
