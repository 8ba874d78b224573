"""The shader assembler: defines after #version, includes, stage selection, every variant compiles."""

import pytest

import shaders


def test_defines_follow_version_and_stage_macro():
    src = shaders.load("edl", "fragment", {"FOO": 3, "BAR": True, "OFF": False})
    lines = src.splitlines()
    assert lines[0] == shaders.GLSL_VERSION
    assert lines[1] == "#define FRAGMENT_SHADER 1"
    assert "#define FOO 3" in lines and "#define BAR 1" in lines
    assert not any("OFF" in l for l in lines)
    assert src.index("#define BAR") < src.index("#line 1")


def test_includes_are_expanded():
    src = shaders.load("fill", "vertex")
    assert "#include" not in src
    assert "gl_VertexID" in src  # from _fullscreen.glsl


def test_programs_listed_without_snippets():
    names = shaders.available()
    for n in ("points", "fill", "edl", "ssao", "blur", "resolve", "hidden_mesh", "bare"):
        assert n in names
    assert not any(n.startswith("_") for n in names)
    assert shaders.stages_of("points") == ("vertex", "fragment")


@pytest.mark.parametrize(
    "bad",
    [
        ("points", "geometry", {}),
        ("nope", "vertex", {}),
        ("points", "vertex", {"1X": 1}),
        ("points", "vertex", {"X": "a\nb"}),
    ],
)
def test_errors_are_one_sentence(bad):
    with pytest.raises(shaders.ShaderSourceError):
        shaders.load(*bad)


def test_every_variant_compiles(gl_ctx):
    """All point variants (6 schemes x adaptive x round x paraboloids x stereo), the compute
    rasterizer's two passes per scheme, and every post pass."""
    from services.render.pipeline.programs import ProgramCache, all_variants

    cache = ProgramCache(gl_ctx)
    variants = all_variants()
    assert len(variants) == 6 * 16 + 6 * 2 + 10 + 3  # + the overlay's marker, line and label programs
    for name, defines in variants:
        prog = cache.get(name, defines)
        assert prog.glo > 0
    assert len(cache) == len(variants)
