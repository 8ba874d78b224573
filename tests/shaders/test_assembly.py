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
    rasterizer's (every size and shape for rgb, the plainest, the fullest and fixed 1 px with and
    without the resolve's tile flags for every scheme; 32-bit words: llvmpipe has no 64-bit
    atomics), its resolve per depth-bit count, tiled and fullscreen, and every post pass."""
    from services.render.pipeline.programs import ProgramCache, all_variants

    cache = ProgramCache(gl_ctx)
    variants = all_variants()
    # + the overlay's marker, line and label programs
    assert len(variants) == 6 * 16 + (8 + 5 * 2 + 6 * 2) + 9 + 6 * 2 + 3
    for name, defines in variants:
        prog = cache.get(name, defines)
        assert prog.glo > 0
    assert len(cache) == len(variants)


def test_the_compute_words_64_bit_variant_asks_for_64_bit_atomics():
    """Where the driver has them (NVIDIA) the compute path is one exact 64-bit word per pixel;
    llvmpipe cannot compile it, so only its source is checked here."""
    from services.render.pipeline.programs import compute_defines, word_defines

    src = shaders.load("points_compute", "compute", compute_defines("rgb", True, True, False, word_bits=64))
    assert "#define WORD_BITS 64" in src and "#define DEPTH_BITS" not in src
    assert "#extension GL_NV_shader_atomic_int64 : require" in src
    resolve = shaders.load("resolve_compute", "fragment", word_defines(64, 20))
    assert "#extension GL_ARB_gpu_shader_int64 : require" in resolve
    plain = shaders.load("points_compute", "compute", compute_defines("rgb", True, True, False, word_bits=32))
    assert "#define WORD_BITS 32" in plain and "#define DEPTH_BITS 20" in plain
