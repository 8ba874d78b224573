// The compute rasterizer's words -> g-buffer colour + depth. TILED: over the tiles its points
// flagged only, one GL point per tile, TILE pixels wide, moved out of the view where the flag is
// 0 (the g-buffer is cleared before, so an unflagged tile is background; a fullscreen pass costs
// llvmpipe 8 ms before it reads a word, and a distant or sparse cloud flags a fraction of the
// tiles). Else a fullscreen pass (no clear: it writes every pixel; for an image the points cover
// mostly, where flagging costs the point pass more than it spares here). Every pixel drawn is
// written (an empty word: the background colour at depth 0); the hidden-area mask is drawn after
// it. Read only: words and flags are zeroed after it by glClearNamedBufferData, a memset (a write
// per pixel here costs llvmpipe a quarter of this pass). Defines: WORD_BITS, DEPTH_BITS, TILE
// (as points_compute.glsl, which writes them), TILED.
#ifndef TILED
#include "_fullscreen.glsl"
#elif defined VERTEX_SHADER
layout(std430, binding = 5) readonly buffer Tiles { uint tiles[]; };
uniform ivec2 u_image;             // the double-width image's size
uniform int u_tiles_row;

void main() {
    int t = gl_VertexID;
    if (tiles[t] == 0u) {
        gl_Position = vec4(2.0, 2.0, 0.0, 1.0);  // clipped
        return;
    }
    // the tile's centre, moved inward for a last partial tile (GL drops a point whose centre is
    // outside the view): it then redraws some pixels of its neighbour, with the same values
    vec2 size = vec2(u_image);
    vec2 c = (vec2(t % u_tiles_row, t / u_tiles_row) + 0.5) * float(TILE);
    c = min(c, max(size - 0.5 * float(TILE), 0.5 * size));
    gl_Position = vec4(c / size * 2.0 - 1.0, 0.0, 1.0);
    gl_PointSize = float(TILE);
}
#endif
#if defined FRAGMENT_SHADER
#if WORD_BITS == 64
#extension GL_ARB_gpu_shader_int64 : require
layout(std430, binding = 4) readonly buffer Words { uint64_t words[]; };
#else
layout(std430, binding = 4) readonly buffer Words { uint words[]; };
const uint COLOR_BITS = 32u - uint(DEPTH_BITS);
const uint B_BITS = COLOR_BITS / 3u;
const uint G_BITS = B_BITS + (COLOR_BITS % 3u >= 1u ? 1u : 0u);
const uint R_BITS = B_BITS + (COLOR_BITS % 3u >= 2u ? 1u : 0u);
const uint DEPTH_BASE = 95u << 23;
#endif
uniform int u_width;               // the double-width image's row length
uniform vec3 u_background;
layout(location = 0) out vec4 out_color;

void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    uint at = uint(px.y) * uint(u_width) + uint(px.x);
#if WORD_BITS == 64
    uint64_t word = words[at];
    if (word == 0ul) {
        out_color = vec4(u_background, 1.0);
        gl_FragDepth = 0.0;
        return;
    }
    out_color = unpackUnorm4x8(uint(word & 0xFFFFFFFFul));
    gl_FragDepth = uintBitsToFloat(uint(word >> 32));
#else
    uint word = words[at];
    if (word == 0u) {
        out_color = vec4(u_background, 1.0);
        gl_FragDepth = 0.0;
        return;
    }
    uvec3 m = (uvec3(1u) << uvec3(R_BITS, G_BITS, B_BITS)) - 1u;
    uvec3 q = uvec3(word >> (G_BITS + B_BITS), word >> B_BITS, word) & m;
    out_color = vec4(vec3(q) / vec3(m), 1.0);
    // the middle of the depth's rounding interval
    uint shift = 28u - uint(DEPTH_BITS);
    uint u = ((word >> COLOR_BITS) << shift) | ((1u << shift) >> 1);
    gl_FragDepth = uintBitsToFloat(u + DEPTH_BASE);
#endif
}
#endif
